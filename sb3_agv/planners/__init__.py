"""Search-based multi-AGV path planners and plan validation.

``CBS`` is optimal in sum of costs; ``LaCAM`` (with PIBT) is fast and complete, and with
``anytime=True`` (LaCAM*) keeps improving its plan. Both plan on a ``GridMap`` with start and
goal cells or on a reset ``WarehouseEnv``, and return one ``(row, col)`` path per AGV padded
to the makespan; ``validate_paths`` checks any plan against the env's conflict model.
"""

from sb3_agv.planners.base import Planner, PlanningFailed
from sb3_agv.planners.cbs import CBS
from sb3_agv.planners.lacam import LaCAM
from sb3_agv.planners.validation import (
    EndpointError,
    IllegalMoveError,
    InvalidPlanError,
    NodeConflictError,
    PlanCost,
    SwapConflictError,
    validate_paths,
)

__all__ = [
    "CBS",
    "EndpointError",
    "IllegalMoveError",
    "InvalidPlanError",
    "LaCAM",
    "NodeConflictError",
    "PlanCost",
    "Planner",
    "PlanningFailed",
    "SwapConflictError",
    "validate_paths",
]
