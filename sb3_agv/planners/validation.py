"""Check a multi-AGV plan against the shared conflict model and measure its cost.

The conflict model is the env's (see :mod:`sb3_agv.envs.conflicts`): no two AGVs in one cell
at one time (node conflict) and no two AGVs swapping cells in one step (head-on conflict);
following an AGV into the cell it leaves, and rotations of three or more AGVs, are allowed.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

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


class PlanCost(NamedTuple):
    """Cost of a valid plan. An AGV's cost is the time it last arrives at its goal and stays."""

    makespan: int  #: the largest AGV cost
    sum_of_costs: int  #: the sum of the AGV costs


def validate_paths(
    grid: GridMap, starts: Sequence[Cell], goals: Sequence[Cell], paths: Sequence[Sequence[Cell]]
) -> PlanCost:
    """Check a plan and return its makespan and sum of costs.

    A path shorter than the longest one is read as its AGV staying at its last cell.

    Args:
        grid: the map.
        starts: start cell of each AGV, ``(row, col)``.
        goals: goal cell of each AGV, ``(row, col)``.
        paths: one path per AGV, each a sequence of ``(row, col)`` cells from time 0.

    Returns:
        :class:`PlanCost`.

    Raises:
        InvalidPlanError: the wrong number of paths or an empty path.
        EndpointError: a path that does not start at its start or end at its goal.
        IllegalMoveError: a cell off the map or on an obstacle, or a jump.
        NodeConflictError, SwapConflictError: the earliest conflict in time (node before
            swap at the same time); the message names the agents, the time and the cells.
    """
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
    return _plan_cost(flat, np.array([grid.index(g) for g in goals], dtype=np.int64))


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


def _check_conflicts(grid: GridMap, flat: np.ndarray) -> None:
    """Find the earliest node or swap conflict in the ``(n, horizon)`` flat-index plan."""
    n_cells = grid.height * grid.width
    node = _first_node_conflict(flat, n_cells)
    swap = _first_swap_conflict(flat, n_cells)
    if node is not None and (swap is None or node[0] <= swap[0]):
        time, a, b = node
        cell = grid.cell(flat[a, time])
        raise NodeConflictError(f"agents {a} and {b} both occupy {cell} at time {time}",
                                agents=(a, b), time=time, cells=(cell,))
    if swap is not None:
        time, a, b = swap
        cell_a, cell_b = grid.cell(flat[a, time - 1]), grid.cell(flat[b, time - 1])
        raise SwapConflictError(
            f"agents {a} and {b} swap cells {cell_a} and {cell_b} between times {time - 1} and {time}",
            agents=(a, b), time=time, cells=(cell_a, cell_b))


def _first_node_conflict(flat: np.ndarray, n_cells: int):
    """``(time, agent_a, agent_b)`` of the earliest node conflict, or None."""
    n, horizon = flat.shape
    keys = (np.arange(horizon)[None, :] * n_cells + flat).ravel(order="F")  # time-major order
    order = np.argsort(keys, kind="stable")
    duplicate = np.flatnonzero(keys[order][1:] == keys[order][:-1])
    if duplicate.size == 0:
        return None
    first = order[duplicate[0]], order[duplicate[0] + 1]
    time = int(first[0] // n)
    agents = sorted(int(k % n) for k in first)
    return time, agents[0], agents[1]


def _first_swap_conflict(flat: np.ndarray, n_cells: int):
    """``(arrival time, agent_a, agent_b)`` of the earliest swap, or None."""
    n, horizon = flat.shape
    if horizon < 2:
        return None
    src, dst = flat[:, :-1], flat[:, 1:]
    moving = src != dst
    steps = np.broadcast_to(np.arange(horizon - 1)[None, :], src.shape)
    agents = np.broadcast_to(np.arange(n)[:, None], src.shape)
    forward = (steps * n_cells + src) * n_cells + dst
    backward = (steps * n_cells + dst) * n_cells + src
    fwd, bwd, stp, agt = forward[moving], backward[moving], steps[moving], agents[moving]
    hit = np.isin(fwd, bwd)
    if not hit.any():
        return None
    candidates = np.flatnonzero(hit)
    first = candidates[np.argmin(stp[candidates])]
    partner = agt[np.flatnonzero(fwd == bwd[first])[0]]
    pair = sorted((int(agt[first]), int(partner)))
    return int(stp[first]) + 1, pair[0], pair[1]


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
