"""Would bf16 arithmetic speed up a QMIX gradient step on this CPU? Plain products and the agent
network's gradient pass, fp32 against bf16.

Run: ``python benchmarks/bench_precision.py [--threads 1] [--repeats 5]``.

It prints, for this machine (:func:`machine.describe_machine` names its vector extensions: bf16
products are fast only with ``avx512_bf16`` or AMX):

- the GFLOP/s of plain matrix products with the three shapes that carry most of a gradient
  step's arithmetic (the input layer and the GRU's input products over every packed step, and
  one time step's hidden product), in fp32 and in bf16;
- the CPU seconds of the pass that dominates a gradient step, :meth:`AgentNetwork.packed`
  forward and backward over the paper plan's simple-layout batch (the batch of
  ``bench_seed_stacking.py``), in fp32 and under ``torch.autocast("cpu", dtype=torch.bfloat16)``,
  with the largest Q-value difference bf16 makes.

The products' speed-up bounds what bf16 can give; the pass's speed-up is what it gives, since
the pass also runs about a thousand small elementwise operations that bf16 does not shorten.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from bench_seed_stacking import EPISODES, STEPS, cpu_seconds, packed_batch
from machine import describe_machine
from rich.console import Console
from rich.table import Table

from sb3_agv.envs import make_env
from sb3_agv.qmix.policies import AgentNetwork

HIDDEN = 64  #: the agent network's width (Table 1)


def product_gflops(m: int, k: int, n: int, dtype: torch.dtype, repeats: int) -> float:
    """GFLOP/s of ``(m, k) @ (k, n)`` products in ``dtype`` (the best of ``repeats`` timed batches)."""
    left, right = torch.randn(m, k).to(dtype), torch.randn(k, n).to(dtype)
    calls = max(3, int(2e8 / (2 * m * k * n)))  # about 0.2 GFLOP per timed batch

    def batch():
        for _ in range(calls):
            left @ right

    return 2 * m * k * n * calls / cpu_seconds(batch, repeats) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (training runs use 1)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats; the least is reported")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    console = Console()
    console.print(describe_machine())

    env = make_env("simple")
    n_agents, obs_dim = env.n_agents, env.obs_dim
    batch = packed_batch(n_agents, obs_dim, np.random.default_rng(0))
    rows = len(batch[0])

    products = Table(title="plain matrix products, GFLOP/s")
    for column in ("product", "M x K by K x N", "fp32", "bf16", "bf16 / fp32"):
        products.add_column(column, justify="right")
    shapes = {"input layer, every step": (rows, obs_dim, HIDDEN), "GRU input, every step": (rows, HIDDEN, 3 * HIDDEN),
              "GRU hidden, one step": (EPISODES * n_agents, HIDDEN, 3 * HIDDEN)}
    for name, (m, k, n) in shapes.items():
        fp32, bf16 = (product_gflops(m, k, n, dtype, args.repeats) for dtype in (torch.float32, torch.bfloat16))
        products.add_row(name, f"{m} x {k} by {k} x {n}", f"{fp32:.1f}", f"{bf16:.1f}", f"{bf16 / fp32:.2f}")
    console.print(products)

    torch.manual_seed(0)
    network = AgentNetwork(obs_dim, n_agents)

    def gradient_pass(bf16: bool) -> torch.Tensor:
        network.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            q = network.packed(*batch)
        q.float().square().mean().backward()
        return q.detach().float()

    difference = (gradient_pass(True) - gradient_pass(False)).abs().max().item()
    seconds = {bf16: cpu_seconds(lambda bf16=bf16: gradient_pass(bf16), args.repeats) for bf16 in (False, True)}
    passes = Table(title=f"agent network, packed pass + backward, {EPISODES} episodes x {n_agents} AGVs x {STEPS} steps")
    for column in ("fp32, s", "bf16 autocast, s", "fp32 / bf16", "largest |Q bf16 - Q fp32|"):
        passes.add_column(column, justify="right")
    passes.add_row(f"{seconds[False]:.3f}", f"{seconds[True]:.3f}", f"{seconds[False] / seconds[True]:.2f}",
                   f"{difference:.4f}")
    console.print(passes)


if __name__ == "__main__":
    main()
