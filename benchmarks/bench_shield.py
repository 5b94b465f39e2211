"""What the PIBT shield costs on one-shot tasks: the no-learning control alone, with the standoff
breaker and through the shield for AGVs that park, on unseen random tasks around parked AGVs.

Run: ``python benchmarks/bench_shield.py [--tasks 5] [--worlds congested:16 congested:32
warehouse-10-20-10-2-1:64]``. Each world is ``LAYOUT:AGVS`` (a paper layout or a bundled MovingAI
map); every fleet drives the same tasks (reset seeds from ``UNSEEN_TASK_SEED``), with the env's
``distance_map="parked"``, the guided observation and its default episode limit. Prints per
world and fleet the process CPU seconds per task and per AGV-step (the env's step included),
the tasks solved and the sum of costs over the solved ones. Each fleet drives a fresh env, so
it starts with cold distance fields, as in any evaluation: the control reads the env's oracle,
which has measured that step's distances around the parked AGVs for the observations, and the
shield reads its own from the same oracle.
"""

from __future__ import annotations

import argparse
import time

from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv.envs import make_env
from sb3_agv.evaluation import AStarGreedyPolicy, PIBTShield, StandoffBreaker, evaluate
from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED

WORLDS = ("congested:16", "congested:32", "warehouse-10-20-10-2-1:64")
FLEETS = {
    "control": lambda control, grid: control,
    "control, standoff patience 6": lambda control, grid: StandoffBreaker(control, grid, 6),
    "control, PIBT shield": lambda control, grid: PIBTShield(control, grid, seed=0, stay=True),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=5, help="unseen tasks per world and fleet (default 5)")
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), metavar="LAYOUT:AGVS",
                        help=f"the worlds to drive (default: {' '.join(WORLDS)})")
    args = parser.parse_args()
    console = Console(width=160)
    console.print(describe_machine())
    table = Table(title=f"One-shot fleets around parked AGVs, {args.tasks} unseen tasks each (1 process)")
    for column in ("world", "AGVs", "fleet", "CPU s / task", "CPU us / AGV-step", "solved", "sum of costs"):
        table.add_column(column, justify="left" if column in ("world", "fleet") else "right")
    for world in args.worlds:
        layout, _, agents = world.partition(":")
        for name, fleet_of in FLEETS.items():
            env = make_env(layout, task="random", n_agents=int(agents), on_target="stay", distance_map="parked",
                           observation="guided")
            fleet = fleet_of(AStarGreedyPolicy(env, seed=0), env.grid)
            cpu = time.process_time()
            result = evaluate(fleet, env, n_episodes=args.tasks, seed=UNSEEN_TASK_SEED, name=name)
            cpu = time.process_time() - cpu
            agent_steps = sum(episode["agent_steps"] for episode in result.to_dict()["episodes"])
            table.add_row(layout, agents, name, f"{cpu / args.tasks:.2f}", f"{1e6 * cpu / agent_steps:.0f}",
                          f"{round(result.success_rate * args.tasks)} of {args.tasks}",
                          "-" if result.sum_of_costs is None else f"{result.sum_of_costs:.1f}")
    console.print(table)


if __name__ == "__main__":
    main()
