"""Doing one run: train (or plan, or build the control), save, test, and mark it complete.

Run as ``python -m sb3_agv.experiments.worker CONFIG FOLDER``, it is the process of one run
of a local sweep: ``CONFIG`` is the run's ``config.json`` content (a
:class:`~sb3_agv.experiments.runs.RunSpec` as JSON) and ``FOLDER`` the run folder. A fresh
interpreter per run keeps runs independent of each other and of the caller's main module (a
script, a notebook, a test runner). The Ray backend calls :func:`execute_run_to_files`.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from os import PathLike
from pathlib import Path
from typing import Optional, Sequence, Union

from sb3_agv.experiments.rollout import evaluate_and_record, evaluate_lifelong_and_record, untrained_fleet
from sb3_agv.experiments.runs import COMPLETE_FILE, CONFIG_FILE, RunSpec, write_json


def execute_run(spec: RunSpec, folder: Union[str, PathLike]) -> dict:
    """Do the run: train (or plan, or build the control or step planner), save, evaluate (a
    lifelong run for throughput), and write the marker last.

    Whatever ``folder`` held before is removed first, so an interrupted run starts over.
    Torch is limited to one thread: runs of a sweep run side by side, one per core.

    Args:
        spec: the run.
        folder: the run folder (created).

    Returns:
        The content of ``complete.json``: ``seconds`` (wall time of the whole run) and
        ``finished`` (a UTC timestamp).
    """
    folder = Path(folder)
    start = time.perf_counter()
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    write_json(folder / CONFIG_FILE, spec.to_dict())
    model = None
    if spec.is_trained:
        from sb3_agv.experiments.training import train_and_record  # torch: learned runs only

        model = train_and_record(spec, folder)
    if spec.lifelong:
        evaluate_lifelong_and_record(spec, folder, model)
    elif spec.is_planner:
        from sb3_agv.planners import make_planner

        evaluate_and_record(spec, folder, make_planner(spec.method, **spec.hyperparameters))
    else:
        evaluate_and_record(spec, folder, model if model is not None else untrained_fleet(spec))
    marker = {"seconds": time.perf_counter() - start, "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    write_json(folder / COMPLETE_FILE, marker)
    return marker


def execute_run_to_files(spec: RunSpec) -> dict[str, bytes]:
    """Do the run in a temporary folder and return its files' contents by name.

    The Ray backend uses this: a worker may not share a file system with the driver,
    which writes the files with :func:`sb3_agv.experiments.runs.write_run_files`.
    """
    with tempfile.TemporaryDirectory(prefix="sb3agv_run_") as scratch:
        folder = Path(scratch) / "run"
        execute_run(spec, folder)
        return {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Do the run; exit status 0 when it completed (an exception exits non-zero with its traceback)."""
    parser = argparse.ArgumentParser(prog="python -m sb3_agv.experiments.worker", description=__doc__)
    parser.add_argument("config", help="the run spec as JSON")
    parser.add_argument("folder", help="the run folder")
    args = parser.parse_args(argv)
    execute_run(RunSpec.from_dict(json.loads(args.config)), args.folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
