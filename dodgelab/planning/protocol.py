"""What the replay engine reads from a planner: the :class:`Planner` protocol and its
:class:`PlannerReport` (nuPlan's ``generate_planner_report``: compute spent so far).

The engine charges a planner's compute through one latency model
(:mod:`dodgelab.sim.latency`) from the report alone, so built-in and plug-in planners pay
alike: a planner that counts its cost evaluations (``evaluations`` not None) pays
``sim.latency_plan_ms + evaluations · sim.latency_plan_per_eval_ms`` per replan; one that
does not pays its measured wall time scaled to the reference machine
(``sim.latency_wall_scale``), and its results are then marked non-deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dodgelab.planning.trajectory import Trajectory
from dodgelab.types import UavState


@dataclass(frozen=True)
class PlannerReport:
    """Compute a planner spent since its last :meth:`Planner.reset`.

    ``solves``: optimisations run; ``evaluations``: cost + gradient evaluations, or
    ``None`` for a planner that does not count them (it is then charged its measured
    time); ``wall_ms``: measured wall time of its solves (reported, never charged unless
    the planner counts no evaluations or ``sim.latency = "measured"``).
    """

    solves: int = 0
    evaluations: int | None = 0
    wall_ms: float = 0.0

    def minus(self, before: PlannerReport) -> PlannerReport:
        """The compute spent between ``before`` and this report (one replan)."""
        ev = None if self.evaluations is None or before.evaluations is None \
            else self.evaluations - before.evaluations
        return PlannerReport(self.solves - before.solves, ev, self.wall_ms - before.wall_ms)


@runtime_checkable
class Planner(Protocol):
    """Everything the replay engine reads from a planner.

    ``threat_kind`` says what it plans against (``"release_candidates"``,
    ``"ball_tracks"`` or ``"any"``), so a system that hands it other threats is refused
    before any output. A system may read further, optional attributes of its own planners
    (PAPT + UAD: ``select(candidates)`` and ``spatial``); the engine reads none.
    """

    name: str
    threat_kind: str

    def reset(self) -> None:
        """Forget any state (start of a trial); the report starts again at zero."""

    def plan(self, t: float, uav_state: UavState, threats: list[Any],
             goal: np.ndarray) -> Trajectory | None:
        """A new trajectory starting at ``t``, or ``None`` to keep the current plan."""

    def report(self) -> PlannerReport:
        """The compute spent since :meth:`reset`."""


class SolveCounter:
    """Accumulates a :class:`PlannerReport` (a helper for planners that count)."""

    def __init__(self) -> None:
        self.solves = 0
        self.evaluations = 0
        self.wall_ms = 0.0

    def add(self, evaluations: int, wall_ms: float = 0.0) -> None:
        """Count one solve of ``evaluations`` cost evaluations."""
        self.solves += 1
        self.evaluations += int(evaluations)
        self.wall_ms += float(wall_ms)

    def report(self) -> PlannerReport:
        """The totals so far."""
        return PlannerReport(self.solves, self.evaluations, self.wall_ms)


class CountingPlanner:
    """The bookkeeping of a planner that counts its solves: the current plan, the last
    solve's result and a :class:`SolveCounter`, with :meth:`reset` and :meth:`report`."""

    current: Trajectory | None
    last: Any  # the planner's own record of its last solve (None before one)

    def __init__(self) -> None:
        self.current = None
        self.last = None
        self._count = SolveCounter()

    def reset(self, plan: Trajectory | None = None) -> None:
        """Forget the current plan (new trial), or set it."""
        self.current = plan
        self.last = None
        self._count = SolveCounter()

    def report(self) -> PlannerReport:
        """Solves and cost evaluations since :meth:`reset` (what the latency model charges)."""
        return self._count.report()

    @staticmethod
    def finite_state(t: float, uav_state: UavState, goal: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(p, v, a, goal)`` as (3,) arrays, or None when ``t`` or any of them is not
        finite (a planner then keeps its current plan)."""
        p, v, a = (np.asarray(x, float).reshape(3) for x in (uav_state.p, uav_state.v,
                                                              uav_state.a))
        g = np.asarray(goal, float).reshape(3)
        if not (np.isfinite(t) and np.all(np.isfinite(np.concatenate([p, v, a, g])))):
            return None
        return p, v, a, g
