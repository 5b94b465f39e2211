"""Env speed with random actions, and the oracle's field lookups against per-query A*.

Run: ``python benchmarks/bench_env.py [--seconds S]``. Prints env-steps/s and AGV-steps/s
for each paper layout (PettingZoo dict API and the array API that learners use), for 16 AGVs
on the MovingAI random-32-32-10 map (the size of POGEMA's usual benchmark), and the oracle's
queries/s in both modes on the large layout.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from sb3_agv.data import movingai_path
from sb3_agv.envs import LAYOUTS, DistanceOracle, load_layout, make_env


def time_env(env, seconds: float, dict_api: bool) -> tuple[float, float]:
    """Env-steps/s and AGV-steps/s of uniformly random actions for about ``seconds``."""
    rng = np.random.default_rng(0)
    n = env.n_agents
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.reset()
        while env.agents:
            actions = rng.integers(0, 5, n)
            if dict_api:
                env.step({agent: int(a) for agent, a in zip(env.agents, actions)})
            else:
                env.step_arrays(actions)
            steps += 1
    elapsed = time.perf_counter() - start
    return steps / elapsed, steps * n / elapsed


def time_oracle(layout: str, n_queries: int) -> dict[str, float]:
    """Queries/s of ``distance(cell, goal)`` over random reachable pairs, per mode; the
    field mode's figure includes building every field it needs."""
    grid = load_layout(layout).grid
    rng = np.random.default_rng(0)
    free = grid.free_cells()
    pairs = [(free[i], free[j]) for i, j in rng.integers(0, len(free), size=(n_queries, 2))]
    rates = {}
    for mode in ("field", "astar"):
        oracle = DistanceOracle(grid, mode=mode)
        count = n_queries if mode == "field" else max(n_queries // 50, 200)
        start = time.perf_counter()
        for cell, goal in pairs[:count]:
            oracle.distance(cell, goal)
        rates[mode] = count / (time.perf_counter() - start)
        if mode == "field":  # again, every field now cached
            start = time.perf_counter()
            for cell, goal in pairs:
                oracle.distance(cell, goal)
            rates["warm"] = n_queries / (time.perf_counter() - start)
    # The env's per-step lookup: all AGVs x 5 actions in one call.
    env = make_env(layout)
    env.reset()
    oracle = env.oracle
    positions, goals = env.position_indices, env.goal_indices
    calls = 20000
    start = time.perf_counter()
    for _ in range(calls):
        oracle.action_distances(positions, goals)
    rates["batch"] = calls * positions.size * 5 / (time.perf_counter() - start)
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    args = parser.parse_args()
    console = Console()

    table = Table(title="Env speed, uniformly random actions (1 process)")
    for column in ("map", "AGVs", "env-steps/s (dict)", "AGV-steps/s (dict)", "env-steps/s (array)", "AGV-steps/s (array)"):
        table.add_column(column, justify="right")
    envs = [(name, make_env(name, seed=0)) for name in LAYOUTS]
    envs.append(("random-32-32-10", make_env(movingai_path("random-32-32-10"), task="random", n_agents=16, seed=0)))
    for name, env in envs:
        dict_rate = time_env(env, args.seconds, dict_api=True)
        array_rate = time_env(env, args.seconds, dict_api=False)
        table.add_row(name, str(env.n_agents), *(f"{v:,.0f}" for v in (*dict_rate, *array_rate)))
    console.print(table)

    rates = time_oracle("large", 20000)
    table = Table(title="A*-distance oracle on the large layout")
    table.add_column("method")
    table.add_column("queries/s", justify="right")
    table.add_column("vs per-query A*", justify="right")
    table.add_row("per-query A* (mode='astar')", f"{rates['astar']:,.0f}", "1x")
    for key, label in (("field", "field lookup incl. building each field, one query per call"),
                       ("warm", "field lookup, fields cached, one query per call")):
        table.add_row(label, f"{rates[key]:,.0f}", f"{rates[key] / rates['astar']:,.0f}x")
    table.add_row("field lookup, 16 AGVs x 5 actions per call", f"{rates['batch']:,.0f}", f"{rates['batch'] / rates['astar']:,.0f}x")
    console.print(table)


if __name__ == "__main__":
    main()
