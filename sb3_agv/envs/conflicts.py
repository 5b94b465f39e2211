"""The priority-based conflict-resolution rule pool (paper section 3.1.5), as a pure function.

Conflict model (shared with the planners and validators): after a step no two AGVs occupy one
cell (node / occupancy conflict) and no two AGVs swapped cells (head-on conflict). Moving into
a cell that its occupant leaves in the same step (following) is allowed, and so is a rotation
of three or more AGVs along a cycle.

Rules, applied to the AGVs in priority order (highest first):

1. A move off the map, into an obstacle or into a ``blocked`` cell (a parked AGV, see
   ``on_target="stay"``) is never executed; the AGV takes its best valid alternative.
2. An AGV may not take a cell already claimed by a higher-priority AGV (node conflict), nor
   swap with one (head-on conflict); it takes its best-scored action that is safe.
3. If an AGV moved into a cell whose occupant, after all choices, cannot leave it (occupancy
   conflict), the move is withdrawn and the AGV stops; withdrawals cascade along the chain
   of followers.

So the higher-priority AGV keeps its intended action whenever that is feasible, and a
lower-priority AGV re-selects its best-scored safe action, which need not be stop.
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS, STOP

#: Event flags, per AGV: what its *intended* action ran into when the pool replaced it.
OBSTACLE = 1  #: the intended move leaves the map, enters an obstacle or a blocked (parked AGV's) cell
HEAD_ON = 2  #: the intended move swaps cells with a higher-priority AGV
NODE = 4  #: the intended cell is already claimed by a higher-priority AGV
OCCUPANCY = 8  #: the intended cell is held by an AGV that cannot leave it


class Resolution(NamedTuple):
    """Result of :func:`resolve_conflicts`; every array has shape ``(n,)``."""

    actions: np.ndarray  #: executed actions, int64
    intended: np.ndarray  #: best-scored action of each AGV, int64
    events: np.ndarray  #: bitwise OR of the event flags, uint8; 0 means no conflict

    @property
    def intervened(self) -> np.ndarray:
        """Boolean ``(n,)``: the rule pool replaced the AGV's intended action."""
        return self.actions != self.intended


def fallback_scores(actions: np.ndarray) -> np.ndarray:
    """Preference scores for AGVs that give one action instead of scores.

    The intended action ranks first, then stop, then the remaining moves in action order
    (up, down, left, right).

    Args:
        actions: int array ``(n,)`` with values in ``0..4``.

    Returns:
        float64 array ``(n, 5)``.
    """
    actions = np.asarray(actions, dtype=np.int64)
    scores = np.zeros((actions.size, N_ACTIONS))
    scores[:, STOP] = 1.0
    scores[np.arange(actions.size), actions] = 2.0
    return scores


def preference_order(scores: np.ndarray) -> np.ndarray:
    """Each AGV's actions from best to worst score, int64 ``(n, 5)``; ties go to the lower
    action index (the order in which :func:`resolve_conflicts` tries them)."""
    return np.argsort(-np.asarray(scores, dtype=np.float64), axis=1, kind="stable")


#: ``FALLBACK_ORDER[a]``: the preference order of :func:`fallback_scores` for intended action
#: ``a``, a tuple of five action indices (a lookup for the env's hot path, where most AGVs give
#: an action and no scores; rows of :func:`resolve_in_order`'s ``order``).
FALLBACK_ORDER = tuple(tuple(row) for row in preference_order(fallback_scores(np.arange(N_ACTIONS))).tolist())


def resolve_conflicts(
    move_table: np.ndarray,
    positions: np.ndarray,
    scores: np.ndarray,
    priority: Optional[Sequence[int]] = None,
    blocked: Optional[Sequence[int]] = None,
) -> Resolution:
    """Turn every AGV's preferences into a joint move with no node and no head-on conflict.

    Total (any input gives a valid joint move) and deterministic: score ties go to the lower
    action index.

    Args:
        move_table: ``GridMap.move_table``, shape ``(cells, 5)``: destination flat index of
            each action from each cell, -1 for an invalid move.
        positions: distinct flat cell indices of the AGVs, shape ``(n,)``.
        scores: preference scores, shape ``(n, 5)``, higher is better; the intended action
            is each row's argmax.
        priority: agent indices from highest to lowest priority, each of ``0..n-1`` once;
            default ``0, 1, ..., n-1`` (AGV i outranks AGV j when i < j).
        blocked: flat indices of cells no AGV may enter, treated like obstacles (the cells of
            parked AGVs under ``on_target="stay"``, which are not among ``positions``);
            default none.

    Returns:
        :class:`Resolution` with executed actions, intended actions and event flags.

    Raises:
        ValueError: two AGVs on one cell, or a ``priority`` that is not an order of all AGVs.
    """
    return resolve_in_order(move_table, positions, preference_order(scores), priority, blocked)


def resolve_in_order(
    move_table: np.ndarray,
    positions: np.ndarray,
    order: np.ndarray,
    priority: Optional[Sequence[int]] = None,
    blocked: Optional[Sequence[int]] = None,
) -> Resolution:
    """:func:`resolve_conflicts` given each AGV's actions from best to worst instead of the
    scores: ``order`` is an int array ``(n, 5)`` (:func:`preference_order` of the scores) or
    ``n`` rows of five ints (e.g. :data:`FALLBACK_ORDER` rows); the other arguments and the
    result are those of :func:`resolve_conflicts`."""
    positions = np.asarray(positions, dtype=np.int64)
    n = positions.size
    options = move_table[positions].tolist()
    pos = positions.tolist()
    prefs_list = order.tolist() if isinstance(order, np.ndarray) else order
    first_choice = [row[0] for row in prefs_list]
    occupant = dict(zip(pos, range(n)))
    if len(occupant) < n:
        raise ValueError(f"two AGVs share a cell: positions {pos}")
    if priority is not None:
        priority = [int(agent) for agent in priority]
        if sorted(priority) != list(range(n)):
            raise ValueError(f"priority must order each of the {n} AGVs once, got {priority}")
    claimed: dict[int, int] = {}
    dest = [-1] * n
    chosen = [STOP] * n
    events = [0] * n
    forced: list[int] = []
    walls = set() if blocked is None else set(np.asarray(blocked, dtype=np.int64).ravel().tolist())
    walls.add(-1)  # the move table's destination of an invalid move

    for agent in range(n) if priority is None else priority:
        here, row = pos[agent], options[agent]
        flag = 0  # what the first (intended) action ran into
        for action in prefs_list[agent]:
            target = row[action]
            if target in walls:
                flag = flag or OBSTACLE
            elif target in claimed:
                flag = flag or NODE
            else:
                other = occupant.get(target)
                if other is None or other == agent or dest[other] != here:
                    dest[agent] = target
                    chosen[agent] = action
                    claimed[target] = agent
                    break
                flag = flag or HEAD_ON
        else:
            # Boxed in with its own cell claimed by a mover: it stays, and the mover withdraws.
            dest[agent] = here
            forced.append(agent)
        if flag:
            events[agent] = flag

    # Rule 3: withdraw every move into a cell whose occupant stays, cascading backwards.
    while forced:
        stayer = forced.pop()
        mover = claimed.get(pos[stayer])
        if mover is None or mover == stayer:
            continue
        if chosen[mover] == first_choice[mover]:
            events[mover] |= OCCUPANCY
        dest[mover], chosen[mover] = pos[mover], STOP
        forced.append(mover)
    # An AGV that ends up doing what it intended (a stay kept after withdrawals) met no conflict.
    for agent, flag in enumerate(events):
        if flag and chosen[agent] == first_choice[agent]:
            events[agent] = 0
    return Resolution(np.fromiter(chosen, np.int64, n), np.fromiter(first_choice, np.int64, n),
                      np.fromiter(events, np.uint8, n))
