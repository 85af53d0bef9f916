"""``papt-uad`` — the paper's system: 2D keypoints, PAPT lifts the wrists to 3D and spawns
release candidates (§III-A); the planner (UAD or a variant) is handed the candidates; the
risk test is the ivory-envelope test of §III-B-1."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dodgelab.config import Config
from dodgelab.perception.keypoints.registry import get_keypoint_source
from dodgelab.perception.papt import Papt
from dodgelab.sim.trace import PerceptionRecord
from dodgelab.systems.base import PathFn, camera_position
from dodgelab.threat.ivory import assess_risk, is_finite_candidate, surviving
from dodgelab.types import ReleaseCandidate, RgbdFrame


class PaptUadSystem:
    """Keypoints + PAPT + a planner of release candidates."""

    name = "papt-uad"
    default_planner = "uad"
    threat_kind = "release_candidates"
    label = None
    tracks_projectile = False
    #: keypoints and PAPT read only the frames and their recorded camera poses, never the
    #: planner: replays of one trial with several planners may perceive once
    perception_shared = True
    #: the config sections perception reads (the reader, PAPT, the perception latency):
    #: replays that differ only in threat/planning/scoring parameters perceive once too
    perception_config = ("log", "perception", "sim")

    def __init__(self, config: Config, planner: Any, keypoints: str = "recorded",
                 keypoint_options: dict[str, Any] | None = None) -> None:
        self.cfg = config
        self.planner = planner
        self.keypoints = keypoints
        self.source = get_keypoint_source(keypoints, **(keypoint_options or {}))
        self.source.reset()
        self.papt: Papt | None = None
        # One hypothesis per release instant: a candidate re-estimated at a later frame
        # (same person, joint and t_L on the grid) replaces the older estimate (§III-B-2:
        # one surviving trajectory per possible release time t_l).
        self._by_key: dict[tuple[int, int, int], ReleaseCandidate] = {}
        self._candidates: list[ReleaseCandidate] = []
        #: is_finite_candidate of every held candidate, by id (each tested once)
        self._finite: dict[int, bool] = {}
        self._spatial = bool(getattr(planner, "spatial", True))

    @staticmethod
    def required_roles(keypoints: str) -> list[str]:
        """The recorded keypoint topic when keypoints come from the log."""
        return ["keypoints"] if keypoints == "recorded" else []

    @staticmethod
    def needs_rgb(keypoints: str) -> bool:
        """A keypoint model needs the colour image; recorded keypoints do not."""
        return keypoints != "recorded"

    def stage_latency_ms(self) -> dict[str, float]:
        """Keypoint model, then PAPT (§IV-B-2's 26.4 ms split)."""
        return {"keypoints": self.cfg.sim.latency_keypoints_ms,
                "papt": self.cfg.sim.latency_papt_ms}

    def perceive(self, frame: RgbdFrame, t0_ns: int) -> PerceptionRecord:
        """Keypoints of the frame, then one PAPT step."""
        if self.papt is None:
            self.papt = Papt(self.cfg.perception, t0_ns)
        k0 = time.perf_counter()
        kp = self.source(frame)
        k1 = time.perf_counter()
        out = self.papt.step(frame, kp)
        joints = [(ps.person_id, ps.joints, ps.valid) for ps in out.persons]
        return PerceptionRecord(
            t_s=out.t, t_visible_s=out.t, keypoints=kp, joints=joints,
            new_candidates=list(out.candidates), surviving=0,
            timings_ms={**out.timings_ms, "keypoints": (k1 - k0) * 1e3}, skipped=out.skipped,
            camera_p=camera_position(frame))

    def observe(self, record: PerceptionRecord) -> None:
        """New candidates join (or replace their own earlier estimate)."""
        if not record.new_candidates:
            return
        for c in record.new_candidates:
            self._by_key[(c.person_id, c.joint, int(round(c.t_release_s * 1e4)))] = c
        self._candidates[:] = list(self._by_key.values())
        # the new objects are tested; every other held one was held before (alive, so
        # its id is its own)
        old = self._finite
        fresh = {id(c): is_finite_candidate(c) for c in record.new_candidates}
        self._finite = {id(c): fresh[id(c)] if id(c) in fresh else old[id(c)]
                        for c in self._candidates}

    def threats(self) -> list[ReleaseCandidate]:
        """Every candidate so far (the planner prunes by survival time itself)."""
        return list(self._candidates)

    def _selected(self) -> list[ReleaseCandidate]:
        sel = getattr(self.planner, "select", None)
        return list(sel(self._candidates)) if callable(sel) else list(self._candidates)

    def surviving(self, t: float) -> int:
        """Candidates the planner believes in that are still possible at ``t`` (eq. 7)."""
        fin = self._finite

        def finite(c: ReleaseCandidate) -> bool:  # each held candidate was tested once
            ok = fin.get(id(c))
            return is_finite_candidate(c) if ok is None else ok

        return len(surviving(self._selected(), t, finite))

    def at_risk(self, t: float, position: np.ndarray, ahead: PathFn) -> bool:
        """§III-B-1: the position and the path ahead against every surviving envelope
        grown by R_s (R ≡ 0 for a planner without spatial uncertainty)."""
        return bool(assess_risk(t, self._selected(), self.cfg.threat, position=position,
                                plan=ahead, spatial=self._spatial).at_risk)

    def ivory(self) -> tuple[float, float, float]:
        """The ivory model's (alpha, beta, gamma), zeros for a planner with R ≡ 0."""
        th = self.cfg.threat
        return (th.alpha, th.beta, th.gamma) if self._spatial else (0, 0, 0)
