"""Exploration for QMIX: the linear epsilon schedule and the A*-distance guidance G.

The paper's action selection (section 3.3) is epsilon-greedy over guided scores::

    a_i = random action                               with probability epsilon
    a_i = argmax_a  Q_i(tau_i, a) + G(p_i, a)         otherwise

    G(p_i, a) = eta * (d_t - d_{t+1}(a)) / max(1, d_t)

where ``d_t`` is the A*-distance from AGV i's cell to its goal and ``d_{t+1}(a)`` the
A*-distance from the cell that action ``a`` leads to. G is positive for moves that bring the
AGV closer, negative for moves away and zero for stop (and for blocked moves, which leave the
AGV where it is). Its size is at most ``eta`` and shrinks as ``1 / d_t`` far from the goal, so
it breaks ties between similar Q-values rather than overriding clear ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from sb3_agv.envs.actions import N_ACTIONS, STOP


@dataclass(frozen=True)
class LinearEpsilon:
    """Epsilon that falls linearly per episode, as in the paper's Table 1.

    ``epsilon(k) = max(final, initial - decay * k)`` for the ``k``-th training episode
    (``k = 0`` for the first).

    Args:
        initial: epsilon of the first episode (Table 1: 1.0).
        decay: decrease per episode (Table 1: 0.5e-3, so epsilon would reach 0 after 2000
            episodes).
        final: floor. The paper does not give one; 0.05 keeps a little exploration in long
            runs and is reached at episode 1900 with the Table 1 values.

    Raises:
        ValueError: if a value is outside [0, 1], ``decay`` is negative or ``final > initial``.
    """

    initial: float = 1.0
    decay: float = 0.5e-3
    final: float = 0.05

    def __post_init__(self):
        for name in ("initial", "final"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"exploration {name} epsilon must be in [0, 1], got {value}")
        if self.decay < 0:
            raise ValueError(f"exploration decay must be >= 0, got {self.decay}")
        if self.final > self.initial:
            raise ValueError(f"final epsilon {self.final} is above the initial epsilon {self.initial}")

    def __call__(self, episode) -> np.ndarray:
        """Epsilon of episode index ``episode`` (an int or an int array), as float64."""
        return np.maximum(self.final, self.initial - self.decay * np.asarray(episode, dtype=np.float64))


def guidance(action_distances: np.ndarray, eta: float) -> np.ndarray:
    """The guiding function G for every agent and action (paper equation in section 3.3).

    Args:
        action_distances: int array ``(n, 5)``, the distance to each agent's goal from the
            cell each action leads to, as returned by
            :meth:`sb3_agv.envs.WarehouseEnv.action_distances` (on the env's distance map) or
            :meth:`sb3_agv.envs.DistanceOracle.action_distances`. The stop column is the
            current distance ``d_t``.
        eta: the guiding coefficient (Table 1: 0.1).

    Returns:
        float64 array ``(n, 5)``: ``eta * (d_t - d_{t+1}(a)) / max(1, d_t)``.
    """
    distances = np.asarray(action_distances, dtype=np.float64)
    if distances.ndim != 2 or distances.shape[1] != N_ACTIONS:
        raise ValueError(f"action_distances must have shape (n, {N_ACTIONS}), got {distances.shape}")
    current = distances[:, STOP : STOP + 1]
    return eta * (current - distances) / np.maximum(1.0, current)


def available_actions(move_table: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Which actions keep each AGV on the map and off obstacles (stop always does).

    This is the static part of the permissible action set: an AGV knows it from the map
    and its own cell (its field of view shows the obstacles next to it). Conflicts with
    other AGVs are left to the rule pool.

    Args:
        move_table: ``GridMap.move_table``, ``(cells, 5)``, -1 for an invalid move.
        positions: flat cells of the AGVs, ``(n,)``.

    Returns:
        bool array ``(n, 5)``.
    """
    return move_table[np.asarray(positions, dtype=np.int64)] >= 0


def epsilon_greedy(
    scores: np.ndarray,
    epsilon: np.ndarray,
    rng: np.random.Generator,
    available: Optional[np.ndarray] = None,
) -> np.ndarray:
    """Pick each row's best-scored action, or a uniformly random one with probability epsilon.

    Args:
        scores: float array ``(..., 5)``: Q-values, or Q-values plus guidance.
        epsilon: exploration probability, broadcastable to ``scores.shape[:-1]``.
        rng: the random generator (the same draws for every call of the same shape, so runs
            are reproducible).
        available: optional bool array like ``scores``; both the greedy and the random
            choice are then restricted to available actions (each row needs one).

    Returns:
        int64 array ``scores.shape[:-1]``. Ties in the greedy part go to the lower action index.
    """
    shape = scores.shape[:-1]
    explore = rng.random(shape) < epsilon
    keys = rng.random(scores.shape)
    if available is None:
        greedy = np.argmax(scores, axis=-1)
    else:
        greedy = np.argmax(np.where(available, scores, -np.inf), axis=-1)
        keys = np.where(available, keys, -1.0)
    random_actions = np.argmax(keys, axis=-1)
    return np.where(explore, random_actions, greedy).astype(np.int64)
