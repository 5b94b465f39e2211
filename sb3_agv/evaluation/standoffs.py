"""A deterministic standoff breaker for any fleet policy.

A greedy fleet can hold itself up for ever: in a one-cell aisle two AGVs that meet head-on
each score waiting (or pushing into the other's cell) above backing away, the rule pool lets
neither pass, and nothing in their observations changes while neither moves. Random moves
break such standoffs (:class:`~sb3_agv.evaluation.EpsilonGreedyFleet`, and epsilon in
training), at the price of random detours for every AGV. :class:`StandoffBreaker` acts only on
the AGVs that are stuck: an AGV off its goal that has not moved for ``patience`` steps ranks
stop last and intends its best-scored move that stays on the map and off shelves, so the
situation changes and the AGVs around it can re-plan. The move still goes through the env's
rule pool, so the fleet stays collision-free; it is a heuristic, not a guarantee: two AGVs that
take turns backing away and coming back can meet again.

It wraps a learned fleet and the no-learning control alike, so the two can be compared with the
same help (``sb3-agv evaluate --standoff-patience K``, ``tools/measure_test_eta.py
--standoff-patience K``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from sb3_agv.envs.actions import STOP
from sb3_agv.envs.conflicts import fallback_scores
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import observation_cells
from sb3_agv.evaluation.fleet_wrapper import FleetWrapper
from sb3_agv.planners.shield import StillSteps, check_patience
from sb3_agv.qmix.exploration import available_actions


class StandoffBreaker(FleetWrapper):
    """A fleet policy whose AGVs, once stuck off their goals for ``patience`` steps, move.

    Each step the wrapped fleet acts; every AGV on the map that is off its goal and has stood
    on one cell for the last ``patience`` steps (or more) then gets its stop score set below its
    lowest score and intends its best-scored available move instead (the wrapped fleet's choice
    for every other AGV is unchanged). The changed scores go to the env's rule pool, which
    re-selects a blocked AGV's action by them: a stuck AGV falls back to its next-best move; it
    stops when no move is safe, or when the pool withdraws its move because the cell's occupant
    cannot leave (rule 3 of :mod:`sb3_agv.envs.conflicts`).

    Args:
        fleet: a fleet policy (``act(observations, env_state, hidden, episode_start) ->
            (actions, scores, hidden)``): a QMIX model's :meth:`~sb3_agv.QMIX.policy_for`, the
            control :class:`~sb3_agv.evaluation.AStarGreedyPolicy`, ...; a fleet that gives no
            scores (None) gets :func:`~sb3_agv.envs.conflicts.fallback_scores` of its actions.
        grid: the map the fleet drives (each AGV's cell and goal are read from its observation).
        patience: steps an AGV off its goal may stand still before it is moved (an integer >= 1).

    Raises:
        ValueError: ``patience`` is not an integer >= 1.
    """

    def __init__(self, fleet: Any, grid: GridMap, patience: int):
        self.patience = check_patience(patience)
        super().__init__(fleet, grid)
        self._still = StillSteps()

    def act(self, observations: np.ndarray, env_state: Optional[np.ndarray] = None, hidden: Any = None,
            episode_start: bool = False):
        """The wrapped fleet's step, with the stuck AGVs moved.

        Args:
            observations: float32 ``(n, obs_dim)``; all-zero rows are AGVs off the map or parked.
            env_state: the env's global state, passed on.
            hidden: the wrapped fleet's recurrent state, passed on.
            episode_start: passed on; also restarts the count of still steps.

        Returns:
            ``(actions int64 (n,), scores float64 (n, 5), hidden)``: the wrapped fleet's state.
        """
        observations = np.asarray(observations)
        stuck = self._still.stuck(*observation_cells(observations, self.grid), self.patience, episode_start,
                                  on_map=observations.any(axis=1))
        actions, scores, hidden = self.fleet.act(observations, env_state, hidden, episode_start)
        actions = np.asarray(actions, dtype=np.int64)
        scores = fallback_scores(actions) if scores is None else np.array(scores, dtype=np.float64)
        if stuck.any():
            scores[stuck, STOP] = scores[stuck].min(axis=1) - 1.0
            moves = available_actions(self.grid.move_table, self._still.cells[stuck])
            moves[:, STOP] = False
            best_move = np.argmax(np.where(moves, scores[stuck], -np.inf), axis=1)
            actions = actions.copy()
            actions[stuck] = np.where(moves.any(axis=1), best_move, STOP)
        return actions, scores, hidden
