"""The report of a random-task sweep (plan ``random-tasks``): how fleets trained on random tasks
do on tasks they never saw, beside CBS, LaCAM and the no-learning control.

Every method of such a sweep is tested on the same unseen tasks (reset seeds from
:data:`sb3_agv.experiments.rollout.UNSEEN_TASK_SEED`, one per test episode), so episode ``k``
of every run is the same task and methods compare task by task. Per (layout, method), over
its seeds (each seed's test counts once):

* **success**: the share of unseen tasks solved (every AGV parked on its goal within the
  episode limit), mean and standard deviation over seeds;
* **makespan / CBS** and **SoC / CBS**: on the tasks that both the method and CBS solved, the
  method's summed makespans (sums of costs) over CBS's, so 1.00 is optimal in sum of costs
  (CBS's objective) and the makespan ratio may dip below 1;
* **tasks vs CBS**: how many tasks those ratios are taken over (summed over seeds);
* **ms / step**: wall-clock milliseconds per fleet step of the test, the method's decisions or
  planning included (a planner's search is spread over the steps of its plan);
* **beats control**: a learned method's mean success above the control's (through the PIBT
  shield: above the shielded control's), with as many AGVs.

A guided method whose runs all have a test-time eta chosen on validation tasks
(:mod:`~sb3_agv.experiments.eta_selection`) gets a second row, the same measures of its tests
at that eta; a method whose runs all have a shielded test
(:attr:`~sb3_agv.experiments.runs.RunSpec.test_pibt_shield`) a row of that test, "through the
PIBT shield" (its fleet's moves made conflict-free by PIBT), at the model's own eta and, where
the selection made it, at the validated one. Runs tested with other fleet sizes too
(:attr:`~sb3_agv.experiments.runs.RunSpec.test_fleets`; the ``random-tasks`` plan: twice the
training fleet, on as many unseen tasks of that fleet) get all these rows again per fleet size,
compared with CBS and the control at that size; runs tested on other maps
(:attr:`~sb3_agv.experiments.runs.RunSpec.test_maps`, e.g. the MovingAI warehouse) per map and
fleet size, their layout cell ``trained on -> tested on``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from sb3_agv.experiments.formatting import TextTable, format_percent, format_pm, layout_cell, write_table_report
from sb3_agv.experiments.rollout import one_shot_test_key
from sb3_agv.experiments.runs import RunRecord, TableReport, group_runs, load_sweep
from sb3_agv.methods import CONTROL_METHODS, LEARNED_METHODS, get_method

#: The planner every ratio is relative to (optimal in sum of costs).
REFERENCE = "cbs"
#: The no-learning control the learned methods are checked against.
CONTROL = CONTROL_METHODS[0]


def is_random_task_sweep(records: Sequence[RunRecord]) -> bool:
    """Whether every run trained and was tested on random one-shot tasks
    (:attr:`~sb3_agv.experiments.runs.RunSpec.random_tasks`, not lifelong)."""
    return bool(records) and all(record.spec.random_tasks and not record.spec.lifelong for record in records)


def ratios_to_reference(
    tests: Sequence[Sequence[dict]], reference: Optional[Sequence[dict]]
) -> tuple[Optional[float], Optional[float], int]:
    """Makespan / CBS and SoC / CBS of the module docstring.

    Args:
        tests: per test (a seed's run), its episodes as in ``eval.json`` (``success``,
            ``makespan``, ``sum_of_costs``), episode ``k`` on unseen task ``k``.
        reference: CBS's episodes on the same tasks, or None when there is no CBS run.

    Returns:
        ``(makespan ratio, SoC ratio, pairs)``: the summed makespans and sums of costs over
        CBS's on the ``pairs`` tasks that both solved (over all tests); the ratios are None
        when there are no such tasks.
    """
    ours_makespan = ours_soc = cbs_makespan = cbs_soc = 0.0
    pairs = 0
    for episodes in tests:
        for episode, optimal in zip(episodes, reference or ()):
            if episode["success"] and optimal["success"]:
                pairs += 1
                ours_makespan += episode["makespan"]
                ours_soc += episode["sum_of_costs"]
                cbs_makespan += optimal["makespan"]
                cbs_soc += optimal["sum_of_costs"]
    if not pairs:
        return None, None, 0
    return ours_makespan / cbs_makespan, ours_soc / cbs_soc, pairs


def unseen_task_rows(records: Sequence[RunRecord]) -> list[dict]:
    """One dict per (layout, method) with the measures of the module docstring, a second one
    (``validated_eta`` True, the chosen etas in its ``label``) for a guided method whose runs
    all have a test-time eta chosen on validation tasks (``sb3-agv select-eta``): their tests
    at that eta, and one more (``pibt_shield`` True) for a method whose runs all have a
    shielded test: that test (and where the eta selections have it, that test at the validated
    eta); all on the same unseen tasks. The same rows again for each other fleet size and map
    that all of a method's runs were tested with
    (:attr:`~sb3_agv.experiments.runs.RunSpec.fleet_tests`; ``n_agents`` and ``map`` say which),
    each against CBS's and the control's test there. Rows come per layout, its own map first, in
    fleet-size order.

    Raises:
        ValueError: the runs of one layout were tested on different numbers of tasks (they
            would not be the same tasks).
    """
    groups = group_runs(records)
    for layout in {record.spec.layout for record in records}:
        tests = {len(record.evaluation["episodes"]) for record in records if record.spec.layout == layout}
        if len(tests) > 1:
            raise ValueError(f"the runs on {layout} were tested on different numbers of tasks {sorted(tests)}: "
                             "they cannot be compared task by task")
    rows = []
    for (layout, method), runs in groups.items():
        reference = groups.get((layout, REFERENCE))
        label = get_method(method).label
        per_run = [tests_of(run) for run in runs]
        common = [key for key in per_run[0] if all(key in tests for tests in per_run[1:])]
        for key in common:
            test_map, n_agents, validated_eta, pibt_shield = key
            cbs = tests_of(reference[0]).get((test_map, n_agents, False, False)) if reference else None
            name = label
            if validated_eta:
                name += f", eta {', '.join(format(run.eta_selection['eta'], 'g') for run in runs)} (validated)"
            if pibt_shield:
                name += ", PIBT shield"
            rows.append(_row(layout, method, name, [tests[key] for tests in per_run], cbs["episodes"] if cbs else None,
                             validated_eta=validated_eta, pibt_shield=pibt_shield))
    order = {layout: index for index, layout in enumerate(dict.fromkeys(layout for layout, _ in groups))}
    # stable: methods keep their order
    rows.sort(key=lambda row: (order[row["layout"]], row["map"] != row["layout"], row["map"], row["n_agents"]))
    control = {(row["layout"], row["map"], row["n_agents"], row["pibt_shield"]): row["success"]
               for row in rows if row["method"] == CONTROL}
    for row in rows:
        versus = control.get((row["layout"], row["map"], row["n_agents"], row["pibt_shield"]))
        row["beats_control"] = row["success"] > versus if row["method"] in LEARNED_METHODS and versus is not None else None
    return rows


def tests_of(record: RunRecord) -> dict[tuple[str, int, bool, bool], dict]:
    """A one-shot run's tests by ``(map, AGVs, at the validated eta, through the PIBT shield)``,
    each the harness's metrics: its test, its shielded test, its tests with other fleets and on
    other maps, and the same at the eta ``sb3-agv select-eta`` chose where it has one; in that
    order."""
    own = (record.spec.layout, record.spec.training_fleet)
    tests = {(*own, False, False): record.evaluation}
    if record.shield_evaluation is not None:
        tests[(*own, False, True)] = record.shield_evaluation
    for test in record.fleet_evaluations:
        test_map, n_agents, pibt_shield = one_shot_test_key(test)
        tests[(test_map, n_agents, False, pibt_shield)] = test
    selection = record.eta_selection
    if selection is not None:
        tests[(*own, True, False)] = selection["evaluation"]
        if "pibt_shield_evaluation" in selection:
            tests[(*own, True, True)] = selection["pibt_shield_evaluation"]
        for test in selection.get("fleet_evaluations", ()):
            test_map, n_agents, pibt_shield = one_shot_test_key(test)
            tests[(test_map, n_agents, True, pibt_shield)] = test
    return tests


def _row(layout: str, method: str, label: str, tests: Sequence[dict], reference: Optional[Sequence[dict]],
         validated_eta: bool = False, pibt_shield: bool = False) -> dict:
    """One row of :func:`unseen_task_rows`: the measures over ``tests`` (per seed, the harness's
    metrics of its test, as in ``eval.json``), against CBS's episodes ``reference``;
    ``validated_eta`` says whether the tests are at the validated test-time eta, ``pibt_shield``
    whether they went through the PIBT shield."""
    success = [float(np.mean([e["success"] for e in test["episodes"]])) for test in tests]
    makespan_ratio, soc_ratio, pairs = ratios_to_reference([test["episodes"] for test in tests], reference)
    steps = sum(e["length"] for test in tests for e in test["episodes"])
    seconds = sum(e["wall_time"] for test in tests for e in test["episodes"])
    return {
        "layout": layout,
        "method": method,
        "label": label,
        "validated_eta": validated_eta,
        "pibt_shield": pibt_shield,
        "map": tests[0]["layout"],
        "n_agents": tests[0]["n_agents"],
        "seeds": len(tests),
        "tasks": len(tests[0]["episodes"]),
        "success": float(np.mean(success)),
        "success_std": float(np.std(success, ddof=1)) if len(success) > 1 else None,
        "makespan_ratio": makespan_ratio,
        "soc_ratio": soc_ratio,
        "tasks_vs_cbs": pairs,
        "ms_per_step": 1e3 * seconds / max(steps, 1),
    }


def unseen_task_table(rows: Sequence[dict]) -> TextTable:
    """The rows as a table."""
    def ratio(value: Optional[float]) -> str:
        return "N/A" if value is None else f"{value:.3f}"

    def verdict(value: Optional[bool]) -> str:
        return "-" if value is None else ("yes" if value else "no")

    tasks = sorted({row["tasks"] for row in rows})
    return TextTable(
        title=f"Unseen tasks ({'/'.join(map(str, tasks))} per layout, the same for every method)",
        headers=("Layout", "Method", "AGVs", "Seeds", "Success", "Makespan / CBS", "SoC / CBS", "Tasks vs CBS",
                 "ms / step", "Beats control"),
        rows=tuple(
            (layout_cell(row), row["label"], str(row["n_agents"]), str(row["seeds"]),
             format_percent(row["success"]) if row["success_std"] is None
             else format_pm(100 * row["success"], 100 * row["success_std"], 1) + "%",
             ratio(row["makespan_ratio"]), ratio(row["soc_ratio"]), str(row["tasks_vs_cbs"]),
             f"{row['ms_per_step']:.2f}", verdict(row["beats_control"]))
            for row in rows
        ),
        note="Success: unseen tasks solved (mean ± std over seeds). Makespan / CBS, SoC / CBS: summed over the tasks "
             "both the method and CBS solved. ms / step: wall time per fleet step of the test, planning included.",
    )


def build_unseen_report(root: Union[str, PathLike]) -> TableReport:
    """Load every complete run below ``root`` and compute the unseen-task table.

    Raises:
        ValueError: ``root`` holds no complete run, or runs that are not random-task runs.
    """
    records, interrupted = load_sweep(root)
    if not is_random_task_sweep(records):
        raise ValueError(f"{root} holds no complete random-task runs only (sb3-agv sweep --preset random-tasks)")
    return TableReport(Path(root), records, interrupted, unseen_task_rows(records))


def write_unseen_report(report: TableReport, out: Union[str, PathLike, None] = None,
                        command: Optional[str] = None, figures: bool = True) -> list[Path]:
    """Write ``unseen_tasks.md`` and ``unseen_tasks.csv`` to ``out`` (default ``<root>/report``),
    with ``figures=True`` also ``figures/unseen_tasks.png``, and return their paths."""
    plot = None
    if figures:
        from sb3_agv.experiments.figures import plot_unseen_success as plot
    return write_table_report(report, out, "unseen_tasks", "Fleets on tasks they never saw", unseen_task_table(report.rows),
                              plot, command)


__all__ = [
    "REFERENCE", "build_unseen_report", "is_random_task_sweep", "ratios_to_reference", "tests_of",
    "unseen_task_rows", "unseen_task_table", "write_unseen_report",
]
