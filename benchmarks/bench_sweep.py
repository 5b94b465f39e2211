"""Sweep throughput with one worker and with several: do N workers on N cores finish N times the runs?

Run: ``python benchmarks/bench_sweep.py [--runs 4] [--episodes 200] [--workers 1 2]``.

For each worker count the same plan, A*-QMIX on the simple layout in the paper plan's settings
(seeds 0 to ``--runs`` - 1, ``--episodes`` training episodes each, one greedy test), goes
through :func:`sb3_agv.experiments.run_sweep` into a fresh temporary root: a process per run,
one torch thread each, as every sweep runs. Prints per worker count the sweep's wall time, the
runs it finishes per hour, the speed-up over the first worker count and the efficiency
(speed-up over the ratio of worker counts). Run it with nothing else on the machine: a third
process on two cores slows every run.
"""

from __future__ import annotations

import argparse
import io
import tempfile

from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv.experiments import run_sweep
from sb3_agv.experiments.plans import PAPER_ENV, SweepPlan, paper_hyperparameters


def bench_plan(runs: int, episodes: int) -> SweepPlan:
    """``runs`` A*-QMIX runs of ``episodes`` episodes on simple, the paper plan's settings."""
    return SweepPlan(
        name="bench-sweep",
        description=f"{runs} A*-QMIX runs of {episodes} episodes on simple",
        layouts=("simple",),
        methods=("astar-qmix",),
        seeds=tuple(range(runs)),
        episodes=episodes,
        eval_episodes=1,
        hyperparameters=paper_hyperparameters,
        env_kwargs=PAPER_ENV,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4, help="runs in the plan (default 4)")
    parser.add_argument("--episodes", type=int, default=200, help="training episodes per run (default 200)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time (default 1 2)")
    args = parser.parse_args()
    console = Console()
    console.print(describe_machine())
    plan = bench_plan(args.runs, args.episodes)
    table = Table(title=f"{plan.description}, one sweep per worker count")
    for column in ("workers", "wall (s)", "runs per hour", "speed-up", "efficiency"):
        table.add_column(column, justify="right")
    first = None
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as root:
            result = run_sweep(plan, root, workers=workers, console=Console(file=io.StringIO()))
        if result.failed:
            raise SystemExit(f"{len(result.failed)} runs failed with {workers} workers: {result.failed[0][1]}")
        first = first or (workers, result.seconds)
        speedup = first[1] / result.seconds
        table.add_row(str(workers), f"{result.seconds:.1f}", f"{3600 * args.runs / result.seconds:.0f}",
                      f"{speedup:.2f}x", f"{speedup / (workers / first[0]):.0%}")
    console.print(table)


if __name__ == "__main__":
    main()
