"""Training speed of A*-QMIX (the "astar-qmix" preset, Table 1 settings) per paper layout.

Run: ``python benchmarks/bench_train.py [--layouts simple large] [--episodes 2000] [--threads 1]``.

For each layout it trains from scratch for ``--episodes`` episodes (default: the paper's full
2000-episode run, measured, not extrapolated) and reports, in process CPU seconds (what one
core spends; wall time on a shared machine is not a measure of the code):

- the run's CPU time next to the paper's reported time for the layout and their ratio;
- seconds per gradient step, and the GFLOP/s of a gradient step (its matrix-product FLOPs,
  counted from the batch shapes, over its time) next to the GFLOP/s of plain matrix products
  of the same shapes on this CPU (the ceiling for a one-thread fp32 step);
- milliseconds per collected episode;
- the matmul floor: the seconds the run's gradient steps would take if they were nothing but
  their matrix products at that plain-matmul rate (no elementwise work, no per-op overhead).
  With the collection time added it bounds from below what any fp32 implementation of the
  same arithmetic can reach on this CPU.

A shorter run (``--episodes 500``) also prints a projection of the full run: collection at the
measured ms per episode and gradient steps at the measured seconds per step. It overestimates:
epsilon decays with the episode count, so later episodes are shorter (AGVs reach their goals
sooner) and both a collected episode and a gradient step (whose batch is cut to its longest
episode) get cheaper as training proceeds.
"""

from __future__ import annotations

import argparse
import time

import torch
from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv import QMIX
from sb3_agv.envs import LAYOUTS
from sb3_agv.experiments.plans import PAPER_ENV, paper_hyperparameters
from sb3_agv.qmix.memory import retain_freed_memory

PAPER_RUN = 2000
#: The paper's reported training times (seconds) of a 2000-episode run.
PAPER_SECONDS = {"simple": 5589.0, "large": 11317.0}


class StepMeter:
    """Adds up the CPU time, matrix-product FLOPs and batch sizes of a model's gradient steps.

    It wraps the model's ``train`` and its buffer's ``sample`` (``from_preset`` builds a plain
    :class:`QMIX`, so the meter attaches to the instance instead of subclassing).
    """

    def __init__(self, model: QMIX):
        self.cpu = self.flops = 0.0
        self.rows = self.transitions = 0  # agent steps and real transitions over all gradient steps
        train, sample = model.train, model.replay_buffer.sample

        def counted_sample(size):
            batch = sample(size)
            rows, transitions = int(batch.packed_observations.shape[0]), int(batch.mask.sum())
            self.rows += rows
            self.transitions += transitions
            self.flops += float(sum(2 * c * m * k * n for c, m, k, n in step_matmuls(model, rows, transitions)))
            return batch

        def timed_train(gradient_steps: int, batch_size: int = 64) -> list[float]:
            start = time.process_time()
            losses = train(gradient_steps=gradient_steps, batch_size=batch_size)
            self.cpu += time.process_time() - start
            return losses

        model.train, model.replay_buffer.sample = timed_train, counted_sample


def step_matmuls(model: QMIX, rows: int, transitions: int) -> list[tuple[int, int, int, int]]:
    """``(count, M, K, N)`` of the matrix products of one gradient step: online agent network
    forward and backward (input, GRU, output layers), and the online mixer forward and backward
    plus the target mixer forward on every real transition (the target agent network's values
    are cached, so they are left out)."""
    h, a, obs, state = model.policy.net_kwargs["hidden_dim"], 5, model.obs_dim, model.state_dim
    agent = [(2, rows, obs, h), (6, rows, h, 3 * h), (3, rows, h, a)]  # forward + weight (+ input) gradients
    mixer_layers = [(state, 64), (64, 32 * model.n_agents), (state, 32), (state, 64), (64, 32), (state, 32), (32, 1)]
    mixer = [(4, transitions, k, n) for k, n in mixer_layers]  # online forward + 2 backward, target forward
    return agent + mixer


def matmul_gflops(model: QMIX, rows: int, transitions: int, repeats: int = 5) -> float:
    """GFLOP/s of plain fp32 matrix products with one gradient step's shapes on this CPU."""
    shapes = step_matmuls(model, rows, transitions)
    operands = [(torch.randn(m, k), torch.randn(k, n), c) for c, m, k, n in shapes]
    flops = sum(2 * c * m * k * n for c, m, k, n in shapes)
    for left, right, _ in operands:
        left @ right
    start = time.process_time()
    for _ in range(repeats):
        for left, right, count in operands:
            for _ in range(count):
                left @ right
    return flops * repeats / (time.process_time() - start) / 1e9


def bench(layout: str, episodes: int, n_envs: int, device: str, seed: int) -> dict:
    """Train A*-QMIX on ``layout`` for ``episodes`` episodes as the ``paper`` plan does (its
    world and learning rate); CPU times, rates and counts."""
    model = QMIX.from_preset(
        "astar-qmix", layout, env_kwargs=dict(PAPER_ENV), seed=seed, n_envs=n_envs, device=device,
        **paper_hyperparameters(layout, "astar-qmix"),
    )
    meter = StepMeter(model)
    start = time.process_time()
    model.learn(total_episodes=episodes, log_interval=None)
    cpu = time.process_time() - start
    collect = cpu - meter.cpu
    updates = max(model._n_updates, 1)
    per_step = meter.cpu / updates
    matmul = matmul_gflops(model, meter.rows // updates, meter.transitions // updates)
    return {
        "agents": model.n_agents,
        "episodes": episodes,
        "steps": model.num_timesteps,
        "cpu": cpu,
        "collect_ms": collect / episodes * 1e3,
        "per_step": per_step,
        "updates": model._n_updates,
        "step_gflops": meter.flops / max(meter.cpu, 1e-9) / 1e9,
        "matmul_gflops": matmul,
        "matmul_floor": meter.flops / (matmul * 1e9) if meter.flops else 0.0,
        "projection": collect / episodes * PAPER_RUN + per_step * max(PAPER_RUN - model.learning_starts + 1, 0),
        "success": sum(model.ep_success_buffer) / max(len(model.ep_success_buffer), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=["simple", "large"], choices=LAYOUTS)
    parser.add_argument("--episodes", type=int, default=PAPER_RUN, help="episodes per run (2000: the paper's full run)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1: the one-core figures)")
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--release-memory", action="store_true",
                        help="let glibc return freed memory to the system (default: keep it, see sb3_agv.qmix.memory)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    retained = False if args.release_memory else retain_freed_memory()
    console = Console(width=220)  # the table is wide; do not let a narrow or piped terminal truncate it
    console.print(describe_machine())
    table = Table(title=f"A*-QMIX training, process CPU time ({torch.get_num_threads()} torch thread(s), "
                        f"n_envs={args.n_envs}, {args.device}, freed memory kept: {retained})")
    columns = ("layout", "AGVs", "episodes", "env steps", "CPU s", f"{PAPER_RUN}-ep. projection s", "paper s",
               "paper / ours", "s / gradient step", "step GFLOP/s", "matmul GFLOP/s", "matmul floor s", "ms / episode",
               "success (last 100)")
    for column in columns:
        table.add_column(column, justify="right")
    for layout in args.layouts:
        r = bench(layout, args.episodes, args.n_envs, args.device, args.seed)
        full = r["cpu"] if r["episodes"] == PAPER_RUN else r["projection"]
        paper = PAPER_SECONDS.get(layout)
        table.add_row(
            layout, str(r["agents"]), str(r["episodes"]), str(r["steps"]), f"{r['cpu']:.1f}",
            "-" if r["episodes"] == PAPER_RUN else f"{r['projection']:.0f}",
            "-" if paper is None else f"{paper:.0f}",
            "-" if paper is None or r["episodes"] != PAPER_RUN else f"{paper / full:.1f}",
            f"{r['per_step']:.3f}", f"{r['step_gflops']:.1f}", f"{r['matmul_gflops']:.1f}", f"{r['matmul_floor']:.0f}",
            f"{r['collect_ms']:.1f}", f"{r['success']:.2f}",
        )
        console.print(f"{layout}: {r['cpu']:.1f} CPU s")
    console.print(table)


if __name__ == "__main__":
    main()
