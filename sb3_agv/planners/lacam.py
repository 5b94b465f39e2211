"""LaCAM (Okumura, AAAI 2023) with PIBT as configuration generator, and its anytime form LaCAM*
(Okumura, IJCAI 2023).

LaCAM searches the space of configurations (one cell per AGV) depth-first. Each high-level
node is a configuration; its successors are generated lazily: a low-level search tree of
constraints ("AGV i goes to cell v next") is expanded one constraint node at a time, and PIBT
(Okumura et al., AIJ 2022) completes each constraint set into a full next configuration.
Because the constraint tree eventually enumerates every successor of every configuration
reached, LaCAM is complete: it finds a plan whenever one exists and reports an unsolvable
instance once the configuration space is exhausted. LaCAM* keeps searching after the first
plan, rewires the explored configuration graph Dijkstra-style when a cheaper way to a known
configuration appears, and prunes nodes whose lower bound cannot beat the incumbent; given
time it converges to a plan optimal in its cost (sum of loss: each step an AGV is not
resting on its goal costs 1, which equals the sum of costs unless an AGV leaves its goal
after waiting there).

PIBT itself (priority inheritance with backtracking, and LaCAM2's swap operation) lives in
:mod:`sb3_agv.planners.pibt`, which also runs it step by step for lifelong operation.

With ``on_target="stay"`` an AGV that reached its goal is fixed there from then on (it parked):
its only successor is its own cell and PIBT never asks it to move, so the configurations
searched are exactly those the env allows under that semantics. With ``distance_map="parked"``
as well (the env's, or :class:`LaCAM`'s own) the search reads, in each configuration, the
distances around the AGVs parked in it, for PIBT's choices and LaCAM*'s bound (still a lower
bound: parked AGVs never move). It drops a configuration in which the parked AGVs have closed
every way of a driving AGV to its goal (no plan goes through it), and from then on PIBT keeps
the AGVs that parked in that step off their goals when it completes the other successors of
the same configuration; the low-level constraints still enumerate every successor, so LaCAM
stays complete. Without this the constraint tree, which branches on the AGVs in priority order,
seldom reaches an AGV next to its goal, whose priority is the lowest. On the static distances
PIBT leads AGVs into aisles that parked ones have closed, and the plans wander: on 100 unseen
congested tasks with 16 AGVs, first plans of 37-238 steps (94 on average) on the static
distances, of 28-78 (47) around the parked AGVs.

LaCAM (not LaCAM*) searches in attempts, restarting with new tie-breaking randomness (Gomes et
al., AAAI 1998: restarts cut the heavy tail of a randomised search's run time): the first
attempt gets ``restart_after`` seconds, each next one twice the last, until one finds a
plan within the makespan bound (an env's ``max_steps``: a longer plan fails the episode) or the
time limit runs out, and the shortest plan found is returned. The time to a first plan and its
length vary that much with the tie-breaks: on 100 unseen congested tasks with 32 AGVs around
parked AGVs one search of 10 s ran out of time on 6 and planned past the 100 steps on 5;
attempts restarted after 0.5 s, 1 s, ... plan 99 of the 100 within the episode, in 53 s of
wall for the 100 instead of 77 s.
"""

from __future__ import annotations

import random
import sys
from array import array
from collections import OrderedDict, deque
from typing import Optional

import numpy as np

from sb3_agv.envs.config import DISTANCE_MAPS
from sb3_agv.planners.base import Deadline, Planner, PlanningFailed, Problem, check_optional_choice
from sb3_agv.planners.pibt import FREE as _FREE
from sb3_agv.planners.pibt import PIBT, pibt_field


class _Constraint:
    """A low-level node: the constraint ``agent -> cell`` on top of its parent's, at ``depth``."""

    __slots__ = ("parent", "agent", "cell", "depth")

    def __init__(self, parent: Optional["_Constraint"], agent: int, cell: int):
        self.parent = parent
        self.agent = agent
        self.cell = cell
        self.depth = 0 if parent is None else parent.depth + 1


class _Node:
    """A high-level node: a configuration with its lazily expanded constraint tree."""

    __slots__ = ("config", "priorities", "order", "tree", "parent", "neighbors", "g", "h", "fields", "kept_off_goals")

    def __init__(self, config, priorities, parent, g, h, fields):
        self.config: tuple[int, ...] = config
        self.priorities: list[float] = priorities
        self.order = sorted(range(len(config)), key=priorities.__getitem__, reverse=True)
        self.tree: deque = deque([_Constraint(None, -1, -1)])
        self.parent: Optional[_Node] = parent
        self.neighbors: dict[tuple[int, ...], _Node] = {}
        self.g = g
        self.h = h
        self.fields: list = fields  # each AGV's distance field in this configuration, as PIBT reads it
        # around parked AGVs: per AGV the goal PIBT may not take from here (parking there sealed another), or FREE
        self.kept_off_goals: Optional[list[int]] = None

    @property
    def f(self) -> int:
        """Lower bound on the cost of a plan through this configuration."""
        return self.g + self.h

    def configurations(self) -> list[tuple[int, ...]]:
        """The configurations from the start to this one, along the parents."""
        configs = []
        node: Optional[_Node] = self
        while node is not None:
            configs.append(node.config)
            node = node.parent
        configs.reverse()
        return configs


#: Seconds of LaCAM's first attempt before it restarts (:class:`LaCAM`'s ``restart_after``).
DEFAULT_RESTART_AFTER = 0.5


class LaCAM(Planner):
    """LaCAM with PIBT; with ``anytime=True``, LaCAM* (see the module docstring).

    Args:
        time_limit: seconds per :meth:`solve`, or None for no limit (default 60). LaCAM
            stops at its first plan; LaCAM* returns its best plan when the limit runs out
            (it fails only if it found none).
        anytime: keep improving the plan until the time limit or until it is proven optimal.
        seed: seed of the tie-breaking and successor-order randomness.
        on_target: ``"stay"`` fixes an AGV at its goal once it gets there; see
            :class:`~sb3_agv.planners.base.Planner`.
        distance_map: with ``on_target="stay"``, ``"parked"`` reads each configuration's
            distances around the AGVs parked in it, drops configurations that seal an AGV off
            its goal and keeps the AGVs that sealed one off their goals from there (see the
            module docstring); ``"static"`` the shelves-only map's. None
            (default): the env's :attr:`~sb3_agv.envs.WarehouseConfig.distance_map` when
            :meth:`solve` gets an env, else ``"static"``.
        restart_after: seconds of LaCAM's first attempt (default 0.5); each next attempt, with
            tie-breaking of its own (seeded from ``seed`` and its number), gets twice the last,
            until one finds a plan within ``max_makespan`` or the time limit runs out (see the
            module docstring); without a time limit the first plan found is kept, whatever its
            length. None: one search until the time limit, whose first plan is kept. LaCAM*
            searches once (a restart would drop the graph it improves).
        max_makespan: the longest plan LaCAM's attempts accept (steps) before they restart; the
            shortest plan found is returned when none fits in the time limit. None (default):
            the env's ``max_steps`` when :meth:`solve` gets an env, else any length. A bound
            below an AGV's distance to its goal, which no plan meets, restarts nothing.

    :attr:`last_info` after a solve: ``time``, ``makespan``, ``sum_of_costs``, ``attempts``
    (searches run), over all attempts ``nodes_generated`` (configurations),
    ``low_level_nodes`` and ``sealing_configs`` (configurations dropped because they seal an
    AGV off; 0 on static distances), ``optimal`` (LaCAM* proved its plan optimal in sum of
    loss), ``first_solution_time`` (seconds into the solve when the returned plan, LaCAM*'s
    first one, was found).

    Raises:
        ValueError: a ``distance_map`` other than None, ``"static"`` and ``"parked"``, a
            ``restart_after`` that is not a positive number or None, a ``max_makespan`` that
            is not a positive integer or None; at :meth:`solve`, ``distance_map="parked"`` for
            AGVs that do not park (``on_target`` other than ``"stay"``).
    """

    def __init__(self, time_limit: Optional[float] = 60.0, anytime: bool = False, seed: int = 0,
                 on_target: Optional[str] = None, distance_map: Optional[str] = None,
                 restart_after: Optional[float] = DEFAULT_RESTART_AFTER, max_makespan: Optional[int] = None):
        super().__init__(time_limit, on_target)
        check_optional_choice("distance_map", distance_map, DISTANCE_MAPS)
        if restart_after is not None and not (isinstance(restart_after, (int, float)) and restart_after > 0):
            raise ValueError(f"restart_after must be a positive number of seconds or None, got {restart_after!r}")
        if max_makespan is not None and not (isinstance(max_makespan, int) and max_makespan >= 1):
            raise ValueError(f"max_makespan must be a positive integer or None, got {max_makespan!r}")
        self.anytime = anytime
        self.seed = seed
        self.distance_map = distance_map
        self.restart_after = restart_after
        self.max_makespan = max_makespan

    def _search(self, problem: Problem, deadline: Deadline) -> list[list[int]]:
        # PIBT's priority inheritance recurses once per pushed AGV, up to one frame per AGV.
        if sys.getrecursionlimit() < problem.n_agents + 1000:
            sys.setrecursionlimit(problem.n_agents + 1000)
        if self.distance_map == "parked" and not problem.stay:
            raise ValueError("distance_map='parked' measures distances around AGVs parked on their goals: it needs "
                             "on_target='stay'")
        around_parked = problem.stay and (self.distance_map or problem.distance_map) == "parked"
        static = [array("q", row.tobytes()) for row in problem.distance_fields()]
        parked_fields = _ParkedFields(problem, static) if around_parked else None  # shared by the attempts
        restarting = not self.anytime and self.restart_after is not None
        # the longest plan an attempt keeps; None: the first plan ends the search (no restarts, no
        # time limit to restart within, or a bound below an AGV's distance to its goal, which no
        # plan meets)
        bound = self.max_makespan if self.max_makespan is not None else problem.max_steps
        if (not restarting or deadline.end is None
                or (bound is not None and max(dist[v] for dist, v in zip(static, problem.starts)) > bound)):
            bound = None
        best: Optional[list[tuple[int, ...]]] = None
        info = {"attempts": 0, "nodes_generated": 0, "low_level_nodes": 0, "sealing_configs": 0, "optimal": False,
                "first_solution_time": None}
        budget = self.restart_after
        while True:
            # one attempt: a search within its budget (the whole time limit without restarts)
            search = _LaCAMSearch(problem, _attempt_rng(self.seed, info["attempts"]), static, parked_fields)
            goal_node = search.run(deadline.within(budget) if restarting else deadline, self.anytime)
            info["attempts"] += 1
            for counter in ("nodes_generated", "low_level_nodes", "sealing_configs"):
                info[counter] += search.info[counter]
            if goal_node is None and search.exhausted:
                self.last_info.update(info)
                raise PlanningFailed("unsolvable", "LaCAM explored every reachable configuration: no plan exists")
            if goal_node is not None:
                configs = goal_node.configurations()
                if best is None or len(configs) < len(best):
                    best = configs
                    info.update(optimal=search.info["optimal"], first_solution_time=search.info["first_solution_time"])
                if bound is None or len(configs) - 1 <= bound:
                    break
            if deadline.expired:
                break
            budget *= 2
        self.last_info.update(info)
        if best is None:
            raise PlanningFailed("time_limit", f"LaCAM found no plan within {self.time_limit} s "
                                               f"({info['nodes_generated']} configurations, {info['attempts']} "
                                               f"attempt{'s' if info['attempts'] > 1 else ''})")
        return [list(path) for path in zip(*best)]


def _attempt_rng(seed: int, attempt: int) -> random.Random:
    """The tie-breaking randomness of LaCAM's attempt ``attempt`` (0, 1, ...): ``seed``'s own for
    the first, for the others a seed spawned from ``(seed, attempt)``, so that what an attempt
    does depends on its number alone and not on how far the ones before it got in their time."""
    if attempt == 0:
        return random.Random(seed)
    return random.Random(int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0]))


#: Bytes of the distance fields round parked AGVs that one search keeps (the fields of
#: parked sets it left are measured again if it comes back to them).
PARKED_FIELDS_BYTES = 64 << 20


class _ParkedFields:
    """Each AGV's distance field around the AGVs parked in a configuration, per parked set.

    A driving AGV's field is measured with the parked AGVs' cells as walls (cells with no way
    to its goal at the map's size, farther than any cell with one); a parked AGV keeps its
    static field, which is 0 on its cell as PIBT's priorities expect.
    """

    def __init__(self, problem: Problem, static: list):
        self.problem = problem
        self.static = static
        self.unreached = problem.grid.height * problem.grid.width
        self._cache: OrderedDict = OrderedDict()  # parked cells -> (fields, driving AGVs), the least used first
        self._sizes: dict[tuple[int, ...], int] = {}  # parked cells -> bytes of the fields measured for them
        self._bytes = 0

    def _of(self, config: tuple[int, ...]) -> tuple[list, list[int]]:
        """``(fields, driving)``: every AGV's field in ``config`` and the AGVs not parked in it."""
        goals = self.problem.goals
        parked = tuple(sorted(cell for cell, goal in zip(config, goals) if cell == goal))
        cached = self._cache.get(parked)
        if cached is not None:
            self._cache.move_to_end(parked)
            return cached
        driving = [agent for agent, (cell, goal) in enumerate(zip(config, goals)) if cell != goal]
        fields = list(self.static)
        if parked:
            grid = self.problem.grid
            around = self.problem.oracle.around(np.array(parked), cache=False)
            around.build_fields([grid.cell(goals[agent]) for agent in driving])
            for agent in driving:
                fields[agent] = pibt_field(around.field(grid.cell(goals[agent])), self.unreached)
        self._cache[parked] = cached = (fields, driving)
        self._sizes[parked] = 8 * self.unreached * len(driving) if parked else 0  # the empty set's are the static ones
        self._bytes += self._sizes[parked]
        while self._bytes > PARKED_FIELDS_BYTES and len(self._cache) > 1:
            old_parked, _ = self._cache.popitem(last=False)
            self._bytes -= self._sizes.pop(old_parked)
        return cached

    def measure(self, config: tuple[int, ...]) -> tuple[list, bool]:
        """``(fields, seals)``: every AGV's field in ``config`` and whether its parked AGVs have
        closed every way of a driving one to its goal (:func:`~sb3_agv.envs.sealed_agvs`'
        question, read from those fields instead of labelling the map again)."""
        fields, driving = self._of(config)
        return fields, any(fields[agent][config[agent]] == self.unreached for agent in driving)


class _LaCAMSearch(PIBT):
    """The state of one LaCAM search (PIBT is its configuration generator): on the ``static``
    distance fields (PIBT's form, per AGV), or with ``parked_fields`` on the distances around
    each configuration's parked AGVs."""

    def __init__(self, problem: Problem, rng: random.Random, static: list,
                 parked_fields: Optional[_ParkedFields] = None):
        super().__init__(problem.successors, static, list(problem.goals), problem.stay, rng)
        self.n = problem.n_agents
        self.starts = problem.starts
        self.goals = problem.goals
        self.static = static
        self.parked_fields = parked_fields
        self.exhausted = False
        self.info: dict = {}

    # ----------------------------------------------------------------------- high level
    def run(self, deadline: Deadline, anytime: bool) -> Optional[_Node]:
        """Search until the first plan (or, anytime, until optimal or out of time); returns
        the goal node or None."""
        starts = self.starts
        fields, sealed = self.measure(starts)
        self.dist = fields  # the starts' priorities are read from them
        root = _Node(starts, self.initial_priorities(starts), None, 0, self.heuristic(starts, fields), fields)
        explored = {starts: root}
        open_stack = [] if sealed else [root]
        goal_node: Optional[_Node] = None
        low_level_nodes = sealing_configs = 0
        first_solution_time = None
        while open_stack and not deadline.expired:
            node = open_stack[-1]
            # goal check: LaCAM is done; LaCAM* keeps the plan as the incumbent to beat
            if goal_node is None and node.config == self.goals:
                goal_node = node
                first_solution_time = deadline.elapsed
                if not anytime:
                    break
            # prune (LaCAM*): no plan through this node can be cheaper than the incumbent
            if goal_node is not None and goal_node.g <= node.f:
                open_stack.pop()
                continue
            # every successor of this configuration has been generated: backtrack
            if not node.tree:
                open_stack.pop()
                continue
            # lower search: breadth-first over constraint sets, so that every successor of
            # the configuration is generated eventually (what makes LaCAM complete)
            constraint = node.tree.popleft()
            if constraint.depth < self.n:
                agent = node.order[constraint.depth]
                here = node.config[agent]
                # stay: a parked AGV's only successor is its own cell
                cells = [here] if self.stay and here == self.goals[agent] else list(self.successors[here])
                self.rng.shuffle(cells)  # no systematic bias in which constraint is tried first
                node.tree.extend(_Constraint(constraint, agent, cell) for cell in cells)
                low_level_nodes += len(cells)
            config = self.next_config(node, constraint)
            # the constraints conflict or PIBT cannot complete them: try the next set
            if config is None:
                continue
            # known configuration: revisiting it helps escape dead ends; LaCAM* also
            # records the edge and passes on a cheaper cost if this way is cheaper
            known = explored.get(config)
            if known is not None:
                node.neighbors[config] = known
                open_stack.append(known)
                if anytime:
                    self.rewire(node, goal_node, open_stack)
                continue
            # around parked AGVs: a new configuration that seals a driving AGV off is a dead end,
            # never searched, and PIBT keeps the AGVs that parked in it off their goals in this
            # node's next ones
            fields, sealed = self.measure(config)
            if sealed:
                sealing_configs += 1
                self.keep_off_goals(node, config)
                continue
            # new configuration: searched next (depth-first), with PIBT priorities updated
            child = _Node(config, self.next_priorities(node.priorities, config), node,
                          node.g + self.edge_cost(node.config, config), self.heuristic(config, fields), fields)
            node.neighbors[config] = child
            explored[config] = child
            open_stack.append(child)
        self.exhausted = not open_stack
        self.info = {
            "nodes_generated": len(explored),
            "low_level_nodes": low_level_nodes,
            "sealing_configs": sealing_configs,
            "optimal": anytime and goal_node is not None and not open_stack,
            "first_solution_time": first_solution_time,
        }
        return goal_node

    def rewire(self, start: _Node, goal_node: Optional[_Node], open_stack: list) -> None:
        """Propagate a cheaper cost from ``start`` through the explored graph (LaCAM*)."""
        queue = deque([start])
        while queue:
            node = queue.popleft()
            for neighbor in node.neighbors.values():
                g = node.g + self.edge_cost(node.config, neighbor.config)
                if g < neighbor.g:
                    neighbor.g = g
                    neighbor.parent = node
                    queue.append(neighbor)
                    if goal_node is not None and neighbor.f < goal_node.g:
                        open_stack.append(neighbor)

    def edge_cost(self, config_from: tuple[int, ...], config_to: tuple[int, ...]) -> int:
        """Sum of loss of one step: AGVs not staying on their goal."""
        goals = self.goals
        return sum(1 for a, b, g in zip(config_from, config_to, goals) if not a == b == g)

    @staticmethod
    def heuristic(config: tuple[int, ...], fields: list) -> int:
        """Sum of the AGVs' distances to their goals on ``fields`` (:meth:`measure`'s)."""
        return sum(dist[v] for dist, v in zip(fields, config))

    def measure(self, config: tuple[int, ...]) -> tuple[list, bool]:
        """``(fields, seals)``: the AGVs' distance fields in ``config`` (around its parked AGVs with
        ``around_parked``, else the static ones) and whether its parked AGVs have closed a driving
        AGV's every way (never on the static ones)."""
        if self.parked_fields is None:
            return self.static, False
        return self.parked_fields.measure(config)

    def keep_off_goals(self, node: _Node, sealing: tuple[int, ...]) -> None:
        """Keep PIBT, in the configurations it completes from ``node``, from parking the AGVs that
        parked in the step to ``sealing`` (the constraints may still park them, so every
        successor is still generated)."""
        if node.kept_off_goals is None:
            node.kept_off_goals = [_FREE] * self.n
        for agent, (before, after, goal) in enumerate(zip(node.config, sealing, self.goals)):
            if after == goal != before:
                node.kept_off_goals[agent] = goal

    # ------------------------------------------------------------------------ low level
    def next_config(self, node: _Node, constraint: _Constraint) -> Optional[tuple[int, ...]]:
        """The configuration that follows ``node`` under ``constraint`` (completed by PIBT),
        or None when the constraints conflict or PIBT cannot complete them."""
        config_from = node.config
        self.dist, self.forbidden = node.fields, node.kept_off_goals
        config_to = [_FREE] * self.n
        occupied_now, occupied_next = self.occupied_now, self.occupied_next
        for agent, cell in enumerate(config_from):
            occupied_now[cell] = agent
        valid = True
        # stay: parked AGVs keep their cells before anything else is placed
        if self.stay:
            for agent, (cell, goal) in enumerate(zip(config_from, self.goals)):
                if cell == goal:
                    config_to[agent] = cell
                    occupied_next[cell] = agent
        link = constraint
        # the constraints first: they fix some AGVs' next cells and must not collide
        while link.parent is not None:
            agent, cell = link.agent, link.cell
            if config_to[agent] == cell:  # a parked AGV's constraint repeats its fixed cell
                link = link.parent
                continue
            other = occupied_now[cell]
            if occupied_next[cell] != _FREE or (other != _FREE and other != agent
                                                and config_to[other] == config_from[agent]):
                valid = False
                break
            config_to[agent] = cell
            occupied_next[cell] = agent
            link = link.parent
        # PIBT completes the rest, highest priority first
        if valid:
            for agent in node.order:
                if config_to[agent] == _FREE and not self.pibt(agent, config_from, config_to):
                    valid = False
                    break
        # the occupancy tables are shared by all calls: leave them empty
        for cell in config_from:
            occupied_now[cell] = _FREE
        for cell in config_to:
            if cell != _FREE:
                occupied_next[cell] = _FREE
        return tuple(config_to) if valid else None
