"""The QMIX / VDN runner: env copies stepped in lockstep and the episodes they play.

:class:`FleetEnvs` plays the role of SB3's ``VecEnv`` (a PettingZoo ``ParallelEnv`` cannot be
wrapped into one), :class:`EpisodeRunner` that of EPyMARL's episode runner: it plays one
episode per copy with the controller's epsilon-greedy actions and records them for the
replay buffer. Counting, the buffer and the callbacks stay with the algorithm, which reads
the runner's output after every lockstep step.
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Iterator, NamedTuple, Optional, Union

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS, STOP
from sb3_agv.envs.warehouse import WarehouseEnv
from sb3_agv.planners.shield import CollisionShield
from sb3_agv.qmix.buffers import Episode, EpisodeRecorder
from sb3_agv.qmix.controller import FleetController
from sb3_agv.qmix.exploration import available_actions, epsilon_greedy, guidance
from sb3_agv.qmix.packing import NO_ACTION

#: What QMIX accepts as an env: a ``WarehouseEnv`` (copied for ``n_envs > 1``) or a factory.
EnvLike = Union[WarehouseEnv, Callable[[], WarehouseEnv]]
#: The available-action row of an AGV that acts no more: stop only.
ONLY_STOP = np.arange(N_ACTIONS) == STOP
#: The per-episode statistics logged under ``rollout/`` (means over the logged episodes).
EPISODE_KEYS = ("team_reward", "success", "arrivals", "ep_length", "epsilon", "oracle_queries")


class FleetEnvs:
    """The env copies a QMIX model trains on, stepped in lockstep (the role of SB3's VecEnv).

    Args:
        envs: ``WarehouseEnv`` copies with the same agent count and observation layout.

    Attributes:
        envs: the copies.
        num_envs: how many.
    """

    def __init__(self, envs: list[WarehouseEnv]):
        self.envs = list(envs)
        self.num_envs = len(self.envs)
        self._pending_seeds: list[Optional[int]] = [None] * self.num_envs

    def seed(self, seed: Optional[int] = None) -> list[Optional[int]]:
        """Seed the task samplers at their next reset: copy ``k`` gets ``seed + k`` (SB3's rule)."""
        self._pending_seeds = [None if seed is None else seed + k for k in range(self.num_envs)]
        return list(self._pending_seeds)

    def reset_copy(self, k: int) -> np.ndarray:
        """Start an episode in copy ``k``; its observations as float32 ``(n, obs_dim)``."""
        env = self.envs[k]
        observations, _ = env.reset(seed=self._pending_seeds[k])
        self._pending_seeds[k] = None
        return np.stack([observations[agent] for agent in env.possible_agents])

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()


def fleet_copies(env: EnvLike, n_envs: int) -> list[WarehouseEnv]:
    """``n_envs`` independent envs from a ``WarehouseEnv`` (deep copies) or a factory (calls).

    Raises:
        ValueError: if ``env`` is neither, the factory returns something else, or the copies
            differ in agent count, observation or state length.
    """
    if isinstance(env, WarehouseEnv):
        copies = [env]
        for _ in range(n_envs - 1):
            twin = copy.deepcopy(env)
            # A deep copy shares the task sampler's state; give it its own stream.
            twin.reset(seed=int(np.random.SeedSequence().generate_state(1)[0]))
            copies.append(twin)
    elif callable(env):
        copies = [env() for _ in range(n_envs)]
        for made in copies:
            if not isinstance(made, WarehouseEnv):
                raise ValueError(f"the env factory must return a WarehouseEnv, it returned {type(made).__name__}")
    else:
        raise ValueError(
            f"env must be a WarehouseEnv or a zero-argument callable returning one, got {type(env).__name__}"
        )
    first = copies[0]
    for k, other in enumerate(copies[1:], start=1):
        if (other.n_agents, other.obs_dim, other.state_dim) != (first.n_agents, first.obs_dim, first.state_dim):
            raise ValueError(
                f"env copy {k} has {other.n_agents} agents / obs_dim {other.obs_dim} / state_dim {other.state_dim}, "
                f"copy 0 has {first.n_agents} / {first.obs_dim} / {first.state_dim}"
            )
    return copies


class FinishedEpisode(NamedTuple):
    """An episode that ended at the latest lockstep step."""

    copy: int  #: the env copy that played it
    episode: Episode  #: its record (views into the runner's recorder, valid until the next round)
    info: dict  #: the final ``step_arrays`` info (``success``, ``arrivals``, ``makespan``, ``length``...)
    team_return: float  #: sum of the team rewards
    oracle_queries: int  #: distance lookups the copy's env oracle made during the episode
    step: int  #: env steps taken in this lockstep step up to and including this episode's last one


class LockstepStep(NamedTuple):
    """What one lockstep step of the running copies produced (SB3's callback locals among it)."""

    n_steps: int  #: env steps taken (one per running copy)
    actions: np.ndarray  #: int64 ``(running copies, n)``, the chosen (intended) actions, after any shield
    dones: np.ndarray  #: bool ``(copies,)``, True where an episode ended at this step
    infos: list  #: the copies' ``step_arrays`` infos (``{}`` for copies no longer running)
    finished: list  #: the :class:`FinishedEpisode` of this step, in copy order


class EpisodeRunner:
    """Plays one episode in each of the first copies of a :class:`FleetEnvs`, in lockstep.

    Args:
        envs: the env copies; the runner keeps one :class:`EpisodeRecorder` per copy.
        shields: None, or one :class:`~sb3_agv.planners.shield.CollisionShield` per copy, which
            turns the chosen actions into a conflict-free step before the env executes them.

    Raises:
        ValueError: not one shield per copy.
    """

    def __init__(self, envs: FleetEnvs, shields: Optional[list[CollisionShield]] = None):
        first = envs.envs[0]
        if shields is not None and len(shields) != envs.num_envs:
            raise ValueError(f"one collision shield per env copy: {len(shields)} for {envs.num_envs} copies")
        self.envs, self.shields = envs, shields
        self.recorders = [
            EpisodeRecorder(first.n_agents, first.obs_dim, first.state_dim, N_ACTIONS) for _ in range(envs.num_envs)
        ]

    def run(
        self, controller: FleetController, n_copies: int, epsilon: np.ndarray, rng: np.random.Generator, guided: bool
    ) -> Iterator[LockstepStep]:
        """Play one episode in each of copies ``0 .. n_copies - 1``, yielding after every lockstep step.

        Every step makes one batched forward pass over all running copies and agents, one
        ``action_distances`` lookup per copy for G, picks epsilon-greedy actions over Q (+ G),
        passes them through the copy's collision shield when the runner has shields, and
        hands the scores to ``step_arrays`` so the rule pool re-selects an infeasible action by
        them. The executed actions (``info["actions"]``) are recorded.

        Args:
            controller: the fleet controller (agent network, ``eta``, move masking).
            n_copies: how many copies play.
            epsilon: float ``(n_copies,)``, each copy's exploration rate.
            rng: the action sampler.
            guided: add the guidance G (from each copy's own env, on its distance map) to the Q-values.
        """
        envs, recorders = self.envs.envs[:n_copies], self.recorders
        n, mask = controller.n_agents, controller.mask_invalid_moves
        obs = np.empty((n_copies, n, envs[0].obs_dim), dtype=np.float32)
        queries_at_start = np.empty(n_copies, dtype=np.int64)
        available = np.ones((n_copies, n, N_ACTIONS), dtype=bool)
        states: list[Optional[np.ndarray]] = [None] * n_copies  # each copy's global state now (recorded; the shield reads it)
        for k, env_k in enumerate(envs):
            obs[k] = self.envs.reset_copy(k)
            available[k] = acting_available(env_k, mask)
            states[k] = env_k.state()
            recorders[k].start(obs[k], states[k], available[k], env_k.max_steps)
            queries_at_start[k] = env_k.oracle.queries
        team_returns = np.zeros(n_copies)
        last_actions = np.full((n_copies, n), NO_ACTION, dtype=np.int64)
        hidden = controller.initial_hidden(n_copies)
        running = np.ones(n_copies, dtype=bool)
        shield_priorities: list[Optional[list]] = [None] * n_copies
        episode_start = True

        while running.any():
            live = np.flatnonzero(running)
            every = live.size == n_copies  # all copies running: no gather/scatter copies
            # Q-values of every running AGV, one batched pass
            q_values, next_hidden = controller.agent_q(
                obs if every else obs[live], last_actions if every else last_actions[live], hidden if every else hidden[live]
            )
            if every:
                hidden = next_hidden
            else:
                hidden[live] = next_hidden
            # guided epsilon-greedy selection
            scores = q_values
            if guided:
                for j, k in enumerate(live):
                    scores[j] += guidance(envs[k].action_distances(), controller.eta)
            actions = epsilon_greedy(scores, epsilon[live, None], rng, available if every else available[live])
            # the collision shield makes each copy's step conflict-free, chosen moves first
            if self.shields is not None:
                for j, k in enumerate(live):
                    actions[j], shield_priorities[k] = self.shields[k].resolve(
                        obs[k], actions[j], shield_priorities[k], episode_start, states[k])
            episode_start = False
            # env steps (the rule pool re-selects blocked moves by the scores) and recording
            dones = np.zeros(n_copies, dtype=bool)
            infos: list[dict[str, Any]] = [{} for _ in range(n_copies)]
            finished = []
            for j, k in enumerate(live):
                env_k = envs[k]
                new_obs, rewards, _, truncated, info = env_k.step_arrays(actions[j], scores[j])
                team_reward = float(rewards.sum())
                team_returns[k] += team_reward
                available[k] = acting_available(env_k, mask)
                states[k] = env_k.state()
                recorders[k].add(info["actions"], team_reward, new_obs, states[k], available[k])
                obs[k], last_actions[k], infos[k] = new_obs, info["actions"], info
                if not env_k.agents:
                    running[k], dones[k] = False, True
                    queries = int(env_k.oracle.queries - queries_at_start[k])
                    episode = recorders[k].episode(terminated=not truncated)
                    finished.append(FinishedEpisode(k, episode, info, float(team_returns[k]), queries, j + 1))
            yield LockstepStep(live.size, actions, dones, infos, finished)


def acting_available(env: WarehouseEnv, mask_invalid_moves: bool) -> np.ndarray:
    """The actions each AGV of ``env`` may take now, bool ``(n, 5)``.

    Moves off the map or into shelves are masked when ``mask_invalid_moves``. An AGV that
    parked (``on_target="stay"``) or left (``"finish"``) acts no more: only stop is available
    to it, as EPyMARL gives dead agents only the no-op, so the TD target's maximum never
    ranges over Q-values that its all-zero observation was never trained on.
    """
    if mask_invalid_moves:
        available = available_actions(env.grid.move_table, env.position_indices)
    else:
        available = np.ones((env.n_agents, N_ACTIONS), dtype=bool)
    available[~env.acting_mask] = ONLY_STOP
    return available


def episode_stats(done: FinishedEpisode, epsilon: float, episode: int, timesteps: int) -> dict[str, Any]:
    """The logged statistics of a finished episode (:data:`EPISODE_KEYS`, ``makespan``, and for a
    lifelong episode, ``on_target="restart"``, its ``deliveries``; else None) and its counters."""
    info = done.info
    return {
        "team_reward": float(done.team_return),
        "success": float(info["success"]),
        "arrivals": float(info["arrivals"]),
        "ep_length": float(info["length"]),
        "epsilon": float(epsilon),
        "oracle_queries": float(done.oracle_queries),
        "makespan": info["makespan"],
        "deliveries": info.get("deliveries"),
        "episode": episode,
        "timesteps": timesteps,
    }


def log_round(logger, episodes: list, losses: list, log_interval: Optional[int], dump: Callable[[int, int], None]) -> None:
    """Record a round's episode statistics in order; episode j carries the loss of gradient step j.

    Args:
        logger: the SB3 logger.
        episodes: :func:`episode_stats` of the round's episodes.
        losses: the round's gradient-step losses.
        log_interval: write the logger (``dump(timesteps, episode)``) after every episode whose
            number is a multiple of this; None never writes.
        dump: the algorithm's ``dump_logs``.
    """
    for j, stats in enumerate(episodes):
        for key in EPISODE_KEYS:
            logger.record_mean(f"rollout/{key}", stats[key])
        if stats["makespan"] is not None:
            logger.record_mean("rollout/makespan", float(stats["makespan"]))
        if stats["deliveries"] is not None:
            logger.record_mean("rollout/deliveries", float(stats["deliveries"]))
        if j < len(losses):
            logger.record_mean("train/loss", losses[j])
        if log_interval is not None and stats["episode"] % log_interval == 0:
            dump(stats["timesteps"], stats["episode"])
