"""PIBT as a collision shield for any fleet policy at test time: the fleet acts, and
:class:`~sb3_agv.planners.shield.CollisionShield` (after CS-PIBT; the rule and why it is built
so are in that module) makes its moves one conflict-free step of the fleet.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from sb3_agv.envs.grid import GridMap
from sb3_agv.evaluation.fleet_wrapper import FleetWrapper
from sb3_agv.evaluation.standoffs import StandoffBreaker
from sb3_agv.planners.shield import DEFAULT_SHIELD_PATIENCE, CollisionShield


class PIBTShield(FleetWrapper):
    """A fleet policy whose chosen moves PIBT turns into one conflict-free step of the fleet.

    Each step the wrapped fleet acts; then its :class:`~sb3_agv.planners.shield.CollisionShield`
    assigns every AGV a next cell by PIBT, trying the fleet's move first unless the AGV has
    stood still off its goal for ``patience`` steps. The scores the fleet gives are not used.
    It drives fleets that all stay on the map (``on_target="restart"`` or ``"nothing"``) or, with
    ``stay``, fleets whose AGVs park at their goals (``on_target="stay"``, one-shot tasks).

    Args:
        fleet: the wrapped fleet policy (``act(observations, env_state, hidden, episode_start)
            -> (actions, scores, hidden)``): a QMIX model's :meth:`~sb3_agv.QMIX.policy_for`,
            the control :class:`~sb3_agv.evaluation.AStarGreedyPolicy`, ...
        grid: the map the fleet drives (each AGV's cell and goal are read from its observation).
        seed: seed of PIBT's random tie-breaking.
        patience: steps an AGV off its goal may stand still on its fleet's choice before PIBT's
            order moves it (an integer >= 1; default :data:`DEFAULT_SHIELD_PATIENCE`); None: the
            fleet's move always comes first.
        progress_patience: steps an AGV may go without getting closer to its goal than it has
            been before PIBT's order moves it (an integer >= 1), for fleets that shuttle back
            and forth; None (default): no such limit.
        stay: the AGVs park at their goals (``on_target="stay"``): the parked AGVs keep their
            cells and the others drive around them (default False); the shield reads the
            distances around them from the fleet's oracle where the fleet has one on ``grid``.
        seal_guard: with ``stay``, an AGV does not enter its goal while parking there would seal
            another driving AGV off from its goal (default False).

    Attributes:
        shield: the :class:`~sb3_agv.planners.shield.CollisionShield` that makes the steps.

    Raises:
        ValueError: a patience that is neither None nor an integer >= 1, or ``seal_guard``
            without ``stay``.
    """

    def __init__(self, fleet: Any, grid: GridMap, seed: Optional[int] = 0,
                 patience: Optional[int] = DEFAULT_SHIELD_PATIENCE, progress_patience: Optional[int] = None,
                 stay: bool = False, seal_guard: bool = False):
        super().__init__(fleet, grid)
        # a fleet that measures distances around the parked AGVs has measured this step's already
        oracle = self.oracle if stay else None
        shared = oracle is not None and np.array_equal(oracle.grid.obstacles, grid.obstacles)
        self.shield = CollisionShield(grid, seed, patience, progress_patience, stay, seal_guard,
                                      oracle if shared else None)

    def act(self, observations: np.ndarray, env_state: Optional[np.ndarray] = None, hidden: Any = None,
            episode_start: bool = False):
        """The wrapped fleet's step, made conflict-free by PIBT.

        Args:
            observations: float ``(n, obs_dim)``, one row per AGV: every AGV on the map, or with
                ``stay`` all-zero rows for the parked ones.
            env_state: the env's global state, passed on (and with ``stay`` read for the parked
                AGVs' cells).
            hidden: ``(the wrapped fleet's recurrent state, PIBT's priorities)`` from the
                previous call, or None at an episode start.
            episode_start: passed on; also starts PIBT from fresh priorities and restarts the
                count of still steps.

        Returns:
            ``(actions int64 (n,), None, hidden)``: no scores, since the step needs no
            re-selection by the rule pool.

        Raises:
            ValueError: an all-zero observation row without ``stay`` (an AGV that left the map
                or parked), or with ``stay`` no ``env_state``.
        """
        observations = np.asarray(observations)
        fleet_hidden, priorities = (None, None) if hidden is None or episode_start else hidden
        actions, _, fleet_hidden = self.fleet.act(observations, env_state, fleet_hidden, episode_start)
        actions, priorities = self.shield.resolve(observations, actions, priorities, episode_start, env_state)
        return actions, None, (fleet_hidden, priorities)


def with_stuck_agv_help(fleet: Any, grid: GridMap, seed: Optional[int], standoff_patience: Optional[int] = None,
                        pibt_shield: bool = False, progress_patience: Optional[int] = None,
                        stay: bool = False, seal_guard: bool = False) -> tuple[Any, str]:
    """``fleet`` with the help for AGVs that stand still that ``sb3-agv evaluate``, ``sb3-agv
    lifelong``, ``examples/train_lifelong.py`` and the measurement tools give the control and the
    models, and the suffix of its name.

    Args:
        fleet: the fleet policy to wrap.
        grid: the map it drives.
        seed: seed of the shield's tie-breaking.
        standoff_patience: the standoff breaker's patience, or with ``pibt_shield`` the shield's
            (None: :data:`DEFAULT_SHIELD_PATIENCE`).
        pibt_shield: wrap ``fleet`` in :class:`PIBTShield` instead of the breaker.
        progress_patience: the shield's ``progress_patience`` (with ``pibt_shield`` only).
        stay: the shield's ``stay``: the fleet's AGVs park at their goals (``on_target="stay"``).
        seal_guard: the shield's ``seal_guard`` (with ``pibt_shield`` and ``stay`` only).

    Returns:
        ``(fleet, suffix)``: :class:`PIBTShield` and ``", PIBT shield, patience K"``, the
        :class:`~sb3_agv.evaluation.StandoffBreaker` and ``", standoff patience K"``, or
        ``fleet`` itself and ``""`` when neither is asked for.

    Raises:
        ValueError: a patience that is not an integer >= 1, ``progress_patience`` without
            ``pibt_shield``, or ``seal_guard`` without ``pibt_shield`` and ``stay``.
    """
    if seal_guard and not (pibt_shield and stay):
        raise ValueError("the seal guard is the PIBT shield's, for AGVs that park at their goals: give it with the "
                         "shield (--pibt-shield) on one-shot tasks (--on-target stay)")
    if pibt_shield:
        patience = DEFAULT_SHIELD_PATIENCE if standoff_patience is None else standoff_patience
        progress = "" if progress_patience is None else f", progress patience {progress_patience}"
        guard = ", seal guard" if seal_guard else ""
        return (PIBTShield(fleet, grid, seed, patience, progress_patience, stay=stay, seal_guard=seal_guard),
                f", PIBT shield, patience {patience}{progress}{guard}")
    if progress_patience is not None:
        raise ValueError("a progress patience is the PIBT shield's: give it with the shield (--pibt-shield)")
    if standoff_patience is not None:
        return StandoffBreaker(fleet, grid, standoff_patience), f", standoff patience {standoff_patience}"
    return fleet, ""
