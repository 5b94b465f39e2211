"""Check a multi-AGV plan against the shared conflict model and measure its cost.

The conflict model is the env's (see :mod:`sb3_agv.envs.conflicts`): no two AGVs in one cell
at one time (node conflict) and no two AGVs swapping cells in one step (head-on conflict);
following an AGV into the cell it leaves, and rotations of three or more AGVs, are allowed.

With ``on_target="stay"`` an AGV parks at its goal the first time it gets there (its cell
becomes an obstacle for the others), so a valid plan also never brings an AGV to its goal
before its final arrival; a parked AGV keeps its cell, which the padding of finished paths
(an AGV stays at its last cell) and the node-conflict check already enforce.
"""

from __future__ import annotations

from typing import Literal, NamedTuple, Optional, Sequence

import numpy as np

from sb3_agv.envs.config import ONE_SHOT_ON_TARGET
from sb3_agv.envs.grid import Cell, GridMap


class InvalidPlanError(ValueError):
    """A plan breaks the conflict model, moves illegally or has wrong endpoints.

    Attributes:
        agents: the AGVs involved, in increasing order.
        time: the time step of the violation (the arrival time for moves), or None for a
            malformed plan (wrong number of paths, an empty path).
        cells: the cells involved.
    """

    def __init__(self, message: str, agents: tuple[int, ...] = (), time=None, cells: tuple[Cell, ...] = ()):
        super().__init__(message)
        self.agents = agents
        self.time = time
        self.cells = cells


class EndpointError(InvalidPlanError):
    """A path does not begin at its AGV's start or does not end at its goal."""


class IllegalMoveError(InvalidPlanError):
    """A path leaves the map, enters an obstacle or jumps more than one cell in one step."""


class NodeConflictError(InvalidPlanError):
    """Two AGVs occupy one cell at one time."""


class SwapConflictError(InvalidPlanError):
    """Two AGVs swap cells in one step (head-on conflict)."""


class EarlyArrivalError(InvalidPlanError):
    """With ``on_target="stay"``: an AGV is at its goal before its final arrival, where it
    would have parked for good."""


class PlanCost(NamedTuple):
    """Cost of a valid plan. An AGV's cost is the time it last arrives at its goal and stays."""

    makespan: int  #: the largest AGV cost
    sum_of_costs: int  #: the sum of the AGV costs


def validate_paths(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    paths: Sequence[Sequence[Cell]],
    on_target: str = "nothing",
) -> PlanCost:
    """Check a plan and return its makespan and sum of costs.

    A path shorter than the longest one is read as its AGV staying at its last cell.

    Args:
        grid: the map.
        starts: start cell of each AGV, ``(row, col)``.
        goals: goal cell of each AGV, ``(row, col)``.
        paths: one path per AGV, each a sequence of ``(row, col)`` cells from time 0.
        on_target: the env semantics the plan must replay under: ``"nothing"`` (default) and
            ``"finish"`` check the conflict model only; ``"stay"`` also rejects an AGV at its
            goal before its final arrival (it would park there; with it, any AGV entering a
            parked AGV's cell is a node conflict).

    Returns:
        :class:`PlanCost`.

    Raises:
        InvalidPlanError: the wrong number of paths or an empty path.
        EndpointError: a path that does not start at its start or end at its goal.
        IllegalMoveError: a cell off the map or on an obstacle, or a jump.
        NodeConflictError, SwapConflictError: the earliest conflict in time (node before
            swap at the same time); the message names the agents, the time and the cells.
        EarlyArrivalError: with ``on_target="stay"``, the earliest AGV to visit its goal
            before its final arrival (checked after the conflicts).
        ValueError: an unknown ``on_target``.
    """
    if on_target not in ONE_SHOT_ON_TARGET:
        raise ValueError(f"on_target must be {' or '.join(repr(c) for c in ONE_SHOT_ON_TARGET)}, got {on_target!r}")
    if len(paths) != len(starts) or len(goals) != len(starts):
        raise InvalidPlanError(f"{len(starts)} starts and {len(goals)} goals but {len(paths)} paths")
    for agent, path in enumerate(paths):
        if len(path) == 0:
            raise InvalidPlanError(f"agent {agent}: path is empty", agents=(agent,))
    horizon = max(len(path) for path in paths)
    cells = np.empty((len(paths), horizon, 2), dtype=np.int64)
    for agent, path in enumerate(paths):
        cells[agent, : len(path)] = np.asarray(path, dtype=np.int64).reshape(len(path), 2)
        cells[agent, len(path) :] = cells[agent, len(path) - 1]
    _check_endpoints(cells, starts, goals)
    _check_moves(grid, cells)
    flat = cells[:, :, 0] * grid.width + cells[:, :, 1]
    _check_conflicts(grid, flat)
    goal_flat = np.array([grid.index(g) for g in goals], dtype=np.int64)
    cost = _plan_cost(flat, goal_flat)
    if on_target == "stay":
        _check_parking(grid, flat, goal_flat)
    return cost


def _check_parking(grid: GridMap, flat: np.ndarray, goals: np.ndarray) -> None:
    """Raise on the earliest AGV at its goal before its final arrival (``on_target="stay"``)."""
    at_goal = flat == goals[:, None]
    # the AGV's first arrival, and the time it stops leaving the goal (its cost)
    first = np.argmax(at_goal, axis=1)
    off_goal = ~at_goal
    last_off = flat.shape[1] - 1 - np.argmax(off_goal[:, ::-1], axis=1)
    cost = np.where(off_goal.any(axis=1), last_off + 1, 0)
    early = np.flatnonzero(first < cost)
    if early.size:
        agent = int(early[np.argmin(first[early])])
        time, cell = int(first[agent]), grid.cell(int(goals[agent]))
        raise EarlyArrivalError(
            f"agent {agent}: reaches its goal {cell} at time {time} but leaves it again (final arrival at "
            f"time {int(cost[agent])}); with on_target='stay' it would park there at time {time}",
            agents=(agent,), time=time, cells=(cell,))


def _check_endpoints(cells: np.ndarray, starts: Sequence[Cell], goals: Sequence[Cell]) -> None:
    for agent, (start, goal) in enumerate(zip(starts, goals)):
        first, last = tuple(cells[agent, 0].tolist()), tuple(cells[agent, -1].tolist())
        if first != tuple(start):
            raise EndpointError(f"agent {agent}: path begins at {first}, not at its start {tuple(start)}",
                                agents=(agent,), time=0, cells=(first,))
        if last != tuple(goal):
            raise EndpointError(f"agent {agent}: path ends at {last}, not at its goal {tuple(goal)}",
                                agents=(agent,), time=cells.shape[1] - 1, cells=(last,))


def _check_moves(grid: GridMap, cells: np.ndarray) -> None:
    rows, cols = cells[:, :, 0], cells[:, :, 1]
    off_map = (rows < 0) | (rows >= grid.height) | (cols < 0) | (cols >= grid.width)
    if off_map.any():
        agent, time = _first(off_map)
        cell = tuple(cells[agent, time].tolist())
        raise IllegalMoveError(f"agent {agent}: cell {cell} at time {time} is outside the {grid.height}x{grid.width} map",
                               agents=(agent,), time=time, cells=(cell,))
    blocked = grid.obstacles[rows, cols]
    if blocked.any():
        agent, time = _first(blocked)
        cell = tuple(cells[agent, time].tolist())
        raise IllegalMoveError(f"agent {agent}: cell {cell} at time {time} is an obstacle",
                               agents=(agent,), time=time, cells=(cell,))
    jumps = np.abs(np.diff(cells, axis=1)).sum(axis=2) > 1
    if jumps.any():
        agent, step = _first(jumps)
        a, b = tuple(cells[agent, step].tolist()), tuple(cells[agent, step + 1].tolist())
        raise IllegalMoveError(f"agent {agent}: jumps from {a} at time {step} to {b} at time {step + 1}",
                               agents=(agent,), time=step + 1, cells=(a, b))


class Conflict(NamedTuple):
    """A node or swap conflict between two AGVs, as :func:`find_conflicts` reports it."""

    kind: Literal["node", "swap"]  #: two AGVs in one cell, or two AGVs that swap cells
    time: int  #: the time of the node conflict, or the arrival time of the swap
    agents: tuple[int, int]  #: the two AGVs, in increasing order


def find_conflicts(flat: np.ndarray, active: Optional[np.ndarray] = None) -> list[Conflict]:
    """Every node and swap conflict of a multi-AGV trajectory, earliest first.

    The one conflict check of the package: :func:`validate_paths` raises on the first of a
    plan's, and the evaluation harness counts those of every executed episode.

    Args:
        flat: int ``(n, horizon)``: the flat cell index of every AGV at times ``0..horizon-1``.
        active: optional bool ``(n, horizon - 1)``: whether AGV ``i`` is on the map during the
            step from ``t`` to ``t + 1``. An AGV off the map (one that left at its goal with
            ``on_target="finish"``) takes no part in that step's swaps nor in the node
            conflicts at ``t + 1``. Default: every AGV is always on the map. Node conflicts at
            time 0 are checked among all AGVs.

    Returns:
        One :class:`Conflict` per pair of AGVs in conflict (``k`` AGVs in one cell make
        ``k (k - 1) / 2``), ordered by time, node conflicts before swaps at one time, then by
        cell (node) or first AGV (swap); so the first is the one a plan check names.
    """
    flat = np.asarray(flat, dtype=np.int64)
    n, horizon = flat.shape
    if active is None:
        active = np.ones((n, max(horizon - 1, 0)), dtype=bool)
    active = np.asarray(active, dtype=bool)
    n_cells = int(flat.max()) + 1 if flat.size else 1
    # An AGV counts in the node conflicts at t + 1 when it was on the map during the step to t + 1.
    present = np.concatenate([np.ones((n, 1), dtype=bool), active], axis=1)
    keyed = [((c.time, 0, int(flat[c.agents[0], c.time]), c.agents), c) for c in _node_conflicts(flat, present, n_cells)]
    keyed += [((c.time, 1, c.agents[0], c.agents), c) for c in _swap_conflicts(flat, active, n_cells)]
    return [conflict for _, conflict in sorted(keyed, key=lambda item: item[0])]


def _node_conflicts(flat: np.ndarray, present: np.ndarray, n_cells: int) -> list[Conflict]:
    """Pairs of AGVs present in one cell at one time."""
    n, horizon = flat.shape
    keys = (np.arange(horizon)[None, :] * n_cells + flat)[present]
    agent_ids = np.broadcast_to(np.arange(n)[:, None], flat.shape)[present]
    order = np.lexsort((agent_ids, keys))
    keys, agent_ids = keys[order], agent_ids[order]
    firsts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    sizes = np.diff(np.r_[firsts, len(keys)])
    conflicts = []
    for first, size in zip(firsts[sizes > 1].tolist(), sizes[sizes > 1].tolist()):
        group = agent_ids[first : first + size].tolist()
        time = int(keys[first] // n_cells)
        conflicts += [Conflict("node", time, (a, b)) for i, a in enumerate(group) for b in group[i + 1 :]]
    return conflicts


def _swap_conflicts(flat: np.ndarray, active: np.ndarray, n_cells: int) -> list[Conflict]:
    """Pairs of AGVs, both on the map during a step, that swap cells in it."""
    n, horizon = flat.shape
    if horizon < 2:
        return []
    src, dst = flat[:, :-1], flat[:, 1:]
    moving = (src != dst) & active
    steps = np.broadcast_to(np.arange(horizon - 1)[None, :], src.shape)[moving]
    agent_ids = np.broadcast_to(np.arange(n)[:, None], src.shape)[moving]
    forward = ((steps * n_cells + src[moving]) * n_cells + dst[moving])
    backward = ((steps * n_cells + dst[moving]) * n_cells + src[moving])
    conflicts = []
    for index in np.flatnonzero(np.isin(forward, backward)).tolist():
        agent = int(agent_ids[index])
        for partner in agent_ids[backward == forward[index]].tolist():
            if partner > agent:  # each swap is found from both sides; keep it once
                conflicts.append(Conflict("swap", int(steps[index]) + 1, (agent, partner)))
    return conflicts


def _check_conflicts(grid: GridMap, flat: np.ndarray) -> None:
    """Raise on the earliest node or swap conflict of the ``(n, horizon)`` flat-index plan."""
    conflicts = find_conflicts(flat)
    if not conflicts:
        return
    kind, time, (a, b) = conflicts[0]
    if kind == "node":
        cell = grid.cell(flat[a, time])
        raise NodeConflictError(f"agents {a} and {b} both occupy {cell} at time {time}",
                                agents=(a, b), time=time, cells=(cell,))
    cell_a, cell_b = grid.cell(flat[a, time - 1]), grid.cell(flat[b, time - 1])
    raise SwapConflictError(
        f"agents {a} and {b} swap cells {cell_a} and {cell_b} between times {time - 1} and {time}",
        agents=(a, b), time=time, cells=(cell_a, cell_b))


def _plan_cost(flat: np.ndarray, goals: np.ndarray) -> PlanCost:
    off_goal = flat != goals[:, None]
    horizon = flat.shape[1]
    # Cost = one past the last time off the goal; 0 for an AGV that never leaves it.
    last_off = horizon - 1 - np.argmax(off_goal[:, ::-1], axis=1)
    costs = np.where(off_goal.any(axis=1), last_off + 1, 0)
    return PlanCost(int(costs.max()), int(costs.sum()))


def _first(mask: np.ndarray) -> tuple[int, int]:
    """``(agent, time)`` of the earliest True entry of an ``(n, horizon)`` mask."""
    time = int(np.flatnonzero(mask.any(axis=0))[0])
    agent = int(np.flatnonzero(mask[:, time])[0])
    return agent, time
