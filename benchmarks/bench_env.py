"""Env speed with random actions, side by side with POGEMA, and the oracle's field lookups
against per-query A*.

Run: ``python benchmarks/bench_env.py [--seconds S] [--pogema-python PATH]``. Prints env-steps/s
and AGV-steps/s for each paper layout (PettingZoo dict API and the array API that learners
use), for 16 AGVs on the MovingAI random-32-32-10 map, and for POGEMA's usual configuration
(16 AGVs, 32x32, 24% random obstacles, 5x5 view, 64-step episodes, arrived AGVs leave), and
the oracle's queries/s in both modes on the large layout.

POGEMA 1.4 pins ``gymnasium==0.28.1`` and ``numpy<=1.26.4``, which this project's environment
cannot share, so it is measured in its own interpreter: give ``--pogema-python`` a Python that
has it (``python -m venv pogema-venv && pogema-venv/bin/pip install pogema==1.4.0``). Both
sides then run in this one benchmark call for the same time with uniformly random actions, in
``--rounds`` alternating rounds (POGEMA, our dict API, our array API, then again), so that a
change in the host's load while the benchmark runs hits both sides alike; the table gives the
median rates and the median and range of the per-round ratios.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np
from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv.data import movingai_path
from sb3_agv.envs import LAYOUTS, DistanceOracle, GridMap, load_layout, make_env

#: POGEMA's usual configuration, which both sides of the comparison run.
POGEMA_AGENTS, POGEMA_SIZE, POGEMA_DENSITY, POGEMA_EPISODE = 16, 32, 0.24, 64
#: What ``--pogema-python`` runs: POGEMA 1.4's own (list) API, random actions.
POGEMA_SCRIPT = f"""
import json, sys, time
import numpy as np
from pogema import GridConfig, pogema_v0
seconds = float(sys.argv[1])
config = GridConfig(num_agents={POGEMA_AGENTS}, size={POGEMA_SIZE}, density={POGEMA_DENSITY}, obs_radius=2,
                    max_episode_steps={POGEMA_EPISODE}, seed=0, on_target="finish")
env = pogema_v0(grid_config=config)
env.reset()
rng = np.random.default_rng(0)
steps, start = 0, time.perf_counter()
while time.perf_counter() - start < seconds:
    _, _, terminated, truncated, _ = env.step(rng.integers(0, 5, {POGEMA_AGENTS}).tolist())
    steps += 1
    if all(terminated) or all(truncated):
        env.reset()
elapsed = time.perf_counter() - start
import pogema
print(json.dumps({{"version": pogema.__version__, "agv_steps": steps * {POGEMA_AGENTS} / elapsed}}))
"""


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


def pogema_like_env():
    """Our env in POGEMA's usual configuration: a seeded 32x32 map with 24% random obstacles,
    16 AGVs on random tasks, 64-step episodes, arrived AGVs leave (``on_target="finish"``)."""
    rng = np.random.default_rng(0)
    grid = GridMap(rng.random((POGEMA_SIZE, POGEMA_SIZE)) < POGEMA_DENSITY)
    return make_env(grid, task="random", n_agents=POGEMA_AGENTS, on_target="finish", max_steps=POGEMA_EPISODE, seed=0,
                    name="32x32, 24% obstacles")


def time_pogema(python: Path, seconds: float) -> dict:
    """POGEMA's AGV-steps/s (and version), measured by ``python``, which must have POGEMA.

    Raises:
        RuntimeError: the interpreter failed (its error output is included).
    """
    done = subprocess.run([str(python), "-c", POGEMA_SCRIPT, str(seconds)], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{python} could not run POGEMA:\n{done.stderr.strip()}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare_with_pogema(python: Path, env, seconds: float, rounds: int) -> Table:
    """POGEMA (run by ``python``) against our ``env`` in its configuration: ``rounds`` rounds of
    POGEMA, our dict API and our array API, ``seconds`` each; medians and per-round ratios."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    pogema, ours_dict, ours_array, version = [], [], [], None
    for _ in range(rounds):
        measured = time_pogema(python, seconds)
        version = measured["version"]
        pogema.append(measured["agv_steps"])
        ours_dict.append(time_env(env, seconds, dict_api=True)[1])
        ours_array.append(time_env(env, seconds, dict_api=False)[1])
    pogema = np.array(pogema)
    table = Table(title=f"16 AGVs, 32x32, 24% obstacles, 5x5 view: ours against POGEMA {version} "
                        f"({rounds} alternating rounds of {seconds:g} s)")
    for column in ("env", "AGV-steps/s (median)", "vs POGEMA (median of rounds)", "range over rounds"):
        table.add_column(column, justify="right")
    table.add_row(f"POGEMA {version} (its list API)", f"{np.median(pogema):,.0f}", "1.00x", "")
    for label, rates in (("sb3-agv, PettingZoo dict API", ours_dict), ("sb3-agv, array API", ours_array)):
        ratios = np.array(rates) / pogema
        table.add_row(label, f"{np.median(rates):,.0f}", f"{np.median(ratios):.2f}x", f"{ratios.min():.2f}-{ratios.max():.2f}x")
    return table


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
    parser.add_argument("--pogema-python", type=Path, default=None,
                        help="a Python interpreter with pogema 1.4 installed, to measure it side by side")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of the POGEMA comparison")
    args = parser.parse_args()
    console = Console(width=160)
    console.print(describe_machine())

    table = Table(title="Env speed, uniformly random actions (1 process)")
    for column in ("map", "AGVs", "env-steps/s (dict)", "AGV-steps/s (dict)", "env-steps/s (array)", "AGV-steps/s (array)"):
        table.add_column(column, justify="right")
    envs = [(name, make_env(name, seed=0)) for name in LAYOUTS]
    envs.append(("random-32-32-10", make_env(movingai_path("random-32-32-10"), task="random", n_agents=16, seed=0)))
    pogemas_configuration = pogema_like_env()
    envs.append(("32x32, 24% obstacles (POGEMA's)", pogemas_configuration))
    for name, env in envs:
        dict_rate = time_env(env, args.seconds, dict_api=True)
        array_rate = time_env(env, args.seconds, dict_api=False)
        table.add_row(name, str(env.n_agents), *(f"{v:,.0f}" for v in (*dict_rate, *array_rate)))
    console.print(table)
    if args.pogema_python is not None:
        console.print(compare_with_pogema(args.pogema_python, pogemas_configuration, args.seconds, args.rounds))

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
