"""QMIX and VDN as Stable-Baselines3 off-policy algorithms, with A*-distance-guided exploration.

QMIX (Rashid et al. 2018) trains one agent network shared by all AGVs and a mixing network
that turns the agents' Q-values into a team value ``Q_tot`` conditioned on the global state;
execution is decentralised (each AGV acts on its own observation). The paper's A*-QMIX
(sections 2.3 and 3.3) adds the A*-distance guidance ``G`` to the greedy part of epsilon-greedy
action selection, and its env reward can use the A*-distance (``reward_distance="astar"``).

The classes keep SB3's surface and delegate by role, as EPyMARL splits them: the runner
(:mod:`.runner`) plays episodes on env copies in lockstep, the controller (:mod:`.controller`)
turns observations into scores and actions, the learner (:mod:`.learner`) takes the TD steps,
the buffer (:mod:`.buffers`) stores episodes; :mod:`.base` holds the SB3 plumbing without a
``VecEnv`` (why there is none: see there), including ``load`` and the env attachment.
"""

from __future__ import annotations

from os import PathLike
from typing import Any, ClassVar, Mapping, Optional, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import RolloutReturn, Schedule

from sb3_agv.envs.config import ON_MAP_ON_TARGET, PIBT_ON_TARGET
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.layouts import Layout
from sb3_agv.envs.warehouse import WarehouseEnv, observation_length_mismatch
from sb3_agv.planners.shield import DEFAULT_SHIELD_PATIENCE, CollisionShield, check_patience
from sb3_agv.qmix.base import FleetOffPolicyAlgorithm, check_range
from sb3_agv.qmix.buffers import EpisodeReplayBuffer
from sb3_agv.qmix.controller import FleetController, FleetPolicy, FleetState
from sb3_agv.qmix.exploration import LinearEpsilon, epsilon_greedy
from sb3_agv.qmix.learner import QLearner
from sb3_agv.qmix.policies import QMixPolicy
from sb3_agv.qmix.presets import build_arm
from sb3_agv.qmix.runner import EnvLike, EpisodeRunner, FleetEnvs

SelfQMIX = TypeVar("SelfQMIX", bound="QMIX")
Observations = Union[np.ndarray, Mapping[str, np.ndarray]]


@FleetOffPolicyAlgorithm.register
class QMIX(FleetOffPolicyAlgorithm):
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
            The paper uses 1e-5 on its large and congested layouts; at 1e-5 A*-QMIX does not
            learn there within 2000 episodes in our runs, so the ``paper`` plan keeps 1e-4.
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
        pibt_shield: train through PIBT as a collision shield (beyond the paper): each collected
            step, the epsilon-greedy moves go through a
            :class:`~sb3_agv.planners.shield.CollisionShield` (one per env copy), which makes
            them one conflict-free step of the fleet, each AGV's chosen move first; the buffer
            holds the executed moves. For fleets that stay on the map (``on_target``
            ``"restart"`` or ``"nothing"``) and, with the shield for AGVs that park (``stay``:
            parked AGVs keep their cells, read from the env's state), for one-shot fleets
            (``"stay"``); not for AGVs that leave (``"finish"``). Test such a model through the
            same shield (:class:`~sb3_agv.evaluation.PIBTShield`, ``sb3-agv lifelong
            --pibt-shield``, ``sb3-agv evaluate --pibt-shield``): ``policy_for`` and ``predict``
            act without it.
        shield_patience: with ``pibt_shield``, steps an AGV off its goal may stand still on
            its chosen move before PIBT's order moves it (an integer >= 1).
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

    Attributes:
        controller: the :class:`~sb3_agv.qmix.controller.FleetController` that acts.
        learner: the :class:`~sb3_agv.qmix.learner.QLearner` that trains.
        env: the :class:`~sb3_agv.qmix.runner.FleetEnvs` it trains on (None without env).
        agent_names: the env's agent names, in the order of the observation rows.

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
        pibt_shield: bool = False,
        shield_patience: int = DEFAULT_SHIELD_PATIENCE,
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
        check_range("gamma", gamma, 0.0, 1.0)
        check_range("eta", eta, 0.0, float("inf"))
        check_range("td_lambda", td_lambda, 0.0, 1.0)
        check_range("max_grad_norm", max_grad_norm, 0.0, float("inf"), low_open=True)
        self._check_episode_counts(target_update_interval=target_update_interval, n_envs=n_envs)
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
        self.pibt_shield = bool(pibt_shield)
        self.shield_patience = check_patience(shield_patience)
        self.n_envs = int(n_envs)
        self.oracle_queries = 0
        self._last_target_update = 0
        self._total_episodes: Optional[int] = None
        self._pending_episodes: list[dict[str, Any]] = []
        self._controller: Optional[FleetController] = None
        self._runner: Optional[EpisodeRunner] = None

        if env is not None:
            self._attach(env)
        elif _init_setup_model:
            raise ValueError("QMIX needs an env (a WarehouseEnv or a factory); env=None is only for loading")
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------ setup
    def _attach(self, env: EnvLike) -> None:
        """Attach the fleet (see the base class) and drop the controller and runner of the old one.

        Raises:
            ValueError: ``pibt_shield`` with an env whose AGVs leave the map.
        """
        super()._attach(env)
        on_target = self.env.envs[0].on_target
        if self.pibt_shield and on_target not in PIBT_ON_TARGET:
            raise ValueError(f"pibt_shield drives fleets that stay on the map (on_target in {ON_MAP_ON_TARGET}) or park "
                             f"at their goals ('stay'); the env has on_target={on_target!r}")
        self._controller, self._runner = None, None

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.exploration_schedule = LinearEpsilon(
            self.exploration_initial_eps, self.exploration_decay, self.exploration_final_eps
        )
        self.replay_buffer = EpisodeReplayBuffer(
            self.buffer_size, self.n_agents, self.obs_dim, self.state_dim, n_actions=int(self.action_space.n),
            device=self.device, seed=None if self.seed is None else [self.seed, 2],
        )
        self.policy = self.policy_class(  # type: ignore[call-arg]
            self.observation_space, self.action_space, self.lr_schedule, n_agents=self.n_agents,
            state_dim=self.state_dim, **self.policy_kwargs,
        ).to(self.device)
        # Store the resolved architecture so a saved model rebuilds exactly.
        self.policy_kwargs = {**self.policy_kwargs, **self.policy.net_kwargs}
        self.learner = QLearner(self.policy)
        self._controller = None
        self._convert_train_freq()

    @property
    def controller(self) -> FleetController:
        """The fleet controller on the model's map, networks, ``eta`` and move masking.

        It follows ``eta`` as it is now, so ``model.eta = 10.0`` before ``act`` or ``predict``
        changes the weight of ``G`` at test time (a choice of the deployment; training used its own).

        Raises:
            ValueError: ``eta`` was set to a negative number or NaN after construction.
        """
        check_range("eta", self.eta, 0.0, float("inf"))
        if self._controller is None:
            self._controller = FleetController(
                self.policy, self.grid, self.agent_names, self.eta, self.mask_invalid_moves, self.device,
                self.distance_map,
            )
        self._controller.eta = self.eta
        return self._controller

    @property
    def oracle(self) -> DistanceOracle:
        """Distance oracle on the model's map, used by ``predict`` and ``act`` for G.

        Its ``queries`` counter shows the guidance lookups made at execution time.
        """
        return self.controller.oracle

    # --------------------------------------------------------------------------- presets
    @classmethod
    def from_preset(
        cls: type[SelfQMIX],
        preset: str,
        env: Union[EnvLike, str, PathLike, GridMap, Layout],
        env_kwargs: Optional[dict[str, Any]] = None,
        **overrides,
    ) -> SelfQMIX:
        """A model configured as one of the paper's ablation arms, e.g.
        ``QMIX.from_preset("astar-qmix", "simple", seed=0)``.

        The arms (paper name, algorithm, reward distance, guided selection) are the QMIX
        family of the method registry :data:`sb3_agv.methods.METHODS`, listed in
        :data:`sb3_agv.qmix.ABLATION_ARMS`. The reward distance is an env setting. Given a
        layout name, a map path, a ``GridMap`` or a ``Layout``, the env is built here with
        ``make_env(..., reward_distance=<preset's>, seed=<seed override>, **env_kwargs)``.
        Given a ``WarehouseEnv`` or a factory, its ``reward_distance`` is checked instead.

        Args:
            preset: a name of :data:`sb3_agv.qmix.ABLATION_ARMS` (the QMIX family of
                :data:`sb3_agv.methods.METHODS`).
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
        return build_arm(cls, cls._algorithms, preset, env, env_kwargs, overrides)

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
        """Play one episode in each of the first ``n_episodes`` env copies, in lockstep
        (see :meth:`sb3_agv.qmix.runner.EpisodeRunner.run`), and store them in the buffer.

        ``train_freq``, ``action_noise``, ``learning_starts`` and ``log_interval`` are
        accepted for SB3 compatibility; rounds are always whole episodes. Callbacks see SB3's
        ``dones`` (per env copy, True where an episode ended at this step), ``infos`` (the
        copies' ``step_arrays`` infos) and ``actions`` in ``self.locals``.

        Returns:
            SB3's ``RolloutReturn(episode_timesteps, n_episodes, continue_training)``;
            ``continue_training`` is False when a callback stopped training (the episodes
            still running are then dropped).
        """
        replay_buffer = self.replay_buffer if replay_buffer is None else replay_buffer
        n_copies = env.num_envs if n_episodes is None else int(n_episodes)
        if self._runner is None or self._runner.envs is not env:
            shields = None
            if self.pibt_shield:
                # with parking AGVs the shield reads the distances around them from the env, which measured them
                shields = [CollisionShield(env_k.grid, seed=None if self.seed is None else self.seed + k,
                                           patience=self.shield_patience, stay=env_k.on_target == "stay",
                                           parked_oracle=env_k.oracle) for k, env_k in enumerate(env.envs)]
            self._runner = EpisodeRunner(env, shields)
        self.policy.set_training_mode(False)
        callback.on_rollout_start()
        epsilon = self.exploration_schedule(self._episode_num + np.arange(n_copies))
        self.exploration_rate = float(epsilon[-1])
        steps = episodes = 0
        for step in self._runner.run(self.controller, n_copies, epsilon, self._action_rng, self.guided_exploration):
            # store and count the episodes that ended
            for done in step.finished:
                replay_buffer.add(done.episode)
                self._episode_num += 1
                episodes += 1
                self._record_episode(done, epsilon[done.copy], self.num_timesteps + done.step)
            self.num_timesteps += step.n_steps
            steps += step.n_steps
            self._update_progress()
            # SB3 callbacks read these (e.g. StopTrainingOnMaxEpisodes counts ``dones``)
            callback.update_locals({"dones": step.dones, "infos": step.infos, "actions": step.actions})
            if not callback.on_step():
                return RolloutReturn(steps, episodes, continue_training=False)
        callback.on_rollout_end()
        return RolloutReturn(steps, episodes, continue_training=True)

    def train(self, gradient_steps: int, batch_size: int = 64) -> list[float]:
        """Run ``gradient_steps`` updates, each on ``batch_size`` episodes; returns their losses.

        The loss is the mean squared TD error of ``Q_tot`` over all real transitions of the
        batch (:func:`sb3_agv.qmix.learner.td_loss`). The hard target update happens when
        ``target_update_interval`` episodes have passed since the last one, counting the
        episode each step belongs to.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        first_episode = self._episode_num - gradient_steps + 1
        for step in range(gradient_steps):
            # sample whole episodes
            batch = self.replay_buffer.sample(batch_size)
            # one TD step of the online agent network and mixer
            loss, q_total = self.learner.train_step(
                batch, self.replay_buffer, self.gamma, self.td_lambda, self.double_q, self.max_grad_norm
            )
            self._n_updates += 1
            losses.append(loss)
            self.logger.record_mean("train/q_total", q_total)
            # hard target update on the episode clock
            episode = first_episode + step
            if episode - self._last_target_update >= self.target_update_interval:
                self.learner.update_target()
                self._last_target_update = episode
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        return losses

    def set_parameters(self, load_path_or_dict, exact_match: bool = True, device: Union[th.device, str] = "auto") -> None:
        """SB3's ``set_parameters``; also invalidates the learner's cached target Q-values."""
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        self.learner.target_q.invalidate()

    # ------------------------------------------------------------------------ acting
    def predict(
        self,
        observation: Observations,
        state: Optional[FleetState] = None,
        episode_start: Optional[Union[bool, np.ndarray]] = None,
        deterministic: bool = False,
    ) -> tuple[Union[np.ndarray, dict[str, int]], FleetState]:
        """All AGVs' actions from their observations, carrying the recurrent state (decentralised).

        Each AGV uses only its own observation, its own history and the static map (for G,
        with its cell and goal decoded by :func:`sb3_agv.envs.observation_cells`). A guided
        model trained with ``distance_map="parked"`` also needs the parked AGVs' cells, which
        observations alone do not hold: drive it with :meth:`act` and the env's state.

        Args:
            observation: the env's observation dict (agent name -> ``(obs_dim,)``, as
                ``env.reset`` / ``env.step`` return it; agents that have left the map may be
                missing or all zeros), or float ``(n_agents, obs_dim)`` rows, e.g. the
                ``step_arrays`` observations.
            state: the :class:`~sb3_agv.qmix.controller.FleetState` returned by the previous
                call, None at an episode's start.
            episode_start: True (or an array with a True entry) resets the state.
            deterministic: greedy over Q (+ G when ``guided_exploration`` and
                ``guide_at_eval``); False (the default, as in SB3) is epsilon-greedy with the
                current ``exploration_rate``, as during training.

        Returns:
            ``(actions, state)``: for a dict, a dict of int actions for the live agents (those
            with a non-zero observation), ready for ``env.step``; for rows, int64
            ``(n_agents,)``. Pass ``state`` to the next call.

        Raises:
            ValueError: on a wrong observation shape or agent name, observations that do
                not follow from the previous ones by one move per AGV (a new episode without
                episode_start), or a guided model with ``distance_map="parked"``.
        """
        obs = self.controller.observation_rows(observation)
        start = state is None or (episode_start is not None and bool(np.any(episode_start)))
        guided = self.guided_exploration and (self.guide_at_eval or not deterministic)
        scores, available, next_state = self.controller.scores(obs, None if start else state, guided)
        epsilon = 0.0 if deterministic else self.exploration_rate
        actions = epsilon_greedy(scores, epsilon, self._action_rng, available)
        if isinstance(observation, Mapping):
            return self.controller.named_actions(actions, obs), next_state
        return actions, next_state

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
            env_state: the env's global state (:meth:`~sb3_agv.envs.WarehouseEnv.state`).
                Used only by a guided model with ``distance_map="parked"``, for the cells of
                the parked AGVs (:func:`~sb3_agv.envs.parked_cells`); the agent network
                never sees it (execution is decentralised).
            hidden: the state returned by the previous call, None at an episode's start.
            episode_start: True at the first step of an episode.

        Returns:
            ``(actions int64 (n,), scores float64 (n, 5), hidden)``: greedy actions, the
            scores Q (+ G) for the env's rule pool, and the next recurrent state.
        """
        return FleetPolicy(self.controller, self._guided_at_eval).act(observations, env_state, hidden, episode_start)

    def policy_for(self, env: WarehouseEnv) -> FleetPolicy:
        """This model driving ``env``'s fleet greedily, as :meth:`act` drives the model's own.

        ``env`` may have another map, and, when the agent network has no agent-id input
        (``policy_kwargs={"obs_agent_id": False}``), another number of AGVs: the network sees
        only each AGV's local observation and history, and ``G`` reads the new map, measured
        on ``env``'s :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`.

        Raises:
            ValueError: an observation length other than the model's, or another fleet size
                with an agent network that feeds agent ids.
        """
        if env.obs_dim != self.obs_dim:
            raise ValueError(observation_length_mismatch(env.obs_dim, self.obs_dim))
        controller = FleetController(self.policy, env.grid, env.possible_agents, self.eta, self.mask_invalid_moves,
                                     self.device, env.config.distance_map)
        return FleetPolicy(controller, self._guided_at_eval)

    @property
    def _guided_at_eval(self) -> bool:
        """Whether greedy acting adds ``G`` (a guided arm with ``guide_at_eval``)."""
        return self.guided_exploration and self.guide_at_eval

    # ------------------------------------------------------------------ saving
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "exploration_schedule", "learner", "_controller", "_runner"]


@FleetOffPolicyAlgorithm.register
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

