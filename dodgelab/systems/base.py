"""The :class:`System` protocol: a system's own perception, the threats it hands its
planner, and its own risk test. The replay engine (:mod:`dodgelab.sim.replay`) calls only
this protocol and never names a system.

A system is built once per replay by ``Cls(config, planner, keypoints=...,
keypoint_options=...)`` and then driven in two passes:

1. **perception, open loop** — :meth:`System.perceive` for every frame in stamp order
   (the engine times it and charges ``stage_latency_ms`` through the latency model);
2. **closed loop** — :meth:`System.observe` for each perception output at the time it
   becomes visible, then :meth:`System.at_risk` (until the first trigger) and
   :meth:`System.threats` (what the planner is given).

A system may set the class attribute ``perception_shared = True`` when its perception
reads nothing of the planner (and :meth:`System.perceive` leaves no state that
:meth:`System.observe` and the rest need): the engine then perceives a trial once for
several planners and hands every closed loop a fresh system built for its planner
(:class:`dodgelab.sim.replay.PerceptionCache`). Without it every replay perceives anew.
``perception_config`` (a tuple of config section names) may say which sections its
perception reads, so replays differing only in other sections share it too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dodgelab.sim.trace import PerceptionRecord
from dodgelab.types import RgbdFrame

#: A UAV path ahead: trial times (n,) -> positions (n, 3).
PathFn = Callable[[np.ndarray], np.ndarray]


def camera_position(frame: RgbdFrame) -> np.ndarray | None:
    """The camera centre of a frame in the world (None without a pose): what a perception
    record carries so scoring can measure detection ranges."""
    T = frame.T_world_cam
    return None if T is None else np.asarray(T, float)[:3, 3].copy()


@runtime_checkable
class System(Protocol):
    """Perception + threat hand-over + risk test of one dodging system."""

    name: str
    #: the planner it drives when none is given
    default_planner: str
    #: what it hands its planner ("release_candidates", "ball_tracks", ...): a planner whose
    #: ``threat_kind`` differs (and is not "any") is refused before any output
    threat_kind: str
    #: one line shown beside its results (e.g. how a reimplementation differs), or None
    label: str | None
    #: True when it detects the projectile itself (its detections are scored for range
    #: and lead time against the real projectile)
    tracks_projectile: bool

    @staticmethod
    def required_roles(keypoints: str) -> list[str]:
        """Roles the recording must have beyond the UAV, depth, camera info and tf."""

    @staticmethod
    def needs_rgb(keypoints: str) -> bool:
        """Whether frames must carry decoded colour images."""

    def stage_latency_ms(self) -> dict[str, float]:
        """Model latency of each perception stage (ms), summed per frame."""

    def perceive(self, frame: RgbdFrame, t0_ns: int) -> PerceptionRecord:
        """One frame's perception output (``t_visible_s`` is filled by the engine)."""

    def observe(self, record: PerceptionRecord) -> None:
        """Take in an output that has just become visible (update the threats)."""

    def threats(self) -> list[Any]:
        """What the planner is handed now."""

    def surviving(self, t: float) -> int:
        """How many threats are still possible at ``t`` (for the record)."""

    def at_risk(self, t: float, position: np.ndarray, ahead: PathFn) -> bool:
        """The system's risk test: is the UAV at ``position`` following ``ahead`` at risk?"""

    def ivory(self) -> tuple[float, float, float]:
        """(alpha, beta, gamma) of the uncertainty tubes it draws (zeros: none)."""
