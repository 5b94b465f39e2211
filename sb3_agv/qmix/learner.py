"""The QMIX / VDN learner: TD(lambda) targets with double Q, the TD loss and the gradient step.

The learner also owns the cache of target-network Q-values. The target network is frozen
between hard updates, so each stored episode's target Q-values are computed once per target
version instead of at every sample (an exact saving of most target forward passes).

Shapes: ``B`` episodes in a batch, ``T`` transitions of the longest one, ``n`` agents,
``A = 5`` actions.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch as th

from sb3_agv.qmix.buffers import EpisodeBatch, EpisodeReplayBuffer
from sb3_agv.qmix.packing import unpack
from sb3_agv.qmix.policies import AgentNetwork, QMixPolicy


def chosen_q(q_values: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """``q_values (..., A)`` at ``actions (...)``, shape ``(...)``."""
    return th.gather(q_values, dim=-1, index=actions.unsqueeze(-1)).squeeze(-1)


def one_step_targets(rewards: th.Tensor, terminated: th.Tensor, next_values: th.Tensor, gamma: float) -> th.Tensor:
    """One-step TD targets ``r_t + gamma * (1 - terminal_t) * V_{t+1}``, all ``(B, T)``.

    ``next_values[:, t]`` is the target network's value of the state after transition t; it
    is used for truncated episodes too (a time limit is not a terminal state).
    """
    return rewards + gamma * (1.0 - terminated) * next_values


def td_lambda_targets(
    rewards: th.Tensor, terminated: th.Tensor, mask: th.Tensor, next_values: th.Tensor, gamma: float, lam: float
) -> th.Tensor:
    """TD(lambda) targets over padded episodes, all arrays ``(B, T)``.

    ``G_t = r_t + gamma (1 - terminal_t) [(1 - lam) V_{t+1} + lam G'_{t+1}]`` with
    ``G'_{t+1} = G_{t+1}`` while transition ``t+1`` exists and ``V_{t+1}`` after an episode's
    last transition, so a truncated episode bootstraps from the value of its final state.
    ``lam = 0`` gives :func:`one_step_targets`.

    Raises:
        ValueError: if ``lam`` is outside [0, 1].
    """
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"td_lambda must be in [0, 1], got {lam}")
    if lam == 0.0:
        return one_step_targets(rewards, terminated, next_values, gamma)
    steps = rewards.shape[1]
    returns = th.zeros_like(rewards)
    following = next_values[:, -1]
    for t in range(steps - 1, -1, -1):
        blended = (1.0 - lam) * next_values[:, t] + lam * following
        returns[:, t] = rewards[:, t] + gamma * (1.0 - terminated[:, t]) * blended
        if t > 0:
            following = th.where(mask[:, t] > 0, returns[:, t], next_values[:, t - 1])
    return returns


def packed_q(agent: AgentNetwork, batch: EpisodeBatch) -> th.Tensor:
    """``agent``'s Q-values ``(B, T + 1, n, A)`` on a batch's packed steps (zero on padding)."""
    q = agent.packed(batch.packed_observations, batch.packed_last_actions, batch.packed_agent_ids, batch.batch_sizes)
    return unpack(q, batch.packed_index, batch.shape)


def td_loss(
    policy: QMixPolicy, batch: EpisodeBatch, target_q: th.Tensor, gamma: float, td_lambda: float, double_q: bool
) -> tuple[th.Tensor, float]:
    """Mean squared TD error of ``Q_tot`` over a batch's real transitions, and their mean ``Q_tot``.

    The mixers only see real transitions (padding is dropped, not masked).

    Args:
        policy: the online and target networks.
        batch: the sampled episodes.
        target_q: float ``(B, T + 1, n, A)``, the target agent network's Q-values of the batch.
        gamma: discount factor.
        td_lambda: lambda of the TD(lambda) targets (0: one-step targets).
        double_q: pick next actions with the online network, value them with the target one.

    Returns:
        ``(loss, mean Q_tot)``; the loss carries the gradient of the online networks.
    """
    real = batch.mask > 0  # (B, T)
    # Q_tot of the executed actions
    q_values = packed_q(policy.agent, batch)  # (B, T+1, n, A)
    q_total = policy.mixer(chosen_q(q_values[:, :-1], batch.actions)[real], batch.states[:, :-1][real])
    with th.no_grad():
        # next-step agent values, over available actions only
        target_q = target_q[:, 1:]
        next_available = batch.available[:, 1:]
        if double_q:
            online_next = q_values[:, 1:].detach().masked_fill(~next_available, -th.inf)
            next_q = chosen_q(target_q, online_next.argmax(dim=-1))
        else:
            next_q = target_q.masked_fill(~next_available, -th.inf).max(dim=-1).values
        # mixed by the target mixer, then TD(lambda) over each episode
        next_values = th.zeros_like(batch.rewards)
        next_values[real] = policy.mixer_target(next_q[real], batch.states[:, 1:][real])
        targets = td_lambda_targets(batch.rewards, batch.terminated, batch.mask, next_values, gamma, td_lambda)[real]
    loss = ((q_total - targets) ** 2).mean()
    return loss, float(q_total.detach().mean())


class TargetQCache:
    """Target-network Q-values of each stored episode, valid until the next hard target update.

    An entry is stale when the target network changed since it was computed (``version``
    moved on) or its buffer slot now holds another episode (``EpisodeReplayBuffer.episode_ids``).

    Attributes:
        version: the target network's version; :meth:`invalidate` advances it.
    """

    def __init__(self):
        self.version = 0
        self._buffer: Optional[EpisodeReplayBuffer] = None
        self._values = np.zeros((0, 1, 0, 0), dtype=np.float32)
        self._versions = np.zeros(0, dtype=np.int64)
        self._episode_ids = np.zeros(0, dtype=np.int64)

    def invalidate(self) -> None:
        """Mark every entry stale (after a hard target update or loading parameters)."""
        self.version += 1

    def __call__(self, agent_target: AgentNetwork, buffer: EpisodeReplayBuffer, batch: EpisodeBatch) -> th.Tensor:
        """The target Q-values ``(B, T + 1, n, A)`` of ``batch`` (sampled from ``buffer``), on its device.

        Only the batch's stale episodes go through ``agent_target``.
        """
        self._fit(buffer)
        index = batch.index
        stale = index[(self._versions[index] != self.version) | (self._episode_ids[index] != buffer.episode_ids[index])]
        if stale.size:
            with th.no_grad():
                fresh = packed_q(agent_target, buffer.batch(stale))
            self._values[stale, : fresh.shape[1]] = fresh.cpu().numpy()
            self._versions[stale] = self.version
            self._episode_ids[stale] = buffer.episode_ids[stale]
        return th.from_numpy(self._values[index, : batch.shape[1]]).to(buffer.device)

    def _fit(self, buffer: EpisodeReplayBuffer) -> None:
        """Start over for a new buffer; widen the time axis as the buffer's does (keeping entries)."""
        steps = buffer.max_steps + 1
        if buffer is not self._buffer:
            self._buffer = buffer
            self._values = np.zeros((buffer.capacity, steps, buffer.n_agents, buffer.n_actions), dtype=np.float32)
            self._versions = np.full(buffer.capacity, -1, dtype=np.int64)
            self._episode_ids = np.full(buffer.capacity, -1, dtype=np.int64)
        elif self._values.shape[1] < steps:
            old, rows = self._values, len(buffer)
            self._values = np.zeros((buffer.capacity, steps, buffer.n_agents, buffer.n_actions), dtype=np.float32)
            self._values[:rows, : old.shape[1]] = old[:rows]


class QLearner:
    """One gradient step of QMIX / VDN on a batch of episodes, and the hard target update.

    Args:
        policy: the networks and their optimizer.

    Attributes:
        policy: the networks.
        target_q: the :class:`TargetQCache` of the target agent network.
    """

    def __init__(self, policy: QMixPolicy):
        self.policy = policy
        self.target_q = TargetQCache()

    def train_step(
        self,
        batch: EpisodeBatch,
        buffer: EpisodeReplayBuffer,
        gamma: float,
        td_lambda: float,
        double_q: bool,
        max_grad_norm: float,
    ) -> tuple[float, float]:
        """Minimise the TD loss of ``batch`` (sampled from ``buffer``) by one optimizer step.

        Returns:
            ``(loss, mean Q_tot)`` of the batch before the step.
        """
        policy = self.policy
        # TD loss against the cached target values
        loss, q_total = td_loss(policy, batch, self.target_q(policy.agent_target, buffer, batch), gamma, td_lambda, double_q)
        # clipped gradient step on the online agent network and mixer
        policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(policy.trainable_parameters(), max_grad_norm)
        policy.optimizer.step()
        return float(loss.item()), q_total

    def update_target(self) -> None:
        """Hard update: copy the online networks into the targets; the cached values go stale."""
        self.policy.update_target()
        self.target_q.invalidate()
