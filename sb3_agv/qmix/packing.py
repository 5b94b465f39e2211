"""Packed-sequence layout of a batch of episodes, shared by the replay buffer and the agent network.

The agent network only ever runs on real steps: a batch's steps are gathered in the order of
a ``PackedSequence`` (time-major, and within a time step the agent sequences still running,
longest first) and scattered back to a padded ``[episode, time, agent]`` array afterwards.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch as th

#: Index of the "no previous action" entry (the first step of an episode).
NO_ACTION = 5


class PackedLayout(NamedTuple):
    """The real steps of a batch of episodes in packed (``PackedSequence``) order.

    Sequence ``s = episode * n + agent``; the packed order runs over time, and within a time
    step over the sequences still running, longest first.
    """

    episode: np.ndarray  #: episode (row of the batch) of each packed step
    time: np.ndarray  #: time step of each packed step
    agent: np.ndarray  #: agent of each packed step
    batch_sizes: list[int]  #: sequences still running at each time step
    n_agents: int  #: agents per episode

    def flat_index(self, steps: int) -> np.ndarray:
        """Index of each packed step in a flattened ``[episode, time, agent]`` array of ``steps`` steps."""
        return (self.episode * steps + self.time) * self.n_agents + self.agent


def packed_layout(lengths: np.ndarray, steps: int, n_agents: int) -> PackedLayout:
    """The packed order of ``B`` episodes of ``lengths (B,)`` real steps (at most ``steps``), ``n`` agents each."""
    per_sequence = np.repeat(np.asarray(lengths, dtype=np.int64), n_agents)
    order = np.argsort(-per_sequence, kind="stable")
    running = per_sequence[order][None, :] > np.arange(steps)[:, None]  # (T, S)
    time, rank = np.nonzero(running)
    sequence = order[rank]
    return PackedLayout(
        episode=sequence // n_agents,
        time=time,
        agent=sequence % n_agents,
        batch_sizes=running.sum(axis=1)[running.any(axis=1)].tolist(),
        n_agents=n_agents,
    )


def unpack(q_packed: th.Tensor, flat_index: th.Tensor, shape: tuple[int, int, int]) -> th.Tensor:
    """Packed ``(N, A)`` values back into a zero-padded ``(B, T, n, A)`` array.

    Args:
        q_packed: ``(N, A)`` values in packed order.
        flat_index: ``(N,)`` long, :meth:`PackedLayout.flat_index` of each packed step.
        shape: ``(B, T, n)`` of the padded result.
    """
    b, t, n = shape
    dense = q_packed.new_zeros(b * t * n, q_packed.shape[-1])
    return dense.index_copy(0, flat_index, q_packed).view(b, t, n, -1)
