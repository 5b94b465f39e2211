"""The episode replay buffer of QMIX, laid out ``[episode, time, agent, ...]`` as in PyMARL.

An episode of length ``L`` (transitions) stores ``L + 1`` observations and states (the last
one is the state the final transition led to, needed to bootstrap a truncated episode), ``L``
executed joint actions, team rewards and terminal flags. Shorter episodes are padded with
zeros and a ``mask`` marks the real transitions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch as th

from sb3_agv.qmix.packing import NO_ACTION, packed_layout


class Episode(NamedTuple):
    """One recorded episode (numpy arrays, ``L`` transitions)."""

    observations: np.ndarray  #: ``(L + 1, n, obs_dim)`` float32
    states: np.ndarray  #: ``(L + 1, state_dim)`` float32
    actions: np.ndarray  #: ``(L, n)`` executed actions, int
    rewards: np.ndarray  #: ``(L,)`` team reward (sum over agents), float32
    available: np.ndarray  #: ``(L + 1, n, A)`` bool, actions each AGV could choose at each step
    terminated: bool  #: the last transition reached a terminal state (False on a time-limit truncation)


class EpisodeBatch(NamedTuple):
    """A sampled batch of ``B`` episodes, cut to the longest one (``T`` transitions); torch tensors.

    The agent network only ever sees real steps, so the observations come packed: every
    real step (``t = 0 .. L``, the final state included) of every agent's sequence, in the
    order of :func:`sb3_agv.qmix.packing.packed_layout`, gathered straight from the
    buffer's storage. The rest is padded ``[episode, time, ...]``.
    """

    packed_observations: th.Tensor  #: ``(N, obs_dim)`` observations of all real steps, packed
    packed_last_actions: th.Tensor  #: ``(N,)`` long, previous executed action (NO_ACTION at t = 0)
    packed_agent_ids: th.Tensor  #: ``(N,)`` long
    packed_index: th.Tensor  #: ``(N,)`` long, flat position of each packed step in ``(B, T + 1, n)``
    batch_sizes: list  #: agent sequences still running at each of the ``T + 1`` steps
    states: th.Tensor  #: ``(B, T + 1, state_dim)``
    actions: th.Tensor  #: ``(B, T, n)`` long, executed actions (0 on padding)
    rewards: th.Tensor  #: ``(B, T)`` team rewards (0 on padding)
    available: th.Tensor  #: ``(B, T + 1, n, A)`` bool, available actions (all True on padding)
    terminated: th.Tensor  #: ``(B, T)`` 1.0 on a transition into a terminal state
    mask: th.Tensor  #: ``(B, T)`` 1.0 on real transitions, 0.0 on padding
    lengths: th.Tensor  #: ``(B,)`` long, transitions per episode
    index: np.ndarray  #: ``(B,)`` buffer slots of the episodes

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(B, T + 1, n)``: the padded shape the packed steps belong to."""
        b, t, n = self.actions.shape
        return b, t + 1, n


class EpisodeRecorder:
    """Collects one episode step by step into preallocated arrays, for one env copy.

    Args:
        n_agents, obs_dim, state_dim: sizes of one step.
        n_actions: actions per agent.
    """

    def __init__(self, n_agents: int, obs_dim: int, state_dim: int, n_actions: int = 5):
        self.n_agents, self.obs_dim, self.state_dim, self.n_actions = n_agents, obs_dim, state_dim, n_actions
        self._allocate(1)
        self.length = 0

    def _allocate(self, max_steps: int) -> None:
        self._obs = np.zeros((max_steps + 1, self.n_agents, self.obs_dim), dtype=np.float32)
        self._states = np.zeros((max_steps + 1, self.state_dim), dtype=np.float32)
        self._actions = np.zeros((max_steps, self.n_agents), dtype=np.int64)
        self._rewards = np.zeros(max_steps, dtype=np.float32)
        self._available = np.ones((max_steps + 1, self.n_agents, self.n_actions), dtype=bool)

    def start(self, observations: np.ndarray, state: np.ndarray, available: np.ndarray, max_steps: int) -> None:
        """Begin an episode that lasts at most ``max_steps`` transitions, from its first step."""
        if self._rewards.shape[0] < max_steps:
            self._allocate(max_steps)
        self.length = 0
        self._obs[0] = observations
        self._states[0] = state
        self._available[0] = available

    def add(
        self, actions: np.ndarray, team_reward: float, observations: np.ndarray, state: np.ndarray, available: np.ndarray
    ) -> None:
        """Record one transition: executed ``actions (n,)``, the team reward, and the next step."""
        t = self.length
        if t >= self._rewards.shape[0]:
            raise ValueError(f"episode is longer than the max_steps={self._rewards.shape[0]} given to start()")
        self._actions[t] = actions
        self._rewards[t] = team_reward
        self._obs[t + 1] = observations
        self._states[t + 1] = state
        self._available[t + 1] = available
        self.length = t + 1

    def episode(self, terminated: bool) -> Episode:
        """The episode so far, as views into the recorder's arrays (copy before the next start)."""
        length = self.length
        return Episode(
            self._obs[: length + 1],
            self._states[: length + 1],
            self._actions[:length],
            self._rewards[:length],
            self._available[: length + 1],
            bool(terminated),
        )


class EpisodeReplayBuffer:
    """Circular buffer of whole episodes with uniform sampling.

    Storage is ``[episode, time, agent, ...]`` and grows along time to the longest episode
    seen. Memory is about ``capacity * (max_steps + 1) * n_agents * obs_dim * 4`` bytes, e.g.
    800 MB for 1000 episodes of the 16-AGV large layout (93 steps); pages are only touched as
    episodes arrive.

    Each slot also records ``episode_ids``, the running number of the episode it holds (-1
    while empty), so that a cache of per-episode values (the learner's target Q-values) can
    tell when a slot has been overwritten.

    Args:
        capacity: number of episodes kept; the oldest is overwritten when full.
        n_agents, obs_dim, state_dim: sizes of one step.
        n_actions: actions per agent (size of the available-action masks).
        device: where sampled batches are put.
        seed: seed of the sampling generator (anything ``np.random.default_rng`` takes).

    Raises:
        ValueError: if ``capacity`` is not a positive integer.
    """

    def __init__(
        self,
        capacity: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int = 5,
        device: th.device | str = "cpu",
        seed=None,
    ):
        if int(capacity) < 1:
            raise ValueError(f"buffer_size (episodes) must be a positive integer, got {capacity}")
        self.capacity = int(capacity)
        self.n_agents, self.obs_dim, self.state_dim = int(n_agents), int(obs_dim), int(state_dim)
        self.n_actions = int(n_actions)
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)
        self.pos = 0
        self.full = False
        self.episodes_added = 0
        self.max_steps = 0
        self._allocate(0)

    def _allocate(self, max_steps: int) -> None:
        c, n = self.capacity, self.n_agents
        self.observations = np.zeros((c, max_steps + 1, n, self.obs_dim), dtype=np.float32)
        self.states = np.zeros((c, max_steps + 1, self.state_dim), dtype=np.float32)
        self.actions = np.zeros((c, max_steps, n), dtype=np.uint8)
        self.rewards = np.zeros((c, max_steps), dtype=np.float32)
        self.available = np.ones((c, max_steps + 1, n, self.n_actions), dtype=bool)
        self.terminated = np.zeros(c, dtype=bool)
        self.lengths = np.zeros(c, dtype=np.int64)
        self.episode_ids = np.full(c, -1, dtype=np.int64)
        self.max_steps = max_steps

    def _grow(self, max_steps: int) -> None:
        """Widen the time axis to ``max_steps`` transitions, keeping what is stored (only the
        stored rows are copied: touching every row of a fresh allocation is slow)."""
        old = (
            self.observations, self.states, self.actions, self.rewards, self.terminated, self.lengths, self.episode_ids,
            self.available,
        )
        steps, rows = self.max_steps, len(self)
        self._allocate(max_steps)
        self.observations[:rows, : steps + 1] = old[0][:rows]
        self.states[:rows, : steps + 1] = old[1][:rows]
        self.actions[:rows, :steps] = old[2][:rows]
        self.rewards[:rows, :steps] = old[3][:rows]
        self.terminated[:rows] = old[4][:rows]
        self.lengths[:rows] = old[5][:rows]
        self.episode_ids[:rows] = old[6][:rows]
        self.available[:rows, : steps + 1] = old[7][:rows]

    def __len__(self) -> int:
        """Number of stored episodes."""
        return self.capacity if self.full else self.pos

    def add(self, episode: Episode) -> None:
        """Copy ``episode`` into the buffer, overwriting the oldest one when full.

        Raises:
            ValueError: if the episode's agent count or observation/state length differ from
                the buffer's, or it has no transition.
        """
        length = int(episode.rewards.shape[0])
        expected = (length + 1, self.n_agents, self.obs_dim)
        if length < 1 or episode.observations.shape != expected:
            raise ValueError(f"episode observations must have shape {expected}, got {episode.observations.shape}")
        if episode.states.shape != (length + 1, self.state_dim) or episode.actions.shape != (length, self.n_agents):
            raise ValueError(
                f"episode states/actions must have shapes {(length + 1, self.state_dim)} / {(length, self.n_agents)}, "
                f"got {episode.states.shape} / {episode.actions.shape}"
            )
        if episode.available.shape != (length + 1, self.n_agents, self.n_actions):
            raise ValueError(
                f"episode available must have shape {(length + 1, self.n_agents, self.n_actions)}, "
                f"got {episode.available.shape}"
            )
        if length > self.max_steps:
            self._grow(length)
        i = self.pos
        self.observations[i, : length + 1] = episode.observations
        self.observations[i, length + 1 :] = 0.0
        self.states[i, : length + 1] = episode.states
        self.states[i, length + 1 :] = 0.0
        self.actions[i, :length] = episode.actions
        self.actions[i, length:] = 0
        self.rewards[i, :length] = episode.rewards
        self.rewards[i, length:] = 0.0
        self.available[i, : length + 1] = episode.available
        self.available[i, length + 1 :] = True
        self.terminated[i] = episode.terminated
        self.lengths[i] = length
        self.episode_ids[i] = self.episodes_added
        self.episodes_added += 1
        self.pos = (i + 1) % self.capacity
        self.full = self.full or self.pos == 0

    def can_sample(self, batch_size: int) -> bool:
        """Whether at least ``batch_size`` episodes are stored."""
        return len(self) >= batch_size

    def sample(self, batch_size: int) -> EpisodeBatch:
        """``batch_size`` distinct episodes drawn uniformly, cut to the longest of them.

        Raises:
            ValueError: if fewer than ``batch_size`` episodes are stored.
        """
        if not self.can_sample(batch_size):
            raise ValueError(f"cannot sample {batch_size} episodes from a buffer holding {len(self)}")
        index = np.sort(self.rng.choice(len(self), size=batch_size, replace=False))
        return self.batch(index)

    def batch(self, index: np.ndarray) -> EpisodeBatch:
        """The stored episodes at ``index`` as an :class:`EpisodeBatch` (cut to the longest)."""
        index = np.asarray(index, dtype=np.int64)
        lengths = self.lengths[index]
        steps = int(lengths.max())
        n = self.n_agents
        layout = packed_layout(lengths + 1, steps + 1, n)
        slot = index[layout.episode]
        stored_rows = (slot * (self.max_steps + 1) + layout.time) * n + layout.agent
        previous = (slot * self.max_steps + np.maximum(layout.time - 1, 0)) * n + layout.agent
        last_actions = np.where(layout.time > 0, self.actions.reshape(-1)[previous], NO_ACTION)
        time = np.arange(steps)
        mask = (time[None] < lengths[:, None]).astype(np.float32)
        terminated = ((time[None] == lengths[:, None] - 1) & self.terminated[index, None]).astype(np.float32)

        def tensor(array: np.ndarray) -> th.Tensor:
            return th.from_numpy(np.ascontiguousarray(array)).to(self.device)

        return EpisodeBatch(
            packed_observations=tensor(self.observations.reshape(-1, self.obs_dim)[stored_rows]),
            packed_last_actions=tensor(last_actions.astype(np.int64)),
            packed_agent_ids=tensor(layout.agent),
            packed_index=tensor(layout.flat_index(steps + 1)),
            batch_sizes=layout.batch_sizes,
            states=tensor(self.states[index, : steps + 1]),
            actions=tensor(self.actions[index, :steps].astype(np.int64)),
            rewards=tensor(self.rewards[index, :steps]),
            available=tensor(self.available[index, : steps + 1]),
            terminated=tensor(terminated),
            mask=tensor(mask),
            lengths=tensor(lengths),
            index=index,
        )

    # Pickling (save_replay_buffer) keeps only the stored part, not the whole preallocation.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        rows, steps = len(self), self.max_steps
        for name in ("observations", "states", "available"):
            state[name] = getattr(self, name)[:rows, : steps + 1].copy()
        for name in ("actions", "rewards"):
            state[name] = getattr(self, name)[:rows, :steps].copy()
        for name in ("terminated", "lengths", "episode_ids"):
            state[name] = getattr(self, name)[:rows].copy()
        state["device"] = str(self.device)
        return state

    def __setstate__(self, state: dict) -> None:
        names = ("observations", "states", "available", "actions", "rewards", "terminated", "lengths", "episode_ids")
        rows = state["lengths"].shape[0]
        # Buffers pickled before episode ids existed: number their episodes in slot order.
        state.setdefault("episode_ids", np.arange(rows, dtype=np.int64))
        state.setdefault("episodes_added", rows)
        stored = {name: state.pop(name) for name in names}
        self.__dict__.update(state)
        self.device = th.device(state["device"])
        self._allocate(self.max_steps)
        for name, values in stored.items():
            getattr(self, name)[:rows] = values
