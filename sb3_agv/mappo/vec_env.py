"""The warehouse as an SB3 vector env with one shared policy for every AGV.

Pipeline built by :func:`make_vec_env`, innermost first::

    WarehouseEnv
      -> TeamReward            (only with reward="team")
      -> EpisodeEndInfos       TimeLimit.truncated and is_success, the info keys SB3 reads
      -> CentralisedObservations   local observation + global state + one-hot agent id
      -> ParkedAgents          every AGV in every step until the episode ends (black death)
      -> supersuit MarkovVectorEnv (pettingzoo_env_to_vec_env_v1, black_death=True)  one entry per AGV
      -> supersuit.concat_vec_envs_v1(..., base_class="stable_baselines3")   n copies
      -> FleetAttributes       get_attr / set_attr / env_method reach each copy's env
      -> SeededVecEnv          seed() and seeded resets
      -> VecMonitor            episode return and length per AGV

One SB3 "env" is one AGV of one copy: ``num_envs = n_copies * n_agents``, ordered copy by
copy (the AGVs of copy 0 first, in agent order).

SuperSuit 3.x with SB3 2.x and Gymnasium 1.x leaves gaps that the small wrappers above close:
its SB3 wrapper forwards ``seed()`` to a Gymnasium vector env that has none (so
``PPO(seed=...)`` raises), its ``reset()`` drops the seed (and the copies, cloned from one env,
would then replay the same task sequence), it merges truncation into ``done`` without setting
``TimeLimit.truncated`` (so SB3 would treat time-outs as terminal and never bootstrap them),
its ``get_attr`` raises, and it keeps no episode statistics.
"""

from __future__ import annotations

from typing import Any, Callable, Literal, Optional, Sequence, Union

import numpy as np
import supersuit
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices
from supersuit.vector import MarkovVectorEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from sb3_agv.envs import WarehouseEnv, make_env
from sb3_agv.envs.warehouse import SUMMARY_KEYS

EnvSource = Union[str, WarehouseEnv, Callable[[], WarehouseEnv]]
#: What each AGV learns from: its own reward, or the fleet's sum.
REWARDS = ("individual", "team")


def centralised_observations(local_observations: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Append the global state and a one-hot agent id to every AGV's local observation.

    Args:
        local_observations: float array ``(n, obs_dim)``, the env's per-AGV observations.
        state: float array ``(state_dim,)``, ``env.state()``.

    Returns:
        float32 array ``(n, obs_dim + state_dim + n)``; row i is
        ``[local_observations[i], state, one_hot(i)]``.
    """
    local_observations = np.asarray(local_observations, dtype=np.float32)
    n = local_observations.shape[0]
    states = np.broadcast_to(np.asarray(state, dtype=np.float32), (n, np.size(state)))
    return np.concatenate([local_observations, states, np.eye(n, dtype=np.float32)], axis=1)


class CentralisedObservations(BaseParallelWrapper):
    """Gives each AGV the observation ``[local | global state | one-hot id]``.

    The first ``local_obs_dim`` entries are the AGV's own observation, all a decentralised
    actor may read; the centralised critic reads everything. All entries lie in [0, 1].

    Args:
        env: the warehouse env (possibly wrapped); it must offer ``state()``.
    """

    def __init__(self, env):
        super().__init__(env)
        agents = env.possible_agents
        self.local_obs_dim = int(env.observation_space(agents[0]).shape[0])
        self.critic_obs_dim = self.local_obs_dim + int(env.state_space.shape[0]) + len(agents)
        box = spaces.Box(0.0, 1.0, shape=(self.critic_obs_dim,), dtype=np.float32)
        self.observation_spaces = {agent: box for agent in agents}

    def observation_space(self, agent: str) -> spaces.Box:
        """``Box(0, 1, (local_obs_dim + state_dim + n_agents,))``, the same for every AGV."""
        return self.observation_spaces[agent]

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset the wrapped env; observations as described in the class docstring."""
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._centralise(observations), infos

    def step(self, actions: dict):
        """Step the wrapped env; observations as described in the class docstring."""
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._centralise(observations), rewards, terminations, truncations, infos

    def _centralise(self, observations: dict) -> dict:
        # An AGV that parked or left before this step (on_target="stay" / "finish") has no
        # entry; its local observation is all zeros (see WarehouseEnv) and it gets no row.
        zeros = np.zeros(self.local_obs_dim, dtype=np.float32)
        local = np.stack([observations.get(agent, zeros) for agent in self.possible_agents])
        full = centralised_observations(local, self.env.state())
        return {agent: full[i] for i, agent in enumerate(self.possible_agents) if agent in observations}


class EpisodeEndInfos(BaseParallelWrapper):
    """Writes the two episode-end flags SB3 reads from infos into every AGV's info.

    * ``"TimeLimit.truncated"``: True when the episode hit the time limit (truncation, not
      termination), so SB3's PPO bootstraps the return with the value of the last state;
    * ``"is_success"``: the env's ``success`` flag at episode end, so SB3 logs
      ``rollout/success_rate``.
    """

    def step(self, actions: dict):
        """Step the wrapped env and add the two flags to each info."""
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        for agent, info in infos.items():
            info["TimeLimit.truncated"] = bool(truncations[agent]) and not bool(terminations[agent])
            if "success" in info:
                info["is_success"] = info["success"]
        return observations, rewards, terminations, truncations, infos


class TeamReward(BaseParallelWrapper):
    """Gives every AGV the team reward, the sum of all AGVs' rewards (what QMIX maximises)."""

    def step(self, actions: dict):
        """Step the wrapped env and replace each AGV's reward by the team's."""
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        team = float(sum(rewards.values()))
        return observations, {agent: team for agent in rewards}, terminations, truncations, infos


class ParkedAgents(BaseParallelWrapper):
    """Keeps every AGV in every step until the episode ends: SuperSuit's "black death".

    With ``on_target="stay"`` an AGV that reaches its goal parks there (its cell stays an
    obstacle), and with ``"finish"`` it leaves the map; either way it is terminated and leaves
    ``env.agents`` while the others drive on. SuperSuit's vector env has one fixed entry per
    AGV, so from the step it parks until the episode ends, this wrapper gives that AGV an
    all-zero observation (the whole ``[local | global state | one-hot id]`` row), reward 0
    (with ``reward="team"`` too: the team reward goes to the AGVs still acting), an empty
    info after its parking step, and ``terminated = truncated = False``; its actions are not
    passed on.
    The episode ends, for every entry at once, when the last AGV is done (or at the time
    limit): then each AGV gets its own flags (an AGV parked earlier: terminated, not
    truncated, so PPO does not bootstrap its return) and the episode-end infos
    (``is_success`` and the summary keys; ``TimeLimit.truncated`` False for parked ones).
    With ``on_target="nothing"`` no AGV leaves early and the wrapper changes nothing.

    What PPO learns from a parked AGV: its entry stays in the rollout, so PPO still trains
    on these transitions (SB3 has no per-sample mask). They carry no signal the policy can
    act on: the input is all zeros (an acting AGV's row always holds its one-hot id, so the
    two never mix), every reward is 0 and the episode ends terminated for it, so the critic
    learns a value of 0 for the zero input and the advantages there are about 0. After
    per-minibatch advantage normalisation they are not exactly 0, so they nudge the actor's
    output for the all-zero input (and the entropy bonus applies to them); that input never
    occurs while an AGV acts. The AGV's own arrival reward is in its last live transition,
    whose next observation is the zero row, so GAE credits arriving through V(0) = 0.

    Why not ``supersuit.black_death_v3``: it ends the episode only when every AGV is both
    terminated *and* truncated (``(terminations & truncations).all()`` over the AGVs that
    stepped), which the warehouse never reports, so the vector env would step a finished
    episode; and it zeroes only AGVs absent from the dicts, not the centralised row (state
    and id) of an AGV that just parked.

    Args:
        env: the wrapped warehouse env (its unwrapped env must be a :class:`WarehouseEnv`,
            whose ``acting_mask`` says which AGVs still act).
    """

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset the wrapped env; AGVs parked from the start get zero observations."""
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._zero_inactive(observations), {agent: infos.get(agent, {}) for agent in self.possible_agents}

    def step(self, actions: dict):
        """Step the AGVs still in ``env.agents`` (other actions are ignored); see the class
        docstring for the entries of the others."""
        agents = self.possible_agents
        live = list(self.env.agents)
        if not live:  # every AGV parked at reset ("stay", a task with starts on goals)
            return self._empty_episode()
        observations, rewards, terminations, truncations, infos = self.env.step(
            {agent: actions[agent] for agent in live}
        )
        over = not self.env.agents
        observations = self._zero_inactive(observations)
        rewards = {agent: float(rewards.get(agent, 0.0)) for agent in agents}
        if over:
            terminations = {agent: bool(terminations.get(agent, True)) for agent in agents}
            truncations = {agent: bool(truncations.get(agent, False)) for agent in agents}
            # The episode-end keys, the same in every info that has them (EpisodeEndInfos).
            ended = [info for info in infos.values() if "success" in info]
            summary = {key: ended[0][key] for key in (*SUMMARY_KEYS, "is_success") if ended and key in ended[0]}
            infos = {agent: infos.get(agent, {"TimeLimit.truncated": False, **summary}) for agent in agents}
        else:
            terminations = dict.fromkeys(agents, False)
            truncations = dict.fromkeys(agents, False)
            infos = {agent: infos.get(agent, {}) for agent in agents}
        return observations, rewards, terminations, truncations, infos

    def _zero_inactive(self, observations: dict) -> dict:
        acting = self.unwrapped.acting_mask
        box = self.observation_space(self.possible_agents[0])
        zeros = np.zeros(box.shape, dtype=box.dtype)
        return {
            agent: observations[agent] if acting[i] and agent in observations else zeros.copy()
            for i, agent in enumerate(self.possible_agents)
        }

    def _empty_episode(self):
        agents = self.possible_agents
        summary = self.unwrapped.episode_summary()
        summary["is_success"] = summary["success"]
        return (
            self._zero_inactive({}),
            dict.fromkeys(agents, 0.0),
            dict.fromkeys(agents, True),
            dict.fromkeys(agents, False),
            {agent: {"TimeLimit.truncated": False, **summary} for agent in agents},
        )


class FleetAttributes(VecEnvWrapper):
    """``get_attr``, ``set_attr`` and ``env_method`` for SuperSuit's SB3 vector env.

    SuperSuit's wrapper forwards these to a Gymnasium vector env that lacks them (SB3 then
    warns that ``render_mode`` is undefined, and nothing can read the envs). Here vector
    entry ``i`` maps to copy ``i // n_agents``: its outermost PettingZoo env, which forwards
    unknown names to the :class:`WarehouseEnv`.

    Args:
        venv: the result of ``supersuit.concat_vec_envs_v1(..., base_class="stable_baselines3")``
            over ``pettingzoo_env_to_vec_env_v1``.
    """

    def __init__(self, venv: SB3VecEnvWrapper):
        if not isinstance(venv, SB3VecEnvWrapper):
            raise TypeError(f"FleetAttributes wraps SuperSuit's SB3VecEnvWrapper, got {type(venv).__name__}")
        self.copies = [markov.par_env for markov in venv.venv.vec_envs]
        self.n_agents = venv.num_envs // len(self.copies)
        super().__init__(venv)

    @property
    def n_copies(self) -> int:
        """Number of env copies."""
        return len(self.copies)

    def reset(self):
        """Reset every copy (unseeded); see :class:`SeededVecEnv` for seeded resets."""
        return self.venv.reset()

    def step_wait(self):
        """Results of the pending step."""
        return self.venv.step_wait()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """``attr_name`` of the copy behind each requested vector entry."""
        return [getattr(self._copy_of(i), attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the copies behind the requested entries (on the unwrapped env)."""
        for i in self._get_indices(indices):
            setattr(self._copy_of(i).unwrapped, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call ``method_name`` once on each copy behind the requested entries; every entry
        gets its copy's result (the AGVs of one copy share it)."""
        results: dict[int, Any] = {}
        for i in self._get_indices(indices):
            copy = i // self.n_agents
            if copy not in results:
                results[copy] = getattr(self._copy_of(i), method_name)(*method_args, **method_kwargs)
        return [results[i // self.n_agents] for i in self._get_indices(indices)]

    def _copy_of(self, index: int):
        if not 0 <= index < self.num_envs:
            raise IndexError(f"vector env index {index} out of range 0..{self.num_envs - 1}")
        return self.copies[index // self.n_agents]


class SeededVecEnv(VecEnvWrapper):
    """``seed()`` and seeded resets for SuperSuit's SB3 vector env.

    ``seed(s)`` (which ``PPO(seed=s)`` calls) takes effect at the next ``reset()``: copy k is
    reset with seed ``s + k`` (SuperSuit's convention), so each copy samples its own task
    sequence and the same seed replays the same episodes. Later automatic resets continue
    each copy's seeded random stream.

    Args:
        venv: a :class:`FleetAttributes` over SuperSuit's SB3 vector env.
        seed: seed of the first reset; None draws one at random (the copies must never share
            their sampler state, which they would, being clones of one env).
    """

    def __init__(self, venv: FleetAttributes, seed: Optional[int] = None):
        if not isinstance(venv, FleetAttributes):
            raise TypeError(f"SeededVecEnv wraps a FleetAttributes vector env, got {type(venv).__name__}")
        super().__init__(venv)
        self._pending_seed: Optional[int] = None
        self.seed(seed)

    def seed(self, seed: Optional[int] = None) -> Sequence[Optional[int]]:
        """Seed of each vector entry's copy, used at the next ``reset()``.

        Args:
            seed: base seed; None draws one at random.

        Returns:
            per vector entry, the seed its copy will be reset with.
        """
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max - self.venv.n_copies, dtype=np.int64))
        self._pending_seed = int(seed)
        return [self._pending_seed + i // self.venv.n_agents for i in range(self.num_envs)]

    def reset(self):
        """Reset every copy, with the pending seed if ``seed()`` was called since the last reset."""
        if self._pending_seed is None:
            return self.venv.reset()
        supersuit_sb3 = self.venv.venv
        # SuperSuit's SB3 wrapper drops the seed, so reset the vector env underneath it.
        observations, infos = supersuit_sb3.venv.reset(seed=self._pending_seed)
        supersuit_sb3.reset_infos = infos
        self.reset_infos = infos
        self._pending_seed = None
        return observations

    def step_wait(self):
        """Results of the pending step."""
        return self.venv.step_wait()


def make_vec_env(
    layout_or_env_factory: EnvSource,
    n_copies: int = 8,
    seed: Optional[int] = None,
    reward: Literal["individual", "team"] = "individual",
    **env_kwargs,
) -> VecMonitor:
    """The warehouse as an SB3 vector env for one policy shared by all AGVs.

    Args:
        layout_or_env_factory: a layout name or map path (built with
            :func:`sb3_agv.make_env` and ``env_kwargs``), a :class:`WarehouseEnv`, or a
            zero-argument callable returning one. The env is cloned ``n_copies`` times; the
            object passed in is never stepped.
        n_copies: number of env copies stepped in lockstep (default 8).
        seed: seed of the copies' first reset (copy k gets ``seed + k``); None draws one.
            Only tasks sampled with ``task="random"`` depend on it; the env is otherwise
            deterministic.
        reward: ``"individual"`` (default): each AGV learns from its own reward;
            ``"team"``: each AGV gets the sum over the fleet (the signal QMIX learns from).
        env_kwargs: keyword arguments of :func:`sb3_agv.make_env`, only with a layout name or path.

    Returns:
        a ``VecMonitor`` with ``num_envs = n_copies * n_agents``, observations
        ``(num_envs, obs_dim + state_dim + n_agents)`` float32 (see
        :class:`CentralisedObservations`), actions ``Discrete(5)`` per entry, ordered copy by
        copy and AGV by AGV within a copy. Each AGV gives one action and no scores, so the
        env's rule pool resolves conflicts with its fallback order (intended action, stop,
        then the remaining moves in action order).
        Any ``on_target`` works: with ``"stay"`` or ``"finish"`` an AGV that parks or leaves
        keeps its entry until the episode ends, with zero observations and rewards
        (:class:`ParkedAgents`); every entry of a copy ends its episode at the same step.

    Raises:
        ValueError: ``n_copies`` below 1, an unknown ``reward``, ``env_kwargs`` with an env or
            factory, or a factory that does not return a :class:`WarehouseEnv`.
    """
    if not isinstance(n_copies, (int, np.integer)) or n_copies < 1:
        raise ValueError(f"n_copies must be a positive integer, got {n_copies!r}")
    if reward not in REWARDS:
        raise ValueError(f"reward must be 'individual' or 'team', got {reward!r}")
    env = as_warehouse_env(layout_or_env_factory, **env_kwargs)
    wrapped = TeamReward(env) if reward == "team" else env
    wrapped = ParkedAgents(CentralisedObservations(EpisodeEndInfos(wrapped)))
    # pettingzoo_env_to_vec_env_v1 without its check that env.agents never shrinks: the
    # black_death flag, which ParkedAgents makes true (every AGV in every step's dicts).
    per_agent = MarkovVectorEnv(wrapped, black_death=True)
    copies = supersuit.concat_vec_envs_v1(per_agent, int(n_copies), base_class="stable_baselines3")
    return VecMonitor(SeededVecEnv(FleetAttributes(copies), seed=seed))


def as_warehouse_env(layout_or_env_factory: EnvSource, **env_kwargs) -> WarehouseEnv:
    """Resolve a layout name / map path, a :class:`WarehouseEnv` or a factory to an env.

    Raises:
        ValueError: ``env_kwargs`` with an env or factory, or a factory that does not return
            a :class:`WarehouseEnv`.
    """
    if isinstance(layout_or_env_factory, WarehouseEnv):
        env = layout_or_env_factory
    elif callable(layout_or_env_factory):
        env = layout_or_env_factory()
        if not isinstance(env, WarehouseEnv):
            raise ValueError(f"the env factory must return a WarehouseEnv, got {type(env).__name__}")
    else:
        return make_env(layout_or_env_factory, **env_kwargs)
    if env_kwargs:
        raise ValueError(f"env keyword arguments {sorted(env_kwargs)} only apply to a layout name or map path")
    return env


def fleet_copies(venv: VecEnv) -> FleetAttributes:
    """The :class:`FleetAttributes` layer of a vector env built by :func:`make_vec_env`.

    Raises:
        ValueError: if ``venv`` was not built by :func:`make_vec_env`.
    """
    layer = venv
    while isinstance(layer, VecEnvWrapper):
        if isinstance(layer, FleetAttributes):
            return layer
        layer = layer.venv
    raise ValueError(f"{type(venv).__name__} is not a fleet vector env from sb3_agv.mappo.make_vec_env")
