"""The fleet controller of QMIX / VDN: observations and recurrent state in, scores and actions out.

It plays the role of EPyMARL's multi-agent controller: one batched pass of the shared agent
network for every AGV, plus the paper's A*-distance guidance ``G`` and the mask of moves into
shelves or off the map. Execution is decentralised: each AGV uses only its own observation,
its own history and the static map (its cell and goal are read from its observation); with
``distance_map="parked"`` G also needs the cells of the parked AGVs, which :meth:`FleetPolicy.act`
reads from the env's global state.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple, Optional, Sequence, Union

import numpy as np
import torch as th

from sb3_agv.envs.actions import N_ACTIONS, actions_between
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import live_actions, observation_cells, observation_rows, parked_cells
from sb3_agv.qmix.exploration import available_actions, guidance
from sb3_agv.qmix.packing import NO_ACTION
from sb3_agv.qmix.policies import QMixPolicy


class FleetState(NamedTuple):
    """A fleet's recurrent state between two ``predict`` / ``act`` calls (as sb3-contrib's ``RNNStates``).

    The previous action each AGV executed is not stored: it follows from ``cells`` and the
    next observation (see :func:`executed_actions`).
    """

    hidden: np.ndarray  #: ``(n, H)`` float32, the agent network's GRU state of every AGV
    cells: np.ndarray  #: ``(n,)`` int64, every AGV's flat cell when the state was made


def executed_actions(previous_cells: np.ndarray, observations: np.ndarray, grid: GridMap) -> np.ndarray:
    """The action each AGV executed, from its previous flat cell and its current observation.

    The rule pool only ever executes valid moves, so the executed action is the one joining
    the two cells; an AGV whose observation is all zeros has left the map (``on_target=
    "finish"``) and counts as stopped. This lets a decentralised policy feed its agent
    network the executed previous action without seeing the env's info.

    Args:
        previous_cells: int ``(n,)`` flat cells one step earlier.
        observations: float ``(n, obs_dim)`` current observations.
        grid: the map the observations come from.

    Returns:
        int64 ``(n,)`` actions.

    Raises:
        ValueError: if an AGV's two cells are not equal or 4-adjacent (naming the agent).
    """
    cells, _ = observation_cells(observations, grid)
    before = np.stack(np.divmod(np.asarray(previous_cells, dtype=np.int64), grid.width), axis=1)
    after = np.stack(np.divmod(cells, grid.width), axis=1)
    try:
        return actions_between(before, after, active=observations.any(axis=1))
    except ValueError as error:
        raise ValueError(f"{error}: pass episode_start=True (or state=None) at the start of an episode") from None


class FleetPolicy:
    """A trained QMIX / VDN model driving a fleet of another env (the fleet-policy protocol of
    :func:`sb3_agv.evaluation.evaluate`): another map, and with an agent network without
    agent ids (``policy_kwargs={"obs_agent_id": False}``) any number of AGVs, since each AGV
    acts on its local observation, its own history and the map alone.

    Built by :meth:`sb3_agv.QMIX.policy_for`.

    Args:
        controller: the :class:`FleetController` on the env's map and fleet.
        guided: add the A*-distance guidance ``G`` to the Q-values, as the model does.
    """

    def __init__(self, controller: "FleetController", guided: bool):
        self.controller, self.guided = controller, guided

    @property
    def oracle(self) -> DistanceOracle:
        """The distance oracle of ``G`` on the env's map (its lookups count as A* calls)."""
        return self.controller.oracle

    def act(self, observations, env_state=None, hidden: Optional[FleetState] = None, episode_start: bool = False):
        """Greedy actions, scores and the next state, as :meth:`sb3_agv.QMIX.act`.

        Raises:
            ValueError: a guided policy with ``distance_map="parked"`` and no ``env_state``
                (the parked AGVs' cells are read from it).
        """
        state = None if hidden is None or episode_start else hidden
        return self.controller.greedy(observations, state, self.guided, env_state)


class FleetController:
    """Scores ``Q (+ G)``, available actions and greedy or epsilon-greedy actions of a fleet.

    Args:
        policy: the networks (only the online agent network is used).
        grid: the map, for ``G`` and the move mask.
        agent_names: the env's agent names, in the order of the observation rows.
        eta: guiding coefficient of ``G``.
        mask_invalid_moves: restrict choices to moves that stay on the map and off obstacles.
        device: where the agent network runs.
        distance_map: the map G's distances are measured on, as the env option
            :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`: ``"static"`` (default) or
            ``"parked"`` (then :meth:`scores` needs the parked AGVs' cells).

    The fleet may be larger or smaller than the one the networks were trained for
    (``len(agent_names)`` AGVs) when the agent network has no agent-id input.

    Raises:
        ValueError: another fleet size than the policy's with an agent network that feeds
            agent ids (its id table has one row per trained AGV).

    Attributes:
        oracle: the :class:`~sb3_agv.envs.DistanceOracle` on ``grid`` that ``G`` queries
            (built at first use; its ``queries`` counter shows the lookups).
    """

    def __init__(
        self,
        policy: QMixPolicy,
        grid: GridMap,
        agent_names: Sequence[str],
        eta: float,
        mask_invalid_moves: bool,
        device: th.device,
        distance_map: str = "static",
    ):
        self.policy, self.grid, self.eta, self.mask_invalid_moves, self.device = (
            policy, grid, eta, mask_invalid_moves, device
        )
        self.distance_map = distance_map
        self.agent_names = tuple(agent_names)
        self.n_agents = len(self.agent_names)
        if self.n_agents != policy.n_agents and policy.net_kwargs["obs_agent_id"]:
            raise ValueError(
                f"the model was trained for {policy.n_agents} AGVs and feeds agent ids, so it cannot drive {self.n_agents}; "
                "train with policy_kwargs={'obs_agent_id': False} for a network that runs at any fleet size"
            )
        self.obs_dim = int(policy.observation_space.shape[0])
        self._oracle: Optional[DistanceOracle] = None
        self._agent_ids: dict[int, th.Tensor] = {}

    @property
    def oracle(self) -> DistanceOracle:
        """Distance oracle on the controller's map (see the class attributes)."""
        if self._oracle is None:
            self._oracle = DistanceOracle(self.grid)
        return self._oracle

    def observation_rows(self, observations: Union[np.ndarray, Mapping[str, np.ndarray]]) -> np.ndarray:
        """Float32 ``(n, obs_dim)`` rows from rows or from an env observation dict (agent name -> obs).

        Agents missing from a dict (they have left the map) get all-zero rows, as the env
        gives them.

        Raises:
            ValueError: on a wrong shape or an unknown agent name.
        """
        if isinstance(observations, Mapping):
            return observation_rows(observations, self.agent_names, self.obs_dim)
        obs = np.asarray(observations, dtype=np.float32)
        if obs.shape != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"observations must be one row per AGV, shape ({self.n_agents}, {self.obs_dim}), got {obs.shape}"
            )
        return obs

    def named_actions(self, actions: np.ndarray, obs: np.ndarray) -> dict[str, int]:
        """``actions (n,)`` as an ``env.step`` dict over the live agents (non-zero observation rows)."""
        return live_actions(actions, self.agent_names, obs)

    def greedy(
        self,
        observations: Union[np.ndarray, Mapping[str, np.ndarray]],
        state: Optional[FleetState],
        guided: bool,
        env_state: Optional[np.ndarray] = None,
    ) -> tuple[np.ndarray, np.ndarray, FleetState]:
        """Greedy (epsilon 0) actions over the available ones: the fleet-policy step of ``act``.

        Args:
            observations: rows ``(n, obs_dim)`` or an env observation dict.
            state: the previous step's state, None at an episode's start.
            guided: add ``G`` to the Q-values.
            env_state: the env's global state, see :meth:`scores`.

        Returns:
            ``(actions int64 (n,), scores float64 (n, 5), next_state)``.
        """
        obs = self.observation_rows(observations)
        scores, available, next_state = self.scores(obs, state, guided, env_state)
        actions = np.argmax(np.where(available, scores, -np.inf), axis=1).astype(np.int64)
        return actions, scores, next_state

    def initial_hidden(self, fleets: int) -> th.Tensor:
        """Zero recurrent state of ``fleets`` fleets, ``(fleets, n, H)``."""
        return self.policy.initial_hidden(fleets * self.n_agents).view(fleets, self.n_agents, -1)

    def agent_q(self, obs: np.ndarray, last_actions: np.ndarray, hidden: th.Tensor) -> tuple[np.ndarray, th.Tensor]:
        """Q-values of ``m`` fleets' observations for the online agent network, one batched pass.

        Args:
            obs: float32 ``(m, n, obs_dim)``.
            last_actions: int64 ``(m, n)``, previous executed actions or ``NO_ACTION``.
            hidden: ``(m, n, H)`` recurrent state.

        Returns:
            ``(q_values (m, n, 5) float64, next_hidden (m, n, H))``.
        """
        m, n = obs.shape[0], self.n_agents
        device = self.device
        if m not in self._agent_ids:
            self._agent_ids[m] = th.arange(n, device=device).repeat(m)
        with th.no_grad():
            q_values, next_hidden = self.policy.agent.step(
                th.as_tensor(obs, device=device).reshape(m * n, -1),
                th.as_tensor(last_actions, device=device).reshape(m * n),
                self._agent_ids[m],
                hidden.reshape(m * n, -1),
            )
        return q_values.reshape(m, n, N_ACTIONS).cpu().numpy().astype(np.float64), next_hidden.reshape(m, n, -1)

    def scores(
        self, obs: np.ndarray, state: Optional[FleetState], guided: bool, env_state: Optional[np.ndarray] = None
    ) -> tuple[np.ndarray, np.ndarray, FleetState]:
        """Every AGV's scores, available actions and next recurrent state.

        Args:
            obs: float32 ``(n, obs_dim)``; an all-zero row is an AGV that has left the map.
            state: the state of the previous step, None at an episode's start.
            guided: add ``G`` to the Q-values.
            env_state: the env's global state, from which G reads the parked AGVs' cells
                (:func:`~sb3_agv.envs.parked_cells`) to go around them; needed when guided with
                ``distance_map="parked"``, unused otherwise.

        Returns:
            ``(scores float64 (n, 5), available bool (n, 5), next_state)``.

        Raises:
            ValueError: guided with ``distance_map="parked"`` and no ``env_state``.
        """
        if state is None:
            hidden = self.policy.initial_hidden(self.n_agents)
            last_actions = np.full(self.n_agents, NO_ACTION, dtype=np.int64)
        else:
            hidden_array, previous_cells = state  # a FleetState, or the plain pair it replaces
            hidden = th.as_tensor(np.asarray(hidden_array, dtype=np.float32), device=self.device)
            last_actions = executed_actions(previous_cells, obs, self.grid)
        q_values, next_hidden = self.agent_q(obs[None], last_actions[None], hidden[None])
        scores = q_values[0]
        positions, goals = observation_cells(obs, self.grid)
        active = obs.any(axis=1)
        if guided:
            parked = None if self.distance_map == "static" else parked_cells(env_state, self.grid, self.n_agents)
            distances = self.oracle.action_distances(positions[active], goals[active], parked=parked)
            scores[active] += guidance(distances, self.eta)
        available = np.ones_like(scores, dtype=bool)
        if self.mask_invalid_moves:
            available[active] = available_actions(self.grid.move_table, positions[active])
        return scores, available, FleetState(next_hidden[0].cpu().numpy(), positions)
