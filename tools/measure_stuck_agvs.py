"""Why does a fleet fail the unseen tasks it fails? Where its AGVs that never arrived ended up.

A random-task run's test (its ``eval.json``: the run's unseen tasks, AGVs parking at their
goals) is replayed with the run's model (or, for a control run, the control as its sweep run
built it), and every AGV still driving when a failed task's episode ends is put in one of
three classes, from the cells of the AGVs parked by then:

* ``blocked``: parked AGVs stand on every shortest way of the shelves-only map from its cell
  to its goal, and a longer way round them is left (the static A*-distance leads it into a
  parked AGV, which a field of view of 5x5 cells shows only when it is close);
* ``sealed``: the parked AGVs have closed every way to its goal (the task became unsolvable
  in the order the fleet parked);
* ``open``: a shortest way is free of parked AGVs (the AGV was held up by driving AGVs, or
  wandered).

A task counts as ``sealed`` when at least one of its AGVs is (the evaluation's ``sealed``,
:func:`~sb3_agv.envs.sealed_agvs`): the order in which the fleet parked made it unsolvable,
which no step of a fleet that parks where it arrives can undo.

Each such AGV is also counted by how it spent the episode's last :data:`MOTION_WINDOW` steps
(``stopped``: on one cell, the evaluation's ``stuck`` with that window; ``shuttling``: back and
forth between two cells; else moving) and whether it was ``alone``: every other AGV parked by the
end, so no driving AGV held it up.

    python tools/measure_stuck_agvs.py RUN_FOLDER [RUN_FOLDER ...] [--standoff-patience K]
        [--eta ETA | --selected-eta] [--agvs N] [--out FOLDER] [--stem NAME]

By default each run's own test is replayed (and checked against its ``eval.json``). Three
options test the runs otherwise, on the same reset seeds: ``--standoff-patience K`` wraps every
fleet in the standoff breaker (:class:`~sb3_agv.evaluation.StandoffBreaker`), ``--eta ETA`` or
``--selected-eta`` sets the guided models' test-time eta (the latter to the one in each run's
``eta_selection.json``; a control has none), and ``--agvs N`` drives N AGVs instead of the
run's fleet (a model trained without agent ids).

It writes ``STEM.json`` and ``STEM.md`` (default stem ``stuck_agvs_<layout>``) to ``--out``
(default: the first run's sweep folder, above ``runs``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import NamedTuple, Optional, Union

import numpy as np
from rich.console import Console

from sb3_agv.envs import DistanceOracle, sealed_agvs
from sb3_agv.evaluation import StandoffBreaker, evaluate, load_model
from sb3_agv.experiments.formatting import TextTable
from sb3_agv.experiments.rollout import evaluation_env, evaluation_seed, untrained_fleet
from sb3_agv.experiments.runs import ETA_SELECTION_FILE, RunSpec, read_eta_selection
from sb3_agv.methods import CONTROL_METHODS

CLASSES = ("blocked", "sealed", "open")
#: Steps at the end of a failed episode over which a driving AGV's motion is classed.
MOTION_WINDOW = 20
#: The columns of the table, in order: what stood in the way, then alone, stopped and shuttling.
COLUMNS = CLASSES + ("alone", "stopped", "shuttling")


class TestOptions(NamedTuple):
    """How the runs are tested: as their sweep did (every field None), or otherwise (see above)."""

    standoff_patience: Optional[int] = None  #: wrap every fleet in the standoff breaker
    eta: Union[float, str, None] = None  #: the guided models' test-time eta, or "selected"
    agvs: Optional[int] = None  #: fleet size instead of the run's

    @property
    def own(self) -> bool:
        """Whether this is the runs' own test (then the replay must give their ``eval.json``)."""
        return self == TestOptions()


def classify_driving_agvs(oracle: DistanceOracle, final_cells: np.ndarray, goals: np.ndarray) -> dict[str, int]:
    """How many of the AGVs not on their goal at the end are blocked, sealed or open (see above).

    Args:
        oracle: the env's distance oracle (shelves-only distances on its map).
        final_cells: int ``(n,)`` flat cells of every AGV at the episode's end.
        goals: int ``(n,)`` flat goal cells.
    """
    grid, parked = oracle.grid, final_cells == goals
    sealed = sealed_agvs(grid, final_cells, goals, parked)
    counts = dict.fromkeys(CLASSES, 0)
    counts["sealed"] = int(sealed.sum())
    reachable = ~parked & ~sealed
    if reachable.any():
        around = oracle.around(final_cells[parked]).distances(final_cells[reachable], goals[reachable])
        shortest = oracle.distances(final_cells[reachable], goals[reachable])
        counts["open"], counts["blocked"] = int((around == shortest).sum()), int((around != shortest).sum())
    return counts


def classify_motion(paths: list[np.ndarray], goals: np.ndarray) -> dict[str, int]:
    """Whether the one AGV not on its goal at the end was alone, and how many of them shuttled (see above).

    Args:
        paths: each AGV's flat cells over the episode, int ``(steps + 1,)`` arrays.
        goals: int ``(n,)`` flat goal cells.
    """
    driving = [path for path, goal in zip(paths, goals.tolist()) if path[-1] != goal]
    shuttling = sum(np.unique(path[-(MOTION_WINDOW + 1):]).size == 2 for path in driving)
    return {"alone": int(len(driving) == 1), "shuttling": int(shuttling)}


def tested_eta(run: Path, spec: RunSpec, test: TestOptions) -> Optional[float]:
    """The test-time eta of a learned run under ``test`` (None: the model's own, or a control)."""
    if test.eta is None or spec.method in CONTROL_METHODS:
        return None
    if test.eta != "selected":
        return float(test.eta)
    selection = read_eta_selection(run)
    if selection is None:
        raise SystemExit(f"{run} has no {ETA_SELECTION_FILE}: run `sb3-agv select-eta` on its sweep first")
    return float(selection["eta"])


def measure(run: Path, test: TestOptions) -> dict:
    """The run's unseen-task test replayed (or tested as ``test`` says), with the classes of
    its AGVs that never arrived."""
    spec = RunSpec.from_dict(json.loads((run / "config.json").read_text()))
    if not spec.random_tasks or spec.env_kwargs.get("on_target") != "stay":
        raise SystemExit(f"{run} is not a random-task run with AGVs parking at their goals")
    if test.agvs is not None:
        spec = dataclasses.replace(spec, env_kwargs={**spec.env_kwargs, "n_agents": test.agvs})
    env = evaluation_env(spec)
    eta = tested_eta(run, spec, test)
    # the fleet as the sweep tested it: the control as its run built it, or the model on the test env
    if spec.method in CONTROL_METHODS:
        fleet = untrained_fleet(spec, env)
    else:
        model = load_model(run / "model.zip")
        if eta is not None:
            if not getattr(model, "guided_exploration", False):
                raise SystemExit(f"{run} is not a guided model: --eta weighs nothing")
            model.eta = eta
        fleet = model.policy_for(env)
    if test.standoff_patience is not None:
        fleet = StandoffBreaker(fleet, env.grid, test.standoff_patience)
    seed = evaluation_seed(spec)
    episodes = evaluate(fleet, env, n_episodes=spec.eval_episodes, seed=seed, record_paths=True,
                        stuck_window=MOTION_WINDOW).episodes
    counts = dict.fromkeys(COLUMNS, 0)
    sealed_tasks = 0
    for k, episode in enumerate(episodes):
        if episode.success:
            continue
        env.reset(seed=seed + k)  # the episode's task again, for its goals
        paths = [np.array([env.grid.index(tuple(cell)) for cell in path]) for path in episode.paths]
        final_cells = np.array([path[-1] for path in paths])
        sealed_tasks += episode.sealed > 0
        for name, count in (classify_driving_agvs(env.oracle, final_cells, env.goal_indices)
                            | classify_motion(paths, env.goal_indices)).items():
            counts[name] += count
        counts["stopped"] += episode.stuck
    solved = sum(episode.success for episode in episodes)
    if test.own:
        recorded = json.loads((run / "eval.json").read_text())["success_rate"]
        if solved != round(recorded * len(episodes)):
            raise SystemExit(f"{run}: the replay solved {solved} tasks, its eval.json {recorded:.0%}; not the run's test")
    return {"run": str(run), "layout": spec.layout, "method": spec.method, "env_kwargs": dict(spec.env_kwargs),
            "n_agents": env.n_agents, "eta": eta, "standoff_patience": test.standoff_patience,
            "tasks": len(episodes), "solved": solved, "sealed_tasks": int(sealed_tasks), "not_arrived": counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="random-task run folders (learned runs with model.zip, or control runs)")
    parser.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                        help="test every fleet with the standoff breaker: an AGV still off its goal for K steps "
                             "ranks stop last (default: none)")
    etas = parser.add_mutually_exclusive_group()
    etas.add_argument("--eta", type=float, default=None, help="the guided models' test-time eta (default: their own)")
    etas.add_argument("--selected-eta", action="store_true",
                      help="each guided model at the eta of its run's eta_selection.json")
    parser.add_argument("--agvs", type=int, default=None, metavar="N",
                        help="drive N AGVs instead of each run's fleet (default: the run's)")
    parser.add_argument("--out", type=Path, default=None, help="default: the first run's sweep folder, above runs/")
    parser.add_argument("--stem", default=None, help="name of the output files (default stuck_agvs_<layout>, "
                                                      "with _patience_K, _eta_E or _selected_eta, _N_agvs)")
    args = parser.parse_args()
    if args.standoff_patience is not None and args.standoff_patience < 1:
        raise SystemExit(f"--standoff-patience must be at least 1 (steps), got {args.standoff_patience}")
    if args.agvs is not None and args.agvs < 1:
        raise SystemExit(f"--agvs must be at least 1, got {args.agvs}")
    test = TestOptions(args.standoff_patience, "selected" if args.selected_eta else args.eta, args.agvs)
    rows = [measure(run, test) for run in args.runs]
    out = args.out or args.runs[0].parent.parent.parent.parent
    options, suffix = "", ""  # the command's test options and the default stem's suffix
    if test.standoff_patience is not None:
        options += f" --standoff-patience {test.standoff_patience}"
        suffix += f"_patience_{test.standoff_patience}"
    if test.eta == "selected":
        options, suffix = options + " --selected-eta", suffix + "_selected_eta"
    elif test.eta is not None:
        options, suffix = options + f" --eta {test.eta:g}", suffix + f"_eta_{test.eta:g}"
    if test.agvs is not None:
        options, suffix = options + f" --agvs {test.agvs}", suffix + f"_{test.agvs}_agvs"
    stem = args.stem or f"stuck_agvs_{rows[0]['layout']}{suffix}"
    table = TextTable(
        title="AGVs that never arrived in the failed unseen tasks, by what stood between them and their goal",
        headers=("Run", "AGVs", "Eta", "Solved", "Sealed tasks", "Not arrived", *(name.capitalize() for name in COLUMNS)),
        rows=tuple((row["run"], str(row["n_agents"]), "-" if row["eta"] is None else f"{row['eta']:g}",
                    f"{row['solved']} of {row['tasks']}", str(row["sealed_tasks"]),
                    str(sum(row["not_arrived"][name] for name in CLASSES)),
                    *(str(row["not_arrived"][name]) for name in COLUMNS)) for row in rows),
        note="Blocked: parked AGVs stand on every shortest way over the shelves-only map, a longer way round them "
             "is left. Sealed: no way is left (a sealed task: at least one such AGV). Open: a shortest way is free of "
             "parked AGVs. Alone: every other AGV had parked. Stopped, shuttling: on one cell, or between two cells, "
             f"over the last {MOTION_WINDOW} steps. Eta: the guided model's test-time eta where the test set it."
             + (f" Every fleet with the standoff breaker, patience {test.standoff_patience}."
                if test.standoff_patience is not None else ""),
    )
    command = "python tools/measure_stuck_agvs.py " + " ".join(str(run) for run in args.runs) + options
    command += (f" --out {args.out}" if args.out else "") + (f" --stem {args.stem}" if args.stem else "")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text(f"# Where the AGVs that never arrived ended up\n\nMade with: `{command}`\n\n"
                                    + table.markdown())
    (out / f"{stem}.json").write_text(json.dumps({"command": command, "rows": rows}, indent=2) + "\n")
    Console(width=200).print(table.rich())


if __name__ == "__main__":
    main()
