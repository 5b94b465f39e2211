"""Search-based multi-AGV path planners (CBS, LaCAM) and plan validation."""

from sb3_agv.planners.base import PlanningFailed
from sb3_agv.planners.cbs import CBS
from sb3_agv.planners.lacam import LaCAM
from sb3_agv.planners.validation import PlanCost, validate_paths

__all__ = ["CBS", "LaCAM", "PlanCost", "PlanningFailed", "validate_paths"]
