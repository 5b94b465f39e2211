"""Conflict-Based Search (Sharon et al., AIJ 2015), optimal in sum of costs.

The high level searches a tree of constraint sets best-first on a lower bound of the sum of
costs; each node holds one path per AGV that respects its constraints, and a node whose paths
have no conflict is an optimal plan. The low level is a space-time A* with the exact distance
field of the AGV's goal as heuristic. The improvements of ICBS (Boyarski et al., IJCAI 2015)
and CBSH (Felner et al., ICAPS 2018; Li et al., IJCAI 2019) keep the tree small:

* conflicts are classified with multi-valued decision diagrams (MDDs, the cells an AGV can be
  in at each time on some optimal path): a cardinal conflict (both AGVs' costs must rise) is
  split first, then semi-cardinal, then the rest;
* an admissible heuristic is added to each node's bound: ``"cg"``, the minimum vertex cover
  of the graph of cardinal conflicts, or ``"wdg"`` (default), the minimum weighted vertex
  cover of the pairwise dependency graph, each edge weighted by the extra cost that AGV pair
  needs to resolve its conflicts alone (solved by a small two-agent CBS, cached);
* bypassing (Boyarski et al., SoCS 2015): a child with the same cost and fewer conflicts
  replaces its parent's path instead of branching;
* target reasoning (Li et al., AAAI 2020): when an AGV runs into another resting on its goal
  at time t, one branch makes the resting AGV arrive for good after t (it may still pass its
  goal earlier) and the other forbids the goal cell to the runner from time t on, so the
  conflict is not re-split time step by time step;
* corridor reasoning (same paper): two AGVs crossing a one-cell-wide corridor in opposite
  directions are split once for the whole corridor with range constraints on its ends;
* the low level breaks ties towards fewer conflicts with the other AGVs' paths.

The cost of an AGV is the time it last arrives at its goal and stays there. An AGV may pass
through its goal before that; once it rests there, any AGV that enters the cell conflicts with
it. With ``on_target="stay"`` (an AGV parks at its goal the first time it gets there) the low
level never enters an AGV's goal before it can rest there for good, so its first arrival is
its last; the target constraints then keep the others out of the parked AGV's cell.
"""

from __future__ import annotations

import dataclasses
import heapq
from dataclasses import dataclass
from itertools import count
from typing import Literal, NamedTuple, Optional

from sb3_agv.planners.base import Deadline, Planner, PlanningFailed, Problem, path_cost

VERTEX, EDGE, TARGET = "vertex", "edge", "target"
FOREVER = 1 << 30  #: the open end of a range constraint
CARDINAL, SEMI_CARDINAL, NON_CARDINAL = 0, 1, 2  # split order: lower first
HEURISTICS = ("wdg", "cg", "none")
#: High-level nodes a two-agent CBS may generate when weighting one WDG edge; when it runs
#: out, its lower bound (still admissible) is used as the weight.
PAIR_NODE_LIMIT = 64
#: Largest conflict-graph component whose vertex cover is computed exactly.
EXACT_COVER_SIZE = 16


@dataclass(frozen=True)
class Constraints:
    """The constraints on one AGV; immutable and hashable so nodes and caches share them.

    Attributes:
        vertex: ``(cell, time)`` pairs the AGV may not occupy.
        edge: ``(from_cell, to_cell, arrival_time)`` moves the AGV may not make.
        ranges: ``(cell, first, last)``: the AGV may not occupy the cell at any time from
            ``first`` to ``last`` (both included; ``last`` may be :data:`FOREVER`).
        min_cost: the AGV may not arrive at its goal for good before this time (it may pass
            through its goal earlier).
    """

    vertex: frozenset = frozenset()
    edge: frozenset = frozenset()
    ranges: frozenset = frozenset()
    min_cost: int = 0

    def adding(self, kind: str, item) -> "Constraints":
        """A copy with one more constraint: ``kind`` is a set field name and ``item`` its
        element, or ``"min_cost"`` and a time."""
        if kind == "min_cost":
            return dataclasses.replace(self, min_cost=max(self.min_cost, item))
        return dataclasses.replace(self, **{kind: getattr(self, kind) | {item}})

    @property
    def horizon(self) -> int:
        """The latest time any constraint names; after it the AGV's world no longer changes."""
        times = [t for _, t in self.vertex] + [t for *_, t in self.edge] + [self.min_cost - 1]
        times += [first if last == FOREVER else last for _, first, last in self.ranges]
        return max(times + [0])

    def earliest_rest(self, goal: int) -> int:
        """The earliest time the AGV can arrive at ``goal`` and stay: ``min_cost`` and after
        every constraint on the goal."""
        times = [t + 1 for cell, t in self.vertex if cell == goal]
        times += [last + 1 for cell, _, last in self.ranges if cell == goal]
        return max(times + [self.min_cost])

    def range_table(self) -> dict[int, list[tuple[int, int]]]:
        """``cell -> [(first, last), ...]`` of the range constraints."""
        table: dict[int, list[tuple[int, int]]] = {}
        for cell, first, last in self.ranges:
            table.setdefault(cell, []).append((first, last))
        return table


class Conflict(NamedTuple):
    """The earliest conflict of two AGVs' paths (local AGV indices of the search).

    For ``VERTEX``: both at ``cell`` at ``time``. For ``EDGE``: ``first`` moves ``cell`` ->
    ``other_cell`` while ``second`` moves back, arriving at ``time``. For ``TARGET``:
    ``first`` rests on its goal ``cell`` when ``second`` enters it at ``time``.
    """

    kind: str
    first: int
    second: int
    cell: int
    other_cell: int
    time: int


class CBS(Planner):
    """Conflict-Based Search, optimal in sum of costs (see the module docstring).

    Args:
        time_limit: seconds per :meth:`solve`, or None for no limit (default 60).
        max_nodes: high-level nodes the search may generate before it gives up, or None.
        heuristic: ``"wdg"`` (default), ``"cg"`` or ``"none"``: the admissible high-level
            heuristic; all three return an optimal plan, they differ in speed.
        on_target: ``"stay"`` plans for parking AGVs (optimal among such plans); see
            :class:`~sb3_agv.planners.base.Planner`.

    :attr:`last_info` after a solve: ``time``, ``makespan``, ``sum_of_costs``,
    ``nodes_generated``, ``nodes_expanded``, ``low_level_searches``, ``root_bound`` and
    ``best_bound`` (the lower bound on the sum of costs at the root and when the search
    stopped; equal to the cost of a plan found).
    """

    def __init__(
        self,
        time_limit: Optional[float] = 60.0,
        max_nodes: Optional[int] = 200_000,
        heuristic: Literal["wdg", "cg", "none"] = "wdg",
        on_target: Optional[str] = None,
    ):
        super().__init__(time_limit, on_target)
        if max_nodes is not None and max_nodes < 1:
            raise ValueError(f"max_nodes must be a positive integer or None, got {max_nodes!r}")
        if heuristic not in HEURISTICS:
            raise ValueError(f"heuristic must be one of {', '.join(HEURISTICS)}, got {heuristic!r}")
        self.max_nodes = max_nodes
        self.heuristic = heuristic

    def _search(self, problem: Problem, deadline: Deadline) -> list[list[int]]:
        single = _SingleAgentSearch(problem, deadline)
        search = _ConstraintTreeSearch(single, list(range(problem.n_agents)), self.heuristic, self.max_nodes)
        try:
            return search.run()
        except PlanningFailed as failure:
            if failure.reason == "time_limit":
                reached = ("before the root node was complete" if search.best_bound is None
                           else f"after {search.generated} nodes; best lower bound {search.best_bound}")
                raise PlanningFailed("time_limit", f"CBS ran out of time ({self.time_limit} s) {reached}") from None
            raise
        finally:
            self.last_info.update(nodes_generated=search.generated, nodes_expanded=search.expanded,
                                  low_level_searches=single.searches, root_bound=search.root_bound,
                                  best_bound=search.best_bound)


class _SingleAgentSearch:
    """The low level: paths and MDDs of single AGVs under constraints, shared by the main
    search and the pairwise searches of the WDG heuristic."""

    def __init__(self, problem: Problem, deadline: Deadline):
        self.problem = problem
        self.deadline = deadline
        self.h = [row.tolist() for row in problem.distance_fields()]
        self.n_cells = problem.grid.height * problem.grid.width
        self.searches = 0
        self._mdds: dict[tuple, list[int]] = {}
        self._arrivals: dict[tuple, int] = {}
        self._target_distances: dict[int, list[int]] = {}
        self._corridors: dict[int, Optional[tuple[frozenset, int, int]]] = {}

    def check_time(self) -> None:
        """Raise ``PlanningFailed("time_limit")`` once the deadline has passed."""
        if self.deadline.expired:
            raise PlanningFailed("time_limit", "out of time")

    def path(self, agent: int, constraints: Constraints, others: list[list[int]]) -> Optional[list[int]]:
        """Space-time A* for ``agent``: a cheapest path under ``constraints`` and, among those,
        one with the fewest conflicts with the ``others`` paths; None if there is none."""
        self.searches += 1
        n_cells = self.n_cells
        h = self.h[agent]
        start, goal = self.problem.starts[agent], self.problem.goals[agent]
        successors = self.problem.successors
        horizon = constraints.horizon
        rest_from = constraints.earliest_rest(goal)
        blocked = {t * n_cells + v for v, t in constraints.vertex}
        edges = constraints.edge
        ranges = constraints.range_table()
        occupancy, resting = _avoidance_table(others, n_cells)
        stay = self.problem.stay
        if stay and start == goal:  # parked from time 0: it cannot move
            return [start] if rest_from == 0 else None

        came_from: dict[int, int] = {}
        # Entries: (f, conflicts, -t, cell, t, parent key, waited on the goal); ties favour
        # fewer conflicts, then depth. Keys are t * n_cells + cell, with t capped after the
        # last constraint, where time no longer matters; a stay on the goal that began earlier
        # is a separate state (keys shifted by waited_offset), since it cannot end the path:
        # the path's cost is the time of its last arrival.
        last_layer = (horizon + 1) * n_cells
        waited_offset = last_layer + n_cells
        heap = [(h[start], 0, 0, start, 0, -1, False)]
        pops = 0
        while heap:
            _, n_conflicts, _, v, t, parent, waited = heapq.heappop(heap)
            layer = t * n_cells
            key = (layer if layer < last_layer else last_layer) + v + (waited_offset if waited else 0)
            if key in came_from:
                continue
            came_from[key] = parent
            if v == goal and t >= rest_from and not waited:
                return _reconstruct(came_from, key, n_cells)
            pops += 1
            if pops % 4096 == 0:
                self.check_time()
            t_next = t + 1
            layer += n_cells
            if layer > last_layer:
                layer = last_layer
            for u in successors[v]:
                # stay: the goal is entered only when the AGV may park there for good
                if stay and u == goal and t_next < rest_from:
                    continue
                waits_on_goal = u == v == goal
                if layer + u + (waited_offset if waits_on_goal else 0) in came_from or t_next * n_cells + u in blocked:
                    continue
                if u in ranges and any(first <= t_next <= last for first, last in ranges[u]):
                    continue
                if edges and (v, u, t_next) in edges:
                    continue
                extra = occupancy.get(t_next * n_cells + u, 0) + (t_next >= resting.get(u, t_next + 1))
                heapq.heappush(heap, (t_next + h[u], n_conflicts + extra, -t_next, u, t_next, key, waits_on_goal))
        return None

    def earliest_arrival(self, agent: int, constraints: Constraints, target: int,
                         avoid: frozenset = frozenset()) -> int:
        """The earliest time ``agent`` can be at ``target`` under ``constraints`` without
        entering the ``avoid`` cells; :data:`FOREVER` if it cannot. With ``on_target="stay"``
        the AGV's own goal is avoided too (unless it is the target): it would park there."""
        goal = self.problem.goals[agent]
        if self.problem.stay and target != goal and goal not in avoid:
            avoid = avoid | {goal}
        key = (agent, constraints, target, avoid)
        cached = self._arrivals.get(key)
        if cached is not None:
            return cached
        h = self._target_distances.get(target)
        if h is None:
            h = self._target_distances[target] = self.problem.oracle.field(self.problem.grid.cell(target)).tolist()
        n_cells = self.n_cells
        successors = self.problem.successors
        start = self.problem.starts[agent]
        last_layer = (constraints.horizon + 1) * n_cells
        blocked = {t * n_cells + v for v, t in constraints.vertex}
        edges = constraints.edge
        ranges = constraints.range_table()
        closed = set()
        heap = [(h[start], 0, start)] if start not in avoid and h[start] >= 0 else []
        arrival = FOREVER
        while heap:
            _, t, v = heapq.heappop(heap)
            layer = t * n_cells
            key_v = (layer if layer < last_layer else last_layer) + v
            if key_v in closed:
                continue
            closed.add(key_v)
            if v == target:
                arrival = t
                break
            t_next = t + 1
            layer = min(layer + n_cells, last_layer)
            for u in successors[v]:
                if u in avoid or layer + u in closed or t_next * n_cells + u in blocked or h[u] < 0:
                    continue
                if u in ranges and any(first <= t_next <= last for first, last in ranges[u]):
                    continue
                if edges and (v, u, t_next) in edges:
                    continue
                heapq.heappush(heap, (t_next + h[u], t_next, u))
        self._arrivals[key] = arrival
        return arrival

    def corridor(self, cell: int) -> Optional[tuple[frozenset, int, int]]:
        """The corridor through ``cell``: its interior (a chain of cells with two free
        neighbours each, ``cell`` among them) and its two end cells, or None when ``cell`` is
        not in a corridor open at both ends."""
        if cell in self._corridors:
            return self._corridors[cell]
        successors = self.problem.successors
        result = None
        if len(successors[cell]) == 3:
            interior = {cell}
            ends = []
            for first in successors[cell][1:]:
                previous, current = cell, first
                while len(successors[current]) == 3 and current not in interior:
                    interior.add(current)
                    previous, current = current, next(u for u in successors[current][1:] if u != previous)
                ends.append(current)
            # Corridors that loop or end in a dead end cannot be traversed from end to end.
            if ends[0] != ends[1] and not interior & set(ends) and all(len(successors[e]) > 2 for e in ends):
                result = (frozenset(interior), ends[0], ends[1])
        self._corridors[cell] = result
        return result

    def mdd(self, agent: int, constraints: Constraints, cost: int) -> list[int]:
        """The single cell of each level of ``agent``'s MDD for its optimal ``cost`` under
        ``constraints`` (-1 where the level holds several cells), for times 0..cost."""
        key = (agent, constraints, cost)
        cached = self._mdds.get(key)
        if cached is not None:
            return cached
        h = self.h[agent]
        start, goal = self.problem.starts[agent], self.problem.goals[agent]
        successors = self.problem.successors
        blocked = constraints.vertex
        edges = constraints.edge
        ranges = constraints.range_table()
        stay = self.problem.stay
        levels = [{start}]
        for t in range(1, cost + 1):
            slack = cost - t
            reach = set()
            for v in levels[-1]:
                for u in successors[v]:
                    if h[u] > slack or (u, t) in blocked or (edges and (v, u, t) in edges):
                        continue
                    if stay and u == goal and t < cost:  # stay: the goal only at the end
                        continue
                    if u in ranges and any(first <= t <= last for first, last in ranges[u]):
                        continue
                    reach.add(u)
            levels.append(reach)
        levels[cost] &= {goal}
        if cost > 0:
            levels[cost - 1].discard(goal)  # a path of cost c is off its goal at c - 1
        for t in range(cost - 1, -1, -1):
            later = levels[t + 1]
            levels[t] = {v for v in levels[t]
                         if any(u in later and not (edges and (v, u, t + 1) in edges) for u in successors[v])}
        singles = [next(iter(level)) if len(level) == 1 else -1 for level in levels]
        self._mdds[key] = singles
        return singles


class _Node:
    """A high-level node: constraints, paths and their conflicts (indexed by local AGV)."""

    __slots__ = ("constraints", "paths", "costs", "conflicts", "cost", "bound")

    def __init__(self, constraints, paths, costs, conflicts):
        self.constraints: list[Constraints] = constraints
        self.paths: list[list[int]] = paths
        self.costs: list[int] = costs
        self.conflicts: dict[tuple[int, int], tuple[Conflict, int]] = conflicts  # pair -> (conflict, class)
        self.cost = sum(costs)
        self.bound = self.cost


class _ConstraintTreeSearch:
    """The high level of CBS over a subset of the AGVs.

    Args:
        single: the shared low level.
        agents: global indices of the AGVs this search plans for (local index = position).
        heuristic: ``"wdg"``, ``"cg"`` or ``"none"``.
        max_nodes: generated-node limit, or None.
        root_constraints, root_paths: start from these (local order) instead of from scratch;
            the paths must be optimal under the constraints.
    """

    def __init__(self, single: _SingleAgentSearch, agents: list[int], heuristic: str, max_nodes: Optional[int],
                 root_constraints: Optional[list[Constraints]] = None,
                 root_paths: Optional[list[list[int]]] = None):
        self.single = single
        self.agents = agents
        self.goals = [single.problem.goals[a] for a in agents]
        self.heuristic = heuristic
        self.max_nodes = max_nodes
        self.root_constraints = root_constraints or [Constraints()] * len(agents)
        self.root_paths = root_paths
        self.generated = 0
        self.expanded = 0
        self.root_bound = None
        self.best_bound = None
        self._pair_costs: dict[tuple, Optional[int]] = {}

    # --------------------------------------------------------------------------- search
    def run(self) -> list[list[int]]:
        """The optimal paths (local order).

        Raises:
            PlanningFailed: time or node limit, or an exhausted tree (no plan).
        """
        root = self._root()
        self.root_bound = self.best_bound = root.bound
        tie = count()
        open_list = [(root.bound, len(root.conflicts), next(tie), root)]
        self.generated = 1
        while open_list:
            self.single.check_time()
            bound, _, _, node = heapq.heappop(open_list)
            self.best_bound = bound
            # goal test on expansion: the lowest bound is conflict-free, hence optimal
            if not node.conflicts:
                return node.paths
            self.expanded += 1
            for child in self._expand(node):
                if not child.conflicts and child.cost == node.bound:
                    return child.paths  # no cheaper plan can exist below this bound
                heapq.heappush(open_list, (child.bound, len(child.conflicts), next(tie), child))
                self.generated += 1
            if not node.conflicts:  # a bypass removed the last conflict
                return node.paths
            # the bound reached so far stays useful (the WDG weights of the pair searches)
            if self.max_nodes is not None and self.generated >= self.max_nodes:
                self.best_bound = min(open_list)[0] if open_list else bound
                raise PlanningFailed("node_limit", f"CBS generated {self.generated} nodes (max_nodes={self.max_nodes})")
        raise PlanningFailed("unsolvable", "CBS exhausted its search tree: no plan exists")

    def _root(self) -> _Node:
        constraints = list(self.root_constraints)
        paths = self.root_paths
        if paths is None:
            paths = []
            for local, agent in enumerate(self.agents):
                path = self.single.path(agent, constraints[local], paths)
                if path is None:
                    raise PlanningFailed("unsolvable", f"agent {agent} has no path to its goal")
                paths.append(path)
        costs = [path_cost(path, goal) for path, goal in zip(paths, self.goals)]
        root = _Node(constraints, list(paths), costs, {})
        n = len(self.agents)
        for a in range(n):
            for b in range(a + 1, n):
                self._record_conflict(root, a, b)
        extra = self._heuristic(root)
        if extra is None:
            raise PlanningFailed("unsolvable", "two AGVs cannot both reach their goals")
        root.bound = root.cost + extra
        return root

    def _expand(self, node: _Node) -> list[_Node]:
        """Split ``node`` on its most constraining conflict, bypassing where possible.

        Returns the children to queue; empty when a bypass left ``node`` conflict-free."""
        while node.conflicts:
            # cardinal conflicts first, earliest first: splitting them raises the bound most
            conflict = min(node.conflicts.values(), key=lambda item: (item[1], item[0].time))[0]
            children = []
            for local, kind, item in self._corridor_branches(node, conflict) or _branches(conflict):
                child = self._child(node, local, node.constraints[local].adding(kind, item))
                # the constrained AGV has no path at all: this branch holds no plan
                if child is None:
                    continue
                # bypass: as cheap and fewer conflicts, so adopt the path and re-pick instead
                # of growing the tree
                if child.costs[local] == node.costs[local] and len(child.conflicts) < len(node.conflicts):
                    self._bypass(node, local, child.paths[local])
                    break
                children.append(child)
            else:
                # branch; a child whose heuristic proves it unsolvable is dropped
                kept = []
                for child in children:
                    extra = self._heuristic(child)
                    if extra is not None:
                        child.bound = max(child.cost + extra, node.bound)
                        kept.append(child)
                return kept
        return []

    def _child(self, parent: _Node, local: int, constraints: Constraints) -> Optional[_Node]:
        others = parent.paths[:local] + parent.paths[local + 1:]
        path = self.single.path(self.agents[local], constraints, others)
        if path is None:
            return None
        paths = list(parent.paths)
        paths[local] = path
        costs = list(parent.costs)
        costs[local] = path_cost(path, self.goals[local])
        all_constraints = list(parent.constraints)
        all_constraints[local] = constraints
        conflicts = {pair: value for pair, value in parent.conflicts.items() if local not in pair}
        child = _Node(all_constraints, paths, costs, conflicts)
        for other in range(len(paths)):
            if other != local:
                self._record_conflict(child, min(local, other), max(local, other))
        return child

    def _bypass(self, node: _Node, local: int, path: list[int]) -> None:
        """Adopt an equally cheap path with fewer conflicts; the node's constraints stay valid."""
        node.paths[local] = path
        for pair in [pair for pair in node.conflicts if local in pair]:
            del node.conflicts[pair]
        for other in range(len(node.paths)):
            if other != local:
                self._record_conflict(node, min(local, other), max(local, other))

    def _corridor_branches(self, node: _Node, conflict: Conflict) -> Optional[list[tuple[int, str, tuple]]]:
        """Corridor reasoning (Li et al., AAAI 2020): a conflict of two AGVs crossing a
        corridor in opposite directions is split once for the whole corridor.

        With corridor ends ``e1`` (where ``a`` enters) and ``e2``, corridor length ``k``
        (steps from end to end), ``t_x(e)`` the earliest time AGV ``x`` can reach ``e`` and
        ``t'_x(e)`` the same without entering the corridor: either ``a`` is kept off ``e2``
        until ``min(t'_a(e2) - 1, t_b(e1) + k)`` (``b`` goes first, or ``a`` goes round), or
        ``b`` is kept off ``e1`` until ``min(t'_b(e1) - 1, t_a(e2) + k)``. Two AGVs that both
        broke their constraint would be in the corridor at once, going opposite ways.

        Returns None (split as usual) when the conflict is not of that kind or the range
        constraints would not rule out the current paths."""
        kind, a, b, cell, other_cell, t = conflict
        if kind == TARGET:
            return None
        single = self.single
        corridor = single.corridor(cell) or (single.corridor(other_cell) if kind == EDGE else None)
        if corridor is None:
            return None
        interior, end_1, end_2 = corridor
        problem = single.problem
        agent_a, agent_b = self.agents[a], self.agents[b]
        if {problem.starts[agent_a], problem.goals[agent_a], problem.starts[agent_b], problem.goals[agent_b]} & interior:
            return None
        crossing_a = _crossing(node.paths[a], t, interior)
        crossing_b = _crossing(node.paths[b], t, interior)
        if crossing_a is None or crossing_b is None or crossing_a != crossing_b[::-1]:
            return None
        exit_a, exit_b = crossing_a[1], crossing_b[1]
        length = len(interior) + 1
        cons_a, cons_b = node.constraints[a], node.constraints[b]
        reach_a = single.earliest_arrival(agent_a, cons_a, exit_a)
        reach_b = single.earliest_arrival(agent_b, cons_b, exit_b)
        last_a = min(single.earliest_arrival(agent_a, cons_a, exit_a, interior) - 1, reach_b + length)
        last_b = min(single.earliest_arrival(agent_b, cons_b, exit_b, interior) - 1, reach_a + length)
        if not (_visits(node.paths[a], exit_a, last_a) and _visits(node.paths[b], exit_b, last_b)):
            return None
        return [(a, "ranges", (exit_a, 0, last_a)), (b, "ranges", (exit_b, 0, last_b))]

    # ------------------------------------------------------------------------ conflicts
    def _record_conflict(self, node: _Node, a: int, b: int) -> None:
        conflict = _first_conflict(node.paths[a], node.paths[b], a, b, node.costs, self.goals)
        if conflict is not None:
            node.conflicts[(a, b)] = (conflict, self._classify(node, conflict))

    def _classify(self, node: _Node, conflict: Conflict) -> int:
        first, second = self._must_rise(node, conflict)
        return CARDINAL if first and second else SEMI_CARDINAL if first or second else NON_CARDINAL

    def _must_rise(self, node: _Node, conflict: Conflict) -> tuple[bool, bool]:
        """Whether each AGV's cost must rise under its branch's constraint, by its MDD."""
        kind, a, b, cell, other_cell, t = conflict
        single_a = self.single.mdd(self.agents[a], node.constraints[a], node.costs[a])
        single_b = self.single.mdd(self.agents[b], node.constraints[b], node.costs[b])
        if kind == VERTEX:
            return single_a[t] == cell, single_b[t] == cell
        if kind == EDGE:
            return (single_a[t - 1] == cell and single_a[t] == other_cell,
                    single_b[t - 1] == other_cell and single_b[t] == cell)
        # TARGET: the resting AGV must now arrive after t; the runner must avoid its goal from t on.
        return True, any(single_b[k] == cell for k in range(t, len(single_b)))

    # ------------------------------------------------------------------------ heuristic
    def _heuristic(self, node: _Node) -> Optional[int]:
        """Admissible extra cost over ``node.cost``; None when some AGV pair has no plan."""
        if self.heuristic == "none":
            return 0
        if self.heuristic == "cg":
            return _min_weighted_vertex_cover({pair: 1 for pair, (_, klass) in node.conflicts.items()
                                               if klass == CARDINAL})
        weights = {}
        for (a, b), (_, klass) in node.conflicts.items():
            weight = self._pair_cost(node, a, b, klass)
            if weight is None:
                return None
            if weight > 0:
                weights[(a, b)] = weight
        return _min_weighted_vertex_cover(weights)

    def _pair_cost(self, node: _Node, a: int, b: int, klass: int) -> Optional[int]:
        """Extra cost AGVs ``a`` and ``b`` need to resolve their conflicts between themselves
        (a lower bound when the two-agent search hits its node limit); None if impossible."""
        key = (self.agents[a], self.agents[b], node.constraints[a], node.constraints[b])
        if key in self._pair_costs:
            return self._pair_costs[key]
        pair = _ConstraintTreeSearch(self.single, [self.agents[a], self.agents[b]], "cg", PAIR_NODE_LIMIT,
                                     [node.constraints[a], node.constraints[b]], [node.paths[a], node.paths[b]])
        base = node.costs[a] + node.costs[b]
        try:
            pair_paths = pair.run()
            weight = sum(path_cost(p, g) for p, g in zip(pair_paths, pair.goals)) - base
        except PlanningFailed as failure:
            if failure.reason == "unsolvable":
                weight = None
            elif failure.reason == "node_limit":
                weight = max(pair.best_bound - base, 1 if klass == CARDINAL else 0)
            else:
                raise
        self._pair_costs[key] = weight
        return weight


# ---------------------------------------------------------------------------- helpers
def _branches(conflict: Conflict) -> list[tuple[int, str, tuple]]:
    """The two children's ``(local agent, constraint kind, constraint)``."""
    kind, a, b, cell, other_cell, t = conflict
    if kind == VERTEX:
        return [(a, "vertex", (cell, t)), (b, "vertex", (cell, t))]
    if kind == EDGE:
        return [(a, "edge", (cell, other_cell, t)), (b, "edge", (other_cell, cell, t))]
    # TARGET: either the resting AGV arrives for good after t, or it is resting by t and the
    # other AGV must keep off that goal from t on.
    return [(a, "min_cost", t + 1), (b, "ranges", (cell, t, FOREVER))]


def _crossing(path: list[int], t: int, interior: frozenset) -> Optional[tuple[int, int]]:
    """``(entry end, exit end)`` of the corridor stretch the path is in at time ``t`` or
    ``t - 1``; None when it is in neither or leaves by the end it came in."""
    last = len(path) - 1
    inside = next((min(k, last) for k in (t, t - 1) if 0 <= k and path[min(k, last)] in interior), None)
    if inside is None:
        return None
    before = inside
    while before > 0 and path[before] in interior:
        before -= 1
    after = inside
    while after < last and path[after] in interior:
        after += 1
    entry, exit_ = path[before], path[after]
    if entry in interior or exit_ in interior or entry == exit_:
        return None
    return entry, exit_


def _visits(path: list[int], cell: int, last: int) -> bool:
    """Whether the path (resting on its last cell afterwards) is at ``cell`` at some time in
    ``0..last``."""
    if last < 0:
        return False
    if cell in path[: last + 1]:
        return True
    return path[-1] == cell and len(path) - 1 <= last


def _first_conflict(path_a, path_b, a, b, costs, goals) -> Optional[Conflict]:
    """The earliest conflict of two paths, each extended by resting on its last cell."""
    if set(path_a).isdisjoint(path_b):
        return None  # every conflict puts both AGVs in a common cell
    len_a, len_b = len(path_a), len(path_b)
    last_a, last_b = path_a[-1], path_b[-1]
    horizon = max(len_a, len_b)
    for t in range(horizon):
        va = path_a[t] if t < len_a else last_a
        vb = path_b[t] if t < len_b else last_b
        if va == vb:
            if t >= costs[a] and va == goals[a]:
                return Conflict(TARGET, a, b, va, -1, t)
            if t >= costs[b] and vb == goals[b]:
                return Conflict(TARGET, b, a, vb, -1, t)
            return Conflict(VERTEX, a, b, va, -1, t)
        if t + 1 < horizon:
            na = path_a[t + 1] if t + 1 < len_a else last_a
            nb = path_b[t + 1] if t + 1 < len_b else last_b
            if na == vb and nb == va:
                return Conflict(EDGE, a, b, va, na, t + 1)
    return None


def _avoidance_table(paths: list[list[int]], n_cells: int) -> tuple[dict[int, int], dict[int, int]]:
    """Occupancy counts of ``paths``, keyed ``t * n_cells + cell``, and the time from which
    each path rests on its last cell."""
    occupancy: dict[int, int] = {}
    resting: dict[int, int] = {}
    for path in paths:
        for t, cell in enumerate(path):
            key = t * n_cells + cell
            occupancy[key] = occupancy.get(key, 0) + 1
        resting[path[-1]] = len(path)
    return occupancy, resting


def _reconstruct(came_from: dict[int, int], key: int, n_cells: int) -> list[int]:
    path = []
    while key >= 0:
        path.append(key % n_cells)
        key = came_from[key]
    path.reverse()
    return path


def _min_weighted_vertex_cover(weights: dict[tuple[int, int], int]) -> int:
    """Minimum of ``sum(x)`` over non-negative integers ``x`` with ``x[a] + x[b] >= w`` for
    every edge ``(a, b)`` of weight ``w``, by depth-first branch and bound per component;
    a component of more than :data:`EXACT_COVER_SIZE` vertices gets the (smaller, still
    admissible) weight of a greedy set of disjoint edges instead."""
    neighbours: dict[int, dict[int, int]] = {}
    for (a, b), w in weights.items():
        neighbours.setdefault(a, {})[b] = w
        neighbours.setdefault(b, {})[a] = w
    total = 0
    unseen = set(neighbours)
    while unseen:
        component = [unseen.pop()]
        frontier = list(component)
        while frontier:
            for u in neighbours[frontier.pop()]:
                if u in unseen:
                    unseen.remove(u)
                    component.append(u)
                    frontier.append(u)
        component.sort(key=lambda v: -len(neighbours[v]))
        if len(component) <= EXACT_COVER_SIZE:
            total += _component_cover(component, neighbours)
        else:
            total += _disjoint_edges_weight(component, neighbours)
    return total


def _disjoint_edges_weight(vertices: list[int], neighbours: dict[int, dict[int, int]]) -> int:
    """Total weight of greedily chosen vertex-disjoint edges, heaviest first: a lower bound on
    the weighted cover, since each such edge needs its weight from its own two vertices."""
    members = set(vertices)
    edges = sorted(((w, a, b) for a in vertices for b, w in neighbours[a].items() if a < b and b in members),
                   reverse=True)
    used: set[int] = set()
    total = 0
    for w, a, b in edges:
        if a not in used and b not in used:
            used.update((a, b))
            total += w
    return total


def _component_cover(order: list[int], neighbours: dict[int, dict[int, int]]) -> int:
    """Exact weighted cover of one connected component, vertices assigned in ``order``."""
    best = sum(max(neighbours[v].values()) for v in order)  # every vertex at its heaviest edge
    values: dict[int, int] = {}

    def need(v: int) -> int:
        """What ``v`` must take, given its assigned neighbours."""
        return max([w - values[u] for u, w in neighbours[v].items() if u in values] + [0])

    def lower_bound(depth: int) -> int:
        """Each unassigned vertex takes at least its need; disjoint unassigned edges at
        least their weight."""
        bound, matched = 0, set()
        for v in order[depth:]:
            if v in matched:
                continue
            partner = next((u for u in neighbours[v] if u not in values and u not in matched and u != v), None)
            if partner is None:
                bound += need(v)
            else:
                matched.update((v, partner))
                bound += max(neighbours[v][partner], need(v) + need(partner))
        return bound

    def search(depth: int, spent: int) -> None:
        nonlocal best
        if depth == len(order):
            best = min(best, spent)
            return
        if spent + lower_bound(depth) >= best:
            return
        v = order[depth]
        least = need(v)
        for value in range(least, max(least, max(neighbours[v].values())) + 1):
            values[v] = value
            search(depth + 1, spent + value)
        del values[v]

    search(0, 0)
    return best
