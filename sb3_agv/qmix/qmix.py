"""QMIX and VDN as Stable-Baselines3 off-policy algorithms, with A*-distance-guided exploration.

QMIX (Rashid et al. 2018) trains one agent network shared by all AGVs and a mixing network
that turns the agents' Q-values into a team value ``Q_tot`` conditioned on the global state;
execution is decentralised (each AGV acts on its own observation). The paper's A*-QMIX
(sections 2.3 and 3.3) adds the A*-distance guidance ``G`` to the greedy part of epsilon-greedy
action selection, and its env reward can use the A*-distance (``reward_distance="astar"``).

Why the env is not handed to SB3: ``BaseAlgorithm`` wraps any env into a single-agent
``VecEnv``, which a PettingZoo ``ParallelEnv`` cannot pass through. QMIX therefore calls the
SB3 constructor with ``env=None`` and explicit spaces (one AGV's observation and action
space), keeps its own :class:`FleetEnvs` (``n_envs`` copies of the ``WarehouseEnv`` stepped
in lockstep through the array API ``step_arrays``) and replaces the parts of the SB3 loop that
assume a ``VecEnv``: ``learn``, ``collect_rollouts``, ``train``, ``predict``, ``set_env``,
``load`` and ``load_replay_buffer``. Everything else (logger, callbacks, ``save``,
``save_replay_buffer``, ``get_parameters``, learning-rate schedules, devices) is SB3's own.
"""

from __future__ import annotations

import copy
import io
import pathlib
import sys
import time
import zipfile
from collections import deque
from dataclasses import dataclass
from os import PathLike
from typing import Any, Callable, ClassVar, Optional, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file
from stable_baselines3.common.type_aliases import MaybeCallback, RolloutReturn, Schedule
from stable_baselines3.common.utils import safe_mean

from sb3_agv.envs.actions import MOVES, N_ACTIONS, STOP
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.layouts import Layout
from sb3_agv.envs.warehouse import WarehouseEnv, make_env, observation_cells
from sb3_agv.qmix.buffers import EpisodeRecorder, EpisodeReplayBuffer
from sb3_agv.qmix.callbacks import EpisodeProgressBar
from sb3_agv.qmix.exploration import LinearEpsilon, available_actions, epsilon_greedy, guidance_for
from sb3_agv.qmix.policies import NO_ACTION, QMixPolicy, chosen_q, td_lambda_targets, unpack

SelfQMIX = TypeVar("SelfQMIX", bound="QMIX")
EnvLike = Union[WarehouseEnv, Callable[[], WarehouseEnv]]
#: A fleet's recurrent state between ``predict`` / ``act`` calls:
#: ``(hidden (n, H) float32, cells (n,) int64)``, the GRU state and each AGV's flat cell.
FleetState = tuple[np.ndarray, np.ndarray]


class PresetMismatchError(ValueError):
    """A preset was combined with an env or an argument that contradicts it."""


@dataclass(frozen=True)
class Preset:
    """One named configuration of the paper's ablation (section 4).

    Attributes:
        name: the preset key.
        label: the paper's name for the configuration.
        algorithm: ``"QMIX"`` or ``"VDN"``.
        reward_distance: the env setting for the distance reward term r4.
        guided_exploration: whether action selection adds the A*-distance guidance G.
    """

    name: str
    label: str
    algorithm: str
    reward_distance: str
    guided_exploration: bool


#: The paper's 2x2 ablation (reward distance x guided selection) plus VDN.
PRESETS: dict[str, Preset] = {
    preset.name: preset
    for preset in (
        Preset("qmix", "QMIX", "QMIX", "manhattan", False),
        Preset("astar-reward", "A*-Distance Reward only", "QMIX", "astar", False),
        Preset("astar-selection", "A*-Guided Selection only", "QMIX", "manhattan", True),
        Preset("astar-qmix", "A*-QMIX (Full)", "QMIX", "astar", True),
        Preset("vdn", "VDN", "VDN", "manhattan", False),
    )
}
PRESET_NAMES = tuple(PRESETS)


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

    def reset(self) -> np.ndarray:
        """Start an episode in every copy; observations ``(num_envs, n, obs_dim)``."""
        return np.stack([self.reset_copy(k) for k in range(self.num_envs)])

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()


def _fleet_copies(env: EnvLike, n_envs: int) -> list[WarehouseEnv]:
    """``n_envs`` independent envs from a ``WarehouseEnv`` (deep copies) or a factory (calls)."""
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


def executed_actions(previous_cells: np.ndarray, observations: np.ndarray, grid: GridMap) -> np.ndarray:
    """The action each AGV executed, from its previous flat cell and its current observation.

    The rule pool only ever executes valid moves, so the executed action is the one joining
    the two cells; an AGV whose observation is all zeros has left the map (``on_target=
    "finish"``) and counts as stopped. This lets a decentralised policy feed its agent
    network the executed previous action without seeing the env's info.

    Raises:
        ValueError: if an AGV's two cells are not equal or 4-adjacent (naming the agent).
    """
    cells, _ = observation_cells(observations, grid)
    delta = np.stack(np.divmod(cells, grid.width), axis=1) - np.stack(np.divmod(previous_cells, grid.width), axis=1)
    match = (delta[:, None, :] == MOVES[None]).all(axis=2)
    active = observations.any(axis=1)
    bad = np.flatnonzero(active & ~match.any(axis=1))
    if bad.size:
        agent = int(bad[0])
        raise ValueError(
            f"agent {agent} moved from cell {grid.cell(int(previous_cells[agent]))} to {grid.cell(int(cells[agent]))}, "
            "which no single action joins: pass episode_start=True (or state=None) at the start of an episode"
        )
    return np.where(active, match.argmax(axis=1), STOP).astype(np.int64)


class QMIX(OffPolicyAlgorithm):
    """QMIX with A*-distance-guided exploration (the paper's A*-QMIX), for ``WarehouseEnv`` fleets.

    Defaults are the paper's Table 1 (gamma 0.95, epsilon 1.0 decaying by 0.5e-3 per episode,
    batch 64 episodes, learning rate 1e-4, target update every 100 episodes, eta 0.1); where
    the paper is silent: epsilon floor 0.05, replay capacity 1000 episodes, double Q, TD(0.6)
    targets, gradient-norm clip 10, moves into shelves masked. Budgets, schedules and the
    buffer count episodes; one gradient step follows every collected episode once the buffer
    holds a batch.

    Args:
        policy: ``"QMixPolicy"`` or a :class:`QMixPolicy` subclass.
        env: a :class:`~sb3_agv.envs.WarehouseEnv` or a zero-argument callable returning one.
            ``None`` only when loading.
        learning_rate: Adam learning rate, or a schedule of the remaining progress (1 -> 0).
            The paper uses 1e-5 on its large and congested layouts.
        buffer_size: replay capacity in episodes (see :class:`EpisodeReplayBuffer` for memory).
        learning_starts: episodes collected before the first gradient step; default (None)
            ``batch_size``. Training never starts before a full batch is stored.
        batch_size: episodes per gradient step.
        gamma: discount factor.
        target_update_interval: hard target-network update every this many episodes.
        exploration_initial_eps: epsilon of the first episode.
        exploration_decay: linear epsilon decrease per episode.
        exploration_final_eps: epsilon floor (not given by the paper; 0.05 is reached at
            episode 1900 with the Table 1 values).
        guided_exploration: add the guidance ``G`` to the Q-values in the greedy part of
            action selection (section 3.3).
        eta: guiding coefficient of ``G``.
        guide_at_eval: whether greedy evaluation (``predict(deterministic=True)``, ``act``)
            keeps ``G``, as the paper's policy does; only matters when
            ``guided_exploration`` is on.
        mask_invalid_moves: restrict each AGV's choices (greedy, random, and the maximum in
            the TD target) to moves that stay on the map and off obstacles, the static
            permissible action set an AGV knows from the map and its own cell. Without it
            the rule pool replaces such moves, and because the buffer holds executed actions
            their Q-values are never trained: a greedy fleet can then keep intending a move
            into a shelf forever. Conflicts between AGVs are always left to the rule pool.
        double_q: pick next actions with the online network and value them with the target
            network (double Q-learning).
        td_lambda: lambda of the TD(lambda) targets over each episode; 0 gives the paper's
            one-step target ``r + gamma * max Q_tot'``. The default 0.6 (PyMARL2's QMIX
            setting) is not in the paper: with one-step targets our A*-QMIX runs on the
            simple layout reach 98% training success around episode 1300 and then fall
            back below 10% as epsilon approaches its floor (AGVs stop next to their goals),
            while 0.6 converges to 100% and stays there.
        max_grad_norm: gradient-norm clip.
        n_envs: env copies stepped in lockstep with one batched forward pass per step.
        stats_window_size: episodes averaged in ``rollout/ep_rew_mean``, ``ep_len_mean``
            and ``success_rate``.
        tensorboard_log: folder for TensorBoard logs (needs the ``tensorboard`` package).
        policy_kwargs: :class:`QMixPolicy` arguments (``mixer``, ``hidden_dim``, ``use_rnn``,
            ``obs_last_action``, ``obs_agent_id``, ``mixing_embed_dim``, ``hypernet_embed``,
            ``optimizer_class``, ``optimizer_kwargs``).
        verbose: 0 silent, 1 logs to stdout, 2 debug.
        seed: seed of torch, numpy, the action sampler, the replay sampler and the env task
            samplers (copy k gets seed + k). The same seed gives the same run on the CPU.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``...
        _init_setup_model: build the networks now (False only when loading).

    Raises:
        ValueError: on a bad hyperparameter or env (the offending name is given).
    """

    policy_aliases: ClassVar[dict[str, type[QMixPolicy]]] = {"QMixPolicy": QMixPolicy}
    policy: QMixPolicy
    replay_buffer: EpisodeReplayBuffer
    env: Optional[FleetEnvs]

    def __init__(
        self,
        policy: Union[str, type[QMixPolicy]],
        env: Optional[EnvLike],
        learning_rate: Union[float, Schedule] = 1e-4,
        buffer_size: int = 1000,
        learning_starts: Optional[int] = None,
        batch_size: int = 64,
        gamma: float = 0.95,
        target_update_interval: int = 100,
        exploration_initial_eps: float = 1.0,
        exploration_decay: float = 0.5e-3,
        exploration_final_eps: float = 0.05,
        guided_exploration: bool = True,
        eta: float = 0.1,
        guide_at_eval: bool = True,
        mask_invalid_moves: bool = True,
        double_q: bool = True,
        td_lambda: float = 0.6,
        max_grad_norm: float = 10.0,
        n_envs: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: Optional[str] = None,
        policy_kwargs: Optional[dict[str, Any]] = None,
        verbose: int = 0,
        seed: Optional[int] = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            None,  # PettingZoo envs cannot pass SB3's VecEnv wrapping; see the module docstring
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=batch_size if learning_starts is None else learning_starts,
            batch_size=batch_size,
            tau=1.0,
            gamma=gamma,
            train_freq=(1, "episode"),
            gradient_steps=1,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            monitor_wrapper=False,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
        )
        _check_range("gamma", gamma, 0.0, 1.0)
        _check_range("eta", eta, 0.0, float("inf"))
        _check_range("td_lambda", td_lambda, 0.0, 1.0)
        _check_range("max_grad_norm", max_grad_norm, 0.0, float("inf"), low_open=True)
        for name, value in (("batch_size", batch_size), ("buffer_size", buffer_size),
                            ("target_update_interval", target_update_interval), ("n_envs", n_envs)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        if buffer_size < batch_size:
            raise ValueError(f"buffer_size ({buffer_size} episodes) is smaller than batch_size ({batch_size}): training could never start")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {learning_starts}")
        if not (isinstance(self.policy_class, type) and issubclass(self.policy_class, QMixPolicy)):
            raise ValueError(f"policy must be 'QMixPolicy' or a QMixPolicy subclass, got {policy!r}")
        LinearEpsilon(exploration_initial_eps, exploration_decay, exploration_final_eps)  # validates

        self.algorithm = type(self).__name__
        self.target_update_interval = int(target_update_interval)
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_decay = exploration_decay
        self.exploration_final_eps = exploration_final_eps
        self.exploration_rate = exploration_initial_eps
        self.guided_exploration = bool(guided_exploration)
        self.eta = float(eta)
        self.guide_at_eval = bool(guide_at_eval)
        self.mask_invalid_moves = bool(mask_invalid_moves)
        self.double_q = bool(double_q)
        self.td_lambda = float(td_lambda)
        self.max_grad_norm = float(max_grad_norm)
        self.n_envs = int(n_envs)
        self.oracle_queries = 0
        self._last_target_update = 0
        self._target_version = 0
        self._total_episodes: Optional[int] = None
        self._pending_episodes: list[dict[str, Any]] = []
        self._oracle: Optional[DistanceOracle] = None

        if env is not None:
            self._attach(env)
        elif _init_setup_model:
            raise ValueError("QMIX needs an env (a WarehouseEnv or a factory); env=None is only for loading")
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------ setup
    def _attach(self, env: EnvLike) -> None:
        """Build the fleet of env copies and take the spaces and sizes from it."""
        copies = _fleet_copies(env, self.n_envs)
        first = copies[0]
        if getattr(self, "n_agents", None) is not None:
            saved = (self.n_agents, self.obs_dim, self.state_dim)
            given = (first.n_agents, first.obs_dim, first.state_dim)
            if saved != given:
                raise ValueError(
                    f"the env has (n_agents, obs_dim, state_dim) = {given}, the model was built for {saved}"
                )
        self.env = FleetEnvs(copies)
        agent = first.possible_agents[0]
        self.observation_space = first.observation_space(agent)
        self.action_space = first.action_space(agent)
        self.n_agents, self.obs_dim, self.state_dim = first.n_agents, first.obs_dim, first.state_dim
        self.grid = first.grid
        self._oracle = None

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.exploration_schedule = LinearEpsilon(
            self.exploration_initial_eps, self.exploration_decay, self.exploration_final_eps
        )
        self.replay_buffer = EpisodeReplayBuffer(
            self.buffer_size,
            self.n_agents,
            self.obs_dim,
            self.state_dim,
            n_actions=int(self.action_space.n),
            device=self.device,
            seed=None if self.seed is None else [self.seed, 2],
        )
        self.policy = self.policy_class(  # type: ignore[call-arg]
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            n_agents=self.n_agents,
            state_dim=self.state_dim,
            **self.policy_kwargs,
        ).to(self.device)
        # Store the resolved architecture so a saved model rebuilds exactly.
        self.policy_kwargs = {**self.policy_kwargs, **self.policy.net_kwargs}
        self._convert_train_freq()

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

    @property
    def oracle(self) -> DistanceOracle:
        """Distance oracle on the model's map, used by ``predict`` and ``act`` for G.

        Its ``queries`` counter shows the guidance lookups made at execution time.
        """
        if self._oracle is None:
            self._oracle = DistanceOracle(self.grid)
        return self._oracle

    # --------------------------------------------------------------------------- presets
    @classmethod
    def from_preset(
        cls: type[SelfQMIX],
        preset: str,
        env: Union[EnvLike, str, PathLike, GridMap, Layout],
        env_kwargs: Optional[dict[str, Any]] = None,
        **overrides,
    ) -> SelfQMIX:
        """A model configured as one of the paper's ablation arms (see :data:`PRESETS`).

        ========================  ===========================  ===============  ================
        preset                    paper name                   reward distance  guided selection
        ========================  ===========================  ===============  ================
        ``"qmix"``                QMIX                         manhattan        no
        ``"astar-reward"``        A*-Distance Reward only      astar            no
        ``"astar-selection"``     A*-Guided Selection only     manhattan        yes
        ``"astar-qmix"``          A*-QMIX (Full)               astar            yes
        ``"vdn"``                 VDN (sum mixer)              manhattan        no
        ========================  ===========================  ===============  ================

        The reward distance is an env setting. Given a layout name, a map path, a
        ``GridMap`` or a ``Layout``, the env is built here with ``make_env(...,
        reward_distance=<preset's>, seed=<seed override>, **env_kwargs)``. Given a
        ``WarehouseEnv`` or a factory, its ``reward_distance`` is checked instead.

        Args:
            preset: one of :data:`PRESET_NAMES`.
            env: the env, an env factory, or what ``make_env`` accepts.
            env_kwargs: extra ``make_env`` arguments (only when ``env`` is not an env yet).
            overrides: any other constructor argument (``learning_rate``, ``seed``,
                ``n_envs``, ``verbose``, ...), except the ones the preset fixes.

        Returns:
            a :class:`QMIX`, or a :class:`VDN` for ``"vdn"``.

        Raises:
            PresetMismatchError: the env's ``reward_distance`` or an override disagrees with
                the preset, or ``cls`` cannot build it (``VDN.from_preset("qmix", ...)``).
            ValueError: unknown preset name.
        """
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; expected one of {', '.join(PRESET_NAMES)}")
        spec = PRESETS[preset]
        algorithm = {"QMIX": QMIX, "VDN": VDN}[spec.algorithm]
        if not issubclass(algorithm, cls):
            raise PresetMismatchError(f"preset {preset!r} builds {spec.algorithm}, which {cls.__name__} cannot be")
        if overrides.get("guided_exploration", spec.guided_exploration) != spec.guided_exploration:
            raise PresetMismatchError(f"preset {preset!r} fixes guided_exploration={spec.guided_exploration}")
        overrides["guided_exploration"] = spec.guided_exploration
        mixer = (overrides.get("policy_kwargs") or {}).get("mixer")
        expected_mixer = "vdn" if spec.algorithm == "VDN" else "qmix"
        if mixer is not None and mixer != expected_mixer:
            raise PresetMismatchError(f"preset {preset!r} uses the {expected_mixer} mixer, policy_kwargs asks for {mixer!r}")
        policy = overrides.pop("policy", "QMixPolicy")
        if isinstance(env, (str, PathLike, GridMap, Layout)):
            env_kwargs = dict(env_kwargs or {})
            if env_kwargs.get("reward_distance", spec.reward_distance) != spec.reward_distance:
                raise PresetMismatchError(
                    f"preset {preset!r} needs reward_distance={spec.reward_distance!r}, env_kwargs asks for "
                    f"{env_kwargs['reward_distance']!r}"
                )
            env_kwargs["reward_distance"] = spec.reward_distance
            env_kwargs.setdefault("seed", overrides.get("seed"))
            env = make_env(env, **env_kwargs)
        elif env_kwargs:
            raise ValueError("env_kwargs only applies when env is a layout name, a map path, a GridMap or a Layout")
        model = algorithm(policy, env, **overrides)
        actual = model.env.envs[0].reward_distance
        if actual != spec.reward_distance:
            raise PresetMismatchError(
                f"preset {preset!r} ({spec.label}) needs an env with reward_distance={spec.reward_distance!r}, "
                f"this env has {actual!r}; build it with make_env(..., reward_distance={spec.reward_distance!r}) "
                "or pass a layout name and let from_preset build it"
            )
        return model

    # ------------------------------------------------------------------------- learning
    def learn(
        self: SelfQMIX,
        total_timesteps: Optional[int] = None,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "QMIX",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        total_episodes: Optional[int] = None,
    ) -> SelfQMIX:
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
            self._log_round(losses, log_interval)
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
            self.num_timesteps = 0
            self._episode_num = 0
            self._last_target_update = 0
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

    def collect_rollouts(
        self,
        env: FleetEnvs,
        callback: BaseCallback,
        train_freq: Any = None,
        replay_buffer: Optional[EpisodeReplayBuffer] = None,
        action_noise: None = None,
        learning_starts: int = 0,
        log_interval: Optional[int] = None,
        n_episodes: Optional[int] = None,
    ) -> RolloutReturn:
        """Play one episode in each of the first ``n_episodes`` env copies, in lockstep.

        Every step makes one batched forward pass over all running copies and agents, one
        ``action_distances`` lookup per copy for G, picks epsilon-greedy actions over Q (+ G),
        and hands those scores to ``step_arrays`` so the rule pool re-selects an infeasible
        action by them. The executed actions (``info["actions"]``) go to the buffer.

        ``train_freq``, ``action_noise``, ``learning_starts`` and ``log_interval`` are
        accepted for SB3 compatibility; rounds are always whole episodes. Callbacks see SB3's
        ``dones`` (per env copy, True where an episode ended at this step) and ``infos`` (the
        copies' ``step_arrays`` infos) in ``self.locals``.

        Returns:
            SB3's ``RolloutReturn(episode_timesteps, n_episodes, continue_training)``;
            ``continue_training`` is False when a callback stopped training (the episodes
            still running are then dropped).
        """
        replay_buffer = self.replay_buffer if replay_buffer is None else replay_buffer
        n_copies = env.num_envs if n_episodes is None else int(n_episodes)
        copies = env.envs[:n_copies]
        n, policy = self.n_agents, self.policy
        policy.set_training_mode(False)
        callback.on_rollout_start()

        epsilon = self.exploration_schedule(self._episode_num + np.arange(n_copies))
        self.exploration_rate = float(epsilon[-1])
        recorders = self._recorders(n_copies)
        obs = np.empty((n_copies, n, self.obs_dim), dtype=np.float32)
        queries_at_start = np.empty(n_copies, dtype=np.int64)
        available = np.ones((n_copies, n, N_ACTIONS), dtype=bool)
        for k, env_k in enumerate(copies):
            obs[k] = env.reset_copy(k)
            if self.mask_invalid_moves:
                available[k] = available_actions(env_k.grid.move_table, env_k.position_indices)
            recorders[k].start(obs[k], env_k.state(), available[k], env_k.max_steps)
            queries_at_start[k] = env_k.oracle.queries
        team_returns = np.zeros(n_copies)
        last_actions = np.full((n_copies, n), NO_ACTION, dtype=np.int64)
        hidden = policy.initial_hidden(n_copies * n).view(n_copies, n, -1)
        running = np.ones(n_copies, dtype=bool)
        steps_collected = episodes_done = 0

        while running.any():
            live = np.flatnonzero(running)
            every = live.size == n_copies
            q_values, next_hidden = self._agent_q(
                obs if every else obs[live], last_actions if every else last_actions[live], hidden if every else hidden[live]
            )
            if every:
                hidden = next_hidden
            else:
                hidden[live] = next_hidden
            scores = q_values
            if self.guided_exploration:
                for j, k in enumerate(live):
                    env_k = copies[k]
                    scores[j] += guidance_for(env_k.oracle, env_k.position_indices, env_k.goal_indices, self.eta)
            actions = epsilon_greedy(
                scores, epsilon[live, None], self._action_rng, available if every else available[live]
            )
            # SB3 callbacks read these two (e.g. StopTrainingOnMaxEpisodes counts ``dones``).
            dones = np.zeros(n_copies, dtype=bool)
            infos: list[dict] = [{} for _ in range(n_copies)]
            for j, k in enumerate(live):
                env_k = copies[k]
                new_obs, rewards, _, truncated, info = env_k.step_arrays(actions[j], scores[j])
                executed = info["actions"]
                team_reward = float(rewards.sum())
                team_returns[k] += team_reward
                if self.mask_invalid_moves:
                    available[k] = available_actions(env_k.grid.move_table, env_k.position_indices)
                recorders[k].add(executed, team_reward, new_obs, env_k.state(), available[k])
                obs[k] = new_obs
                last_actions[k] = executed
                infos[k] = info
                self.num_timesteps += 1
                steps_collected += 1
                if not env_k.agents:
                    running[k], dones[k] = False, True
                    replay_buffer.add(recorders[k].episode(terminated=not truncated))
                    self._episode_num += 1
                    episodes_done += 1
                    self._record_episode(info, team_returns[k], epsilon[k], env_k.oracle.queries - queries_at_start[k])
            self._update_progress()
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(steps_collected, episodes_done, continue_training=False)
        callback.on_rollout_end()
        return RolloutReturn(steps_collected, episodes_done, continue_training=True)

    def _recorders(self, count: int) -> list[EpisodeRecorder]:
        recorders = getattr(self, "_episode_recorders", None)
        if recorders is None or len(recorders) < count or recorders[0].obs_dim != self.obs_dim:
            recorders = [
                EpisodeRecorder(self.n_agents, self.obs_dim, self.state_dim, N_ACTIONS)
                for _ in range(max(count, self.n_envs))
            ]
            self._episode_recorders = recorders
        return recorders

    def _agent_q(self, obs: np.ndarray, last_actions: np.ndarray, hidden: th.Tensor) -> tuple[np.ndarray, th.Tensor]:
        """Q-values of ``obs (m, n, obs_dim)`` for the online agent network, one batched pass.

        Returns:
            ``(q_values (m, n, 5) float64, next_hidden (m, n, H))``.
        """
        m, n = obs.shape[0], self.n_agents
        device = self.device
        with th.no_grad():
            q_values, next_hidden = self.policy.agent.step(
                th.as_tensor(obs, device=device).reshape(m * n, -1),
                th.as_tensor(last_actions, device=device).reshape(m * n),
                self._agent_ids(m),
                hidden.reshape(m * n, -1),
            )
        return q_values.reshape(m, n, N_ACTIONS).cpu().numpy().astype(np.float64), next_hidden.reshape(m, n, -1)

    def _agent_ids(self, copies: int) -> th.Tensor:
        """Agent ids ``0..n-1`` repeated for ``copies`` fleets, cached per size and device."""
        cache = self.__dict__.setdefault("_agent_id_cache", {})
        key = (copies, str(self.device))
        if key not in cache:
            cache[key] = th.arange(self.n_agents, device=self.device).repeat(copies)
        return cache[key]

    def _record_episode(self, info: dict, team_return: float, epsilon: float, oracle_queries: int) -> None:
        self.oracle_queries += int(oracle_queries)
        stats = {
            "team_reward": float(team_return),
            "success": float(info["success"]),
            "arrivals": float(info["arrivals"]),
            "ep_length": float(info["length"]),
            "epsilon": float(epsilon),
            "oracle_queries": float(oracle_queries),
            "makespan": info["makespan"],
            "episode": self._episode_num,
            "timesteps": self.num_timesteps,
        }
        self._pending_episodes.append(stats)
        self.ep_info_buffer.append({"r": stats["team_reward"], "l": info["length"]})
        self.ep_success_buffer.append(bool(info["success"]))

    def _log_round(self, losses: list[float], log_interval: Optional[int]) -> None:
        """Log the round's episodes in order; episode j carries the loss of gradient step j."""
        for j, stats in enumerate(self._pending_episodes):
            for key in ("team_reward", "success", "arrivals", "ep_length", "epsilon", "oracle_queries"):
                self.logger.record_mean(f"rollout/{key}", stats[key])
            if stats["makespan"] is not None:
                self.logger.record_mean("rollout/makespan", float(stats["makespan"]))
            if j < len(losses):
                self.logger.record_mean("train/loss", losses[j])
            if log_interval is not None and stats["episode"] % log_interval == 0:
                self.dump_logs(stats["timesteps"], stats["episode"])
        self._pending_episodes = []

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

    def train(self, gradient_steps: int, batch_size: int = 64) -> list[float]:
        """Run ``gradient_steps`` updates, each on ``batch_size`` episodes; returns their losses.

        The loss is the masked mean squared TD error of ``Q_tot`` over all real transitions
        of the batch. The hard target update happens when ``target_update_interval`` episodes
        have passed since the last one, counting the episode each step belongs to.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        first_episode = self._episode_num - gradient_steps + 1
        for step in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size)
            loss, q_total = self._td_loss(batch)
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.trainable_parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1
            losses.append(float(loss.item()))
            self.logger.record_mean("train/q_total", q_total)
            episode = first_episode + step
            if episode - self._last_target_update >= self.target_update_interval:
                self.policy.update_target()
                self._target_version += 1
                self._last_target_update = episode
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        return losses

    def _td_loss(self, batch) -> tuple[th.Tensor, float]:
        """TD loss of a batch over its real transitions, and their mean ``Q_tot``.

        The mixers only see real transitions (padding is dropped, not masked); the loss is
        the mean squared TD error of ``Q_tot`` over them.
        """
        policy = self.policy
        real = batch.mask > 0  # (B, T)
        q_values = self._packed_q(policy.agent, batch)  # (B, T+1, n, A)
        q_total = policy.mixer(chosen_q(q_values[:, :-1], batch.actions)[real], batch.states[:, :-1][real])
        with th.no_grad():
            target_q = self._target_q(batch)[:, 1:]
            next_available = batch.available[:, 1:]
            if self.double_q:
                online_next = q_values[:, 1:].detach().masked_fill(~next_available, -th.inf)
                next_q = chosen_q(target_q, online_next.argmax(dim=-1))
            else:
                next_q = target_q.masked_fill(~next_available, -th.inf).max(dim=-1).values
            next_values = th.zeros_like(batch.rewards)
            next_values[real] = policy.mixer_target(next_q[real], batch.states[:, 1:][real])
            targets = td_lambda_targets(
                batch.rewards, batch.terminated, batch.mask, next_values, self.gamma, self.td_lambda
            )[real]
        loss = ((q_total - targets) ** 2).mean()
        return loss, float(q_total.detach().mean())

    @staticmethod
    def _packed_q(agent, batch) -> th.Tensor:
        """``agent``'s Q-values ``(B, T + 1, n, A)`` on a batch's packed steps (zero on padding)."""
        q = agent.packed(batch.packed_observations, batch.packed_last_actions, batch.packed_agent_ids, batch.batch_sizes)
        return unpack(q, batch.packed_index, batch.shape)

    def _target_q(self, batch) -> th.Tensor:
        """Target-network Q-values ``(B, T + 1, n, A)`` of a batch.

        The target network only changes at a hard update, so each episode's values are
        computed once per target version and kept in the buffer's cache; only the episodes
        whose cache is stale go through the network (an exact saving of most of the target
        forward passes).
        """
        buffer = self.replay_buffer
        steps = batch.shape[1]
        stale = batch.index[buffer.target_version[batch.index] != self._target_version]
        if stale.size:
            stale_batch = buffer.batch(stale)
            fresh = self._packed_q(self.policy.agent_target, stale_batch)
            buffer.target_q[stale, : fresh.shape[1]] = fresh.cpu().numpy()
            buffer.target_version[stale] = self._target_version
        return th.from_numpy(buffer.target_q[batch.index, :steps]).to(self.device)

    def set_parameters(self, load_path_or_dict, exact_match: bool = True, device: Union[th.device, str] = "auto") -> None:
        """SB3's ``set_parameters``; also invalidates the cached target Q-values."""
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        self._target_version += 1

    # ------------------------------------------------------------------------ acting
    def _check_observations(self, observations) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float32)
        if obs.shape != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"observations must be one row per AGV, shape ({self.n_agents}, {self.obs_dim}), got {obs.shape}"
            )
        return obs

    def _fleet_scores(
        self, obs: np.ndarray, state: Optional[FleetState], guided: bool
    ) -> tuple[np.ndarray, np.ndarray, FleetState]:
        """Q (+ G), the available actions and the next recurrent state of every AGV, from
        its observation and the fleet's recurrent state."""
        n = self.n_agents
        if state is None:
            hidden = self.policy.initial_hidden(n)
            last_actions = np.full(n, NO_ACTION, dtype=np.int64)
        else:
            hidden_array, previous_cells = state
            hidden = th.as_tensor(np.asarray(hidden_array, dtype=np.float32), device=self.device)
            last_actions = executed_actions(np.asarray(previous_cells, dtype=np.int64), obs, self.grid)
        q_values, next_hidden = self._agent_q(obs[None], last_actions[None], hidden[None])
        scores = q_values[0]
        positions, goals = observation_cells(obs, self.grid)
        active = obs.any(axis=1)
        if guided:
            scores[active] += guidance_for(self.oracle, positions[active], goals[active], self.eta)
        available = np.ones_like(scores, dtype=bool)
        if self.mask_invalid_moves:
            available[active] = available_actions(self.grid.move_table, positions[active])
        return scores, available, (next_hidden[0].cpu().numpy(), positions)

    def predict(
        self,
        observation: np.ndarray,
        state: Optional[FleetState] = None,
        episode_start: Optional[Union[bool, np.ndarray]] = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, FleetState]:
        """All AGVs' actions from their observations, carrying the recurrent state (decentralised).

        Each AGV uses only its own observation, its own history and the static map (for G,
        with its cell and goal decoded by :func:`sb3_agv.envs.observation_cells`).

        Args:
            observation: float ``(n_agents, obs_dim)``, e.g. the ``step_arrays`` observations
                or ``np.stack([obs[a] for a in env.possible_agents])``.
            state: the state returned by the previous call, None at an episode's start.
            episode_start: True (or an array with a True entry) resets the state.
            deterministic: greedy over Q (+ G when ``guided_exploration`` and
                ``guide_at_eval``); False is epsilon-greedy with the current
                ``exploration_rate``, as during training.

        Returns:
            ``(actions int64 (n_agents,), state)``; pass ``state`` to the next call.

        Raises:
            ValueError: on a wrong observation shape, or observations that do not follow from
                the previous ones by one move per AGV (a new episode without episode_start).
        """
        obs = self._check_observations(observation)
        start = state is None or (episode_start is not None and bool(np.any(episode_start)))
        guided = self.guided_exploration and (self.guide_at_eval or not deterministic)
        scores, available, next_state = self._fleet_scores(obs, None if start else state, guided)
        epsilon = 0.0 if deterministic else self.exploration_rate
        return epsilon_greedy(scores, epsilon, self._action_rng, available), next_state

    def act(
        self,
        observations: np.ndarray,
        env_state: Optional[np.ndarray] = None,
        hidden: Optional[FleetState] = None,
        episode_start: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, FleetState]:
        """The fleet-policy protocol used by :func:`sb3_agv.evaluation.evaluate` (greedy, epsilon 0).

        Args:
            observations: float ``(n_agents, obs_dim)``.
            env_state: the env's global state; unused (execution is decentralised).
            hidden: the state returned by the previous call, None at an episode's start.
            episode_start: True at the first step of an episode.

        Returns:
            ``(actions int64 (n,), scores float64 (n, 5), hidden)``: greedy actions, the
            scores Q (+ G) for the env's rule pool, and the next recurrent state.
        """
        obs = self._check_observations(observations)
        guided = self.guided_exploration and self.guide_at_eval
        scores, available, next_state = self._fleet_scores(obs, None if hidden is None or episode_start else hidden, guided)
        actions = np.argmax(np.where(available, scores, -np.inf), axis=1).astype(np.int64)
        return actions, scores, next_state

    # ------------------------------------------------------------------ saving, loading
    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "exploration_schedule",
            "_action_rng",
            "_oracle",
            "_episode_recorders",
            "_pending_episodes",
            "_agent_id_cache",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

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

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfQMIX],
        path: Union[str, pathlib.Path, io.BufferedIOBase],
        env: Optional[EnvLike] = None,
        device: Union[th.device, str] = "auto",
        custom_objects: Optional[dict[str, Any]] = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs,
    ) -> SelfQMIX:
        """Load a model saved with :meth:`save` (an SB3 zip file).

        The file holds the algorithm class, the agent count, the observation and state
        layout, the map and the full network architecture, so ``env`` is optional: without
        it the model can still ``predict`` / ``act``; with it it can also train.

        Args:
            path: the ``.zip`` file (the suffix may be left out).
            env: a ``WarehouseEnv`` or factory with the same agent count and layout.
            device: where to put the networks.
            custom_objects, print_system_info: as in SB3.
            force_reset: accepted for SB3 compatibility (every round starts with a reset).
            kwargs: attributes to override after loading (e.g. ``learning_rate``).

        Returns:
            a :class:`QMIX` (or :class:`VDN`, whatever was saved).

        Raises:
            ValueError: if the file is not a QMIX/VDN model, holds an algorithm that ``cls``
                cannot be, or the env does not fit.
        """
        try:
            data, params, _ = load_from_zip_file(
                path, device=device, custom_objects=custom_objects, print_system_info=print_system_info
            )
        except (zipfile.BadZipFile, KeyError, ValueError) as error:
            raise ValueError(f"{path} is not a QMIX/VDN model file: {error}") from error
        if not data or "n_agents" not in data or data.get("algorithm") not in _ALGORITHMS or params is None:
            raise ValueError(f"{path} is not a QMIX/VDN model file (no fleet model data in it)")
        algorithm = _ALGORITHMS[data["algorithm"]]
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


class VDN(QMIX):
    """VDN (Sunehag et al. 2018): QMIX with the sum mixer, ``Q_tot = sum_i Q_i``.

    Takes every :class:`QMIX` argument; ``policy_kwargs["mixer"]`` is fixed to ``"vdn"``.

    Raises:
        ValueError: if ``policy_kwargs`` asks for another mixer.
    """

    def __init__(
        self,
        policy: Union[str, type[QMixPolicy]],
        env: Optional[EnvLike],
        policy_kwargs: Optional[dict[str, Any]] = None,
        **kwargs,
    ):
        policy_kwargs = dict(policy_kwargs or {})
        if policy_kwargs.get("mixer", "vdn") != "vdn":
            raise ValueError(f"VDN uses the sum mixer; policy_kwargs asks for mixer={policy_kwargs['mixer']!r}")
        policy_kwargs["mixer"] = "vdn"
        super().__init__(policy, env, policy_kwargs=policy_kwargs, **kwargs)


_ALGORITHMS: dict[str, type[QMIX]] = {"QMIX": QMIX, "VDN": VDN}


def _check_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    if not (low < value if low_open else low <= value) or value > high:
        raise ValueError(f"{name} must be in {'(' if low_open else '['}{low}, {high}], got {value}")
