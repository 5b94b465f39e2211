"""Doing one run: train (or plan, or build the control), save, test, and mark it complete.

Run as ``python -m sb3_agv.experiments.worker CONFIG FOLDER``, it is the process of one run
of a local sweep: ``CONFIG`` is the run's ``config.json`` content (a
:class:`~sb3_agv.experiments.runs.RunSpec` as JSON) and ``FOLDER`` the run folder. A fresh
interpreter per run keeps runs independent of each other and of the caller's main module (a
script, a notebook, a test runner). The Ray backend calls :func:`execute_run_to_files`.

A complete run that the spec asks more tests of (status ``"retest"`` of
:func:`~sb3_agv.experiments.runs.run_status`: a lifelong run's fleet sizes or progress
patience, a one-shot run's shielded test or other fleet sizes) is not made again: its saved
model (or its control, planner or step planner) runs the tests it lacks, and what it recorded
stays.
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

from sb3_agv.experiments.rollout import (
    evaluate_and_record,
    evaluate_fleets_and_record,
    evaluate_lifelong_and_record,
    evaluate_through_shield_and_record,
    untrained_fleet,
)
from sb3_agv.experiments.runs import (
    COMPLETE_FILE,
    CONFIG_FILE,
    EVAL_FILE,
    FLEETS_EVAL_FILE,
    MODEL_FILE,
    RunSpec,
    read_json,
    read_spec,
    run_status,
    write_json,
    write_run_files,
)


def execute_run(spec: RunSpec, folder: Union[str, PathLike]) -> dict:
    """Do the run: train (or plan, or build the control or step planner), save, evaluate (a
    lifelong run for throughput; with ``spec.test_pibt_shield`` once more through the PIBT
    shield; with ``spec.test_fleets`` and ``spec.test_maps`` with those fleet sizes and on those
    maps), and write the marker last; or re-test a complete run that ``spec`` asks more tests of
    (:func:`retest_run`).

    Otherwise whatever ``folder`` held before is removed first, so an interrupted run starts
    over. Torch is limited to one thread: runs of a sweep run side by side, one per core.

    Args:
        spec: the run.
        folder: the run folder (created).

    Returns:
        The content of ``complete.json``: ``seconds`` (wall time of the whole run) and
        ``finished`` (a UTC timestamp).
    """
    folder = Path(folder)
    if run_status(folder, spec) == "retest":
        return retest_run(spec, folder)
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
    else:
        method = planner_of(spec) if spec.is_planner else model
        evaluate_and_record(spec, folder, method if method is not None else untrained_fleet(spec))
        if spec.test_pibt_shield:
            evaluate_through_shield_and_record(spec, folder, model)
        if spec.fleet_tests:
            evaluate_fleets_and_record(spec, folder, method)
    marker = {"seconds": time.perf_counter() - start, "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    write_json(folder / COMPLETE_FILE, marker)
    return marker


def retest_run(spec: RunSpec, folder: Union[str, PathLike]) -> dict:
    """Run the tests of ``spec`` that the complete run in ``folder`` lacks (it was made with
    fewer, :meth:`~sb3_agv.experiments.runs.RunSpec.extends_tests_of`), from its saved model
    for a learned run: a lifelong run's are added to ``eval.json`` (its recorded tests kept, in
    ``spec``'s order), a one-shot run's shielded test goes to ``pibt_shield_eval.json`` and its
    tests with other fleets and maps to ``fleets_eval.json`` (its recorded ones kept). Then
    ``config.json`` (``spec``) and the marker are rewritten, the marker last.

    A re-test is an addition: the tasks and streams are seeded as in the first test, and the
    model saved after training drives them as the trained one did, so a re-tested run holds
    what the run made with ``spec`` from the start would (tests in tests/test_lifelong_sweep.py
    and tests/test_one_shot_shield.py).

    Returns:
        The content of ``complete.json``: the run's marker, with ``retested`` (a UTC timestamp)
        and ``retest_seconds`` (wall time of the re-test) added.

    Raises:
        ValueError: a learned run whose ``model.zip`` was not kept (nothing to re-test with).
    """
    from sb3_agv.evaluation.loading import load_model

    folder = Path(folder)
    if spec.is_trained and not (folder / MODEL_FILE).is_file():
        raise ValueError(f"{folder} is a complete run that lacks tests asked of it now, and its {MODEL_FILE} was not "
                         "kept, so it cannot be re-tested: put its model back, or delete the folder to make the run "
                         "again")
    start = time.perf_counter()
    model = load_model(folder / MODEL_FILE) if spec.is_trained else None
    if spec.lifelong:
        evaluate_lifelong_and_record(spec, folder, model, recorded=read_json(folder / EVAL_FILE)["lifelong"])
    else:
        if spec.test_pibt_shield and not read_spec(folder).test_pibt_shield:
            evaluate_through_shield_and_record(spec, folder, model)
        if spec.fleet_tests:
            fleets = folder / FLEETS_EVAL_FILE
            recorded = read_json(fleets)["tests"] if fleets.is_file() else ()
            evaluate_fleets_and_record(spec, folder, planner_of(spec) if spec.is_planner else model, recorded)
    write_json(folder / CONFIG_FILE, spec.to_dict())
    marker = {**read_json(folder / COMPLETE_FILE), "retested": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "retest_seconds": time.perf_counter() - start}
    write_json(folder / COMPLETE_FILE, marker)
    return marker


def planner_of(spec: RunSpec):
    """The planner of a planner run, with the run's settings."""
    from sb3_agv.planners import make_planner

    return make_planner(spec.method, **spec.hyperparameters)


def execute_run_to_files(spec: RunSpec, recorded: Optional[dict[str, bytes]] = None) -> dict[str, bytes]:
    """Do the run in a temporary folder and return its files' contents by name.

    The Ray backend uses this: a worker may not share a file system with the driver,
    which writes the files with :func:`sb3_agv.experiments.runs.write_run_files`.
    ``recorded``: the files of the run's folder where it is complete (a run to re-test),
    put in the temporary folder first.
    """
    with tempfile.TemporaryDirectory(prefix="sb3agv_run_") as scratch:
        folder = Path(scratch) / "run"
        if recorded:
            write_run_files(folder, recorded)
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
