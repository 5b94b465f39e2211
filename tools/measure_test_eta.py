"""How much of a guided fleet's success is learned? Its unseen-task test at other weights of G.

A*-QMIX acts on the scores ``Q + eta G`` (``eta = 0.1`` in training, the paper's). This script
tests a run of a random-task sweep (a guided QMIX run folder with its ``model.zip``) on the
run's own unseen tasks (the same reset seeds as its ``eval.json``) at several test-time
``eta``, beside two fleets without learning on the same tasks:

* the no-learning control (A*-greedy with a random tie-break), read from the sweep's
  ``astar-greedy`` runs of the layout (every seed it has; ``--controls`` names another folder);
* an untrained network of the same architecture at the largest ``eta``: G with the scores of
  random weights as tie-break, so what the trained network adds at that ``eta`` is learned.

Each trained ``eta`` is compared task by task with the control's first seed by McNemar's exact
test (the two-sided binomial test on the tasks that exactly one of the two solves). On the run's
own tasks every fleet's sum of costs is also given relative to the sweep's CBS run (on the tasks
both solved, as in the unseen-task report).

``--tasks N`` tests on N unseen tasks instead of the run's own (the same reset seeds, continued:
the first ones are the run's), for a test with more power; the controls are then run again on
them, each as its sweep run was (its seed and options, from its ``config.json``).
``--first-task K`` (with ``--tasks N``) skips the first K of those tasks: ``--first-task 100
--tasks 200`` gives 200 validation tasks disjoint from the run's own 100, on which to choose a
test-time eta without looking at the tasks it is then reported on.
``--distance-map static|parked`` tests every fleet with G (and the control's scores) measured
on that map instead of the one the run trained with (the env option ``distance_map``): a model
trained on the static map, guided at test time around the parked AGVs; the controls are then
run again with it too. ``--epsilon E`` tests every fleet, the controls included (run again),
epsilon-greedily: each AGV takes a random available move with probability E per step
(:class:`~sb3_agv.evaluation.EpsilonGreedyFleet`, seeded 0), instead of the greedy test.
``--standoff-patience K`` tests every fleet, the controls included (run again), with the
standoff breaker: an AGV that has stood still off its goal for K steps ranks stop last
(:class:`~sb3_agv.evaluation.StandoffBreaker`). ``--pibt-shield`` tests every fleet, the controls
included (run again), through the PIBT shield for AGVs that park
(:class:`~sb3_agv.evaluation.PIBTShield` with ``stay``, seeded 0; ``--standoff-patience K`` is then
its patience, ``--seal-guard`` adds its seal guard).

    python tools/measure_test_eta.py RUN_FOLDER [--etas 0.1 1 3 10 100] [--untrained-seeds 0 1]
        [--controls FOLDER] [--tasks N [--first-task K]] [--distance-map MAP] [--epsilon E]
        [--standoff-patience K] [--pibt-shield [--seal-guard]] [--out FOLDER]

It writes ``test_eta_<layout>.json`` and ``test_eta_<layout>.md`` to ``--out`` (default: the
sweep's folder above ``runs``); with ``--tasks N``, ``test_eta_<layout>_<N>_tasks.*`` (with
``--first-task K``, ``..._<N>_tasks_from_<K>.*``); with ``--distance-map MAP`` other than the
run's, ``..._<MAP>_distances.*``; with ``--epsilon E``, ``..._epsilon_<E>.*``; with
``--standoff-patience K``, ``..._patience_<K>.*``; with ``--pibt-shield``, ``..._pibt_shield.*``
(``..._pibt_shield_seal_guard.*``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from rich.console import Console

from sb3_agv import QMIX
from sb3_agv.envs.config import DISTANCE_MAPS
from sb3_agv.evaluation import EpsilonGreedyFleet, evaluate
from sb3_agv.evaluation.pibt_shield import with_stuck_agv_help
from sb3_agv.experiments.formatting import TextTable
from sb3_agv.experiments.metrics import mcnemar_p_value
from sb3_agv.experiments.rollout import evaluation_env, evaluation_seed, untrained_fleet
from sb3_agv.experiments.runs import RunSpec
from sb3_agv.experiments.unseen import REFERENCE, ratios_to_reference
from sb3_agv.methods import CONTROL_METHODS


def solved(episodes: list[dict]) -> np.ndarray:
    """Per task, whether the fleet solved it (bool ``(tasks,)``), from an evaluation's episodes."""
    return np.array([episode["success"] for episode in episodes], dtype=bool)


def fleet_row(fleet: str, eta, episodes: list[dict], reference, optimal) -> dict:
    """One row of the table: a fleet, its test-time eta (None: the control), its test
    ``episodes``, McNemar's p against the per-task successes ``reference`` (None: no test) and
    its sum of costs over CBS's ``optimal`` episodes on the same tasks (None: not measured)."""
    solved_tasks = solved(episodes)
    soc_ratio = ratios_to_reference([episodes], optimal)[1]
    return {"fleet": fleet, "eta": eta, "solved": int(solved_tasks.sum()), "tasks": int(solved_tasks.size),
            "p_vs_control": None if reference is None else mcnemar_p_value(solved_tasks, reference),
            "soc_vs_cbs": soc_ratio}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a guided QMIX run folder of a random-task sweep, with model.zip")
    parser.add_argument("--etas", type=float, nargs="+", default=[0.1, 1.0, 3.0, 10.0, 100.0])
    parser.add_argument("--untrained-seeds", type=int, nargs="*", default=[0, 1])
    parser.add_argument("--controls", type=Path, default=None,
                        help="the folder of the control's seed_* runs on the same tasks (default: the run's sweep's)")
    parser.add_argument("--tasks", type=int, default=None,
                        help="test on this many unseen tasks (the run's test seeds, continued) and run the controls again")
    parser.add_argument("--first-task", type=int, default=0,
                        help="with --tasks: skip this many of the test seeds' tasks (default 0: start at the run's own)")
    parser.add_argument("--distance-map", choices=DISTANCE_MAPS, default=None,
                        help="measure G on this map at test (default: the run's own); the controls run again with it")
    parser.add_argument("--epsilon", type=float, default=0.0,
                        help="test every fleet epsilon-greedily with this share of random moves (default 0: greedy); "
                             "the controls run again with it")
    parser.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                        help="test every fleet with the standoff breaker: an AGV still off its goal for K steps ranks "
                             "stop last (default: none); the controls run again with it")
    parser.add_argument("--pibt-shield", action="store_true",
                        help="test every fleet through the PIBT shield for AGVs that park (--standoff-patience: its "
                             "patience); the controls run again with it")
    parser.add_argument("--seal-guard", action="store_true",
                        help="with --pibt-shield: the shield's seal guard (an AGV stays off its goal while parking "
                             "there would seal another)")
    parser.add_argument("--out", type=Path, default=None, help="default: the folder above the sweep's runs/")
    args = parser.parse_args()
    if args.tasks is not None and args.tasks < 1:
        raise SystemExit(f"--tasks must be at least 1, got {args.tasks}")
    if args.first_task and args.tasks is None:
        raise SystemExit("--first-task needs --tasks: how many tasks to test from it")
    if args.first_task < 0:
        raise SystemExit(f"--first-task must be at least 0, got {args.first_task}")
    if not 0.0 <= args.epsilon <= 1.0:
        raise SystemExit(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if args.standoff_patience is not None and args.standoff_patience < 1:
        raise SystemExit(f"--standoff-patience must be at least 1 (steps), got {args.standoff_patience}")
    if args.seal_guard and not args.pibt_shield:
        raise SystemExit("--seal-guard is the PIBT shield's: give it with --pibt-shield")
    spec = RunSpec.from_dict(json.loads((args.run / "config.json").read_text()))
    if not spec.random_tasks:
        raise SystemExit(f"{args.run} is not a random-task run: its test is one fixed task")
    trained_map = spec.env_kwargs.get("distance_map", "static")
    other_map = args.distance_map not in (None, trained_map)

    def tested(run: RunSpec) -> RunSpec:
        """``run`` with the distance map of the test."""
        return dataclasses.replace(run, env_kwargs={**run.env_kwargs, "distance_map": args.distance_map or trained_map})

    spec = tested(spec)
    trained = QMIX.load(args.run / "model.zip")
    if not trained.guided_exploration:
        raise SystemExit(f"{args.run} is not a guided model: eta weighs nothing")
    training_eta = trained.eta
    layout_root = args.run.parent.parent
    out = args.out or layout_root.parent.parent
    console = Console()

    n_tasks = args.tasks or spec.eval_episodes

    def test(fleet, env) -> list[dict]:
        fleet = with_stuck_agv_help(fleet, env.grid, 0, args.standoff_patience, args.pibt_shield,
                                    stay=env.on_target == "stay", seal_guard=args.seal_guard)[0]
        if args.epsilon:
            fleet = EpsilonGreedyFleet(fleet, env.grid, args.epsilon, seed=0)
        return evaluate(fleet, env, n_episodes=n_tasks, seed=evaluation_seed(spec) + args.first_task).to_dict()["episodes"]

    def test_model(model: QMIX, eta: float) -> list[dict]:
        model.eta = eta
        env = evaluation_env(spec)
        return test(model.policy_for(env), env)

    def control_episodes(folder: Path) -> list[dict]:
        retest = other_map or args.epsilon or args.standoff_patience or args.pibt_shield
        if args.tasks is None and not retest:  # the run's own test
            return json.loads((folder / "eval.json").read_text())["episodes"]
        control = tested(RunSpec.from_dict(json.loads((folder / "config.json").read_text())))
        env = evaluation_env(control)
        return test(untrained_fleet(control, env), env)

    control_root = args.controls or layout_root / CONTROL_METHODS[0]
    controls = {folder.name: control_episodes(folder) for folder in sorted(control_root.glob("seed_*"))}
    if not controls:
        raise SystemExit(f"no {CONTROL_METHODS[0]} runs (seed_* folders) to compare with; give --controls")
    # every run of the sweep is tested on the same tasks, and CBS's plans do not depend on the
    # fleets' distance map, so the sweep's CBS run holds the optimum of the run's own tasks
    cbs_runs = sorted((layout_root / REFERENCE).glob("seed_*/eval.json"))
    optimal = json.loads(cbs_runs[0].read_text())["episodes"] if args.tasks is None and cbs_runs else None
    reference_name = next(iter(controls))
    reference = solved(controls[reference_name])
    rows = [fleet_row(f"control ({CONTROL_METHODS[0]}, {name})", None, e, None, optimal) for name, e in controls.items()]
    for eta in args.etas:
        rows.append(fleet_row("trained A*-QMIX", eta, test_model(trained, eta), reference, optimal))
        console.print(f"trained, eta {eta}: {rows[-1]['solved']} of {rows[-1]['tasks']}")
    for seed in args.untrained_seeds:
        untrained = QMIX("QMixPolicy", evaluation_env(spec), policy_kwargs=trained.policy_kwargs,
                         guided_exploration=True, seed=seed)
        rows.append(fleet_row(f"untrained network (seed {seed})", max(args.etas), test_model(untrained, max(args.etas)),
                              reference, optimal))
        console.print(f"untrained seed {seed}, eta {max(args.etas)}: {rows[-1]['solved']} of {rows[-1]['tasks']}")

    command = f"python tools/measure_test_eta.py {args.run} --etas {' '.join(f'{eta:g}' for eta in args.etas)}"
    command += " --untrained-seeds" + "".join(f" {seed}" for seed in args.untrained_seeds)
    command += f" --controls {args.controls}" if args.controls else ""
    command += f" --tasks {args.tasks}" if args.tasks else ""
    command += f" --first-task {args.first_task}" if args.first_task else ""
    command += f" --distance-map {args.distance_map}" if args.distance_map else ""
    command += f" --epsilon {args.epsilon:g}" if args.epsilon else ""
    command += f" --standoff-patience {args.standoff_patience}" if args.standoff_patience else ""
    command += " --pibt-shield" if args.pibt_shield else ""
    command += " --seal-guard" if args.seal_guard else ""
    command += f" --out {args.out}" if args.out else ""
    table = TextTable(
        title=f"{spec.layout}: {n_tasks} unseen tasks ({'the run' if args.tasks is None else 'from the run'}'s test seeds"
              + (f", after the first {args.first_task}" if args.first_task else "") + "), "
              + f"model trained with eta {training_eta:g} on {trained_map} distances"
              + (f", tested on {args.distance_map} distances" if other_map else "")
              + (f", epsilon {args.epsilon:g} at test" if args.epsilon else "")
              + (f", standoff patience {args.standoff_patience} at test" if args.standoff_patience else "")
              + (", through the PIBT shield" + (" with its seal guard" if args.seal_guard else "") if args.pibt_shield
                 else ""),
        headers=("Fleet", "eta at test", "Solved", f"p vs control {reference_name} (McNemar)", "SoC / CBS"),
        rows=tuple((row["fleet"], "-" if row["eta"] is None else f"{row['eta']:g}", f"{row['solved']} of {row['tasks']}",
                    "-" if row["p_vs_control"] is None else f"{row['p_vs_control']:.3f}",
                    "-" if row["soc_vs_cbs"] is None else f"{row['soc_vs_cbs']:.3f}") for row in rows),
    )
    text = f"# Test-time eta: `{args.run}`\n\nMade with: `{command}`\n\n{table.markdown()}"
    stem = f"test_eta_{spec.layout}" + ("" if args.tasks is None else f"_{args.tasks}_tasks")
    stem += f"_from_{args.first_task}" if args.first_task else ""
    stem += f"_{args.distance_map}_distances" if other_map else ""
    stem += f"_epsilon_{args.epsilon:g}" if args.epsilon else ""
    stem += f"_patience_{args.standoff_patience}" if args.standoff_patience else ""
    stem += "_pibt_shield" if args.pibt_shield else ""
    stem += "_seal_guard" if args.seal_guard else ""
    (out / f"{stem}.md").write_text(text)
    (out / f"{stem}.json").write_text(json.dumps({"command": command, "rows": rows}, indent=2) + "\n")
    console.print(text)


if __name__ == "__main__":
    main()
