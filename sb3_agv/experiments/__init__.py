"""Experiments: runs, resumable sweeps (local processes or Ray), the paper's training metrics,
Tables 2 and 3, figures and the claims check (``sb3-agv sweep`` / ``sb3-agv report``).

Nothing here imports torch at import time; a run's process imports the learners it needs.
"""

from sb3_agv.experiments.metrics import (
    PROGRESS_COLUMNS,
    TrainingMetrics,
    episodes_to_success,
    final_reward,
    global_average_reward,
    mean_std,
    read_progress,
    rolling_rate,
    training_metrics,
    welch_p_value,
)
from sb3_agv.experiments.presets import PRESETS, Preset, get_preset
from sb3_agv.experiments.report import Claim, Report, build_report, print_report, write_report
from sb3_agv.experiments.runs import (
    LEARNED_METHODS,
    METHOD_LABELS,
    METHODS,
    PLANNER_METHODS,
    RunConflictError,
    RunRecord,
    RunSpec,
    execute_run,
    find_runs,
    load_run,
    run_status,
)
from sb3_agv.experiments.sweep import BackendUnavailable, SweepResult, plan_sweep, run_sweep

__all__ = [
    "BackendUnavailable",
    "Claim",
    "LEARNED_METHODS",
    "METHODS",
    "METHOD_LABELS",
    "PLANNER_METHODS",
    "PRESETS",
    "PROGRESS_COLUMNS",
    "Preset",
    "Report",
    "RunConflictError",
    "RunRecord",
    "RunSpec",
    "SweepResult",
    "TrainingMetrics",
    "build_report",
    "episodes_to_success",
    "execute_run",
    "final_reward",
    "find_runs",
    "get_preset",
    "global_average_reward",
    "load_run",
    "mean_std",
    "plan_sweep",
    "print_report",
    "read_progress",
    "rolling_rate",
    "run_status",
    "run_sweep",
    "training_metrics",
    "welch_p_value",
    "write_report",
]
