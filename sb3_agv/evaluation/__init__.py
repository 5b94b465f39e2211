"""Evaluate any method (learned fleet, random fleet, callable, planner) through the env with the
paper's Table 2 metrics."""

from sb3_agv.evaluation.callbacks import FleetEvalCallback
from sb3_agv.evaluation.harness import (
    DEADLOCK_WINDOW,
    TABLE2_COLUMNS,
    EpisodeRecord,
    EvaluationResult,
    RandomPolicy,
    evaluate,
    results_table,
)
from sb3_agv.evaluation.loading import load_model

__all__ = [
    "DEADLOCK_WINDOW",
    "TABLE2_COLUMNS",
    "EpisodeRecord",
    "EvaluationResult",
    "FleetEvalCallback",
    "RandomPolicy",
    "evaluate",
    "load_model",
    "results_table",
]
