"""Epsilon-greedy acting at test time, for any fleet policy.

The paper tests a fleet greedily (epsilon 0), and a greedy fleet that meets another head-on in
a one-cell aisle can wait there for ever: nothing in its scores changes while neither AGV
moves. In training, epsilon's random moves break such standoffs (a fleet's training success at
epsilon 0.05 can lie above its greedy test). :class:`EpsilonGreedyFleet` gives a test the same
small share of random moves, for a learned fleet and for the no-learning control alike, so the
two are compared under the same noise.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import observation_cells
from sb3_agv.evaluation.fleet_wrapper import FleetWrapper
from sb3_agv.qmix.exploration import available_actions


class EpsilonGreedyFleet(FleetWrapper):
    """A fleet policy that replaces each AGV's action, with probability ``epsilon``, by a
    uniformly random one among the moves that stay on the map and off obstacles (stop included).

    The wrapped policy's scores pass through unchanged, so the env's rule pool still re-selects
    a blocked AGV's action by them (a random move that is blocked falls back to the AGV's
    best-scored alternatives).

    Args:
        fleet: a fleet policy (``act(observations, env_state, hidden, episode_start) ->
            (actions, scores, hidden)``): a QMIX model's :meth:`~sb3_agv.QMIX.policy_for`, the
            control :class:`~sb3_agv.evaluation.AStarGreedyPolicy`, ...
        grid: the map the fleet drives (an AGV's cell is read from its observation).
        epsilon: probability of a random move per AGV and step, in [0, 1].
        seed: seed of the random moves (one stream over all episodes of an evaluation).

    Raises:
        ValueError: ``epsilon`` outside [0, 1].
    """

    def __init__(self, fleet: Any, grid: GridMap, epsilon: float, seed: Optional[int] = 0):
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        super().__init__(fleet, grid)
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)

    def act(self, observations: np.ndarray, env_state: Optional[np.ndarray] = None, hidden: Any = None,
            episode_start: bool = False):
        """The wrapped fleet's step with random moves mixed in.

        Args:
            observations: float32 ``(n, obs_dim)``.
            env_state: the env's global state, passed on.
            hidden: the wrapped fleet's recurrent state, passed on.
            episode_start: passed on.

        Returns:
            ``(actions int64 (n,), scores, hidden)``: the wrapped fleet's scores and state.
        """
        actions, scores, hidden = self.fleet.act(observations, env_state, hidden, episode_start)
        n = len(actions)
        explore = self.rng.random(n) < self.epsilon
        keys = self.rng.random((n, N_ACTIONS))  # drawn at every step, explored or not: one stream position per step
        if explore.any():
            positions, _ = observation_cells(observations, self.grid)
            keys = np.where(available_actions(self.grid.move_table, positions), keys, -1.0)
            actions = np.where(explore, np.argmax(keys, axis=1), actions).astype(np.int64)
        return actions, scores, hidden
