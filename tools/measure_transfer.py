"""How far does a fleet trained on random tasks carry: other fleet sizes, another map, lifelong?

A*-QMIX trained on random tasks without agent ids (the ``random-tasks`` plan) drives, through
``model.policy_for(env)``, worlds it was not trained in. This script measures it beside the
no-learning control and the planners, every method on the same unseen tasks (reset seeds from
``UNSEEN_TASK_SEED``):

* one-shot tasks (AGVs park at their goals): the training layout with twice its AGVs, and the
  MovingAI warehouse-10-20-10-2-1 map with 32 and 64 AGVs, beside LaCAM (and CBS where it
  finishes), success rate and seconds per task, and each other method's McNemar p-value against
  the learned fleet (the exact test on the tasks that exactly one of the two solves; the record
  keeps every method's per-task successes);
* lifelong operation (``on_target="restart"``): throughput (goals per 100 steps) of the
  learned fleet, PIBT and the control with 16, 32 and 64 AGVs on the MovingAI warehouse, and
  the Welch p-value of PIBT's and the control's deliveries per episode against the learned
  fleet's (``--episodes`` each, on the same seeded task streams).

    python tools/measure_transfer.py MODEL.zip [--tasks 20] [--steps 500] [--distance-map static|parked]
        [--worlds double warehouse lifelong] [--fleets 32 64] [--eta ETA] [--standoff-patience K]
        [--pibt-shield [--seal-guard]] [--out docs/results/random_tasks] [--stem transfer]

``--worlds`` picks the measurements (default all three): ``double``, the training layout with
twice its AGVs (with CBS, and the sum of costs over CBS's on the tasks both solved);
``warehouse``, the MovingAI map with 32 and 64 AGVs (``--fleets``); ``lifelong``, the lifelong rows. It
writes ``STEM.json`` and ``STEM.md`` to ``--out``. ``--standoff-patience K`` tests the learned fleet
and the control with :class:`~sb3_agv.evaluation.StandoffBreaker` (an AGV that has stood still off
its goal for K steps ranks stop last), in every world; the planners and PIBT are unchanged.
``--pibt-shield`` tests the learned fleet and the control through the PIBT shield instead
(:class:`~sb3_agv.evaluation.PIBTShield`, seeded 0; on one-shot tasks the parked AGVs keep their
cells; ``--standoff-patience K`` is then its patience), ``--seal-guard`` with its seal guard on the
one-shot tasks.

The sweep makes the one-shot tests itself (``sb3-agv sweep --preset random-tasks
--test-maps warehouse-10-20-10-2-1:32 ...``, every seed and method of a root, into the report);
with the model's own world options (observation, ``--distance-map``) its seed-0 runs give this
script's successes task for task (measured on the guided around-parked large model). The
lifelong plan's models, trained lifelong, are tested on other maps by the sweep too
(``sb3-agv sweep --preset lifelong --test-maps warehouse-10-20-10-2-1:32 ...``); this script's
lifelong rows are for a model trained on one-shot tasks.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rich.console import Console

from sb3_agv.envs import make_env
from sb3_agv.envs.config import DISTANCE_MAPS
from sb3_agv.evaluation import AStarGreedyPolicy, evaluate, load_model
from sb3_agv.evaluation.lifelong import LIFELONG_COLUMNS, evaluate_lifelong, lifelong_table
from sb3_agv.evaluation.pibt_shield import with_stuck_agv_help
from sb3_agv.experiments.formatting import TextTable, format_p, format_percent
from sb3_agv.experiments.metrics import mcnemar_p_value, welch_p_value
from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED
from sb3_agv.experiments.unseen import ratios_to_reference
from sb3_agv.planners import CBS, LaCAM, LifelongPIBT

WAREHOUSE = "warehouse-10-20-10-2-1"
#: AGVs of the one-shot warehouse tests (default).
WAREHOUSE_FLEETS = (32, 64)
#: Seconds per task of the planners.
PLANNER_SECONDS = 10.0


WORLDS = ("double", "warehouse", "lifelong")
#: The learned fleet's name in the tables; every other method is compared with it.
LEARNED = "A*-QMIX"
#: The no-learning control's name in the tables.
CONTROL = "A*-greedy (no learning)"


def one_shot_worlds(layout: str, n_agents: int, worlds: tuple[str, ...],
                    fleets: tuple[int, ...] = WAREHOUSE_FLEETS) -> list[tuple[str, object, int, bool]]:
    """``(label, map, AGVs, run CBS)`` of the one-shot transfer tests among ``worlds``, the
    warehouse's with each of ``fleets`` AGVs."""
    tests = []
    if "double" in worlds:
        tests.append((layout, layout, 2 * n_agents, True))
    if "warehouse" in worlds:
        tests += [(WAREHOUSE, WAREHOUSE, fleet, False) for fleet in fleets]
    return tests


def format_ratio(value) -> str:
    """A ratio to CBS's for the table, ``-`` where there is none (no CBS run, or no task both solved)."""
    return "-" if value is None else f"{value:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="a QMIX model trained without agent ids (random-tasks plan)")
    parser.add_argument("--tasks", type=int, default=20, help="unseen one-shot tasks per world (default 20)")
    parser.add_argument("--steps", type=int, default=500, help="steps per lifelong episode (default 500)")
    parser.add_argument("--episodes", type=int, default=3, help="lifelong episodes per fleet size (default 3)")
    parser.add_argument("--distance-map", choices=DISTANCE_MAPS, default="static",
                        help="the one-shot worlds' distance map: 'static' (default) or 'parked' (A*-distances "
                             "round parked AGVs, for the learned fleet's G and the control alike)")
    parser.add_argument("--worlds", nargs="+", choices=WORLDS, default=list(WORLDS),
                        help="what to measure (default: all): 'double' (the training layout, twice the AGVs), "
                             "'warehouse' (the MovingAI map with --fleets AGVs), 'lifelong'")
    parser.add_argument("--fleets", type=int, nargs="+", default=list(WAREHOUSE_FLEETS),
                        help="AGVs of the one-shot warehouse tests (default: 32 64)")
    parser.add_argument("--eta", type=float, default=None,
                        help="weight of G in the model's greedy scores (default: the eta it trained with)")
    parser.add_argument("--out", type=Path, default=Path("docs/results/random_tasks"))
    parser.add_argument("--stem", default="transfer", help="name of the output files, STEM.json and STEM.md")
    parser.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                        help="move the learned fleet's and the control's AGVs that stood still off their goals for "
                             "K steps (default: none; with --pibt-shield: the shield's patience)")
    parser.add_argument("--pibt-shield", action="store_true",
                        help="test the learned fleet and the control through the PIBT shield (default: off)")
    parser.add_argument("--seal-guard", action="store_true",
                        help="with --pibt-shield: the shield's seal guard on the one-shot tasks (default: off)")
    args = parser.parse_args()
    if args.standoff_patience is not None and args.standoff_patience < 1:
        raise SystemExit(f"--standoff-patience must be at least 1 (steps), got {args.standoff_patience}")
    if args.seal_guard and not args.pibt_shield:
        raise SystemExit("--seal-guard is the PIBT shield's: give it with --pibt-shield")

    def acting(fleet, env):
        """The learned fleet or the control as tested: with the standoff breaker or the shield when
        asked for."""
        stay = env.on_target == "stay"
        return with_stuck_agv_help(fleet, env.grid, 0, args.standoff_patience, args.pibt_shield, stay=stay,
                                   seal_guard=args.seal_guard and stay)[0]

    patience = "" if args.standoff_patience is None else f", patience {args.standoff_patience}"
    if args.pibt_shield:
        fleet_help = ", PIBT shield" + (" with seal guard" if args.seal_guard else "") + patience
    else:
        fleet_help = "" if args.standoff_patience is None else f", standoff patience {args.standoff_patience}"

    console = Console(width=200)
    model = load_model(args.model)
    if args.eta is not None:
        model.eta = args.eta
    trained_on = model.grid
    run_config = json.loads((args.model.parent / "config.json").read_text())
    layout = run_config["layout"]
    observation = run_config["env_kwargs"].get("observation", "paper")  # every world shows what the model trained on

    # one-shot tasks: twice the fleet, another map
    one_shot = []
    for label, world, n_agents, with_cbs in one_shot_worlds(layout, model.n_agents, tuple(args.worlds), tuple(args.fleets)):
        env = make_env(world, task="random", n_agents=n_agents, on_target="stay", distance_map=args.distance_map,
                       observation=observation, name=label)
        methods = {LEARNED: acting(model.policy_for(env), env), CONTROL: acting(AStarGreedyPolicy(env, seed=0), env),
                   "LaCAM": LaCAM(time_limit=PLANNER_SECONDS)}
        if with_cbs:
            methods["CBS"] = CBS(time_limit=PLANNER_SECONDS)
        results = {name: evaluate(method, env, n_episodes=args.tasks, seed=UNSEEN_TASK_SEED, name=name)
                   for name, method in methods.items()}
        episodes = {name: result.to_dict()["episodes"] for name, result in results.items()}
        solved = {name: [episode["success"] for episode in records] for name, records in episodes.items()}
        for name, result in results.items():
            makespan_ratio, soc_ratio, pairs = ratios_to_reference([episodes[name]], episodes.get("CBS"))
            one_shot.append({"world": label, "n_agents": n_agents, "max_steps": env.max_steps, "method": name,
                             "success": result.success_rate, "arrival": result.arrival_rate,
                             "makespan": result.makespan, "sum_of_costs": result.sum_of_costs,
                             "makespan_over_cbs": makespan_ratio, "sum_of_costs_over_cbs": soc_ratio,
                             "pairs_with_cbs": pairs, "solved_tasks": solved[name],
                             "p_vs_learned": None if name == LEARNED else mcnemar_p_value(solved[LEARNED], solved[name]),
                             "seconds_per_task": result.wall_time / args.tasks,
                             "executed_collisions": result.executed_collisions})
            console.print(f"{label}, {n_agents} AGVs, {name}: {result.success_rate:.0%}")
    eta = model.eta if getattr(model, "guided_exploration", False) else None
    table = TextTable(
        title=f"One-shot unseen tasks ({args.tasks} per world), A*-QMIX trained on {layout} with {model.n_agents} AGVs"
              + ("" if eta is None else f", tested at eta {eta:g}")
              + ("" if not fleet_help else f"{fleet_help} (fleets)"),
        headers=("World", "AGVs", "Method", "Success", "p vs A*-QMIX", "Arrival", "Makespan", "Sum of costs",
                 "SoC / CBS", "s / task"),
        rows=tuple((r["world"], str(r["n_agents"]), r["method"], format_percent(r["success"]),
                    "-" if r["p_vs_learned"] is None else format_p(r["p_vs_learned"]), format_percent(r["arrival"]),
                    "N/A" if r["makespan"] is None else f"{r['makespan']:.1f}",
                    "N/A" if r["sum_of_costs"] is None else f"{r['sum_of_costs']:.1f}",
                    format_ratio(r["sum_of_costs_over_cbs"]),
                    f"{r['seconds_per_task']:.2f}") for r in one_shot),
        note="p vs A*-QMIX: McNemar's exact test on the same tasks (two-sided). Makespan and sum of costs: mean "
             "over each method's own solved tasks; SoC / CBS: summed over the tasks that the method and CBS both solved.",
    )
    if one_shot:
        console.print(table.rich())

    # lifelong: the learned fleet, PIBT and the control
    lifelong, lifelong_tests = [], []
    for n_agents in (16, 32, 64) if "lifelong" in args.worlds else ():
        env = make_env(WAREHOUSE, task="random", n_agents=n_agents, on_target="restart", max_steps=args.steps,
                       observation=observation)
        fleets = {LEARNED: acting(model.policy_for(env), env), "PIBT": LifelongPIBT(env, seed=0),
                  CONTROL: acting(AStarGreedyPolicy(env, seed=0), env)}
        results = [evaluate_lifelong(fleet, env, n_episodes=args.episodes, seed=0, name=name)
                   for name, fleet in fleets.items()]
        lifelong += results
        # the other fleets' deliveries per episode against the learned fleet's, on the same task streams
        lifelong_tests += [{"n_agents": n_agents, "method": result.method, "throughput": result.throughput,
                            "p_vs_learned": welch_p_value(results[0].deliveries, result.deliveries)}
                           for result in results[1:]]
    if lifelong:
        console.print(lifelong_table(lifelong))
    lifelong_test_table = TextTable(
        title=f"Lifelong throughput against {LEARNED}'s ({args.episodes} episodes each)",
        headers=("AGVs", "Method", "Throughput /100 steps", "p vs A*-QMIX"),
        rows=tuple((str(r["n_agents"]), r["method"], f"{r['throughput']:.1f}",
                    "-" if r["p_vs_learned"] is None else format_p(r["p_vs_learned"])) for r in lifelong_tests),
        note="p vs A*-QMIX: Welch's t-test (two-sided) on the deliveries per episode, each fleet on the same "
             "seeded task streams.",
    )
    if lifelong_tests:
        console.print(lifelong_test_table.rich())

    args.out.mkdir(parents=True, exist_ok=True)
    record = {"model": str(args.model), "trained_on": {"layout": layout, "n_agents": model.n_agents,
                                                       "shape": list(trained_on.shape)},
              "distance_map": args.distance_map, "observation": observation, "eta": eta,
              "standoff_patience": args.standoff_patience, "pibt_shield": args.pibt_shield,
              "seal_guard": args.seal_guard,
              "one_shot": one_shot, "lifelong": [r.to_dict() for r in lifelong], "lifelong_tests": lifelong_tests}
    json_path, md_path = args.out / f"{args.stem}.json", args.out / f"{args.stem}.md"
    json_path.write_text(json.dumps(record, indent=2) + "\n")
    sections = [table.markdown()] if one_shot else []
    if lifelong:
        sections.append(TextTable(title=f"Lifelong operation, {args.steps} steps x {args.episodes} episodes"
                                        + ("" if not fleet_help else f"{fleet_help} (A*-QMIX, A*-greedy)"),
                                  headers=LIFELONG_COLUMNS, rows=tuple(tuple(r.row()) for r in lifelong)).markdown())
        sections.append(lifelong_test_table.markdown())
    command = (f"python tools/measure_transfer.py {args.model} --tasks {args.tasks} --steps {args.steps} "
               f"--episodes {args.episodes} --distance-map {args.distance_map} --worlds {' '.join(args.worlds)}"
               + ("" if tuple(args.fleets) == WAREHOUSE_FLEETS else f" --fleets {' '.join(map(str, args.fleets))}")
               + ("" if args.eta is None else f" --eta {args.eta:g}")
               + ("" if args.standoff_patience is None else f" --standoff-patience {args.standoff_patience}")
               + (" --pibt-shield" if args.pibt_shield else "") + (" --seal-guard" if args.seal_guard else "")
               + f" --out {args.out} --stem {args.stem}")
    md_path.write_text(f"# Transfer of `{args.model}`\n\nMade with: `{command}`\n\n" + "\n".join(sections))
    console.print(f"wrote {json_path} and {md_path}")


if __name__ == "__main__":
    main()
