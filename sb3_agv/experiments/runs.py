"""What a run is: a method trained (or a planner run) on one layout with one seed, its folder,
its files and, once complete, its record. The bottom layer of :mod:`sb3_agv.experiments`:
doing a run is :mod:`~sb3_agv.experiments.worker`'s job, planning many
:mod:`~sb3_agv.experiments.plans`', reading them :mod:`~sb3_agv.experiments.report`'s.

A run's folder, ``<root>/<layout>/<method>/seed_<seed>/``, holds:

* ``config.json``: the :class:`RunSpec` (written first);
* ``progress.csv``: one row per training episode (columns
  :data:`sb3_agv.experiments.metrics.PROGRESS_COLUMNS`), learned methods only;
* ``model.zip``: the trained model (SB3 format), learned methods only;
* ``eval.json``: the evaluation harness's metrics of the greedy policy (epsilon = 0) or of
  the planner's plan, see :func:`sb3_agv.evaluation.evaluate`;
* ``rollout.json``: the cells every AGV visits in one greedy episode (for the route figures);
* ``complete.json``: the completion marker, written last. A folder without it is an
  interrupted run and is redone from scratch by the next sweep.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping, Optional, Union

import numpy as np

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.experiments.metrics import Progress, read_progress
from sb3_agv.methods import METHOD_NAMES, Method, get_method

CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
MODEL_FILE = "model.zip"
EVAL_FILE = "eval.json"
ROLLOUT_FILE = "rollout.json"
COMPLETE_FILE = "complete.json"

RunStatus = Literal["complete", "interrupted", "missing"]


class RunConflictError(ValueError):
    """A run folder holds a run with a different configuration than the one asked for."""


@dataclass(frozen=True)
class RunSpec:
    """What a run is: a method on a layout with a seed and hyperparameters.

    Args:
        layout: one of :data:`sb3_agv.envs.LAYOUTS`.
        method: a name of the registry :data:`sb3_agv.methods.METHODS`.
        seed: seed of the method (weights, exploration) and of the env.
        episodes: training episodes (0 for planners).
        eval_episodes: greedy evaluation episodes.
        hyperparameters: keyword overrides of the method's preset (learned methods) or of
            the planner's constructor (planners); JSON-serialisable values.

    Raises:
        ValueError: an unknown layout or method, a negative budget, a learned method with
            no training episodes, or hyperparameters that are not JSON values.
    """

    layout: str
    method: str
    seed: int
    episodes: int
    eval_episodes: int = 1
    hyperparameters: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}; expected one of {', '.join(LAYOUTS)}")
        get_method(self.method)  # raises ValueError for an unknown name
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1, got {self.eval_episodes}")
        if self.is_planner != (self.episodes == 0) or self.episodes < 0:
            kind = "a planner takes 0" if self.is_planner else "a learned method needs a positive number of"
            raise ValueError(f"run {self.method} on {self.layout}: {kind} training episodes, got {self.episodes}")
        try:
            # Stored as its JSON form, so a spec read back from config.json compares equal.
            normalised = json.loads(json.dumps(dict(self.hyperparameters)))
        except TypeError as exc:
            raise ValueError(f"run {self.method} on {self.layout}: hyperparameters must be JSON values: {exc}") from None
        object.__setattr__(self, "hyperparameters", normalised)

    @property
    def method_entry(self) -> Method:
        """The method's registry entry (label, kind, algorithm, reward distance)."""
        return get_method(self.method)

    @property
    def is_planner(self) -> bool:
        """Whether the method is a search-based planner (no training)."""
        return not self.method_entry.learned

    @property
    def label(self) -> str:
        """The method's name in the paper's tables."""
        return self.method_entry.label

    @property
    def relative_path(self) -> Path:
        """``<layout>/<method>/seed_<seed>``, the run's folder below the sweep root."""
        return Path(self.layout) / self.method / f"seed_{self.seed}"

    def to_dict(self) -> dict:
        """JSON-ready dict (the content of ``config.json``)."""
        return {
            "layout": self.layout,
            "method": self.method,
            "seed": self.seed,
            "episodes": self.episodes,
            "eval_episodes": self.eval_episodes,
            "hyperparameters": dict(self.hyperparameters),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RunSpec":
        """Inverse of :meth:`to_dict`.

        Raises:
            ValueError: a missing field (named) or a bad value.
        """
        missing = [key for key in ("layout", "method", "seed", "episodes") if key not in data]
        if missing:
            raise ValueError(f"run config lacks field(s) {', '.join(missing)}")
        return cls(
            layout=data["layout"],
            method=data["method"],
            seed=int(data["seed"]),
            episodes=int(data["episodes"]),
            eval_episodes=int(data.get("eval_episodes", 1)),
            hyperparameters=data.get("hyperparameters", {}),
        )


def read_spec(folder: Union[str, PathLike]) -> RunSpec:
    """The :class:`RunSpec` stored in ``folder/config.json``.

    Raises:
        ValueError: the file is missing or not a run config (the path is named).
    """
    path = Path(folder) / CONFIG_FILE
    try:
        return RunSpec.from_dict(json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{path} is not a readable run config: {exc}") from exc


def run_status(folder: Union[str, PathLike], spec: Optional[RunSpec] = None) -> RunStatus:
    """Whether the run in ``folder`` is ``"complete"`` (its marker exists), ``"interrupted"``
    (the folder exists without a marker) or ``"missing"``.

    Args:
        folder: the run folder.
        spec: when given, a complete run must have been made with exactly this spec.

    Raises:
        RunConflictError: a complete run in ``folder`` was made with another spec, so
            skipping it would mix configurations (use another sweep root or delete it).
    """
    folder = Path(folder)
    if not folder.exists():
        return "missing"
    if not (folder / COMPLETE_FILE).exists():
        return "interrupted"
    if spec is not None and read_spec(folder) != spec:
        raise RunConflictError(
            f"{folder} holds a complete run with config {read_spec(folder).to_dict()}, "
            f"not the requested {spec.to_dict()}; use another output folder or delete this run"
        )
    return "complete"


def write_run_files(folder: Union[str, PathLike], files: Mapping[str, bytes]) -> None:
    """Write a run's files (from :func:`sb3_agv.experiments.worker.execute_run_to_files`) into
    ``folder``, replacing what was there; the completion marker goes last.

    Raises:
        ValueError: ``files`` has no completion marker or a name that is not a plain file name.
    """
    if COMPLETE_FILE not in files:
        raise ValueError(f"run files lack the completion marker {COMPLETE_FILE}")
    for name in files:
        if Path(name).name != name or name in ("", ".", ".."):
            raise ValueError(f"run file name {name!r} is not a plain file name")
    folder = Path(folder)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name in sorted(files, key=lambda n: n == COMPLETE_FILE):
        (folder / name).write_bytes(files[name])


@dataclass(frozen=True)
class RunRecord:
    """A complete run, loaded for the report.

    Attributes:
        folder: the run folder.
        spec: its configuration.
        progress: the training progress columns (None for planners).
        evaluation: the ``eval.json`` metrics.
        rollout: the ``rollout.json`` content: ``starts``, ``goals`` and ``paths`` (one list
            of ``[row, col]`` per AGV), or None when the rollout is missing.
        seconds: wall time of the whole run (training, saving, testing), from ``complete.json``;
            None when the marker does not say.
    """

    folder: Path
    spec: RunSpec
    progress: Optional[Progress]
    evaluation: dict
    rollout: Optional[dict]
    seconds: Optional[float] = None


def load_run(folder: Union[str, PathLike]) -> RunRecord:
    """Load a complete run.

    Raises:
        ValueError: the run is not complete or one of its files is unreadable (named).
    """
    folder = Path(folder)
    if run_status(folder) != "complete":
        raise ValueError(f"{folder} is not a complete run (no {COMPLETE_FILE})")
    spec = read_spec(folder)
    progress = None if spec.is_planner else read_progress(folder / PROGRESS_FILE)
    rollout_path = folder / ROLLOUT_FILE
    return RunRecord(
        folder=folder,
        spec=spec,
        progress=progress,
        evaluation=_read_json(folder / EVAL_FILE),
        rollout=_read_json(rollout_path) if rollout_path.exists() else None,
        seconds=_read_json(folder / COMPLETE_FILE).get("seconds"),
    )


def find_runs(root: Union[str, PathLike]) -> tuple[list[Path], list[Path]]:
    """The run folders below ``root``: ``(complete, interrupted)``, each sorted.

    Raises:
        ValueError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder of runs")
    folders = sorted(path.parent for path in root.glob(f"*/*/seed_*/{CONFIG_FILE}"))
    complete = [f for f in folders if (f / COMPLETE_FILE).exists()]
    interrupted = [f for f in folders if not (f / COMPLETE_FILE).exists()]
    return complete, interrupted


def group_runs(records: Iterable[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Runs by ``(layout, method)``, in layout then registry order, each list by seed."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    order = sorted(records, key=lambda r: (LAYOUTS.index(r.spec.layout), METHOD_NAMES.index(r.spec.method), r.spec.seed))
    for record in order:
        groups.setdefault((record.spec.layout, record.spec.method), []).append(record)
    return groups


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` to ``path`` as indented JSON with sorted keys, NumPy scalars and arrays
    as plain values (how ``config.json``, ``eval.json`` and ``complete.json`` are written)."""
    path.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_value) + "\n")


def _json_value(value: Any):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"a value of type {type(value).__name__} is not JSON-serialisable")


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable JSON: {exc}") from exc
