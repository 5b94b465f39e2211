"""Training speed of A*-QMIX (the "astar-qmix" preset, Table 1 settings) per paper layout.

Run: ``python benchmarks/bench_train.py [--layouts simple large] [--episodes 2000] [--threads 1]``.

For each layout it trains from scratch for ``--episodes`` episodes (the paper's full run is
2000) and reports episodes/s, env-steps/s, the time spent collecting episodes and in
gradient steps, and the time a 2000-episode run takes (measured, or extrapolated from a
shorter run: collection per episode and gradient steps per step, both at the rate measured).
Targets on the 2-core development machine: 2000 episodes under 300 s on simple, under 900 s
on large (the paper reports 5,589 s and 11,317 s). Wall-clock times on a machine shared with
other work are upper bounds; the process CPU time (also shown) is what an idle machine would
take with one thread.
"""

from __future__ import annotations

import argparse
import time

import torch
from rich.console import Console
from rich.table import Table

from sb3_agv import QMIX, make_env
from sb3_agv.envs import LAYOUTS

TARGETS = {"simple": 300.0, "large": 900.0}
PAPER_RUN = 2000
PAPER_LEARNING_RATE = {"simple": 1e-4, "complex": 1e-4, "large": 1e-5, "congested": 1e-5}


class TimedQMIX(QMIX):
    """QMIX that adds up the wall time of its gradient steps."""

    train_seconds = 0.0

    def train(self, gradient_steps: int, batch_size: int = 64) -> list[float]:
        """:meth:`QMIX.train`, timed."""
        start = time.perf_counter()
        losses = super().train(gradient_steps, batch_size)
        self.train_seconds += time.perf_counter() - start
        return losses


def bench(layout: str, episodes: int, n_envs: int, device: str, seed: int) -> dict:
    """Train A*-QMIX on ``layout`` for ``episodes`` episodes; timings and counts."""
    env = make_env(layout, reward_distance="astar", seed=seed)
    model = TimedQMIX(
        "QMixPolicy",
        env,
        guided_exploration=True,
        learning_rate=PAPER_LEARNING_RATE[layout],
        n_envs=n_envs,
        device=device,
        seed=seed,
    )
    start, cpu_start = time.perf_counter(), time.process_time()
    model.learn(total_episodes=episodes, log_interval=None)
    total = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    collect = total - model.train_seconds
    steps_per_gradient = model.train_seconds / max(model._n_updates, 1)
    full_run = collect / episodes * PAPER_RUN + steps_per_gradient * (PAPER_RUN - model.batch_size + 1)
    return {
        "agents": model.n_agents,
        "episodes": episodes,
        "steps": model.num_timesteps,
        "seconds": total,
        "cpu": cpu,
        "collect": collect,
        "train": model.train_seconds,
        "updates": model._n_updates,
        "full_run": total if episodes == PAPER_RUN else full_run,
        "success": sum(model.ep_success_buffer) / max(len(model.ep_success_buffer), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=["simple", "large"], choices=LAYOUTS)
    parser.add_argument("--episodes", type=int, default=PAPER_RUN)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 on a shared machine)")
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    console = Console(width=200)  # the table is wide; do not let a narrow or piped terminal truncate it
    table = Table(title=f"A*-QMIX training speed ({args.threads} torch thread(s), n_envs={args.n_envs}, {args.device})")
    columns = ("layout", "AGVs", "episodes", "env steps", "wall s", "CPU s", "episodes/s", "env-steps/s",
               "collect s", "gradient s", "s / gradient step", f"{PAPER_RUN}-episode run s", "target s",
               "success (last 100)")
    for column in columns:
        table.add_column(column, justify="right")
    for layout in args.layouts:
        result = bench(layout, args.episodes, args.n_envs, args.device, args.seed)
        target = TARGETS.get(layout)
        table.add_row(
            layout,
            str(result["agents"]),
            str(result["episodes"]),
            str(result["steps"]),
            f"{result['seconds']:.1f}",
            f"{result['cpu']:.1f}",
            f"{result['episodes'] / result['seconds']:.2f}",
            f"{result['steps'] / result['seconds']:.0f}",
            f"{result['collect']:.1f}",
            f"{result['train']:.1f}",
            f"{result['train'] / max(result['updates'], 1):.3f}",
            f"{result['full_run']:.0f}" + ("" if result["episodes"] == PAPER_RUN else " (extrapolated)"),
            "-" if target is None else f"{target:.0f}",
            f"{result['success']:.2f}",
        )
        console.print(f"{layout}: done in {result['seconds']:.1f} s")
    console.print(table)


if __name__ == "__main__":
    main()
