"""PIBT (Okumura et al., AIJ 2022): one collision-free step of a whole fleet, the configuration
generator inside LaCAM and, step by step, a lifelong planner of its own.

AGVs pick their next cell in priority order, preferring cells closer to their goal (exact
distance fields; random tie-breaking), or first a cell chosen for them (as
:class:`~sb3_agv.planners.shield.CollisionShield` gives each AGV its fleet's move); an AGV
whose preferred cell is occupied asks the occupant to move first (priority inheritance) and
backtracks to its next choice when the occupant cannot. Priorities grow each step an AGV is
away from its goal, which is what lets every AGV eventually arrive. The steps it produces never put two AGVs in one cell and never
swap two AGVs, the env's conflict model, so the rule pool never has to intervene.

:class:`LifelongPIBT` runs it as a fleet policy (the ``act`` protocol of
:func:`sb3_agv.evaluation.evaluate`): the baseline of lifelong operation
(``on_target="restart"``), where every AGV that reaches its goal gets a new one.
"""

from __future__ import annotations

import random
from array import array
from typing import Any, Optional, Union

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS, actions_between
from sb3_agv.envs.distance import UNREACHABLE, DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import WarehouseEnv, observation_cells, parked_cells
from sb3_agv.planners.base import successor_lists

FREE = -1  #: no AGV in a cell / no next cell yet


class PIBT:
    """The PIBT step over flat cell indices, with LaCAM2's swap operation.

    Args:
        successors: ``successors[v]``: the cells reachable from ``v`` in one step, ``v``
            itself first (see :class:`~sb3_agv.planners.base.Problem`).
        dist: per AGV, the distance of every cell to its goal (indexable by cell).
        goals: flat goal cell of each AGV.
        stay: AGVs on their goals are parked (``on_target="stay"``) and are never pulled.
        rng: the tie-breaking randomness.

    Attributes:
        first_choices: None, or per AGV a flat cell it tries before the others (``FREE``: none),
            e.g. the move a learned fleet chose (:class:`~sb3_agv.planners.shield.CollisionShield`); its
            other cells keep their order by distance.
        forbidden: None, or per AGV a flat cell it may not take this step (``FREE``: none), e.g.
            a goal where parking would seal another AGV's way
            (:func:`~sb3_agv.planners.shield.sealing_goals`); never the AGV's own cell.

    ``config_from`` / ``config_to`` below are per-AGV flat cells (``FREE`` for "not assigned
    yet"); :attr:`occupied_now` and :attr:`occupied_next` map cells to AGVs and must be
    filled for ``config_from`` (and left empty again) by the caller of :meth:`pibt`.
    """

    def __init__(self, successors: list[list[int]], dist: list, goals: list[int], stay: bool, rng: random.Random):
        self.successors = successors
        self.dist = dist
        self.goals = goals
        self.stay = stay
        self.rng = rng
        self.first_choices: Optional[list[int]] = None
        self.forbidden: Optional[list[int]] = None
        self.occupied_now = [FREE] * len(successors)
        self.occupied_next = [FREE] * len(successors)

    def initial_priorities(self, config: tuple[int, ...]) -> list[float]:
        """Priorities at the start: each AGV's distance to its goal over the fleet size (farther
        AGVs first; the fractional part stays as the tie-breaker)."""
        return [self.dist[i][v] / len(config) for i, v in enumerate(config)]

    def next_priorities(self, priorities: list[float], config: tuple[int, ...]) -> list[float]:
        """Priorities after a step to ``config``: +1 for each AGV still away from its goal, back
        to the fractional tie-breaker for each AGV on it."""
        return [p + 1 if self.dist[i][v] != 0 else p - int(p) for i, (p, v) in enumerate(zip(priorities, config))]

    def pibt(self, agent: int, config_from: list, config_to: list) -> bool:
        """Assign ``agent`` a next cell, pushing the occupant of its choice first.

        With the swap operation of LaCAM2 (Okumura, IJCAI 2023): when ``agent`` and a
        neighbour must pass each other in a corridor, ``agent`` backs out towards a place
        where they can and pulls the neighbour after it, instead of pushing it back and
        forth.
        """
        here = config_from[agent]
        cells = self.candidates(agent, here)
        partner = self.swap_partner(agent, cells[0], here, config_to)
        if partner != FREE:
            cells.reverse()
        occupied_now, occupied_next = self.occupied_now, self.occupied_next
        for rank, cell in enumerate(cells):
            # vertex conflict: a higher-priority AGV has already claimed this cell
            if occupied_next[cell] != FREE:
                continue
            other = occupied_now[cell]
            if other != FREE and other != agent and config_to[other] == here:
                continue  # a swap with an AGV already assigned
            config_to[agent] = cell
            occupied_next[cell] = agent
            # priority inheritance: the occupant must move out first; if it cannot, this
            # cell is lost and the next choice is tried
            if other != FREE and other != agent and config_to[other] == FREE \
                    and not self.pibt(other, config_from, config_to):
                continue
            if rank == 0 and partner != FREE and config_to[partner] == FREE and occupied_next[here] == FREE \
                    and config_from[partner] != cell:
                config_to[partner] = here  # pull the partner into the cell left behind
                occupied_next[here] = partner
            return True
        # no cell works: stay, and make the AGV that pushed this one try its next cell
        config_to[agent] = here
        occupied_next[here] = agent
        return False

    def candidates(self, agent: int, here: int) -> list[int]:
        """The cells ``agent`` may take from ``here``, best first: its first choice if it has
        one, then closer to its goal first, ties broken at random; never its forbidden cell."""
        dist, rand = self.dist[agent], self.rng.random
        cells = sorted(self.successors[here], key=lambda cell: dist[cell] + rand())
        first = FREE if self.first_choices is None else self.first_choices[agent]
        if first != FREE and first != cells[0]:
            cells.remove(first)
            cells.insert(0, first)
        banned = FREE if self.forbidden is None else self.forbidden[agent]
        if banned != FREE and banned in cells:
            cells.remove(banned)
        return cells

    def swap_partner(self, agent: int, best: int, here: int, config_to: list) -> int:
        """The AGV ``agent`` should swap with, or ``FREE``.

        Either the occupant of ``agent``'s preferred cell, when it wants to come the other
        way through a corridor (LaCAM2's cases a and b), or a neighbour behind ``agent`` that
        ``agent`` is blocking in a corridor (case c)."""
        if best == here:
            return FREE
        occupied_now = self.occupied_now
        other = occupied_now[best]
        if other != FREE and config_to[other] == FREE and self.swap_required(agent, other, here, best) \
                and self.swap_possible(best, here):
            return other
        for cell in self.successors[here][1:]:
            behind = occupied_now[cell]
            if behind == FREE or cell == best or (self.stay and self.goals[behind] == cell):
                continue  # stay: a parked AGV cannot be pulled
            if self.swap_required(behind, agent, here, best) and self.swap_possible(best, here):
                return behind
        return FREE

    def swap_required(self, pusher: int, puller: int, pusher_cell: int, puller_cell: int) -> bool:
        """Whether pushing ``puller`` ahead along the corridor cannot let ``pusher`` pass,
        while both would gain by exchanging places."""
        dist_pusher, dist_puller = self.dist[pusher], self.dist[puller]
        while dist_pusher[puller_cell] < dist_pusher[pusher_cell]:
            exits = self.corridor_exits(puller_cell, pusher_cell)
            if len(exits) >= 2:
                return False  # the puller can step aside here
            if not exits:
                break
            pusher_cell, puller_cell = puller_cell, exits[0]
        return dist_puller[pusher_cell] < dist_puller[puller_cell] and (
            dist_pusher[pusher_cell] == 0 or dist_pusher[puller_cell] < dist_pusher[pusher_cell])

    def swap_possible(self, pusher_cell: int, puller_cell: int) -> bool:
        """Whether backing out from ``puller_cell`` (away from ``pusher_cell``) reaches a
        branching cell where two AGVs can pass each other."""
        origin = pusher_cell
        for _ in range(len(self.occupied_now)):
            if puller_cell == origin:
                return False
            exits = self.corridor_exits(puller_cell, pusher_cell)
            if len(exits) >= 2:
                return True
            if not exits:
                return False
            pusher_cell, puller_cell = puller_cell, exits[0]
        return False

    def corridor_exits(self, cell: int, came_from: int) -> list[int]:
        """Neighbours of ``cell`` one can move on to, other than ``came_from`` and dead ends
        where an AGV rests on its goal."""
        successors, occupied_now, goals = self.successors, self.occupied_now, self.goals
        exits = []
        for u in successors[cell][1:]:
            if u == came_from:
                continue
            occupant = occupied_now[u]
            if len(successors[u]) == 2 and occupant != FREE and goals[occupant] == u:
                continue
            exits.append(u)
        return exits


class LifelongPIBT:
    """PIBT as a fleet policy: every call plans one step of the whole fleet from the AGVs'
    current cells and goals (decoded from their observations), so goals may change between
    steps, as they do with ``on_target="restart"``; with ``stay``, one-shot tasks whose AGVs
    park at their goals (``on_target="stay"``), the parked AGVs kept on their cells.

    Priorities are the policy's recurrent state (``hidden``): they start at each AGV's
    distance to its goal over the fleet size, grow by one per step spent away from the goal
    and drop back to their fractional tie-breaker when the AGV arrives.

    Args:
        world: the env (its map is used) or the map the observations come from.
        seed: seed of PIBT's random tie-breaking.
        parked_oracle: a distance oracle on the same map that measures the distances around
            parked AGVs (:meth:`plan_cells`' ``parked``), cached per parked set: the oracle of a
            fleet that measures the same ones every step (the A*-greedy control and the guided
            models with ``distance_map="parked"``), whose fields PIBT then reads instead of
            measuring them again; None (default): :attr:`oracle`, without caching them.
        stay: as a fleet policy (:meth:`act`), drive AGVs that park at their goals: the all-zero
            observation rows are the parked AGVs, read from the env's global state (default
            False: every AGV on the map).

    Attributes:
        oracle: the distance oracle whose fields PIBT reads (one per goal, cached).
        parked_oracle: the ``parked_oracle`` given, or None.

    Raises:
        ValueError: a ``parked_oracle`` on another map.
    """

    def __init__(self, world: Union[WarehouseEnv, GridMap], seed: Optional[int] = 0,
                 parked_oracle: Optional[DistanceOracle] = None, stay: bool = False):
        self.grid = world.grid if isinstance(world, WarehouseEnv) else world
        self.seed = seed
        self.stay = bool(stay)
        self.rng = random.Random(seed)
        self.oracle = DistanceOracle(self.grid)
        if parked_oracle is not None and not np.array_equal(parked_oracle.grid.obstacles, self.grid.obstacles):
            raise ValueError(f"parked_oracle measures another map ({parked_oracle.grid.shape}) than PIBT's "
                             f"({self.grid.shape})")
        self.parked_oracle = parked_oracle
        # one PIBT step generator, its occupancy tables emptied again after every step
        self._step = PIBT(successor_lists(self.grid), [], [], False, self.rng)
        self._static: dict[int, array] = {}
        # the oracle and fields around the last set of parked AGVs' cells (on_target="stay")
        self._around: Optional[DistanceOracle] = None
        self._around_walls: Optional[np.ndarray] = None
        self._around_fields: dict[int, array] = {}

    def act(self, observations: np.ndarray, env_state: Any = None, hidden: Optional[list] = None,
            episode_start: bool = False):
        """One PIBT step of the fleet.

        Args:
            observations: float ``(n, obs_dim)``, one row per AGV: every AGV on the map, or with
                ``stay`` all-zero rows for the parked ones.
            env_state: with ``stay``, the env's global state (the parked AGVs' cells); else unused.
            hidden: the priorities returned by the previous call, or None at an episode start.
            episode_start: start from fresh priorities.

        Returns:
            ``(actions int64 (n,), None, priorities)``: the moves of one conflict-free step (no
            scores: the rule pool has nothing to re-select).

        Raises:
            ValueError: see :meth:`read_fleet`.
        """
        cells, goals, parked = self.read_fleet(observations, env_state)
        actions, priorities = self.plan_cells(cells, goals, None if episode_start else hidden, parked=parked)
        return actions, None, priorities

    def read_fleet(self, observations: np.ndarray, env_state: Any = None):
        """``(cells, goals, parked)``: every AGV's flat cell and goal (int64 ``(n,)`` each) and,
        with ``stay``, which AGVs are parked (bool ``(n,)``; None without ``stay``).

        Raises:
            ValueError: an all-zero observation row without ``stay`` (:func:`fleet_cells`), or with
                it no ``env_state`` or one that does not match (:func:`parked_fleet_cells`).
        """
        if self.stay:
            return parked_fleet_cells(observations, self.grid, env_state)
        return (*fleet_cells(observations, self.grid), None)

    def plan(self, observations: np.ndarray, priorities: Optional[list] = None,
             first_actions: Optional[np.ndarray] = None) -> tuple[np.ndarray, list]:
        """The moves of one conflict-free step of the fleet and the priorities after it
        (:meth:`plan_cells` of the cells and goals in ``observations``).

        Args:
            observations: float ``(n, obs_dim)``, one row per AGV, every AGV on the map.
            priorities: the priorities the previous step returned; None starts from fresh ones.
            first_actions: optional int ``(n,)``, the move each AGV tries before PIBT's own
                choices (see :attr:`PIBT.first_choices`); a negative entry, or a move that would
                leave the map or enter a shelf, is no choice, and the AGV keeps PIBT's order.

        Returns:
            ``(actions int64 (n,), priorities)``.

        Raises:
            ValueError: an all-zero observation row (an AGV that left the map or parked: PIBT
                drives fleets that all stay in play, ``on_target="restart"`` or ``"nothing"``),
                or ``first_actions`` not ``n`` integers below 5.
        """
        return self.plan_cells(*fleet_cells(observations, self.grid), priorities, first_actions)

    def plan_cells(self, cells: np.ndarray, goals: np.ndarray, priorities: Optional[list] = None,
                   first_actions: Optional[np.ndarray] = None, parked: Optional[np.ndarray] = None,
                   forbidden: Optional[np.ndarray] = None) -> tuple[np.ndarray, list]:
        """:meth:`plan` from every AGV's flat cell and goal (int ``(n,)`` each, as
        :func:`fleet_cells` reads them), for a caller that has read them already.

        Args:
            cells: int ``(n,)``, every AGV's flat cell.
            goals: int ``(n,)``, every AGV's flat goal cell.
            priorities: as in :meth:`plan`.
            first_actions: as in :meth:`plan`.
            parked: optional bool ``(n,)``, the AGVs parked on their goals for good
                (``on_target="stay"``): they keep their cells, no AGV pushes or pulls them, and
                every other AGV ranks its cells by its distance around them, where they leave it a
                way (:meth:`~sb3_agv.envs.distance.DistanceOracle.around`; else on the static map).
                None (default): every AGV drives.
            forbidden: optional bool ``(n,)``, the AGVs that may not enter their goals this step.

        Raises:
            ValueError: ``first_actions`` not ``n`` integers below 5.
        """
        positions = cells.tolist()
        n = len(positions)
        step = self._step
        step.stay = parked is not None
        step.dist, step.goals = self._fields(cells, goals, parked), goals.tolist()
        if first_actions is not None:
            first_actions = np.asarray(first_actions, dtype=np.int64)
            if first_actions.shape != (n,) or (first_actions >= N_ACTIONS).any():
                raise ValueError(f"first_actions must be {n} actions in 0..4 (or negative: none), "
                                 f"got {first_actions.tolist()}")
            moves = self.grid.move_table[positions, np.maximum(first_actions, 0)]
            step.first_choices = np.where(first_actions < 0, FREE, moves).tolist()
        if forbidden is not None:
            step.forbidden = np.where(forbidden, goals, FREE).tolist()
        if priorities is None:
            priorities = step.initial_priorities(positions)
        for agent, cell in enumerate(positions):
            step.occupied_now[cell] = agent
        config_to = [FREE] * n
        # parked AGVs keep their cells before anything else is placed
        for agent in [] if parked is None else np.flatnonzero(parked).tolist():
            config_to[agent] = positions[agent]
            step.occupied_next[positions[agent]] = agent
        order = sorted(range(n), key=priorities.__getitem__, reverse=True)
        if forbidden is not None and forbidden.any():  # AGVs kept off their goals give way to all others
            order = [a for a in order if not forbidden[a]] + [a for a in order if forbidden[a]]
        for agent in order:
            if config_to[agent] == FREE:
                step.pibt(agent, positions, config_to)
        for before, after in zip(positions, config_to):
            step.occupied_now[before] = step.occupied_next[after] = FREE
        step.first_choices = step.forbidden = None
        width = self.grid.width
        cells = np.stack(np.divmod(np.asarray(positions), width), axis=1)
        next_cells = np.stack(np.divmod(np.asarray(config_to), width), axis=1)
        return actions_between(cells, next_cells), step.next_priorities(priorities, config_to)

    def _fields(self, cells: np.ndarray, goals: np.ndarray, parked: Optional[np.ndarray]) -> list:
        """Each AGV's distance field: around the ``parked`` AGVs where they leave it a way to its
        goal, else the static one."""
        static = [self._static_field(goal) for goal in goals.tolist()]
        if parked is None or not parked.any():
            return static
        walls = np.sort(cells[parked])
        if self._around is None or not np.array_equal(walls, self._around_walls):
            # a new parked set: PIBT's own oracle keeps no cache of the old ones (they never come
            # back within an episode), a shared one has just measured the new one for its fleet
            shared = self.parked_oracle is not None
            self._around = (self.parked_oracle if shared else self.oracle).around(walls, cache=shared)
            self._around_walls, self._around_fields = walls, {}
            self._around.build_fields([self.grid.cell(goal) for goal in goals[~parked].tolist()])
        around = self._around
        unreached = self.grid.height * self.grid.width
        fields = []
        for agent, (cell, goal) in enumerate(zip(cells.tolist(), goals.tolist())):
            field = self._around_fields.get(goal)
            if field is None and not parked[agent]:
                field = self._around_fields[goal] = pibt_field(around.field(self.grid.cell(goal)), unreached)
            fields.append(static[agent] if parked[agent] or field[cell] == unreached else field)
        return fields

    def _static_field(self, goal: int) -> array:
        field = self._static.get(goal)
        if field is None:
            field = self._static[goal] = array("q", self.oracle.field(self.grid.cell(goal)).tobytes())  # int64
        return field


def pibt_field(field: np.ndarray, unreached: int) -> array:
    """A distance field (int64 ``(cells,)``, :data:`~sb3_agv.envs.distance.UNREACHABLE` where no
    way leads to the goal) as PIBT reads it: indexable from Python at list speed, the cells with
    no way at ``unreached`` (the map's cell count: farther than any cell with one), so that PIBT
    ranks them last."""
    return array("q", np.where(field == UNREACHABLE, unreached, field).tobytes())


def parked_fleet_cells(observations: np.ndarray, grid: GridMap,
                       env_state: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every AGV's flat cell and goal (int64 ``(n,)`` each) and whether it is parked (bool
    ``(n,)``), of a fleet whose AGVs park at their goals (``on_target="stay"``): the all-zero
    observation rows are the parked AGVs, whose cells come from the env's global state.

    Raises:
        ValueError: parked AGVs and no ``env_state``, or a state whose AGVs on their goals are not
            the all-zero rows.
    """
    observations = np.asarray(observations)
    parked = ~observations.any(axis=1)
    cells, goals = observation_cells(observations, grid)
    if parked.any():
        if env_state is None:
            raise ValueError("PIBT for AGVs that park (stay=True) reads the parked AGVs' cells from the env's "
                             "global state: pass env_state=env.state()")
        at_goals = parked_cells(env_state, grid, len(observations))
        if len(at_goals) != parked.sum():
            raise ValueError(f"the global state has {len(at_goals)} AGVs on their goals but the observations "
                             f"{int(parked.sum())} all-zero rows: stay=True drives AGVs that park at their goals "
                             "(on_target='stay')")
        cells[parked] = goals[parked] = at_goals
    return cells, goals, parked


def fleet_cells(observations: np.ndarray, grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
    """Every AGV's flat cell and goal (int64 ``(n,)`` each, :func:`~sb3_agv.envs.warehouse.observation_cells`)
    of a fleet that is all on the map.

    Raises:
        ValueError: an all-zero observation row (an AGV that left the map or parked: PIBT drives
            fleets that all stay in play, ``on_target="restart"`` or ``"nothing"``).
    """
    observations = np.asarray(observations)
    on_map = observations.any(axis=1)
    if not on_map.all():
        raise ValueError("LifelongPIBT needs every AGV on the map (on_target 'restart' or 'nothing'); "
                         f"rows {np.flatnonzero(~on_map).tolist()} are all zeros")
    return observation_cells(observations, grid)


__all__ = ["FREE", "PIBT", "LifelongPIBT", "fleet_cells", "parked_fleet_cells", "pibt_field"]
