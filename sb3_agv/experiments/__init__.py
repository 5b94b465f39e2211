"""Experiments: runs, resumable sweeps (local processes or Ray), the paper's training metrics,
Tables 2 and 3, figures and the claims check (``sb3-agv sweep`` / ``sb3-agv select-eta`` /
``sb3-agv report``).

The modules form layers; each imports only from the layers before it:

1. what a run is: :mod:`~sb3_agv.experiments.metrics` (a run's training progress and its
   statistics) and :mod:`~sb3_agv.experiments.runs` (a run's spec, folder, files and record),
   with the methods of :mod:`sb3_agv.methods`;
2. which runs: :mod:`~sb3_agv.experiments.plans` (the named sweep plans);
3. doing runs: :mod:`~sb3_agv.experiments.training` (torch) and
   :mod:`~sb3_agv.experiments.rollout` (the test through :mod:`sb3_agv.evaluation`), called by
   :mod:`~sb3_agv.experiments.worker` (one run), called by :mod:`~sb3_agv.experiments.sweep`
   (many, on local processes or Ray); :mod:`~sb3_agv.experiments.eta_selection` tests guided
   runs again, at a test-time eta chosen on validation tasks;
4. reading runs: :mod:`~sb3_agv.experiments.figures` (plots of run records) and
   :mod:`~sb3_agv.experiments.report` (tables, claims, and the files with the figures), for
   random-task sweeps :mod:`~sb3_agv.experiments.unseen` and for lifelong ones
   :mod:`~sb3_agv.experiments.throughput`;
   :mod:`~sb3_agv.experiments.formatting` shows numbers for both the report and the sweep;
5. :mod:`~sb3_agv.experiments.cli`, the commands.

Nothing here imports torch at import time; a run's process imports the learners it needs.
"""

from sb3_agv.experiments.metrics import (
    PROGRESS_COLUMNS,
    TrainingMetrics,
    episodes_to_success,
    final_reward,
    global_average_reward,
    mcnemar_p_value,
    mean_std,
    read_progress,
    rolling_rate,
    training_metrics,
    welch_p_value,
)
from sb3_agv.experiments.plans import SWEEP_PLANS, SweepPlan, estimate_sweep, get_plan
from sb3_agv.experiments.report import Claim, Report, build_report, print_report, write_report
from sb3_agv.experiments.runs import RunConflictError, RunRecord, RunSpec, find_runs, load_run, run_status
from sb3_agv.experiments.sweep import BackendUnavailable, SweepResult, plan_sweep, run_sweep
from sb3_agv.experiments.worker import execute_run

__all__ = [
    "BackendUnavailable",
    "Claim",
    "PROGRESS_COLUMNS",
    "Report",
    "RunConflictError",
    "RunRecord",
    "RunSpec",
    "SWEEP_PLANS",
    "SweepPlan",
    "SweepResult",
    "TrainingMetrics",
    "build_report",
    "episodes_to_success",
    "estimate_sweep",
    "execute_run",
    "final_reward",
    "find_runs",
    "get_plan",
    "global_average_reward",
    "load_run",
    "mcnemar_p_value",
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
