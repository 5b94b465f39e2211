"""The A*-distance oracle: exact obstacle-aware shortest-path lengths.

The paper runs A* for every distance it needs (millions of calls per training run). On a
static map with unit costs, one shortest-path search from a goal gives the exact A* result
for every cell at once (scipy's compiled graph search, many goals per call), so mode
``"field"`` builds one such distance field per goal, caches it, and answers each query by an
array lookup. Mode ``"astar"`` runs one A* search per query, as the paper does, and exists to
reproduce its "A* calls" and to cross-check the fields.
"""

from __future__ import annotations

import heapq
from typing import Literal, NamedTuple, Optional, Sequence

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS
from sb3_agv.envs.errors import TaskError, UnreachableGoalError
from sb3_agv.envs.grid import Cell, GridMap

#: Distance-field value of a cell from which the goal cannot be reached.
UNREACHABLE = -1
#: Most bytes of distance fields that an oracle keeps in its oracles round parked AGVs (one per
#: parked set met; the oldest go first). On a 10,000-cell map each holds about 10 MB with 64
#: AGVs, so a bound by count alone let 100 tasks fill 21 GB.
AROUND_CACHE_BYTES = 1 << 30
#: Most oracles round parked AGVs kept, whatever their size.
AROUND_CACHE_ORACLES = 4096


def manhattan(cell: Cell, goal: Cell) -> int:
    """Obstacle-agnostic ``|d_row| + |d_col|`` between two cells."""
    return abs(cell[0] - goal[0]) + abs(cell[1] - goal[1])


def distance_field(grid: GridMap, goal: Cell) -> np.ndarray:
    """Shortest 4-connected path length from every cell to ``goal``.

    Returns:
        int64 array of shape ``(height * width,)`` indexed by flat cell index, with
        :data:`UNREACHABLE` on obstacles and on cells with no path to ``goal``.

    Raises:
        TaskError: if ``goal`` is off the map or on an obstacle.
    """
    return distance_fields(grid, [goal])[0]


def distance_fields(grid: GridMap, goals: Sequence[Cell], graph=None) -> np.ndarray:
    """:func:`distance_field` of each of ``goals``, in one call of scipy's compiled
    shortest-path search with unit edge lengths (the moves are symmetric, so a search from the
    goal gives every cell's distance to it).

    Args:
        grid: the map.
        goals: ``k`` goal cells.
        graph: the map's :func:`move_graph`, when the caller keeps one (default: built here).

    Returns:
        int64 array ``(k, height * width)``.

    Raises:
        TaskError: a goal off the map or on an obstacle.
    """
    from scipy.sparse.csgraph import shortest_path

    for goal in goals:
        _check_free(grid, goal, "goal")
    lengths = shortest_path(move_graph(grid) if graph is None else graph, method="D", unweighted=True,
                            indices=[grid.index(goal) for goal in goals])
    return np.where(np.isinf(lengths), UNREACHABLE, lengths).astype(np.int64).reshape(len(goals), -1)


def move_graph(grid: GridMap):
    """The map's moves as a scipy sparse adjacency matrix over flat cells (obstacles have none),
    float64: the type scipy's graph search works in, so that no call converts it."""
    from scipy.sparse import csr_matrix

    cells = grid.height * grid.width
    sources = np.repeat(np.arange(cells), 4)
    targets = grid.move_table[:, :4].ravel()
    real = targets >= 0
    return csr_matrix((np.ones(int(real.sum())), (sources[real], targets[real])), shape=(cells, cells))


def walled_graph(graph, cells: np.ndarray):
    """``graph`` (a :func:`move_graph`) without the moves into or out of the flat ``cells``: the
    move graph of the map with those cells as obstacles, cheaper than building it again."""
    keep = np.ones(graph.shape[0], dtype=bool)
    keep[cells] = False
    walled = graph.copy()
    walled.data[~(keep[walled.indices] & np.repeat(keep, np.diff(walled.indptr)))] = 0.0
    walled.eliminate_zeros()  # scipy's graph search would take a stored zero for an edge
    return walled


def manhattan_lure(grid: GridMap, start: Cell, goal: Cell) -> int:
    """How far a walk that only ever gets closer to ``goal`` in Manhattan terms can lead astray.

    Over every cell that such a walk from ``start`` reaches (each move lowers the Manhattan
    distance to ``goal``), the most by which the cell's A*-distance exceeds what a shortest path
    has left after as many moves. 0 when every Manhattan-descending walk stays on a shortest
    path; a walk into a dead-end pocket scores the extra steps it costs to get out. A learner
    rewarded for Manhattan progress (the paper's r4) is drawn into such pockets: it must give
    back ``lure`` steps' worth of reward more than a shortest route demands
    (docs/paper_fidelity.md). A route that must begin by moving away scores 0 here: that cost
    is the A*-minus-Manhattan gap itself, not a lure.

    Raises:
        TaskError: ``start`` or ``goal`` off the map or on an obstacle.
        UnreachableGoalError: no path joins them.
    """
    _check_free(grid, start, "start")
    field = distance_field(grid, goal)
    origin = grid.index(start)
    if field[origin] == UNREACHABLE:
        raise UnreachableGoalError(f"goal {tuple(goal)} cannot be reached from {tuple(start)}")
    rows, cols = np.divmod(np.arange(grid.height * grid.width), grid.width)
    to_goal = np.abs(rows - goal[0]) + np.abs(cols - goal[1])
    moves = grid.move_table[:, :4]
    reached = np.zeros(to_goal.size, dtype=bool)
    reached[origin] = True
    frontier = np.array([origin])
    while frontier.size:
        nxt = moves[frontier]
        closer = (nxt >= 0) & (to_goal[nxt] < to_goal[frontier][:, None])
        nxt = np.unique(nxt[closer])
        nxt = nxt[~reached[nxt]]
        reached[nxt] = True
        frontier = nxt
    cells = np.flatnonzero(reached)
    left_on_a_shortest_path = field[origin] - (to_goal[origin] - to_goal[cells])
    return int((field[cells] - left_on_a_shortest_path).max())


class ParkingTrap(NamedTuple):
    """AGV ``agent``'s shortest routes all cross the goal of AGV ``blocker``, which can park there first."""

    agent: int  #: the AGV whose route is sealed
    blocker: int  #: the AGV that parks on it
    detour: Optional[int]  #: extra steps of ``agent``'s shortest route around the parked AGV (None: none exists)


def parking_traps(grid: GridMap, starts: Sequence[Cell], goals: Sequence[Cell]) -> list[ParkingTrap]:
    """The pairs of a task in which one AGV, parked on its goal (``on_target="stay"``), seals another's route.

    A pair ``(i, j)`` is a trap when every shortest route of AGV ``i`` passes through AGV
    ``j``'s goal and ``j`` can be parked there before ``i`` gets to it (``j``'s A*-distance to
    its goal is no more than ``i``'s to that cell; an AGV that starts on ``j``'s goal leaves it
    first, so that is no trap). Then ``i`` has to take the detour, or ``j`` has to hold back:
    a fleet that follows the A*-distance, which knows only the shelves, runs ``i`` into the
    parked AGV and keeps it there (docs/paper_fidelity.md).

    Args:
        grid: the map.
        starts, goals: the task, one cell per AGV each.

    Returns:
        The traps, ordered by ``(agent, blocker)``.

    Raises:
        TaskError: a start or goal off the map or on an obstacle, or ``starts`` and ``goals``
            of different lengths.
        UnreachableGoalError: an AGV whose goal no path reaches.
    """
    if len(starts) != len(goals):
        raise TaskError(f"{len(starts)} starts but {len(goals)} goals")
    for start in starts:
        _check_free(grid, start, "start")
    fields = distance_fields(grid, goals)
    at_start = [grid.index(start) for start in starts]
    for i, field in enumerate(fields):
        if field[at_start[i]] == UNREACHABLE:
            raise UnreachableGoalError(f"goal {tuple(goals[i])} cannot be reached from {tuple(starts[i])}")
    traps = []
    for i, field in enumerate(fields):
        shortest = field[at_start[i]]
        for j, blocker_goal in enumerate(goals):
            to_blocker = fields[j][at_start[i]]
            if j == i or to_blocker == 0 or fields[j][at_start[j]] > to_blocker:
                continue  # the same AGV, i starts on j's goal (it leaves first), or i gets there first
            if to_blocker + field[grid.index(blocker_goal)] != shortest:
                continue  # j's goal is on none of i's shortest routes
            walled = grid.obstacles.copy()
            walled[tuple(blocker_goal)] = True
            around = distance_field(GridMap(walled), goals[i])[at_start[i]]
            if around != shortest:
                traps.append(ParkingTrap(i, j, None if around == UNREACHABLE else int(around - shortest)))
    return traps


class DistanceOracle:
    """Exact A*-distance between cells of one static map.

    Args:
        grid: the map.
        mode: ``"field"`` (default) caches one BFS distance field per goal and answers by
            lookup; ``"astar"`` runs one A* search (Manhattan heuristic) per query.

    Attributes:
        fields_built: distance fields built so far (field mode).
        queries: distances answered so far, in either mode; this is the number of A* calls
            the paper's implementation would have made for the same work.
        astar_calls: A* searches actually run (astar mode).
        nbytes: bytes of the distance fields this oracle caches (its oracles round parked AGVs
            not included; :meth:`around` bounds theirs by :data:`AROUND_CACHE_BYTES`).
    """

    def __init__(self, grid: GridMap, mode: Literal["field", "astar"] = "field"):
        if mode not in ("field", "astar"):
            raise ValueError(f"unknown oracle mode {mode!r}; expected 'field' or 'astar'")
        self.grid = grid
        self.mode = mode
        self.fields_built = 0
        self.queries = 0
        self.astar_calls = 0
        self.nbytes = 0
        # every built field is a row of one matrix, so that a batch of lookups for any goals is
        # one gather (no copying of whole fields when the goals change, as in lifelong episodes)
        self._matrix = np.empty((0, grid.height * grid.width), dtype=np.int64)
        self._rows: dict[int, int] = {}  # flat goal cell -> its row of _matrix
        self._goal_rows: dict[bytes, np.ndarray] = {}  # the rows of a goal tuple, as an episode repeats it
        self._around: dict[bytes, DistanceOracle] = {}
        self._graph = None

    def reset_counters(self) -> None:
        """Set ``fields_built``, ``queries`` and ``astar_calls`` back to zero (caches stay)."""
        self.fields_built = self.queries = self.astar_calls = 0

    # ----------------------------------------------------------------------- single queries
    def field(self, goal: Cell) -> np.ndarray:
        """The cached distance field of ``goal`` (see :func:`distance_field`), read-only."""
        key = self.grid.index(goal) if self.grid.in_bounds(goal) else -1
        row = self._rows.get(key)
        if row is None:
            self.build_fields([goal])
            row = self._rows[key]
        field = self._matrix[row]
        field.setflags(write=False)
        return field

    def build_fields(self, goals: Sequence[Cell]) -> None:
        """Build the fields of those ``goals`` that are not cached yet, in one search.

        Raises:
            TaskError: a goal off the map or on an obstacle.
        """
        for goal in goals:
            _check_free(self.grid, goal, "goal")
        missing = {self.grid.index(goal): goal for goal in goals}
        missing = [goal for key, goal in missing.items() if key not in self._rows]
        if not missing:
            return
        fields = distance_fields(self.grid, missing, self._move_graph())
        used = len(self._rows)
        if used + len(missing) > len(self._matrix):  # grow by doubling: amortised one copy per field
            capacity = max(2 * len(self._matrix), used + len(missing))
            grown = np.empty((capacity, self._matrix.shape[1]), dtype=np.int64)
            grown[:used] = self._matrix[:used]
            self._matrix = grown
            self.nbytes = grown.nbytes
        self._matrix[used : used + len(missing)] = fields
        for row, goal in enumerate(missing, start=used):
            self._rows[self.grid.index(goal)] = row
        self.fields_built += len(missing)

    def distance(self, cell: Cell, goal: Cell) -> int:
        """Exact shortest-path length from ``cell`` to ``goal``.

        Raises:
            TaskError: if either cell is off the map or on an obstacle.
            UnreachableGoalError: if no path joins them.
        """
        _check_free(self.grid, cell, "cell")
        self.queries += 1
        if self.mode == "astar":
            _check_free(self.grid, goal, "goal")
            value = self._astar(self.grid.index(cell), self.grid.index(goal))
        else:
            value = int(self.field(goal)[self.grid.index(cell)])
        if value == UNREACHABLE:
            raise UnreachableGoalError(f"goal {tuple(goal)} is unreachable from cell {tuple(cell)}")
        return value

    # ------------------------------------------------------------------------ batch queries
    def distances(self, positions: np.ndarray, goals: np.ndarray, parked: Optional[np.ndarray] = None) -> np.ndarray:
        """Distance from ``positions[i]`` to ``goals[i]`` for every agent ``i``.

        Args:
            positions: flat cell indices, shape ``(n,)``.
            goals: flat cell indices, shape ``(n,)``.
            parked: optional flat cells of parked AGVs: each agent not among them is measured
                around them, see :meth:`around_parked`. None (default): the static map.

        Returns:
            int64 array ``(n,)``.

        Raises:
            UnreachableGoalError: naming the first agent whose goal cannot be reached.
        """
        positions = np.asarray(positions, dtype=np.int64)
        self.queries += positions.size
        if self.mode == "astar":
            result = np.array([self._astar(p, g) for p, g in zip(positions.tolist(), np.asarray(goals).tolist())],
                              dtype=np.int64)
        else:
            rows = self._rows_of(goals)  # first: it may grow the matrix
            result = self._matrix[rows, positions]
        self._check_reachable(result, positions, goals)
        if parked is not None and len(parked):
            result = self.around_parked(parked, positions, goals, result[:, None], positions[:, None])[:, 0]
        return result

    def action_distances(
        self, positions: np.ndarray, goals: np.ndarray, parked: Optional[np.ndarray] = None
    ) -> np.ndarray:
        """Distance to each agent's goal from the cell each of the five actions leads to.

        A move off the map or into an obstacle leaves the AGV where it is, so its entry equals
        the stop entry. This is the one lookup per step that the guided action selection and
        the env's distance reward need for all agents and actions.

        Args:
            positions: flat cell indices, shape ``(n,)``.
            goals: flat cell indices, shape ``(n,)``.
            parked: optional flat cells of parked AGVs: each agent not among them is measured
                around them, and a move into one leaves it where it is, see
                :meth:`around_parked`. None (default): the static map.

        Returns:
            int64 array ``(n, 5)`` in action order.
        """
        positions = np.asarray(positions, dtype=np.int64)
        dest = self.grid.move_table[positions]
        dest = np.where(dest >= 0, dest, positions[:, None])
        self.queries += dest.size
        if self.mode == "astar":
            goal_list = np.asarray(goals).tolist()
            result = np.array(
                [[self._astar(d, goal_list[i]) for d in row] for i, row in enumerate(dest.tolist())], dtype=np.int64
            )
        else:
            rows = self._rows_of(goals)  # first: it may grow the matrix
            result = self._matrix[rows[:, None], dest]
        self._check_reachable(result[:, N_ACTIONS - 1], positions, goals)
        if parked is not None and len(parked):
            dest = np.where(np.isin(dest, parked), positions[:, None], dest)
            result = self.around_parked(parked, positions, goals, result, dest)
        return result

    def around_parked(
        self, parked: np.ndarray, positions: np.ndarray, goals: np.ndarray, static: np.ndarray, dest: np.ndarray
    ) -> np.ndarray:
        """Distances on the map with the parked AGVs' cells as obstacles, where they leave a way.

        On the static map an AGV parked in a one-cell aisle lengthens no distance, although no
        AGV can pass it (``on_target="stay"``, docs/paper_fidelity.md). Here each agent that is
        not itself parked (its cell is not in ``parked``) and can still reach its goal around
        the parked cells gets its row measured on :meth:`around` ``parked``; an agent whose
        goal they seal off keeps its static row (it must wait for no one: parked AGVs never
        move, so the static distance is the only finite measure it has).

        Args:
            parked: flat cells of the parked AGVs, any order.
            positions: flat cells of the agents, ``(n,)``.
            goals: flat goal cells of the agents, ``(n,)``.
            static: int64 ``(n, k)``, the static distances from the cells ``dest``.
            dest: int64 ``(n, k)``, the cells each row's entries are measured from.

        Returns:
            int64 ``(n, k)``: ``static`` with the rows of the agents that drive around the
            parked cells replaced.
        """
        detour = self.around(parked)
        result = static.copy()
        driving = ~np.isin(positions, parked)
        detour.build_fields([self.grid.cell(int(goal)) for goal in goals[driving]])
        for i in np.flatnonzero(driving).tolist():
            field = detour.field(self.grid.cell(int(goals[i])))
            if field[positions[i]] != UNREACHABLE:
                result[i] = field[dest[i]]
        return result

    def around(self, cells: np.ndarray, cache: bool = True) -> "DistanceOracle":
        """The oracle of this map with the flat ``cells`` as extra obstacles.

        Its counters are its own: lookups on it do not count in this oracle's ``queries``.

        Args:
            cells: flat cells, any order.
            cache: keep the oracle for later calls with the same cells (default True; the cache
                is bounded by :data:`AROUND_CACHE_BYTES`); False: a new oracle that only the caller
                holds, for a caller that keeps it while the cells stay the same.
        """
        cells = np.unique(np.asarray(cells, dtype=np.int64))
        key = cells.tobytes()
        oracle = self._around.get(key)
        if oracle is not None:
            return oracle
        obstacles = self.grid.obstacles.copy()
        obstacles.ravel()[cells] = True
        oracle = DistanceOracle(GridMap(obstacles), mode=self.mode)
        if self.mode == "field":
            oracle._graph = walled_graph(self._move_graph(), cells)
        if cache:
            # parked sets of past steps and episodes, the oldest first
            cached_bytes = sum(cached.nbytes for cached in self._around.values())
            while self._around and (len(self._around) >= AROUND_CACHE_ORACLES or cached_bytes > AROUND_CACHE_BYTES):
                cached_bytes -= self._around.pop(next(iter(self._around))).nbytes
            self._around[key] = oracle
        return oracle

    # ----------------------------------------------------------------------------- internal
    def _move_graph(self):
        """The map's :func:`move_graph`, built on first use (an oracle round parked AGVs is given
        its own, cut from its parent's)."""
        if self._graph is None:
            self._graph = move_graph(self.grid)
        return self._graph

    def _rows_of(self, goals: np.ndarray) -> np.ndarray:
        """The field matrix's rows of ``goals`` (flat cells), building the missing fields; cached
        per goal tuple because an episode asks for the same goals step after step."""
        goals = np.asarray(goals, dtype=np.int64)
        key = goals.tobytes()
        rows = self._goal_rows.get(key)
        if rows is None:
            if len(self._goal_rows) > 4096:
                self._goal_rows.clear()
            indices = goals.tolist()
            if not all(index in self._rows for index in indices):  # fields are keyed by valid goals
                self.build_fields([self.grid.cell(index) for index in indices])
            rows = self._goal_rows[key] = np.array([self._rows[index] for index in indices], dtype=np.int64)
        return rows

    def _check_reachable(self, values: np.ndarray, positions: np.ndarray, goals: np.ndarray) -> None:
        if np.count_nonzero(values == UNREACHABLE):
            agent = int(np.flatnonzero(values == UNREACHABLE)[0])
            raise UnreachableGoalError(
                f"agent {agent}: goal {self.grid.cell(np.asarray(goals)[agent])} is unreachable "
                f"from cell {self.grid.cell(positions[agent])}"
            )

    def _astar(self, start: int, goal: int) -> int:
        """One A* search with the Manhattan heuristic over flat indices; UNREACHABLE if none."""
        self.astar_calls += 1
        width = self.grid.width
        goal_row, goal_col = divmod(goal, width)

        def heuristic(index: int) -> int:
            row, col = divmod(index, width)
            return abs(row - goal_row) + abs(col - goal_col)

        moves = self.grid.move_table
        best = {start: 0}
        heap = [(heuristic(start), 0, start)]
        while heap:
            _, cost, current = heapq.heappop(heap)
            if current == goal:
                return cost
            if cost > best[current]:
                continue
            for nxt in moves[current, :4].tolist():
                if nxt >= 0 and cost + 1 < best.get(nxt, 1 << 62):
                    best[nxt] = cost + 1
                    heapq.heappush(heap, (cost + 1 + heuristic(nxt), cost + 1, nxt))
        return UNREACHABLE


def _check_free(grid: GridMap, cell: Cell, what: str) -> None:
    if not grid.in_bounds(cell):
        raise TaskError(f"{what} {tuple(cell)} is outside the {grid.height}x{grid.width} map")
    if grid.obstacles[cell[0], cell[1]]:
        raise TaskError(f"{what} {tuple(cell)} is on an obstacle")
