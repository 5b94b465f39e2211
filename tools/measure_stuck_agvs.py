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

Each such AGV is also counted by how it spent the episode's last :data:`MOTION_WINDOW` steps
(``stopped``: on one cell, the evaluation's ``stuck`` with that window; ``shuttling``: back and
forth between two cells; else moving) and whether it was ``alone``: every other AGV parked by the
end, so no driving AGV held it up.

    python tools/measure_stuck_agvs.py RUN_FOLDER [RUN_FOLDER ...] [--out FOLDER] [--stem NAME]

It writes ``STEM.json`` and ``STEM.md`` (default stem ``stuck_agvs_<layout>``) to ``--out``
(default: the first run's sweep folder, above ``runs``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from rich.console import Console

from sb3_agv.envs import DistanceOracle, GridMap
from sb3_agv.envs.errors import UnreachableGoalError
from sb3_agv.evaluation import evaluate, load_model
from sb3_agv.experiments.formatting import TextTable
from sb3_agv.experiments.rollout import evaluation_env, evaluation_seed, run_control
from sb3_agv.experiments.runs import RunSpec
from sb3_agv.methods import CONTROL_METHODS

CLASSES = ("blocked", "sealed", "open")
#: Steps at the end of a failed episode over which a driving AGV's motion is classed.
MOTION_WINDOW = 20
#: The columns of the table, in order: what stood in the way, then alone, stopped and shuttling.
COLUMNS = CLASSES + ("alone", "stopped", "shuttling")


def classify_driving_agvs(oracle: DistanceOracle, final_cells: np.ndarray, goals: np.ndarray) -> dict[str, int]:
    """How many of the AGVs not on their goal at the end are blocked, sealed or open (see above).

    Args:
        oracle: the env's distance oracle (shelves-only distances on its map).
        final_cells: int ``(n,)`` flat cells of every AGV at the episode's end.
        goals: int ``(n,)`` flat goal cells.
    """
    grid, parked = oracle.grid, final_cells == goals
    walls = grid.obstacles.ravel().copy()
    walls[final_cells[parked]] = True
    # a sealed goal raises on the walled map, so each AGV is measured there on its own
    walled = DistanceOracle(GridMap(walls.reshape(grid.shape)))
    counts = dict.fromkeys(CLASSES, 0)
    driving_cells, driving_goals = final_cells[~parked], goals[~parked]
    for cell, goal, shortest in zip(driving_cells.tolist(), driving_goals.tolist(),
                                    oracle.distances(driving_cells, driving_goals).tolist()):
        try:
            around = int(walled.distances(np.array([cell]), np.array([goal]))[0])
        except UnreachableGoalError:
            counts["sealed"] += 1
            continue
        counts["open" if around == shortest else "blocked"] += 1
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


def measure(run: Path) -> dict:
    """The run's unseen-task test replayed, with the classes of its AGVs that never arrived."""
    spec = RunSpec.from_dict(json.loads((run / "config.json").read_text()))
    if not spec.random_tasks or spec.env_kwargs.get("on_target") != "stay":
        raise SystemExit(f"{run} is not a random-task run with AGVs parking at their goals")
    env = evaluation_env(spec)
    # the fleet as the sweep tested it: the control as its run built it, or the model itself
    fleet = run_control(spec, env) if spec.method in CONTROL_METHODS else load_model(run / "model.zip")
    seed = evaluation_seed(spec)
    episodes = evaluate(fleet, env, n_episodes=spec.eval_episodes, seed=seed, record_paths=True,
                        stuck_window=MOTION_WINDOW).episodes
    counts = dict.fromkeys(COLUMNS, 0)
    for k, episode in enumerate(episodes):
        if episode.success:
            continue
        env.reset(seed=seed + k)  # the episode's task again, for its goals
        paths = [np.array([env.grid.index(tuple(cell)) for cell in path]) for path in episode.paths]
        final_cells = np.array([path[-1] for path in paths])
        for name, count in (classify_driving_agvs(env.oracle, final_cells, env.goal_indices)
                            | classify_motion(paths, env.goal_indices)).items():
            counts[name] += count
        counts["stopped"] += episode.stuck
    recorded = json.loads((run / "eval.json").read_text())["success_rate"]
    solved = sum(episode.success for episode in episodes)
    if solved != round(recorded * len(episodes)):
        raise SystemExit(f"{run}: the replay solved {solved} tasks, its eval.json {recorded:.0%}; not the run's test")
    return {"run": str(run), "layout": spec.layout, "method": spec.method, "env_kwargs": dict(spec.env_kwargs),
            "tasks": len(episodes), "solved": solved, "not_arrived": counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="random-task run folders (learned runs with model.zip, or control runs)")
    parser.add_argument("--out", type=Path, default=None, help="default: the first run's sweep folder, above runs/")
    parser.add_argument("--stem", default=None, help="name of the output files (default stuck_agvs_<layout>)")
    args = parser.parse_args()
    rows = [measure(run) for run in args.runs]
    out = args.out or args.runs[0].parent.parent.parent.parent
    stem = args.stem or f"stuck_agvs_{rows[0]['layout']}"
    table = TextTable(
        title="AGVs that never arrived in the failed unseen tasks, by what stood between them and their goal",
        headers=("Run", "Solved", "Not arrived", *(name.capitalize() for name in COLUMNS)),
        rows=tuple((row["run"], f"{row['solved']} of {row['tasks']}",
                    str(sum(row["not_arrived"][name] for name in CLASSES)),
                    *(str(row["not_arrived"][name]) for name in COLUMNS)) for row in rows),
        note="Blocked: parked AGVs stand on every shortest way over the shelves-only map, a longer way round them "
             "is left. Sealed: no way is left. Open: a shortest way is free of parked AGVs. Alone: every other AGV "
             f"had parked. Stopped, shuttling: on one cell, or between two cells, over the last {MOTION_WINDOW} steps.",
    )
    command = "python tools/measure_stuck_agvs.py " + " ".join(str(run) for run in args.runs)
    command += (f" --out {args.out}" if args.out else "") + (f" --stem {args.stem}" if args.stem else "")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text(f"# Where the AGVs that never arrived ended up\n\nMade with: `{command}`\n\n"
                                    + table.markdown())
    (out / f"{stem}.json").write_text(json.dumps({"command": command, "rows": rows}, indent=2) + "\n")
    Console(width=200).print(table.rich())


if __name__ == "__main__":
    main()
