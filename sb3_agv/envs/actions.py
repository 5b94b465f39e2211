"""The action set shared by the env, the planners and the learners.

Actions follow the paper's order (section 3.1.3). This module holds the one table of move
offsets in the package; everything that moves an AGV reads it.
"""

from __future__ import annotations

import numpy as np

UP, DOWN, LEFT, RIGHT, STOP = range(5)
N_ACTIONS = 5
ACTION_NAMES = ("up", "down", "left", "right", "stop")

#: ``MOVES[a]`` is the ``(d_row, d_col)`` of action ``a``; row 0 is the top row.
MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)], dtype=np.int64)
MOVES.setflags(write=False)


def _joining_actions(cells: np.ndarray, next_cells: np.ndarray) -> np.ndarray:
    """The action joining each ``(row, col)`` pair of ``cells (n, 2)`` to ``next_cells (n, 2)``; -1 where none does."""
    match = ((next_cells - cells)[:, None, :] == MOVES[None]).all(axis=2)
    return np.where(match.any(axis=1), match.argmax(axis=1), -1)


def actions_between(cells, next_cells, active=None) -> np.ndarray:
    """The action that moves each AGV from its cell to its (4-adjacent or equal) next cell.

    Args:
        cells: int ``(n, 2)``, each AGV's ``(row, col)``.
        next_cells: int ``(n, 2)``, each AGV's ``(row, col)`` one step later.
        active: optional bool ``(n,)``; inactive AGVs (finished, off the map) get ``STOP``
            whatever their cells.

    Returns:
        int64 ``(n,)`` actions.

    Raises:
        ValueError: if an active AGV's two cells are neither equal nor 4-adjacent (naming the
            first such agent by its index).
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    next_cells = np.asarray(next_cells, dtype=np.int64).reshape(-1, 2)
    actions = _joining_actions(cells, next_cells)
    if active is not None:
        actions = np.where(active, actions, STOP)
    bad = np.flatnonzero(actions < 0)
    if bad.size:
        agent = int(bad[0])
        raise ValueError(
            f"agent {agent} moved from cell {tuple(cells[agent].tolist())} to {tuple(next_cells[agent].tolist())}, "
            "which no single action joins"
        )
    return actions.astype(np.int64)


def action_between(cell, next_cell) -> int:
    """The action that moves an AGV from ``cell`` to the 4-adjacent (or equal) ``next_cell``.

    The one-AGV case of :func:`actions_between`; cells are ``(row, col)``.

    Raises:
        ValueError: if the two cells are neither equal nor 4-adjacent.
    """
    action = int(_joining_actions(np.asarray([cell], dtype=np.int64), np.asarray([next_cell], dtype=np.int64))[0])
    if action < 0:
        raise ValueError(f"cells {tuple(cell)} and {tuple(next_cell)} are not adjacent: no single action joins them")
    return action
