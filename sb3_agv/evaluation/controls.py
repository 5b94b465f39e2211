"""The no-learning control: a fleet that only follows A*-distances.

A reproduction that cannot tell a learned fleet from the heuristic it is guided by proves
nothing, so every learned method is compared with :class:`AStarGreedyPolicy`, which has the
paper's A* ingredient and nothing learned:

* each AGV takes the action that most reduces its exact A*-distance to its goal; among
  equally good actions it picks one at random (seeded), and it never picks a move into an
  obstacle or off the map (stop is as good and is not a collision);
* the same distance reductions, with the same tie-break, are the scores the env's rule pool
  uses to re-select the action of an AGV whose intended move is blocked.

It is decentralised like QMIX: each AGV's cell and goal are decoded from its own observation
(:func:`sb3_agv.envs.observation_cells`) and the distances come from the policy's own
:class:`~sb3_agv.envs.DistanceOracle` on the static map (one batched lookup per step), whose
queries the harness counts as A* calls. On an env with ``distance_map="parked"`` they are
measured around the parked AGVs, read from the env's global state, as a guided QMIX on that
env measures its G. An all-zero observation row is an AGV that is no longer on the map
(``on_target="finish"``); it gets stop and zero scores, which the env ignores.
"""

from __future__ import annotations

from typing import Any, Optional, Union

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS, STOP
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import WarehouseEnv, observation_cells, parked_cells
from sb3_agv.methods import CONTROL_METHODS

#: Score of a move into an obstacle or off the map: below every real distance reduction
#: (at least -1), so such a move is never chosen and is the rule pool's last resort.
BLOCKED_SCORE = -2.0
#: Size of the random tie-break added to the scores: below 1, the smallest gap between two
#: different integer distance reductions, so it only orders equally good actions.
TIE_BREAK = 0.5


class AStarGreedyPolicy:
    """A fleet that steps every AGV along its A*-distance gradient (the fleet-policy protocol).

    Args:
        world: the env (its map and its :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`
            are used) or the map the observations come from (the static distance map).
        seed: seed of the random tie-break among equally good actions.
        oracle_mode: the distance oracle's mode (``"field"``: a cached reverse search per goal,
            or ``"astar"``: one A* search per lookup); both give the exact A*-distance. Given
            an env whose oracle has this mode, the control reads the env's oracle.
        epsilon: probability that an AGV takes a uniformly random move that stays on the map
            and off shelves instead of its greedy one (default 0: the control). With epsilon
            > 0 it is the best an epsilon-greedy learner could do at that epsilon, which tells
            what training success a given exploration rate allows (docs/paper_fidelity.md).

    Raises:
        ValueError: ``epsilon`` outside [0, 1].
    """

    def __init__(
        self,
        world: Union[WarehouseEnv, GridMap],
        seed: Optional[int] = None,
        oracle_mode: str = "field",
        epsilon: float = 0.0,
    ):
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.grid = world.grid if isinstance(world, WarehouseEnv) else world
        self.distance_map = world.config.distance_map if isinstance(world, WarehouseEnv) else "static"
        self.seed = seed
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)
        # an env's own oracle answers the same distances, and around parked AGVs it has just
        # measured this step's for the observations: sharing it builds each field once
        shared = isinstance(world, WarehouseEnv) and world.oracle.mode == oracle_mode
        self.oracle = world.oracle if shared else DistanceOracle(self.grid, mode=oracle_mode)

    def act(self, observations: np.ndarray, env_state: Any = None, hidden: Any = None, episode_start: bool = False):
        """The greedy A*-distance action of every AGV.

        Args:
            observations: float ``(n, obs_dim)``; all-zero rows are AGVs off the map.
            env_state: the env's global state; read only with ``distance_map="parked"``, for
                the parked AGVs' cells (:func:`~sb3_agv.envs.parked_cells`).
            hidden: unused (no memory); returned as None.
            episode_start: unused.

        Returns:
            ``(actions int64 (n,), scores float64 (n, 5), None)``: each AGV's best action and,
            for the rule pool, the reduction of its A*-distance per action plus the tie-break
            (:data:`BLOCKED_SCORE` for moves into obstacles; zeros for AGVs off the map).
        """
        observations = np.asarray(observations)
        on_map = observations.any(axis=1)
        scores = np.zeros((len(observations), N_ACTIONS))
        if on_map.any():
            positions, goals = observation_cells(observations[on_map], self.grid)
            parked = None if self.distance_map == "static" else parked_cells(env_state, self.grid, len(observations))
            distances = self.oracle.action_distances(positions, goals, parked=parked)
            reduction = distances[:, STOP : STOP + 1] - distances
            blocked = self.grid.move_table[positions] < 0
            # The tie-break is drawn for every AGV on the map, every step: seeded, reproducible.
            jitter = TIE_BREAK * self.rng.random(reduction.shape)
            scores[on_map] = np.where(blocked, BLOCKED_SCORE, reduction + jitter)
        actions = np.where(on_map, np.argmax(scores, axis=1), STOP).astype(np.int64)
        if self.epsilon > 0.0 and on_map.any():
            # Exploring AGVs take the highest of fresh random keys over their feasible moves.
            explore = on_map & (self.rng.random(len(observations)) < self.epsilon)
            keys = np.where(scores > BLOCKED_SCORE, self.rng.random(scores.shape), -1.0)
            actions = np.where(explore, np.argmax(keys, axis=1), actions).astype(np.int64)
        return actions, scores, None


def make_control(name: str, world: Union[WarehouseEnv, GridMap], seed: Optional[int] = None, **options: Any):
    """The control method registered as ``name`` (see :data:`sb3_agv.methods.CONTROL_METHODS`).

    Args:
        name: a control method's registry name (``"astar-greedy"``).
        world: the env (or map) it will act on.
        seed: seed of its random tie-break.
        options: keyword arguments of its class.

    Raises:
        ValueError: ``name`` is not a control method.
    """
    if name not in CONTROL_METHODS:
        raise ValueError(f"unknown control method {name!r}; expected one of {', '.join(CONTROL_METHODS)}")
    return AStarGreedyPolicy(world, seed=seed, **options)
