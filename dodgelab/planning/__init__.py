"""UAD trajectory planning (§III-B-2): MINCO, costs, L-BFGS, planners by name."""

from dodgelab.planning.registry import (
    HoverPlanner,
    Planner,
    UnknownPlannerError,
    available,
    get_planner,
)
from dodgelab.planning.trajectory import Trajectory
from dodgelab.planning.uad import UadNoSpatialPlanner, UadNoTemporalPlanner, UadPlanner

__all__ = ["HoverPlanner", "Planner", "Trajectory", "UadNoSpatialPlanner",
           "UadNoTemporalPlanner", "UadPlanner", "UnknownPlannerError", "available",
           "get_planner"]
