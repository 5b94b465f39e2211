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


def action_between(cell, next_cell) -> int:
    """The action that moves an AGV from ``cell`` to the 4-adjacent (or equal) ``next_cell``.

    Raises:
        ValueError: if the two cells are neither equal nor 4-adjacent.
    """
    delta = (next_cell[0] - cell[0], next_cell[1] - cell[1])
    for action, move in enumerate(MOVES.tolist()):
        if delta == tuple(move):
            return action
    raise ValueError(f"cells {tuple(cell)} and {tuple(next_cell)} are not adjacent: no single action joins them")
