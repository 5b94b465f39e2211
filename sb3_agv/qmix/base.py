"""The Stable-Baselines3 plumbing of an off-policy fleet algorithm that trains without a ``VecEnv``.

Why the env is not handed to SB3: ``BaseAlgorithm`` wraps any env into a single-agent
``VecEnv``, which a PettingZoo ``ParallelEnv`` cannot pass through. A fleet algorithm
therefore calls the SB3 constructor with ``env=None`` and explicit spaces (one AGV's), keeps
its own :class:`~sb3_agv.qmix.runner.FleetEnvs` and replaces the parts of the SB3 loop that
assume a ``VecEnv``: ``learn`` (with an episode or a step budget), ``set_env``, ``get_env``,
``load``, ``load_replay_buffer`` and the logging. Everything else (logger, callbacks,
``save``, ``save_replay_buffer``, ``get_parameters``, learning-rate schedules, devices) is
SB3's own. This module is to :mod:`sb3_agv.qmix.qmix` what SB3's ``off_policy_algorithm.py``
is to ``dqn.py``: subclasses provide ``_setup_model``, ``collect_rollouts`` and ``train``, and
register themselves with :meth:`FleetOffPolicyAlgorithm.register` so that ``load`` can
rebuild them.
"""

from __future__ import annotations

import io
import pathlib
import sys
import time
import zipfile
from collections import deque
from typing import Any, ClassVar, Optional, TypeVar, Union

import numpy as np
import torch as th
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import safe_mean

from sb3_agv.envs.warehouse import observation_length_mismatch
from sb3_agv.qmix.buffers import EpisodeReplayBuffer
from sb3_agv.qmix.callbacks import EpisodeProgressBar
from sb3_agv.qmix.runner import EnvLike, FinishedEpisode, FleetEnvs, episode_stats, fleet_copies, log_round

SelfFleetAlgorithm = TypeVar("SelfFleetAlgorithm", bound="FleetOffPolicyAlgorithm")


class FleetOffPolicyAlgorithm(OffPolicyAlgorithm):
    """An SB3 off-policy algorithm over :class:`FleetEnvs`, with budgets counted in episodes.

    Subclasses set ``algorithm`` (the saved class name), ``n_envs``, ``oracle_queries`` and
    ``_pending_episodes`` in their constructor, implement ``_setup_model``,
    ``collect_rollouts`` and ``train``, and register with :meth:`register`. ``_attach`` takes
    ``n_agents``, ``obs_dim``, ``state_dim``, the spaces, ``agent_names``, ``grid`` and
    ``distance_map`` from the env; a subclass extends it to drop what it built for the previous
    env.
    """

    env: Optional[FleetEnvs]
    replay_buffer: EpisodeReplayBuffer
    #: The env's :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`, which the guidance G of
    #: ``predict`` / ``act`` follows; saved with the model (files saved before the option
    #: existed were all trained on the static map, hence this default).
    distance_map: str = "static"
    #: saved ``algorithm`` name -> class, for :meth:`load` (filled by :meth:`register`).
    _algorithms: ClassVar[dict[str, type[FleetOffPolicyAlgorithm]]] = {}

    @staticmethod
    def register(algorithm: type[SelfFleetAlgorithm]) -> type[SelfFleetAlgorithm]:
        """Class decorator: let :meth:`load` and ``from_preset`` rebuild ``algorithm`` by its name."""
        FleetOffPolicyAlgorithm._algorithms[algorithm.__name__] = algorithm
        return algorithm

    def _attach(self, env: EnvLike) -> None:
        """Build the fleet of env copies and take the spaces and sizes from it."""
        copies = fleet_copies(env, self.n_envs)
        first = copies[0]
        if getattr(self, "n_agents", None) is not None:
            saved = (self.n_agents, self.obs_dim, self.state_dim)
            given = (first.n_agents, first.obs_dim, first.state_dim)
            if saved[1] != given[1]:
                raise ValueError(observation_length_mismatch(given[1], saved[1]))
            if saved != given:
                raise ValueError(f"the env has (n_agents, obs_dim, state_dim) = {given}, the model was built for {saved}")
        self.env = FleetEnvs(copies)
        self.observation_space = first.observation_space(first.possible_agents[0])
        self.action_space = first.action_space(first.possible_agents[0])
        self.n_agents, self.obs_dim, self.state_dim = first.n_agents, first.obs_dim, first.state_dim
        self.agent_names = tuple(first.possible_agents)
        self.grid = first.grid
        self.distance_map = first.config.distance_map

    def _check_episode_counts(self, **counts: int) -> None:
        """Check ``batch_size``, ``buffer_size`` and ``counts`` are positive integers, the
        buffer holds a batch and ``learning_starts >= 0``.

        Raises:
            ValueError: naming the offending argument.
        """
        for name, value in (("batch_size", self.batch_size), ("buffer_size", self.buffer_size), *counts.items()):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"buffer_size ({self.buffer_size} episodes) is smaller than batch_size ({self.batch_size}): "
                "training could never start"
            )
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")

    def set_random_seed(self, seed: Optional[int] = None) -> None:
        """Seed torch, numpy, Python, the action and replay samplers and the env copies."""
        self._action_rng = np.random.default_rng(None if seed is None else [seed, 1])
        if seed is not None:
            super().set_random_seed(seed)

    def set_env(self, env: EnvLike, force_reset: bool = True) -> None:
        """Train or act on another env (same agent count and observation layout).

        The map may differ: the guidance G of ``predict`` / ``act`` then uses the new map.

        Raises:
            ValueError: if the env's agent count, observation or state length differ.
        """
        self._attach(env)
        if self.seed is not None:
            self.env.seed(self.seed)

    def get_env(self) -> Optional[FleetEnvs]:
        """The :class:`FleetEnvs` the model trains on (None for a model loaded without env)."""
        return self.env

    # ------------------------------------------------------------------------- learning
    def learn(
        self: SelfFleetAlgorithm,
        total_timesteps: Optional[int] = None,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "QMIX",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        total_episodes: Optional[int] = None,
    ) -> SelfFleetAlgorithm:
        """Train for ``total_episodes`` episodes or ``total_timesteps`` env steps.

        Each round, ``min(n_envs, episodes left)`` env copies play one episode each in
        lockstep; then one gradient step per collected episode follows (once the buffer holds
        a batch), and the round's episodes are logged. A step budget finishes the round in
        progress, so it may be exceeded by up to one round.

        Args:
            total_timesteps: budget in env steps (one step of one env copy counts 1).
            callback: SB3 callback(s), called after every lockstep env step.
            log_interval: write the logger every this many episodes; each row holds the
                means over those episodes (``log_interval=1``: one row per episode).
            tb_log_name: TensorBoard run name.
            reset_num_timesteps: restart the step and episode counters (and so the epsilon
                schedule and target-update clock); False continues a previous ``learn``.
            progress_bar: show a tqdm/rich bar in episodes (or steps for a step budget).
            total_episodes: budget in episodes.

        Raises:
            ValueError: unless exactly one budget is a positive integer, or without an env.
        """
        if (total_timesteps is None) == (total_episodes is None):
            raise ValueError("give exactly one budget: total_episodes=... or total_timesteps=...")
        budget = total_episodes if total_episodes is not None else total_timesteps
        if int(budget) != budget or budget < 1:
            raise ValueError(f"the training budget must be a positive integer, got {budget}")
        if log_interval is not None and (int(log_interval) != log_interval or log_interval < 1):
            raise ValueError(f"log_interval must be a positive integer or None, got {log_interval}")
        if self.env is None:
            raise ValueError("this model has no env; pass one to QMIX.load(path, env=...) or call set_env(env)")
        callback = self._setup_fleet_learn(
            total_timesteps, total_episodes, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        while (n_episodes := self._episodes_in_next_round()) > 0:
            rollout = self.collect_rollouts(self.env, callback, log_interval=log_interval, n_episodes=n_episodes)
            losses: list[float] = []
            if rollout.continue_training and len(self.replay_buffer) >= max(self.learning_starts, self.batch_size):
                losses = self.train(gradient_steps=rollout.n_episodes, batch_size=self.batch_size)
            log_round(self.logger, self._pending_episodes, losses, log_interval, self.dump_logs)
            self._pending_episodes = []
            if not rollout.continue_training:
                break
        callback.on_training_end()
        return self

    def _setup_fleet_learn(
        self,
        total_timesteps: Optional[int],
        total_episodes: Optional[int],
        callback: MaybeCallback,
        reset_num_timesteps: bool,
        tb_log_name: str,
        progress_bar: bool,
    ) -> BaseCallback:
        """SB3's ``_setup_learn`` for an episode or step budget, without the VecEnv reset."""
        self.start_time = time.time_ns()
        if self.ep_info_buffer is None or reset_num_timesteps:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        if reset_num_timesteps:
            self.num_timesteps = self._episode_num = self._last_target_update = 0
        elif total_episodes is not None:
            total_episodes += self._episode_num
        else:
            total_timesteps += self.num_timesteps
        self._total_episodes = total_episodes
        self._total_timesteps = total_timesteps if total_timesteps is not None else 0
        self._num_timesteps_at_start = self.num_timesteps
        self._pending_episodes = []
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        return self._init_callback(callback, progress_bar)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, EpisodeProgressBar()])
        callback.init_callback(self)
        return callback

    def _episodes_in_next_round(self) -> int:
        if self._total_episodes is not None:
            return min(self.n_envs, self._total_episodes - self._episode_num)
        return self.n_envs if self.num_timesteps < self._total_timesteps else 0

    def _update_progress(self) -> None:
        """Remaining progress (1 -> 0) for learning-rate schedules, in the budget's unit."""
        if self._total_episodes is not None:
            self._current_progress_remaining = 1.0 - self._episode_num / self._total_episodes
        else:
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)

    def _record_episode(self, done: FinishedEpisode, epsilon: float, timesteps: int) -> None:
        self.oracle_queries += done.oracle_queries
        self._pending_episodes.append(episode_stats(done, epsilon, self._episode_num, timesteps))
        self.ep_info_buffer.append({"r": float(done.team_return), "l": done.info["length"]})
        self.ep_success_buffer.append(bool(done.info["success"]))

    def dump_logs(self, timesteps: Optional[int] = None, episodes: Optional[int] = None) -> None:
        """Write the logger: the recorded per-episode means plus window and time statistics."""
        timesteps = self.num_timesteps if timesteps is None else timesteps
        episodes = self._episode_num if episodes is None else episodes
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        self.logger.record("time/episodes", episodes, exclude="tensorboard")
        self.logger.record("time/total_timesteps", timesteps, exclude="tensorboard")
        self.logger.record("time/time_elapsed", round(elapsed, 3), exclude="tensorboard")
        self.logger.record("time/fps", int((timesteps - self._num_timesteps_at_start) / elapsed))
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer]))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.record("rollout/oracle_queries_total", self.oracle_queries)
        self.logger.dump(step=timesteps)

    # ------------------------------------------------------------------ saving, loading
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_action_rng", "_pending_episodes"]

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfFleetAlgorithm],
        path: Union[str, pathlib.Path, io.BufferedIOBase],
        env: Optional[EnvLike] = None,
        device: Union[th.device, str] = "auto",
        custom_objects: Optional[dict[str, Any]] = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs,
    ) -> SelfFleetAlgorithm:
        """Load a model saved with :meth:`save` (an SB3 zip file).

        The file holds the algorithm class, the agent count and names, the observation and
        state layout, the map and the full network architecture, so ``env`` is optional:
        without it the model can still ``predict`` / ``act``; with it it can also train.

        Args:
            path: the ``.zip`` file (the suffix may be left out).
            env: a ``WarehouseEnv`` or factory with the same agent count and layout.
            device: where to put the networks.
            custom_objects, print_system_info: as in SB3.
            force_reset: accepted for SB3 compatibility (every round starts with a reset).
            kwargs: attributes to override after loading (e.g. ``learning_rate``).

        Returns:
            the registered algorithm that was saved: for ``QMIX.load`` a :class:`QMIX` (or
            :class:`VDN`, whatever was saved).

        Raises:
            ValueError: if the file is not a QMIX/VDN model, holds an algorithm that ``cls``
                cannot be, or the env does not fit.
        """
        names = "/".join(cls._algorithms)
        try:
            data, params, _ = load_from_zip_file(
                path, device=device, custom_objects=custom_objects, print_system_info=print_system_info
            )
        except (zipfile.BadZipFile, KeyError, ValueError) as error:
            raise ValueError(f"{path} is not a {names} model file: {error}") from error
        if not data or "n_agents" not in data or data.get("algorithm") not in cls._algorithms or params is None:
            raise ValueError(f"{path} is not a {names} model file (no fleet model data in it)")
        algorithm = cls._algorithms[data["algorithm"]]
        if not issubclass(algorithm, cls):
            raise ValueError(f"{path} holds a {data['algorithm']} model, which {cls.__name__}.load cannot return")
        data["policy_kwargs"].pop("device", None)
        model = algorithm(policy=data["policy_class"], env=None, device=device, _init_setup_model=False)
        model.__dict__.update(data)
        model.__dict__.update(kwargs)
        if env is not None:
            model._attach(env)
        model._setup_model()
        model.set_parameters(params, exact_match=True, device=device)
        return model

    def load_replay_buffer(
        self, path: Union[str, pathlib.Path, io.BufferedIOBase], truncate_last_traj: bool = True
    ) -> None:
        """Load an episode buffer written by ``save_replay_buffer`` (episodes are whole, so
        ``truncate_last_traj`` has nothing to do).

        Raises:
            ValueError: if the file holds no :class:`EpisodeReplayBuffer` or one for another
                agent count or observation layout.
        """
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, EpisodeReplayBuffer):
            raise ValueError(f"{path} holds a {type(buffer).__name__}, not an EpisodeReplayBuffer")
        given = (buffer.n_agents, buffer.obs_dim, buffer.state_dim)
        if given != (self.n_agents, self.obs_dim, self.state_dim):
            raise ValueError(
                f"the replay buffer has (n_agents, obs_dim, state_dim) = {given}, the model "
                f"{(self.n_agents, self.obs_dim, self.state_dim)}"
            )
        buffer.device = self.device
        self.replay_buffer = buffer


def check_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    """Raise ``ValueError`` (naming ``name``) unless ``low <= value <= high`` (``low < value`` with ``low_open``)."""
    if not (low < value if low_open else low <= value) or value > high:
        raise ValueError(f"{name} must be in {'(' if low_open else '['}{low}, {high}], got {value}")
