"""A guided fleet's test-time eta, chosen on validation tasks and never on its test.

A guided QMIX (A*-QMIX, A*-Guided Selection only) acts on the scores ``Q + eta G``. Which eta
is best at test depends on the layout and the model, and is not always the one it trained
with: docs/results measured a large model that solves 70 unseen tasks of 100 at eta 0.1 and 98
at eta 1, and complex models that lose 5-7 tasks from 0.1 to 1. Choosing eta on the
test tasks would flatter the test, so :func:`select_eta` chooses it on **validation tasks**:
random tasks whose reset seeds follow the run's test tasks' (``UNSEEN_TASK_SEED +
eval_episodes + k`` for ``k < validation_tasks``), so they are disjoint from the test (and, as
every unseen task, from training). The chosen eta solves the most validation tasks (a tie goes
to the smallest such eta: the least weight on G over the learned values); the run is then
tested at it on its own test tasks, as its sweep tested it at the trained eta, and where the
sweep tested it through the PIBT shield too
(:attr:`~sb3_agv.experiments.runs.RunSpec.test_pibt_shield`) or with other fleet sizes and maps
(:attr:`~sb3_agv.experiments.runs.RunSpec.fleet_tests`), so is it at the chosen eta (the eta is
chosen with the training fleet on its layout alone).

The result goes to the run folder's ``eta_selection.json``
(:data:`~sb3_agv.experiments.runs.ETA_SELECTION_FILE`), which the unseen-task report reads
(:func:`sb3_agv.experiments.unseen.unseen_task_rows`: a second row per method). ``sb3-agv
select-eta ROOT --etas 0.1 1 10`` does it for every guided random-task run of a sweep root.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Optional, Sequence, Union

from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.rollout import (
    evaluate_fleets,
    evaluate_one_shot,
    evaluation_env,
    evaluation_seed,
    one_shot_test_key,
)
from sb3_agv.experiments.runs import (
    ETA_SELECTION_FILE,
    MODEL_FILE,
    RunSpec,
    find_runs,
    read_eta_selection,
    read_spec,
    run_status,
    write_json,
)

#: Validation tasks per run by default (twice a sweep's 100 test tasks, for a choice with
#: more power than the test it is reported on).
VALIDATION_TASKS = 200


def has_test_time_eta(spec: RunSpec) -> bool:
    """Whether a run of ``spec`` has a test-time eta to choose: a one-shot random-task run of a
    guided method (:attr:`~sb3_agv.methods.Method.guided_exploration`); a lifelong run has no
    tasks to solve to choose it on."""
    return spec.random_tasks and not spec.lifelong and spec.method_entry.guided_exploration


def is_selectable(folder: Union[str, PathLike]) -> bool:
    """Whether the run in ``folder`` can have its test-time eta chosen: a complete run that
    :func:`has_test_time_eta`."""
    return has_test_time_eta(read_spec(folder)) and run_status(folder) == "complete"


def candidate_etas(etas: Sequence[float], validation_tasks: int) -> list[float]:
    """The candidate etas sorted, each once (as :func:`select_eta` tries them and records them).

    Raises:
        ValueError: no candidate, a negative one, or fewer than one validation task.
    """
    candidates = sorted({float(eta) for eta in etas})
    if not candidates or candidates[0] < 0:
        raise ValueError(f"the candidate etas must be at least one value, each >= 0, got {list(etas)}")
    if validation_tasks < 1:
        raise ValueError(f"validation_tasks must be >= 1, got {validation_tasks}")
    return candidates


def select_eta(folder: Union[str, PathLike], etas: Sequence[float], validation_tasks: int = VALIDATION_TASKS) -> dict:
    """Choose the run's test-time eta on validation tasks, test it there, and write
    ``eta_selection.json`` to the run folder.

    Args:
        folder: a complete random-task run of a guided method, with its ``model.zip``.
        etas: the candidate weights of G (each >= 0; at least one).
        validation_tasks: how many validation tasks (>= 1), see the module docstring.

    Returns:
        The content of ``eta_selection.json``: ``etas`` (the candidates, sorted),
        ``validation_tasks``, ``first_validation_seed``, ``validation_solved`` (per
        candidate, in that order, the validation tasks solved), ``training_eta``, ``eta``
        (the chosen one), ``evaluation`` (the harness's metrics of the test at ``eta``, as
        in ``eval.json``), for a run with a shielded test ``pibt_shield_evaluation`` (that
        test at ``eta``) and for a run with test fleets or maps ``fleet_evaluations`` (its
        ``fleets_eval.json`` tests at ``eta``, :func:`~sb3_agv.experiments.rollout.evaluate_fleets`).

    Raises:
        ValueError: the run is not complete, not a random-task run or not of a guided method
            (named), has no ``model.zip`` (not every sweep keeps its models), no candidate, a
            negative candidate or fewer than one validation task.
    """
    from sb3_agv.qmix import QMIX  # torch: only here, not for the report

    folder = Path(folder)
    etas = candidate_etas(etas, validation_tasks)
    if not is_selectable(folder):
        raise ValueError(f"{folder} is not a complete random-task run of a guided method (astar-qmix, "
                         "astar-selection): it has no test-time eta to choose")
    if not (folder / MODEL_FILE).is_file():
        raise ValueError(f"{folder} has no {MODEL_FILE} (the model was not kept): there is nothing to test")
    spec = read_spec(folder)
    model = QMIX.load(folder / MODEL_FILE)
    training_eta = model.eta
    first_validation_seed = evaluation_seed(spec) + spec.eval_episodes

    def test_at(eta: float, n_tasks: int, seed: int, **options):
        model.eta = eta
        env = evaluation_env(spec)
        return evaluate(model.policy_for(env), env, n_episodes=n_tasks, seed=seed, **options)

    solved = [sum(e.success for e in test_at(eta, validation_tasks, first_validation_seed).episodes) for eta in etas]
    chosen = etas[solved.index(max(solved))]  # index() finds the first best: the smallest eta of a tie
    test = test_at(chosen, spec.eval_episodes, evaluation_seed(spec), record_paths=True)
    selection = {
        "etas": etas,
        "validation_tasks": validation_tasks,
        "first_validation_seed": first_validation_seed,
        "validation_solved": solved,
        "training_eta": training_eta,
        "eta": chosen,
        "evaluation": test.to_dict(),
    }
    # Written before the other tests at the chosen eta: where they are cut short, the next
    # select-eta keeps the choice and adds them.
    write_json(folder / ETA_SELECTION_FILE, selection)
    return add_missing_tests(folder, selection, model)


def lacks_tests(spec: RunSpec, selection: dict) -> bool:
    """Whether ``selection`` (the run's ``eta_selection.json``) lacks tests at its chosen eta that
    the run has at its trained eta: the shielded one or some with other fleets or maps (it was made
    before the run had them)."""
    fleets = {one_shot_test_key(test) for test in selection.get("fleet_evaluations", ())}
    return (spec.test_pibt_shield and "pibt_shield_evaluation" not in selection) or not set(spec.fleet_tests) <= fleets


def add_missing_tests(folder: Union[str, PathLike], selection: dict, model=None) -> dict:
    """``selection`` (the run's ``eta_selection.json``) with the tests it lacks (:func:`lacks_tests`)
    added at its chosen eta, written back; ``model``: the run's model when the caller has it
    loaded (its eta is set to the chosen one)."""
    folder = Path(folder)
    spec = read_spec(folder)
    if model is None:
        from sb3_agv.qmix import QMIX  # torch: only here, not for the report

        model = QMIX.load(folder / MODEL_FILE)
    model.eta = selection["eta"]
    added = {}
    if spec.test_pibt_shield and "pibt_shield_evaluation" not in selection:
        added["pibt_shield_evaluation"] = evaluate_one_shot(spec, (spec.layout, spec.training_fleet, True), model)
    if spec.fleet_tests:
        added["fleet_evaluations"] = evaluate_fleets(spec, model, selection.get("fleet_evaluations", ()))
    selection = {**selection, **added}
    write_json(folder / ETA_SELECTION_FILE, selection)
    return selection


def select_eta_below(
    root: Union[str, PathLike],
    etas: Sequence[float],
    validation_tasks: int = VALIDATION_TASKS,
    layouts: Optional[Sequence[str]] = None,
    redo: bool = False,
) -> list[tuple[Path, Optional[dict], bool]]:
    """:func:`select_eta` for every selectable run below the sweep root ``root``.

    A run whose ``eta_selection.json`` was made with the same candidates and number of
    validation tasks is kept (the test is deterministic), unless ``redo``, and gets the tests at
    its chosen eta that the run has and the selection lacks (:func:`add_missing_tests`: the
    shielded one, other fleets and maps); one made with other settings is made again. A run without its
    ``model.zip`` (a sweep root may keep only some models) is listed with no selection.

    Args:
        root: the sweep root.
        etas, validation_tasks: as in :func:`select_eta`.
        layouts: only the runs on these layouts (default: all).
        redo: make every selection again.

    Returns:
        Per run, in folder order: ``(folder, selection, made)``, ``made`` False for a kept one
        (True where it got tests added);
        ``selection`` is None for a run without its model.

    Raises:
        ValueError: ``root`` holds no selectable run (of those layouts), or a bad argument.
    """
    wanted = candidate_etas(etas, validation_tasks)
    folders = [folder for folder in find_runs(root)[0] if is_selectable(folder)
               and (layouts is None or read_spec(folder).layout in layouts)]
    if not folders:
        raise ValueError(f"{root} holds no complete random-task run of a guided method"
                         + (f" on {', '.join(layouts)}" if layouts else ""))
    results = []
    for folder in folders:
        kept = None if redo else read_eta_selection(folder)
        if kept is not None and kept.get("etas") == wanted and kept.get("validation_tasks") == validation_tasks:
            if lacks_tests(read_spec(folder), kept):
                results.append((folder, add_missing_tests(folder, kept), True))
            else:
                results.append((folder, kept, False))
        elif not (folder / MODEL_FILE).is_file():
            results.append((folder, None, False))
        else:
            results.append((folder, select_eta(folder, wanted, validation_tasks), True))
    return results


__all__ = [
    "VALIDATION_TASKS", "add_missing_tests", "candidate_etas", "has_test_time_eta", "is_selectable", "lacks_tests",
    "select_eta", "select_eta_below",
]
