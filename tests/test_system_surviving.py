"""papt-uad's surviving count (finiteness tested once per candidate) against
threat.ivory.surviving on everything it holds, as candidates arrive and replace."""

from __future__ import annotations

import numpy as np

from dodgelab.config import Config
from dodgelab.sim.trace import PerceptionRecord
from dodgelab.systems.papt_uad import PaptUadSystem
from dodgelab.threat.ivory import surviving
from dodgelab.types import ReleaseCandidate


class _Latest:
    """A planner that believes only the newest candidates (as Ours-NoTemporal does)."""

    spatial = True

    def select(self, cands):
        last = max((c.created_s for c in cands), default=None)
        return [c for c in cands if c.created_s == last]


def test_surviving_count_equals_ivory_surviving() -> None:
    rng = np.random.default_rng(11)
    for planner in (object(), _Latest()):
        sysm = PaptUadSystem(Config(), planner)
        for step in range(60):
            t = 0.05 * step
            new = []
            for _ in range(int(rng.integers(0, 5))):
                p0 = rng.normal(size=3)
                if rng.random() < 0.15:
                    p0[int(rng.integers(3))] = np.nan
                new.append(ReleaseCandidate(
                    t_release_s=round(t - float(rng.integers(0, 6)) * 0.02, 4), p0=p0,
                    v0=rng.normal(size=3), survival_s=float(rng.uniform(-0.1, 0.8)),
                    created_s=t, person_id=int(rng.integers(2)), joint=9))
            sysm.observe(PerceptionRecord(t_s=t, t_visible_s=t, keypoints=None, joints=[],
                                          new_candidates=new, surviving=0, timings_ms={}))
            for tq in (t, t + 0.013, t + 0.4):
                want = len(surviving(sysm._selected(), tq))
                assert sysm.surviving(tq) == want
