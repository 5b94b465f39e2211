"""MAPPO: SB3's PPO with one policy shared by every AGV and a centralised critic.

The fleet runs as an SB3 vector env with one entry per AGV (:func:`make_vec_env`), so PPO's
rollouts, GAE and clipped updates are SB3's own; what makes it multi-agent lives in the
observation layout and :class:`MAPPOPolicy` (a local actor, a critic on the global state).
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Literal, Mapping, Optional, TypeVar, Union

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv
from tqdm.auto import tqdm

from sb3_agv.envs.warehouse import (
    WarehouseEnv,
    agent_names,
    live_actions,
    observation_length_mismatch,
    observation_rows,
)
from sb3_agv.mappo.policies import CRITICS, ActorFleetPolicy, MAPPOPolicy
from sb3_agv.mappo.vec_env import (
    REWARDS,
    EnvSource,
    as_warehouse_env,
    fleet_copies,
    make_vec_env,
)

SelfMAPPO = TypeVar("SelfMAPPO", bound="MAPPO")

#: The paper's training budget for every learned method (Table 1): 2000 episodes.
PAPER_EPISODES = 2000
#: The paper's discount factor (Table 1), used for all learned methods.
PAPER_GAMMA = 0.95


class StopAfterEpisodes(BaseCallback):
    """Stops training once the fleet has finished ``total_episodes`` episodes over all copies.

    An episode is one copy's episode (all its AGVs end together); the rollout in progress
    when the count is reached is dropped, as SB3's ``StopTrainingOnMaxEpisodes`` does.

    Args:
        total_episodes: episodes to run.
        n_agents: AGVs per copy (each contributes one ``done`` per episode).
        progress_bar: show a tqdm bar counting episodes.
    """

    def __init__(self, total_episodes: int, n_agents: int, progress_bar: bool = False):
        super().__init__()
        self.total_episodes = int(total_episodes)
        self.n_agents = int(n_agents)
        self.episodes = 0
        self._show_bar = progress_bar
        self._bar: Optional[tqdm] = None

    @property
    def progress_remaining(self) -> float:
        """``1 - episodes / total_episodes``, clipped at 0."""
        return max(0.0, 1.0 - self.episodes / self.total_episodes)

    def _on_training_start(self) -> None:
        if self._show_bar:
            self._bar = tqdm(total=self.total_episodes, unit="episode")

    def _on_step(self) -> bool:
        finished = int(np.asarray(self.locals["dones"]).reshape(-1, self.n_agents)[:, 0].sum())
        finished = min(finished, self.total_episodes - self.episodes)
        self.episodes += finished
        if self._bar is not None:
            self._bar.update(finished)
        return self.episodes < self.total_episodes

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class MAPPO(PPO):
    """MAPPO (Yu et al., 2022) for the warehouse: parameter-shared PPO over all AGVs.

    Each AGV is one entry of an SB3 vector env (:func:`make_vec_env`) and the policy is
    shared. The actor reads only the AGV's local observation, so the learned policy runs
    decentralised; the critic, used only in training, also reads the global state
    (``env.state()``) and a one-hot agent id (``critic="central"``, MAPPO). With
    ``critic="local"`` the critic reads the local observation only: independent PPO (IPPO).

    To act in a plain PettingZoo loop, ``model.predict(observations)`` takes the env's
    observation dict and returns an action dict for the AGVs still acting (any
    ``on_target``); :meth:`act` is the array form the evaluation harness uses.

    Conflict resolution: PPO gives one action per AGV and no scores, so the env's rule pool
    resolves conflicts with its fallback order (the intended action, then stop, then the
    remaining moves in action order). The env, rewards and rule pool are otherwise those
    QMIX trains on.

    Defaults follow EPyMARL's MAPPO for small grid worlds (Papoudakis et al., 2021): Adam with
    lr 3e-4, 4 epochs per update, clip 0.2, entropy coefficient 0.001, gradient-norm clip 10,
    64-64 ReLU networks, agent id in the critic input; GAE with lambda 0.95 stands in for
    EPyMARL's n-step returns. The discount is the paper's 0.95 (Table 1) rather than
    EPyMARL's 0.99, so every learned method optimises the same objective.

    Args:
        policy: ``"MAPPOPolicy"`` or the :class:`MAPPOPolicy` class (or a subclass).
        env: a :class:`WarehouseEnv`, a zero-argument callable returning one, or a layout
            name; MAPPO builds its vector env with :func:`make_vec_env`. Any ``on_target``:
            with ``"stay"`` (the paper's) or ``"finish"`` an AGV that parks or leaves sees zero
            observations and rewards until the episode ends (see
            :class:`~sb3_agv.mappo.vec_env.ParkedAgents`). None only when loading.
        critic: ``"central"`` (MAPPO, default) or ``"local"`` (IPPO).
        n_copies: env copies stepped in lockstep (default 8); SB3's ``n_envs`` is
            ``n_copies * n_agents``.
        reward: ``"individual"`` (default; each AGV learns from its own reward, whose terms
            are all its own doing) or ``"team"`` (each AGV learns from the fleet's sum).
        learning_rate: Adam step size or schedule (default 3e-4).
        n_steps: steps per copy per rollout (default 64); a rollout holds
            ``n_steps * n_copies`` env steps of the fleet, ``n_steps * n_envs`` samples.
        batch_size: minibatch size in AGV-samples (default 512).
        n_epochs: passes over each rollout (default 4).
        gamma: discount (default 0.95, the paper's).
        gae_lambda: GAE lambda (default 0.95).
        clip_range: PPO clip (default 0.2).
        clip_range_vf: value clip (default None: no clipping).
        normalize_advantage: normalise advantages per minibatch (default True).
        ent_coef: entropy coefficient (default 0.001).
        vf_coef: value-loss coefficient (default 0.5).
        max_grad_norm: gradient-norm clip (default 10, EPyMARL's).
        target_kl: optional early stop of an update on this KL divergence.
        stats_window_size: episodes (per AGV) averaged in the rollout logs.
        tensorboard_log: tensorboard folder, or None.
        policy_kwargs: extra :class:`MAPPOPolicy` arguments (``net_arch``, ``activation_fn``,
            ...); ``local_obs_dim`` and ``critic`` are set by MAPPO.
        verbose: 0 silent, 1 training logs, 2 debug.
        seed: seeds torch, numpy and the env copies (copy k: ``seed + k``).
        device: torch device (default ``"auto"``; these small MLPs are fastest on the CPU).

    Raises:
        ValueError: an unknown ``critic`` or ``reward``, an env that is not a warehouse env
            (a ready-made vector env included: pass the env itself), or ``policy_kwargs``
            that set ``local_obs_dim`` or ``critic``.
    """

    policy_aliases: ClassVar[dict[str, type[MAPPOPolicy]]] = {"MAPPOPolicy": MAPPOPolicy}
    policy: MAPPOPolicy

    def __init__(
        self,
        policy: Union[str, type[MAPPOPolicy]],
        env: Optional[EnvSource],
        critic: Literal["central", "local"] = "central",
        n_copies: int = 8,
        reward: Literal["individual", "team"] = "individual",
        learning_rate: Union[float, Schedule] = 3e-4,
        n_steps: int = 64,
        batch_size: int = 512,
        n_epochs: int = 4,
        gamma: float = PAPER_GAMMA,
        gae_lambda: float = 0.95,
        clip_range: Union[float, Schedule] = 0.2,
        clip_range_vf: Union[None, float, Schedule] = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.001,
        vf_coef: float = 0.5,
        max_grad_norm: float = 10.0,
        target_kl: Optional[float] = None,
        stats_window_size: int = 100,
        tensorboard_log: Optional[str] = None,
        policy_kwargs: Optional[dict[str, Any]] = None,
        verbose: int = 0,
        seed: Optional[int] = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
    ):
        if critic not in CRITICS:
            raise ValueError(f"critic must be 'central' or 'local', got {critic!r}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be 'individual' or 'team', got {reward!r}")
        policy_kwargs = dict(policy_kwargs or {})
        for reserved in ("local_obs_dim", "critic"):
            if reserved in policy_kwargs:
                raise ValueError(f"policy_kwargs[{reserved!r}] is set by MAPPO; pass critic=... to MAPPO instead")
        self.critic = critic
        self.n_copies = int(n_copies)
        self.reward = reward
        self.n_agents: Optional[int] = None
        vec_env = None
        if env is not None:
            vec_env = self._fleet_vec_env(env, seed)
            fleet = fleet_copies(vec_env)
            self.n_agents = fleet.n_agents
            policy_kwargs.update(local_obs_dim=fleet.copies[0].local_obs_dim, critic=critic)
        self._episode_budget: Optional[StopAfterEpisodes] = None
        super().__init__(
            policy,
            vec_env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    # ------------------------------------------------------------------------ the fleet env
    def _fleet_vec_env(self, env: EnvSource, seed: Optional[int]) -> VecEnv:
        if isinstance(env, VecEnv):
            raise ValueError(
                "MAPPO builds its own vector env: pass the WarehouseEnv (or a zero-argument factory), "
                f"not a {type(env).__name__}; set n_copies=, reward= and seed= on MAPPO"
            )
        return make_vec_env(as_warehouse_env(env), n_copies=self.n_copies, seed=seed, reward=self.reward)

    def set_env(self, env: EnvSource, force_reset: bool = True) -> None:
        """Train on ``env`` from now on: a :class:`WarehouseEnv`, a factory or a layout name
        with the same number of AGVs; its vector env gets this model's ``n_copies``,
        ``reward`` and ``seed``.

        Raises:
            ValueError: a different number of AGVs (the observation space differs), or an
                env MAPPO cannot use (see the class docstring).
        """
        vec_env = self._fleet_vec_env(env, self.seed)
        n_agents = fleet_copies(vec_env).n_agents
        if n_agents != self.n_agents:
            raise ValueError(f"this model drives {self.n_agents} AGVs, the env has {n_agents}")
        super().set_env(vec_env, force_reset=force_reset)

    @classmethod
    def load(
        cls: type[SelfMAPPO],
        path,
        env: Optional[EnvSource] = None,
        device: Union[th.device, str] = "auto",
        custom_objects: Optional[dict[str, Any]] = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs,
    ) -> SelfMAPPO:
        """Load a saved MAPPO; as SB3's ``load``, but ``env`` is a :class:`WarehouseEnv`, a
        factory or a layout name, run with the saved ``n_copies``, ``reward`` and ``seed``.
        Without ``env`` the model can still :meth:`act` and ``predict``.

        Raises:
            ValueError: ``env`` has a different number of AGVs than the saved model.
        """
        model = super().load(
            path,
            env=None,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if env is not None:
            model.set_env(env, force_reset=force_reset)
        return model

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_episode_budget"]

    # ---------------------------------------------------------------------------- training
    def learn(
        self: SelfMAPPO,
        total_timesteps: Optional[int] = None,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MAPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        total_episodes: Optional[int] = None,
    ) -> SelfMAPPO:
        """Train for a budget of fleet env steps or of episodes (give exactly one).

        Args:
            total_timesteps: env steps of the whole fleet, summed over copies (one step moves
                every AGV of one copy once); SB3 counts AGV-steps, ``n_agents`` times as many.
                Rounded up to whole rollouts (``n_steps * n_copies`` env steps), as in SB3.
            callback: SB3 callback(s), called once per vector step.
            log_interval: log every this many rollouts (``verbose=1``).
            tb_log_name: tensorboard run name.
            reset_num_timesteps: restart the step counter (and reset the envs).
            progress_bar: show a progress bar (in episodes with ``total_episodes``).
            total_episodes: episodes over all copies; training stops at the vector step that
                completes the last one (that unfinished rollout is not trained on). Learning
                rate and clip schedules then follow the fraction of episodes done.

        Raises:
            ValueError: neither or both budgets, or a budget below 1.
        """
        if (total_timesteps is None) == (total_episodes is None):
            raise ValueError("give exactly one of total_timesteps (fleet env steps) or total_episodes")
        if self.env is None:
            raise ValueError("this MAPPO has no env; pass one to MAPPO.load(path, env=...) or set_env()")
        budget = total_timesteps if total_episodes is None else total_episodes
        if budget < 1:
            name = "total_timesteps" if total_episodes is None else "total_episodes"
            raise ValueError(f"{name} must be at least 1, got {budget}")
        if total_episodes is None:
            self._episode_budget = None
            return super().learn(
                int(total_timesteps) * self.n_agents, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
            )
        self._episode_budget = StopAfterEpisodes(total_episodes, self.n_agents, progress_bar)
        callbacks: list[BaseCallback] = [self._episode_budget]
        if isinstance(callback, list):
            callbacks += callback
        elif isinstance(callback, BaseCallback):
            callbacks.append(callback)
        elif callback is not None:
            callbacks.append(ConvertCallback(callback))
        try:
            # The episode callback ends training; the step bound only has to be out of reach.
            return super().learn(sys.maxsize // 2, CallbackList(callbacks), log_interval, tb_log_name, reset_num_timesteps, False)
        finally:
            self._episode_budget = None

    def _update_current_progress_remaining(self, num_timesteps: int, total_timesteps: int) -> None:
        if self._episode_budget is None:
            super()._update_current_progress_remaining(num_timesteps, total_timesteps)
        else:
            self._current_progress_remaining = self._episode_budget.progress_remaining

    @property
    def env_steps(self) -> int:
        """Env steps of the fleet taken so far (SB3's ``num_timesteps`` counts AGV-steps)."""
        return self.num_timesteps // self.n_agents if self.n_agents else 0

    # ---------------------------------------------------------------- fleet-policy protocol
    def act(
        self,
        observations: np.ndarray,
        env_state: Optional[np.ndarray] = None,
        hidden: None = None,
        episode_start: bool = False,
    ) -> tuple[np.ndarray, None, None]:
        """Greedy actions of the model's own fleet (the fleet-policy protocol used by
        ``evaluate``), as :meth:`policy_for` drives another env's.

        Each AGV's action comes from its local observation alone.

        Args:
            observations: float array ``(n_agents, obs_dim)``, the env's observations; the
                all-zero rows of AGVs that parked or left (``on_target="stay"`` /
                ``"finish"``) get an action too, which the env ignores.
            env_state: unused: it would fill only the critic's part of the input.
            hidden: recurrent state; the policy is feed-forward, so None in and out.
            episode_start: unused (no recurrent state to reset).

        Returns:
            ``(actions int64 (n_agents,), None, None)``: no scores, so the env's rule pool
            uses its fallback order.

        Raises:
            ValueError: observations whose shape does not fit this model's fleet.
        """
        return ActorFleetPolicy(self.policy, self.n_agents).act(observations)

    def policy_for(self, env: WarehouseEnv) -> ActorFleetPolicy:
        """This model's actor driving ``env``'s fleet greedily, as :meth:`act` drives the
        model's own: ``env`` may have another map and another number of AGVs, since the actor
        reads each AGV's local observation alone (agent ids and the fleet's state are the
        critic's input, used only in training).

        Raises:
            ValueError: an observation length other than the model's (another view size or
                observation kind).
        """
        if env.obs_dim != self.policy.local_obs_dim:
            raise ValueError(observation_length_mismatch(env.obs_dim, self.policy.local_obs_dim))
        return ActorFleetPolicy(self.policy, env.n_agents)

    def predict(
        self,
        observation: Union[np.ndarray, dict[str, Any]],
        state: Optional[tuple[np.ndarray, ...]] = None,
        episode_start: Optional[np.ndarray] = None,
        deterministic: bool = False,
    ) -> tuple[Union[np.ndarray, dict[str, int]], Optional[tuple[np.ndarray, ...]]]:
        """Actions for a PettingZoo observation dict, or SB3's ``predict`` for arrays.

        The plain PettingZoo loop works as it is::

            observations, infos = env.reset()
            while env.agents:
                actions, _ = model.predict(observations)
                observations, rewards, terminations, truncations, infos = env.step(actions)

        Args:
            observation: the env's observations, ``{agent: local observation}``, as ``reset``
                and ``step`` return them; with ``on_target="finish"`` or ``"stay"`` the entries
                of AGVs that just left the map or parked (all zeros) get no action, so the
                actions are those of ``env.agents``. Or, as in SB3, an array of vector-env observations
                ``[local | global state | one-hot id]`` (see :func:`make_vec_env`).
            state: recurrent state; the policy is feed-forward, so None.
            episode_start: unused (no recurrent state).
            deterministic: the most likely action instead of a sample (SB3's default: False).

        Returns:
            ``(actions, None)``: for a dict, ``{agent: int action}`` for its AGVs still on
            the map, in its order; for an array, SB3's action array.

        Raises:
            ValueError: a dict with an agent this model's fleet does not have, or an
                observation of the wrong length.
        """
        if not isinstance(observation, dict):
            return super().predict(observation, state, episode_start, deterministic)
        agents = agent_names(self.n_agents)
        local_dim = self.policy.local_obs_dim
        rows = observation_rows(observation, agents, local_dim)
        live = np.flatnonzero(rows.any(axis=1))  # AGVs that just left or parked observe zeros
        if not live.size:
            return {}, None
        # The vector-env layout [local | global state | one-hot id]. The actor reads only the
        # local part, so the global state, which a dict of local observations cannot give,
        # stays zero without changing any action.
        full = np.zeros((self.n_agents, self.observation_space.shape[0]), dtype=np.float32)
        full[:, :local_dim] = rows
        full[np.arange(self.n_agents), self.observation_space.shape[0] - self.n_agents + np.arange(self.n_agents)] = 1.0
        actions, _ = super().predict(full[live], state, episode_start, deterministic)
        chosen = np.full(self.n_agents, -1, dtype=np.int64)
        chosen[live] = np.asarray(actions).reshape(-1)
        return live_actions(chosen, agents, rows), None


@dataclass(frozen=True)
class MAPPOSettings:
    """Named MAPPO hyperparameters with their training budget (see :data:`MAPPO_SETTINGS`).

    Args:
        name: the settings' name (``"mappo"``, ``"ippo"``, ``"astar-mappo"``).
        model_kwargs: :class:`MAPPO` keyword arguments.
        episodes: the budget as a number of episodes' worth of env steps.
    """

    name: str
    model_kwargs: Mapping[str, Any] = field(default_factory=dict)
    episodes: int = PAPER_EPISODES

    def total_timesteps(self, env: EnvSource) -> int:
        """The budget in fleet env steps: ``episodes`` times the env's episode limit
        (``max_steps`` of a first episode on a copy of ``env``; exact for a fixed task)."""
        probe = copy.deepcopy(as_warehouse_env(env))
        probe.reset()
        return self.episodes * probe.max_steps

    def make_model(self, env: EnvSource, **overrides) -> MAPPO:
        """``MAPPO("MAPPOPolicy", env, **model_kwargs, **overrides)`` (e.g. ``seed=0``)."""
        return MAPPO("MAPPOPolicy", env, **{**self.model_kwargs, **overrides})


_PAPER_HYPERPARAMETERS = MappingProxyType(
    dict(
        n_copies=8,
        reward="individual",
        learning_rate=3e-4,
        n_steps=64,
        batch_size=512,
        n_epochs=4,
        gamma=PAPER_GAMMA,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.001,
        vf_coef=0.5,
        max_grad_norm=10.0,
    )
)

_CENTRAL_CRITIC = MappingProxyType({**_PAPER_HYPERPARAMETERS, "critic": "central"})

#: ``"mappo"``: the paper's MAPPO comparison (centralised critic, 2000 episodes' worth of env
#: steps); ``"ippo"``: the same with a local critic; ``"astar-mappo"``: the settings of the
#: registry's A*-MAPPO, the same as ``"mappo"`` (it differs in the env's reward distance, which
#: the run's env carries: ``sb3_agv.methods.METHODS["astar-mappo"].reward_distance``).
MAPPO_SETTINGS: Mapping[str, MAPPOSettings] = MappingProxyType(
    {
        "mappo": MAPPOSettings("mappo", _CENTRAL_CRITIC),
        "ippo": MAPPOSettings("ippo", MappingProxyType({**_PAPER_HYPERPARAMETERS, "critic": "local"})),
        "astar-mappo": MAPPOSettings("astar-mappo", _CENTRAL_CRITIC),
    }
)
