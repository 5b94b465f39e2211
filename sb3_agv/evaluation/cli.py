"""``sb3-agv solve`` and ``sb3-agv evaluate``.

Examples::

    sb3-agv solve --layout congested --planner cbs
    sb3-agv solve --layout large --planner lacam --anytime --time-limit 5 --plot routes.png
    sb3-agv evaluate astar_qmix_large.zip --layout large --episodes 5
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.methods import PLANNER_METHODS, get_method


def register(subparsers) -> None:
    """Add the ``solve`` and ``evaluate`` subcommands to ``sb3-agv``."""
    solve = subparsers.add_parser(
        "solve",
        help=f"plan a layout's task with a search-based planner ({', '.join(PLANNER_METHODS)})",
        description="Plan collision-free paths for a layout's default task and print their makespan, sum of costs "
        "and planning time.",
    )
    _add_layout_arguments(solve)
    solve.add_argument("--planner", choices=PLANNER_METHODS, default="cbs", help="CBS (optimal) or LaCAM (default: cbs)")
    solve.add_argument("--time-limit", type=float, default=60.0, help="seconds the planner may search (default 60)")
    solve.add_argument("--anytime", action="store_true", help="LaCAM*: improve the plan until the time limit")
    solve.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the routes as a picture")
    solve.set_defaults(func=solve_command)

    evaluate = subparsers.add_parser(
        "evaluate",
        help="the Table 2 metrics of a saved QMIX/VDN/MAPPO model",
        description="Run a saved model greedily on a layout and print the paper's Table 2 metrics.",
    )
    evaluate.add_argument("model", type=Path, help="the model's .zip file (from model.save)")
    _add_layout_arguments(evaluate)
    evaluate.add_argument("--episodes", type=int, default=1, help="evaluation episodes (default 1)")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    evaluate.set_defaults(func=evaluate_command)


def _add_layout_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--layout", default="simple",
                        help=f"a paper layout ({', '.join(LAYOUTS)}) or a MovingAI .map file with a .scen beside it "
                             "(default: simple)")
    parser.add_argument("--agents", type=int, default=None, help="use the first N AGVs of the task")


def solve_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv solve``; exit status 1 when the planner fails, 2 on bad input."""
    from sb3_agv.envs.warehouse import make_env
    from sb3_agv.planners import PlanningFailed, make_planner, validate_paths

    console = Console()
    anytime = args.anytime and args.planner == "lacam"  # LaCAM*; CBS has no anytime mode and ignores the flag
    options = {"time_limit": args.time_limit, **({"anytime": True} if anytime else {})}
    try:
        env = make_env(args.layout, n_agents=args.agents)
        planner = make_planner(args.planner, **options)
    except ValueError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return 2
    label = get_method(args.planner).label
    env.reset()
    try:
        plan = planner.solve(env)
    except PlanningFailed as failure:
        console.print(f"[red]{label} failed ({failure.reason}):[/red] {escape(str(failure))}", soft_wrap=True)
        return 1
    cost = validate_paths(env.grid, env.starts, env.goals, plan)
    name = f"{label}*" if anytime else label
    table = Table(title=f"{name} on {env.name} ({env.n_agents} AGVs)")
    for column in ("Planner", "Layout", "AGVs", "Makespan", "Sum of costs", "Time (s)"):
        table.add_column(column, justify="left" if column in ("Planner", "Layout") else "right")
    table.add_row(name, env.name, str(env.n_agents), str(cost.makespan), str(cost.sum_of_costs),
                  f"{planner.last_info['time']:.2f}")
    console.print(table)
    if args.plot is not None:
        from sb3_agv.evaluation.plots import plot_routes

        rollout = {"starts": env.starts, "goals": env.goals, "paths": plan}
        plot_routes(env.grid, rollout, f"{name} on {env.name}: makespan {cost.makespan}, "
                                       f"sum of costs {cost.sum_of_costs}", args.plot)
        console.print(f"routes written to {escape(str(args.plot))}")
    return 0


def evaluate_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv evaluate``; exit status 2 on bad input (file, layout, agent count)."""
    from sb3_agv.envs.warehouse import make_env
    from sb3_agv.evaluation.harness import evaluate, results_table
    from sb3_agv.evaluation.loading import load_model

    console = Console()
    try:
        env = make_env(args.layout, n_agents=args.agents)
        model = load_model(args.model)
        result = evaluate(model, env, n_episodes=args.episodes, seed=args.seed, name=type(model).__name__)
    except ValueError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return 2
    console.print(results_table([result], title=f"{escape(args.model.name)} on {env.name} ({args.episodes} episodes)"))
    return 0
