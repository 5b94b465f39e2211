"""PIBT as a collision shield: the moves a fleet intends, made into one conflict-free step, in
the spirit of CS-PIBT (Veerapaneni et al., "Improving Learnt Local MAPF Policies with Heuristic
Search", ICAPS 2024).

A learned fleet moves well where it sees crowding coming, but its one-step choices can still
meet head-on in an aisle, and the env's rule pool only stops the losers. PIBT resolves a whole
step at once, with priority inheritance: an AGV whose cell another wants is asked to move on
first, and priorities that grow while an AGV is away from its goal let each AGV in turn take
the lead. :class:`CollisionShield` lets each AGV try the move it intends first, and only where
that move cannot be made does PIBT's own order (closer to the goal first) take over. The steps
are conflict-free by construction, so the rule pool never intervenes. It serves both the
test-time wrapper :class:`~sb3_agv.evaluation.PIBTShield` and training through the shield
(``QMIX(..., pibt_shield=True)``).

Two choices differ from CS-PIBT, both measured on congested (``docs/results/README.md``):

* Only the first choice comes from the fleet. Ordering every candidate cell by the learned
  scores (as CS-PIBT orders by action probabilities) delivered less than PIBT alone in a trial.
* A fleet that keeps choosing to wait would hold its AGV, and everyone queued behind it, for
  ever: PIBT's progress guarantee rests on the AGV with the highest priority moving towards
  its goal. So an AGV that has stood still off its goal for ``patience`` steps follows PIBT's
  order until it moves (with no patience, one of the one-shot congested models delivered 41%
  less than PIBT with 16 AGVs).

With ``on_target="stay"`` (one-shot tasks: an AGV parks for good where it arrives) the shield
keeps the parked AGVs on their cells, ranks the others' cells by their distances around the
parked ones, and, with ``seal_guard``, keeps an AGV off its goal while parking there would
close the last way of another driving AGV to its goal (:func:`sealing_goals`): the order of
parking that a one-step fleet cannot see, which sealed most of the tasks the fleets failed on
congested. PIBT's priorities then move the waiting AGV out of the other's way.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import sealed_agvs
from sb3_agv.planners.pibt import LifelongPIBT

#: The shield's patience when none is given (steps).
DEFAULT_SHIELD_PATIENCE = 1


def check_patience(patience: int) -> int:
    """``patience`` as an int, checked to be an integer >= 1 (steps).

    Raises:
        ValueError: ``patience`` is not an integer >= 1.
    """
    if isinstance(patience, bool) or int(patience) != patience or patience < 1:
        raise ValueError(f"patience must be an integer >= 1 (steps), got {patience!r}")
    return int(patience)


class StillSteps:
    """How many steps in a row each AGV has stood on its cell, from one step to the next.

    Attributes:
        cells: int64 ``(n,)``, every AGV's flat cell at the last :meth:`stuck` call.
    """

    def __init__(self):
        self.cells: Optional[np.ndarray] = None
        self._still: Optional[np.ndarray] = None

    def stuck(self, cells: np.ndarray, goals: np.ndarray, patience: int, episode_start: bool,
              on_map: Optional[np.ndarray] = None) -> np.ndarray:
        """bool ``(n,)``: the AGVs on the map (``on_map``, bool ``(n,)``; None: all), off their
        goals, that have stood on their cell for the last ``patience`` steps or more (counting
        restarts at ``episode_start``); ``cells`` and ``goals``: flat cells, int ``(n,)``, as
        :func:`~sb3_agv.envs.warehouse.observation_cells` reads them."""
        if episode_start or self.cells is None or self.cells.shape != cells.shape:
            self._still = np.zeros(len(cells), dtype=np.int64)
        else:
            self._still = np.where(cells == self.cells, self._still + 1, 0)
        self.cells = cells
        stuck = (self._still >= patience) & (cells != goals)
        return stuck if on_map is None else stuck & on_map


class ProgressSteps:
    """How many steps in a row each AGV has gone without getting closer to its goal than it has
    been since the goal was set (a new goal, or an episode start, starts the count again)."""

    def __init__(self):
        self.goals: Optional[np.ndarray] = None
        self._best: Optional[np.ndarray] = None
        self._since: Optional[np.ndarray] = None

    def stalled(self, goals: np.ndarray, distances: np.ndarray, patience: int, episode_start: bool) -> np.ndarray:
        """bool ``(n,)``: the AGVs whose distance to their goal (``distances``, int ``(n,)``) has not
        reached a new low over the last ``patience`` steps or more (``goals``: flat cells, ``(n,)``)."""
        if episode_start or self.goals is None or self.goals.shape != goals.shape:
            self._best, self._since = distances.copy(), np.zeros(len(goals), dtype=np.int64)
        else:
            improved = (goals != self.goals) | (distances < self._best)
            self._best = np.where(improved, distances, self._best)
            self._since = np.where(improved, 0, self._since + 1)
        self.goals = goals
        return (self._since >= patience) & (distances > 0)


def sealing_goals(grid: GridMap, cells: np.ndarray, goals: np.ndarray, parked: np.ndarray) -> np.ndarray:
    """Which driving AGVs would seal another one off from its goal by parking on their own next.

    With ``on_target="stay"`` an AGV that enters its goal stays there for good; if that cell is
    on every way left to another driving AGV's goal, the task becomes unsolvable
    (:func:`~sb3_agv.envs.sealed_agvs`). Only AGVs one step from their goals can park next, so
    only they are checked, one labelling of the map each.

    Args:
        grid: the map.
        cells: int ``(n,)`` flat cell of every AGV.
        goals: int ``(n,)`` flat goal cell of every AGV.
        parked: bool ``(n,)``, the AGVs parked on their goals.

    Returns:
        bool ``(n,)``: True for each driving AGV next to its goal whose parking there would leave
        some other driving AGV, that has a way to its goal now, without one.
    """
    cells, goals, parked = np.asarray(cells), np.asarray(goals), np.asarray(parked, dtype=bool)
    sealing = np.zeros(len(cells), dtype=bool)
    near = ~parked & (cells != goals) & (grid.move_table[cells] == goals[:, None]).any(axis=1)
    if not near.any():
        return sealing
    sealed_now = sealed_agvs(grid, cells, goals, parked)
    for agent in np.flatnonzero(near).tolist():
        cells_after, parked_after = cells.copy(), parked.copy()
        cells_after[agent], parked_after[agent] = goals[agent], True
        sealing[agent] = (sealed_agvs(grid, cells_after, goals, parked_after) & ~sealed_now).any()
    return sealing


class CollisionShield:
    """Turns the moves a fleet intends into one conflict-free step of the fleet, by PIBT.

    Each call, :meth:`~sb3_agv.planners.LifelongPIBT.plan` assigns every AGV a next cell in
    priority order, trying its intended move first
    (:attr:`~sb3_agv.planners.PIBT.first_choices`), except for AGVs that have stood still off
    their goals for ``patience`` steps (and, with ``progress_patience``, AGVs that have not got
    closer to their goals for that many steps), which follow PIBT's own order. It drives fleets
    that all stay on the map (``on_target="restart"`` or ``"nothing"``) or, with ``stay``, fleets
    whose AGVs park at their goals (``on_target="stay"``). One shield serves one env at a time: it
    counts each AGV's still steps from call to call.

    Args:
        grid: the map the fleet drives (each AGV's cell and goal are read from its observation).
        seed: seed of PIBT's random tie-breaking.
        patience: steps an AGV off its goal may stand still on its intended move before PIBT's
            order moves it (an integer >= 1; default :data:`DEFAULT_SHIELD_PATIENCE`); None: the
            intended move always comes first.
        progress_patience: steps an AGV may go without getting closer to its goal than it has
            been since the goal was set before PIBT's order moves it (an integer >= 1), so that
            AGVs that shuttle back and forth, which never stand still, cannot pen others in;
            None (default): no such limit.
        stay: the AGVs park at their goals (``on_target="stay"``): all-zero observation rows are
            parked AGVs, whose cells come from the env's global state; they keep them, and the
            others' distances are measured around them (default False: every AGV drives).
        seal_guard: with ``stay``, an AGV does not enter its goal while parking there would seal
            another driving AGV off from its goal (:func:`sealing_goals`; default False).
        parked_oracle: with ``stay``, the oracle to read the distances around the parked AGVs
            from (see :class:`~sb3_agv.planners.LifelongPIBT`); None (default): the shield's own.

    Raises:
        ValueError: a patience that is neither None nor an integer >= 1, ``seal_guard`` without
            ``stay``, or a ``parked_oracle`` on another map.
    """

    def __init__(self, grid: GridMap, seed: Optional[int] = 0, patience: Optional[int] = DEFAULT_SHIELD_PATIENCE,
                 progress_patience: Optional[int] = None, stay: bool = False, seal_guard: bool = False,
                 parked_oracle: Optional[DistanceOracle] = None):
        if seal_guard and not stay:
            raise ValueError("seal_guard keeps AGVs that park at their goals from sealing others in: it needs stay=True")
        self.patience = None if patience is None else check_patience(patience)
        self.progress_patience = None if progress_patience is None else check_patience(progress_patience)
        self.seal_guard = bool(seal_guard)
        self.pibt = LifelongPIBT(grid, seed=seed, parked_oracle=parked_oracle if stay else None, stay=stay)
        self._still = StillSteps()
        self._progress = ProgressSteps()

    def resolve(self, observations: np.ndarray, intended: np.ndarray, priorities: Optional[list] = None,
                episode_start: bool = False, env_state: Optional[np.ndarray] = None) -> tuple[np.ndarray, list]:
        """The conflict-free step closest to the intended moves, and PIBT's priorities after it.

        Args:
            observations: float ``(n, obs_dim)``, one row per AGV: every AGV on the map, or with
                ``stay`` all-zero rows for the parked ones.
            intended: int ``(n,)``, the move each AGV intends (0..4).
            priorities: the priorities the previous call returned; None starts from fresh ones.
            episode_start: also restarts the count of still steps.
            env_state: the env's global state (:meth:`~sb3_agv.envs.WarehouseEnv.state`), which
                holds the parked AGVs' cells; needed with ``stay`` only.

        Returns:
            ``(actions int64 (n,), priorities)``.

        Raises:
            ValueError: an all-zero observation row without ``stay`` (an AGV that left the map
                or parked), with ``stay`` no ``env_state`` or one whose parked AGVs are not the
                all-zero rows, or ``intended`` not ``n`` actions below 5.
        """
        cells, goals, parked = self.pibt.read_fleet(observations, env_state)  # read once for all three
        intended = np.asarray(intended, dtype=np.int64)
        if self.patience is not None:
            intended = np.where(self._still.stuck(cells, goals, self.patience, episode_start), -1, intended)
        if self.progress_patience is not None:
            walls = None if parked is None else cells[parked]
            distances = self.pibt.oracle.distances(cells, goals, parked=walls)
            stalled = self._progress.stalled(goals, distances, self.progress_patience, episode_start)
            intended = np.where(stalled, -1, intended)
        forbidden = sealing_goals(self.pibt.grid, cells, goals, parked) if parked is not None and self.seal_guard else None
        return self.pibt.plan_cells(cells, goals, None if episode_start else priorities, first_actions=intended,
                                    parked=parked, forbidden=forbidden)


__all__ = ["DEFAULT_SHIELD_PATIENCE", "CollisionShield", "ProgressSteps", "StillSteps", "check_patience",
           "sealing_goals"]
