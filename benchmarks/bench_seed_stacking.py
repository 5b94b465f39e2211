"""Would training several seeds in one process fill the CPU better? The agent network's
gradient pass for K seeds, one after the other against all K at once with stacked parameters.

Run: ``python benchmarks/bench_seed_stacking.py [--seeds 1 2 4 8] [--threads 1] [--repeats 3]``.

The pass measured is the one that dominates a QMIX gradient step: the shared agent network
(:class:`sb3_agv.qmix.policies.AgentNetwork`, the paper's GRU agent) over a batch of whole
episodes in packed order, forward and backward. The batch has the paper plan's shape on the
simple layout: 64 episodes of 5 AGVs, 81 steps long (the first-episode length; later batches
are shorter), and every seed gets a batch of the same layout (the best case for stacking: real
seeds' batches differ in length and would need padding to one layout). For each K it prints
the CPU seconds of

- K solo passes: K networks, one :meth:`~AgentNetwork.packed` pass and ``backward`` each
  (what K processes, or K runs one after another, do);
- vmap: the K networks' parameters stacked with ``torch.func.stack_module_state`` and the
  same pass mapped over them with ``torch.func.vmap``, one ``backward`` (torch has no batching
  rule for ``gru_cell``, so vmap runs it seed by seed);
- batched products: the same arithmetic written for stacked parameters, every product a
  ``bmm`` / ``baddbmm`` over the K seeds and the GRU gates as separate elementwise operations
  (checked against the solo passes before it is timed);

and each stacked time over the solo time. Stacking pays where a pass is bound by
per-operation overhead (many small kernels whose cost does not grow with the batch): one
stacked kernel then does the work of K. Where it is bound by arithmetic, K seeds cost K times
one whichever way they run, and unfusing the GRU cell costs more than stacking saves.
"""

from __future__ import annotations

import argparse
import copy
import time
import warnings

import numpy as np
import torch
from machine import describe_machine
from rich.console import Console
from rich.table import Table
from torch.func import functional_call, stack_module_state, vmap

from sb3_agv.envs import make_env
from sb3_agv.qmix.packing import NO_ACTION, packed_layout
from sb3_agv.qmix.policies import AgentNetwork

EPISODES, STEPS = 64, 81  #: the paper plan's batch and the simple layout's first episode length


class PackedPass(torch.nn.Module):
    """:meth:`AgentNetwork.packed` as a module's ``forward`` (what ``functional_call`` calls)."""

    def __init__(self, network: AgentNetwork):
        super().__init__()
        self.network = network

    def forward(self, *batch):
        return self.network.packed(*batch)


def packed_batch(n_agents: int, obs_dim: int, rng: np.random.Generator) -> tuple:
    """A packed batch of ``EPISODES`` full-length episodes: observations, last actions, agent
    ids and the per-step batch sizes of :meth:`AgentNetwork.packed`."""
    layout = packed_layout(np.full(EPISODES, STEPS), STEPS, n_agents)
    rows = len(layout.agent)
    obs = torch.as_tensor(rng.random((rows, obs_dim), dtype=np.float32))
    last_actions = torch.as_tensor(rng.integers(0, NO_ACTION + 1, rows))  # the 5 actions and "none yet"
    return obs, last_actions, torch.as_tensor(layout.agent), layout.batch_sizes


def batched_packed(params: dict[str, torch.Tensor], batch: tuple, n_agents: int) -> torch.Tensor:
    """:meth:`AgentNetwork.packed` for K networks at once: ``params`` are their parameters
    stacked on a leading axis of K (names as in ``stack_module_state`` of :class:`PackedPass`);
    returns ``(K, N, 5)`` Q-values."""
    obs, last_actions, agent_ids, batch_sizes = batch
    p = {name.removeprefix("network."): value for name, value in params.items()}
    k = p["obs_in.weight"].shape[0]
    real_action = (last_actions != NO_ACTION).to(obs.dtype)[None, :, None]  # "none yet" adds no row
    x = torch.matmul(obs, p["obs_in.weight"].transpose(1, 2)) + p["obs_in.bias"][:, None]
    x = x + p["last_action_in.weight"][:, last_actions] * real_action + p["agent_id_in.weight"][:, agent_ids]
    x = torch.relu(x)
    w_ih, w_hh = p["rnn.weight_ih_l0"].transpose(1, 2), p["rnn.weight_hh_l0"].transpose(1, 2)
    gates_in = torch.baddbmm(p["rnn.bias_ih_l0"][:, None], x, w_ih)  # every step's input products at once
    hidden = x.new_zeros(k, int(batch_sizes[0]), w_hh.shape[1])
    outputs = []
    for gates_t in torch.split(gates_in, list(batch_sizes), dim=1):
        h = hidden[:, : gates_t.shape[1]]
        gates_h = torch.baddbmm(p["rnn.bias_hh_l0"][:, None], h, w_hh)
        reset_i, update_i, new_i = gates_t.chunk(3, dim=-1)
        reset_h, update_h, new_h = gates_h.chunk(3, dim=-1)
        reset, update = torch.sigmoid(reset_i + reset_h), torch.sigmoid(update_i + update_h)
        candidate = torch.tanh(new_i + reset * new_h)
        hidden = candidate + update * (h - candidate)
        outputs.append(hidden)
    return torch.baddbmm(p["q_out.bias"][:, None], torch.cat(outputs, dim=1), p["q_out.weight"].transpose(1, 2))


def cpu_seconds(run, repeats: int) -> float:
    """The least process CPU time of ``repeats`` calls of ``run`` (after one warm-up call)."""
    run()
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        run()
        best = min(best, time.process_time() - start)
    return best


def measure(k: int, batch: tuple, obs_dim: int, n_agents: int, repeats: int) -> tuple[float, float, float]:
    """CPU seconds of K solo passes, of the vmap pass and of the batched-products pass, for K
    networks seeded 0..K-1."""
    networks = []
    for seed in range(k):
        torch.manual_seed(seed)
        networks.append(PackedPass(AgentNetwork(obs_dim, n_agents)))
    params, buffers = stack_module_state(networks)
    template = copy.deepcopy(networks[0]).to("meta")
    solo_q = torch.stack([network(*batch) for network in networks]).detach()
    torch.testing.assert_close(batched_packed(params, batch, n_agents).detach(), solo_q)

    def solo():
        for network in networks:
            network.zero_grad()
            network(*batch).square().mean().backward()

    def one_seed(params, buffers):
        return functional_call(template, (params, buffers), batch).square().mean()

    def mapped():
        for value in params.values():
            value.grad = None
        vmap(one_seed)(params, buffers).sum().backward()

    def batched():
        for value in params.values():
            value.grad = None
        batched_packed(params, batch, n_agents).square().mean(dim=(1, 2)).sum().backward()

    return cpu_seconds(solo, repeats), cpu_seconds(mapped, repeats), cpu_seconds(batched, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 4, 8], help="numbers of seeds K")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (training runs use 1)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats; the least is reported")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    # torch warns on every vmap call that gru_cell has no batching rule; the docstring says so once
    warnings.filterwarnings("ignore", message=".*batching rule for aten::gru_cell")
    console = Console()
    console.print(describe_machine())

    env = make_env("simple")
    n_agents, obs_dim = env.n_agents, env.obs_dim
    batch = packed_batch(n_agents, obs_dim, np.random.default_rng(0))

    table = Table(title=f"agent network, packed pass + backward, {EPISODES} episodes x {n_agents} AGVs x {STEPS} steps")
    for column in ("seeds K", "K solo passes, s", "vmap, s", "vmap / solo", "batched products, s", "batched / solo"):
        table.add_column(column, justify="right")
    for k in args.seeds:
        solo_s, mapped_s, batched_s = measure(k, batch, obs_dim, n_agents, args.repeats)
        table.add_row(str(k), f"{solo_s:.3f}", f"{mapped_s:.3f}", f"{mapped_s / solo_s:.2f}",
                      f"{batched_s:.3f}", f"{batched_s / solo_s:.2f}")
    console.print(table)


if __name__ == "__main__":
    main()
