"""Training metrics of section 4 of the paper, computed from a run's ``progress.csv``.

A progress file has one row per training episode with the columns of
:data:`PROGRESS_COLUMNS`. From it:

* **global average reward**: the mean team reward over every training episode;
* **final reward**: the mean team reward over the last 100 episodes (all of them when the run
  is shorter);
* **episodes to 90% success**: the first episode ``e`` (1-based) at which the success rate
  of the window of episodes ``e - 99 .. e`` reaches 0.9. The window must be full, so the
  earliest possible answer is episode 100; ``None`` means "not reached".

Across seeds a metric is summarised as mean and sample standard deviation (``ddof=1``; 0 for
a single seed), and two methods are compared with Welch's t-test (unequal variances). Two
fleets tested on the same tasks are compared task by task with McNemar's exact test.
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from os import PathLike
from typing import Optional, Sequence, Union

import numpy as np

#: Columns of ``progress.csv``, in file order. ``team_reward`` is the sum over AGVs of the
#: episode's rewards; ``success`` 1 when every AGV ended on its goal; ``arrivals`` how many
#: did; ``length`` env steps; ``epsilon`` the exploration rate used (empty for methods
#: without one); ``loss`` the mean training loss of the episode's gradient steps (empty
#: before learning starts); ``oracle_queries`` distance-oracle lookups (A*-equivalent calls)
#: made during the episode; ``wall_time`` seconds since training started, at episode end;
#: ``deliveries`` goals reached in a lifelong episode (``on_target="restart"``; empty otherwise).
PROGRESS_COLUMNS = (
    "episode",
    "team_reward",
    "success",
    "arrivals",
    "length",
    "epsilon",
    "loss",
    "oracle_queries",
    "wall_time",
    "deliveries",
)
#: Columns that progress files written before they existed lack: read as empty.
LATER_PROGRESS_COLUMNS = ("deliveries",)

#: Window (episodes) of the final reward and of the success-rate milestone.
WINDOW = 100
#: Success-rate milestone of "episodes to 90% success".
SUCCESS_THRESHOLD = 0.9

Progress = dict[str, np.ndarray]


def read_progress(path: Union[str, PathLike]) -> Progress:
    """Read a ``progress.csv`` into one float64 array per column (empty cells are NaN).

    A file without a column of :data:`LATER_PROGRESS_COLUMNS` (written before it existed)
    reads as if that column were empty.

    Raises:
        ValueError: the file lacks a column of :data:`PROGRESS_COLUMNS` or holds a value
            that is not a number (the file, row and column are named).
    """
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        present = reader.fieldnames or []
        missing = [name for name in PROGRESS_COLUMNS if name not in present and name not in LATER_PROGRESS_COLUMNS]
        if missing:
            raise ValueError(f"{path}: progress file lacks column(s) {', '.join(missing)}")
        columns: dict[str, list[float]] = {name: [] for name in PROGRESS_COLUMNS}
        for row_number, row in enumerate(reader, start=2):
            for name in PROGRESS_COLUMNS:
                text = row.get(name, "")
                try:
                    columns[name].append(float(text) if text not in ("", None) else math.nan)
                except ValueError:
                    raise ValueError(f"{path}, line {row_number}: column {name!r} holds {text!r}, not a number") from None
    return {name: np.asarray(values, dtype=np.float64) for name, values in columns.items()}


def global_average_reward(team_rewards: Sequence[float]) -> float:
    """Mean episode team reward over the whole training run.

    Raises:
        ValueError: for an empty sequence.
    """
    rewards = _nonempty(team_rewards, "team_rewards")
    return float(rewards.mean())


def final_reward(team_rewards: Sequence[float], last: int = WINDOW) -> float:
    """Mean team reward of the last ``last`` episodes (of all of them in a shorter run).

    Raises:
        ValueError: for an empty sequence or ``last < 1``.
    """
    if last < 1:
        raise ValueError(f"last must be a positive number of episodes, got {last}")
    rewards = _nonempty(team_rewards, "team_rewards")
    return float(rewards[-last:].mean())


def rolling_rate(values: Sequence[float], window: int = WINDOW) -> np.ndarray:
    """Trailing mean over ``window`` episodes, float64 of the same length; the first
    ``window - 1`` entries average the episodes so far (used for the curves)."""
    if window < 1:
        raise ValueError(f"window must be a positive number of episodes, got {window}")
    values = np.asarray(values, dtype=np.float64)
    sums = np.cumsum(np.insert(values, 0, 0.0))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def episodes_to_success(
    success: Sequence[float], threshold: float = SUCCESS_THRESHOLD, window: int = WINDOW
) -> Optional[int]:
    """First episode (1-based) whose full trailing window of ``window`` episodes has a
    success rate of at least ``threshold``; None when no such episode exists.

    Args:
        success: 0/1 per training episode, in order.
        threshold: the milestone rate in (0, 1].
        window: episodes per window; the earliest possible answer is ``window``.
    """
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    if window < 1:
        raise ValueError(f"window must be a positive number of episodes, got {window}")
    success = np.asarray(success, dtype=np.float64)
    if len(success) < window:
        return None
    counts = np.convolve(success, np.ones(window), mode="valid")  # successes in episodes e-window+1 .. e
    # Counting successes avoids float rounding in rate >= threshold (0.9 * 100 is not 90.0 exactly).
    reached = np.flatnonzero(counts >= math.ceil(threshold * window - 1e-9))
    return int(reached[0]) + window if reached.size else None


@dataclass(frozen=True)
class TrainingMetrics:
    """The section 4 training metrics of one run.

    Attributes:
        global_average_reward: mean team reward over all training episodes.
        final_reward: mean team reward over the last 100 episodes.
        episodes_to_90: first episode whose window-100 success rate reaches 0.9, or None.
        final_success_rate: success rate of the last 100 training episodes.
        n_episodes: training episodes in the run.
        training_seconds: wall time of training (``wall_time`` at the last episode).
        oracle_queries: distance-oracle lookups during training (the paper's "A* calls").
    """

    global_average_reward: float
    final_reward: float
    episodes_to_90: Optional[int]
    final_success_rate: float
    n_episodes: int
    training_seconds: float
    oracle_queries: int


def training_metrics(progress: Progress) -> TrainingMetrics:
    """Compute :class:`TrainingMetrics` from the columns returned by :func:`read_progress`.

    Raises:
        ValueError: the progress holds no episode.
    """
    rewards = _nonempty(progress["team_reward"], "progress team_reward")
    return TrainingMetrics(
        global_average_reward=global_average_reward(rewards),
        final_reward=final_reward(rewards),
        episodes_to_90=episodes_to_success(progress["success"]),
        final_success_rate=float(progress["success"][-WINDOW:].mean()),
        n_episodes=len(rewards),
        training_seconds=float(progress["wall_time"][-1]),
        oracle_queries=int(np.nansum(progress["oracle_queries"])),
    )


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (``ddof=1``; 0.0 for one value) of ``values``.

    Raises:
        ValueError: for an empty sequence.
    """
    array = _nonempty(values, "values")
    return float(array.mean()), float(array.std(ddof=1)) if len(array) > 1 else 0.0


def welch_p_value(a: Sequence[float], b: Sequence[float]) -> Optional[float]:
    """Two-sided p-value of Welch's t-test (unequal variances) between samples ``a`` and
    ``b``; None when it is undefined (fewer than two values on a side, or both samples
    constant)."""
    from scipy.stats import ttest_ind

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return None
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        # Both constant: equal means give no evidence of a difference, unequal ones are
        # separated with certainty; scipy returns NaN for both.
        return 1.0 if a[0] == b[0] else 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy's precision note on near-constant samples
        p_value = float(ttest_ind(a, b, equal_var=False).pvalue)
    return None if math.isnan(p_value) else p_value


def mcnemar_p_value(ours: Sequence[bool], theirs: Sequence[bool]) -> float:
    """Two-sided exact McNemar p-value of two fleets' per-task successes on the same tasks.

    Args:
        ours, theirs: per task, whether each fleet solved it (bool ``(tasks,)``, the same tasks
            in the same order).

    Only the tasks that exactly one of the two solves count: under the null hypothesis each is
    equally likely to be either's, so the p-value is the two-sided binomial test of their split
    (1.0 when there is none).

    Raises:
        ValueError: when the two have different numbers of tasks.
    """
    from scipy.stats import binomtest

    ours, theirs = np.asarray(ours, dtype=bool), np.asarray(theirs, dtype=bool)
    if ours.shape != theirs.shape:
        raise ValueError(f"McNemar's test needs the same tasks: {ours.size} results against {theirs.size}")
    only_ours, only_theirs = int((ours & ~theirs).sum()), int((~ours & theirs).sum())
    if only_ours + only_theirs == 0:
        return 1.0
    return float(binomtest(only_ours, only_ours + only_theirs, 0.5).pvalue)


def _nonempty(values: Sequence[float], what: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise ValueError(f"{what} is empty: a run needs at least one episode")
    return array
