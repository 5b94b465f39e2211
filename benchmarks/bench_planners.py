"""Planner speed: CBS and LaCAM on both task sets of the paper layouts (the default ``paper``
tasks and the older ``crossed`` ones), and LaCAM on the MovingAI warehouse-10-20-10-2-1 map
with the first 50, 100, 200 and 400 AGVs of its random-1 scenario.

Run: ``python benchmarks/bench_planners.py [--time-limit S] [--skip-cbs] [--on-target stay]``. Prints one rich
table row per run: wall and CPU seconds (CPU time is less sensitive to other processes on a
shared machine), makespan, sum of costs, the planner's lower bound or search counters, and
whether it solved. Every plan is checked with ``validate_paths`` (under the semantics it was
planned for). Targets: CBS optimal on each paper task within 1 s (crossed tasks: 10 s);
LaCAM on 200 warehouse AGVs within 10 s.
"""

from __future__ import annotations

import argparse
import time

from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv.data import load_movingai
from sb3_agv.envs import LAYOUTS, TASKS, GridMap, load_layout
from sb3_agv.planners import CBS, LaCAM, PlanningFailed, validate_paths

WAREHOUSE = "warehouse-10-20-10-2-1"
WAREHOUSE_AGENTS = (50, 100, 200, 400)


def run(planner, grid: GridMap, starts, goals) -> dict:
    """Solve once; the row of the table as a dict."""
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        plan = planner.solve(grid, starts, goals)
        cost = validate_paths(grid, starts, goals, plan, on_target=planner.on_target or "nothing")
        outcome = {"solved": "yes", "makespan": cost.makespan, "soc": cost.sum_of_costs}
    except PlanningFailed as failure:
        outcome = {"solved": f"no ({failure.reason})", "makespan": None, "soc": None}
    outcome.update(wall=time.perf_counter() - wall, cpu=time.process_time() - cpu, info=planner.last_info)
    return outcome


def describe(info: dict) -> str:
    """The planner's search counters in a few words."""
    if "root_bound" in info:
        return f"{info['nodes_generated']} nodes, bound {info['root_bound']} -> {info['best_bound']}"
    return f"{info['nodes_generated']} configurations"


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds per planner run (default 60)")
    parser.add_argument("--skip-cbs", action="store_true", help="only LaCAM")
    parser.add_argument("--on-target", choices=["nothing", "stay"], default="nothing",
                        help="plan for classical MAPF (default) or for AGVs that park at their goals")
    parser.add_argument("--skip-warehouse", action="store_true", help="only the paper layouts")
    args = parser.parse_args()

    table = Table(title="Planners (wall and CPU seconds; the machine may be shared)")
    for column in ("Planner", "Instance", "AGVs", "Solved", "Wall (s)", "CPU (s)", "Makespan", "SoC", "Search"):
        table.add_column(column, justify="left" if column in ("Planner", "Instance", "Solved", "Search") else "right")

    def add(name: str, instance: str, n_agents: int, outcome: dict) -> None:
        table.add_row(name, instance, str(n_agents), outcome["solved"], f"{outcome['wall']:.2f}",
                      f"{outcome['cpu']:.2f}", str(outcome["makespan"] or "-"), str(outcome["soc"] or "-"),
                      describe(outcome["info"]))

    for task in TASKS:
        for layout_name in LAYOUTS:
            layout = load_layout(layout_name, task)
            starts, goals = layout.task.starts, layout.task.goals
            planners = [] if args.skip_cbs else [("CBS", CBS(time_limit=args.time_limit, on_target=args.on_target))]
            planners.append(("LaCAM", LaCAM(time_limit=args.time_limit, on_target=args.on_target)))
            for name, planner in planners:
                add(name, f"{layout_name} ({task})", layout.n_agents, run(planner, layout.grid, starts, goals))

    for n_agents in [] if args.skip_warehouse else WAREHOUSE_AGENTS:
        grid, task = load_movingai(WAREHOUSE, n_agents)
        add("LaCAM", WAREHOUSE, n_agents, run(LaCAM(time_limit=args.time_limit), grid, task.starts, task.goals))
    console = Console()
    console.print(describe_machine())
    console.print(table)


if __name__ == "__main__":
    main()
