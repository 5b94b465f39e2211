"""The report of a lifelong sweep (plan ``lifelong``): goals reached per 100 steps when every AGV
that reaches its goal gets a new one, beside step-by-step PIBT.

Every run of such a sweep is tested on the same unseen task streams (reset seeds from
:data:`sb3_agv.experiments.rollout.UNSEEN_TASK_SEED`) at each of its fleet sizes, a fleet
without and with the PIBT shield, and through the shield with its progress patience where the
plan asks (:func:`sb3_agv.experiments.rollout.evaluate_lifelong_and_record`), on its layout and
on the plan's test maps. Per (layout, map, method, shield setting, fleet size), over its seeds:

* **throughput**: deliveries per 100 steps, each seed's mean over its streams, then mean and
  standard deviation over seeds;
* **vs PIBT**: that mean over PIBT's on the same layout, map and fleet size, and Welch's p-value
  between the two methods' per-stream throughputs, every seed's streams pooled (so it speaks
  of these trained models, not of training seeds in general);
* **vs control**: a learned fleet's the same way over the no-learning control's with the same
  shield setting: what learning adds to the A*-distances;
* **interventions per step** (rule-pool interventions per AGV-step), **decision ms per step**
  (wall time of the method's choice of one fleet step) and **executed collisions** (must be 0).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.experiments.formatting import TextTable, format_p, format_pm, layout_cell, write_table_report
from sb3_agv.experiments.metrics import welch_p_value
from sb3_agv.experiments.rollout import lifelong_test_key
from sb3_agv.experiments.runs import RunRecord, TableReport, group_runs, load_sweep
from sb3_agv.methods import CONTROL_METHODS, STEP_PLANNER_METHODS, get_method
from sb3_agv.planners.shield import DEFAULT_SHIELD_PATIENCE

#: The method every throughput is compared with.
REFERENCE = STEP_PLANNER_METHODS[0]
#: The no-learning control every learned fleet is also compared with (with the same shield setting).
CONTROL = CONTROL_METHODS[0]


def is_lifelong_sweep(records: Sequence[RunRecord]) -> bool:
    """Whether every run trained and was tested lifelong (:attr:`~sb3_agv.experiments.runs.RunSpec.lifelong`)."""
    return bool(records) and all(record.spec.lifelong for record in records)


def stream_throughputs(test: dict) -> list[float]:
    """Deliveries per 100 steps of each stream of one test (an entry of a lifelong ``eval.json``)."""
    return [100.0 * deliveries / test["steps"] for deliveries in test["deliveries"]]


def shield_setting(row: dict) -> str:
    """A row's (or test's) shield setting in words: ``"-"``, ``"yes"`` or ``"yes, progress K"``."""
    if not row["pibt_shield"]:
        return "-"
    return "yes" if row.get("progress_patience") is None else f"yes, progress {row['progress_patience']}"


def throughput_rows(records: Sequence[RunRecord]) -> list[dict]:
    """One dict per (layout, map, method, shield setting, fleet size) with the measures of the
    module docstring; ``map`` is where the fleet was tested (the layout it trained on, or a test
    map), ``pibt_shield`` and ``progress_patience`` (None without) name the shield setting.

    Raises:
        ValueError: the runs of one layout were tested on different streams (numbers or
            lengths), so they cannot be compared.
    """
    for layout in {record.spec.layout for record in records}:
        shapes = {(test["n_episodes"], test["steps"]) for record in records if record.spec.layout == layout
                  for test in record.evaluation["lifelong"]}
        if len(shapes) > 1:
            raise ValueError(f"the lifelong runs on {layout} were tested on different streams "
                             f"(streams, steps: {sorted(shapes)}): they cannot be compared")
    cells: dict[tuple, list[dict]] = {}
    for (layout, method), runs in group_runs(records).items():
        for run in runs:
            for test in run.evaluation["lifelong"]:
                test_map, n_agents, *shield = lifelong_test_key(test)
                cells.setdefault((layout, test_map, method, tuple(shield), n_agents), []).append(test)

    def comparison(streams: list[float], other: Optional[list[dict]]) -> tuple[Optional[float], Optional[float]]:
        """Mean throughput over ``other``'s (its tests pooled) and Welch's p; Nones without ``other``
        (or when it delivered nothing: no ratio)."""
        theirs = [value for test in other or () for value in stream_throughputs(test)]
        if not np.mean(theirs or [0.0]):
            return None, None
        return float(np.mean(streams) / np.mean(theirs)), welch_p_value(streams, theirs)

    rows = []
    for (layout, test_map, method, shield, n_agents), tests in cells.items():
        per_seed = [float(np.mean(stream_throughputs(test))) for test in tests]
        streams = [value for test in tests for value in stream_throughputs(test)]
        vs_reference, p_vs_reference = comparison(
            streams, cells.get((layout, test_map, REFERENCE, (False, None), n_agents)) if method != REFERENCE else None)
        vs_control, p_vs_control = comparison(streams, cells.get((layout, test_map, CONTROL, shield, n_agents))
                                              if get_method(method).learned else None)
        rows.append({
            "layout": layout,
            "map": test_map,
            "method": method,
            "label": get_method(method).label,
            "pibt_shield": shield[0],
            "progress_patience": shield[1],
            "n_agents": n_agents,
            "seeds": len(tests),
            "streams": tests[0]["n_episodes"],
            "steps": tests[0]["steps"],
            "throughput": float(np.mean(per_seed)),
            "throughput_std": float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else None,
            "vs_reference": vs_reference,
            "p_vs_reference": p_vs_reference,
            "vs_control": vs_control,
            "p_vs_control": p_vs_control,
            "intervention_rate": float(np.mean([test["intervention_rate"] for test in tests])),
            "decision_ms": float(np.mean([test["decision_ms"] for test in tests])),
            "executed_collisions": int(sum(test["executed_collisions"] for test in tests)),
        })
    # each layout's own map first, then its test maps, each by fleet size
    return sorted(rows, key=lambda row: (LAYOUTS.index(row["layout"]), row["map"] != row["layout"], row["map"],
                                         row["n_agents"]))


def throughput_table(rows: Sequence[dict]) -> TextTable:
    """The rows as a table."""
    def ratio(value: Optional[float]) -> str:
        return "-" if value is None else f"{value:.3f}"

    def p(row: dict, against: str) -> str:
        return "-" if row[f"vs_{against}"] is None else format_p(row[f"p_vs_{against}"])

    streams = sorted({(row["streams"], row["steps"]) for row in rows})
    return TextTable(
        title="Lifelong operation (" + ", ".join(f"{n} streams of {steps} steps" for n, steps in streams)
              + " per fleet size, the same for every method)",
        headers=("Layout", "AGVs", "Method", "PIBT shield", "Seeds", "Throughput / 100 steps", "vs PIBT", "Welch p",
                 "vs control", "Welch p", "Interv. / step", "Decision ms / step", "Exec. coll."),
        rows=tuple(
            (layout_cell(row), str(row["n_agents"]), row["label"], shield_setting(row), str(row["seeds"]),
             format_pm(row["throughput"], row["throughput_std"], 1), ratio(row["vs_reference"]), p(row, "reference"),
             ratio(row["vs_control"]), p(row, "control"),
             f"{row['intervention_rate']:.3f}", f"{row['decision_ms']:.2f}", str(row["executed_collisions"]))
            for row in rows
        ),
        note=f"PIBT shield: the fleet's moves made one conflict-free step by PIBT (patience {DEFAULT_SHIELD_PATIENCE}); "
             "progress K: and an AGV that has gone K steps without getting closer to its goal follows PIBT's order. "
             "Throughput: goals reached per 100 steps (mean ± std over seeds of each seed's mean over its streams). "
             + ("Layout: the one the fleet trained on (-> the map it was tested on, where another). "
                if any(row["map"] != row["layout"] for row in rows) else "")
             + "vs PIBT: mean throughput over PIBT's on the same layout, map and fleet size; vs control: a learned "
             "fleet's over the control's with the same shield setting; Welch p: between the two methods' per-stream "
             "throughputs, every seed's streams pooled.",
    )


def build_throughput_report(root: Union[str, PathLike]) -> TableReport:
    """Load every complete run below ``root`` and compute the throughput table.

    Raises:
        ValueError: ``root`` holds no complete run, or runs that are not lifelong runs.
    """
    records, interrupted = load_sweep(root)
    if not is_lifelong_sweep(records):
        raise ValueError(f"{root} holds no complete lifelong runs only (sb3-agv sweep --preset lifelong)")
    return TableReport(Path(root), records, interrupted, throughput_rows(records))


def write_throughput_report(report: TableReport, out: Union[str, PathLike, None] = None,
                            command: Optional[str] = None, figures: bool = True) -> list[Path]:
    """Write ``lifelong.md`` and ``lifelong.csv`` to ``out`` (default ``<root>/report``), with
    ``figures=True`` also ``figures/lifelong.png``, and return their paths."""
    plot = None
    if figures:
        from sb3_agv.experiments.figures import plot_lifelong_throughput as plot
    return write_table_report(report, out, "lifelong", "Lifelong operation: a new goal at every arrival",
                              throughput_table(report.rows), plot, command)


__all__ = [
    "CONTROL", "REFERENCE", "build_throughput_report", "is_lifelong_sweep", "shield_setting", "stream_throughputs",
    "throughput_rows", "throughput_table", "write_throughput_report",
]
