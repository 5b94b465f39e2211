"""Pictures of the warehouse: ANSI text and RGB frames. Pure functions of the state."""

from __future__ import annotations

import numpy as np

from sb3_agv.envs.grid import GridMap

_FREE = np.array([245, 245, 245], dtype=np.uint8)
_OBSTACLE = np.array([40, 40, 40], dtype=np.uint8)


def agent_colors(n_agents: int) -> np.ndarray:
    """A distinct RGB colour per AGV, uint8 array ``(n, 3)`` (evenly spaced hues)."""
    hues = np.arange(n_agents) / max(n_agents, 1)
    h6 = hues * 6.0
    sector = np.floor(h6).astype(int) % 6
    frac = h6 - np.floor(h6)
    value, sat = 0.9, 0.75
    p, q, t = value * (1 - sat), value * (1 - sat * frac), value * (1 - sat * (1 - frac))
    table = np.stack(
        [
            np.select([sector == k for k in range(6)], [value, q, p, p, t, value]),
            np.select([sector == k for k in range(6)], [t, value, value, q, p, p]),
            np.select([sector == k for k in range(6)], [p, p, t, value, value, q]),
        ],
        axis=1,
    )
    return (table * 255).astype(np.uint8)


def render_ansi(grid: GridMap, positions, goals, active=None) -> str:
    """Text picture: ``@`` obstacle, ``.`` free, AGV ``k`` as its number, an empty goal of
    AGV ``k`` as ``g`` + number. Cells are padded to a common width.

    Args:
        grid: the map.
        positions: ``(row, col)`` of each AGV.
        goals: ``(row, col)`` of each AGV's goal.
        active: optional booleans; inactive AGVs (finished and removed) are not drawn.
    """
    n = len(positions)
    active = [True] * n if active is None else list(active)
    width = max(2, len(str(max(n - 1, 0))) + 1)
    cells = [["@" if grid.obstacles[r, c] else "." for c in range(grid.width)] for r in range(grid.height)]
    for agent, (r, c) in enumerate(goals):
        if active[agent]:
            cells[r][c] = f"g{agent}"
    for agent, (r, c) in enumerate(positions):
        if active[agent]:
            cells[r][c] = str(agent)
    return "\n".join(" ".join(cell.rjust(width) for cell in row) for row in cells)


def render_rgb(grid: GridMap, positions, goals, active=None, cell_size: int = 16) -> np.ndarray:
    """RGB frame, uint8 array ``(height * cell_size, width * cell_size, 3)``: obstacles dark,
    each AGV a filled square in its colour, its goal a hollow square in the same colour."""
    n = len(positions)
    active = [True] * n if active is None else list(active)
    base = np.where(grid.obstacles[..., None], _OBSTACLE, _FREE)
    frame = np.repeat(np.repeat(base, cell_size, axis=0), cell_size, axis=1)
    colors = agent_colors(n)
    border = max(1, cell_size // 8)
    for agent in range(n):
        if not active[agent]:
            continue
        r, c = goals[agent]
        block = frame[r * cell_size : (r + 1) * cell_size, c * cell_size : (c + 1) * cell_size]
        block[:border], block[-border:], block[:, :border], block[:, -border:] = (colors[agent],) * 4
        r, c = positions[agent]
        inset = cell_size // 5
        frame[r * cell_size + inset : (r + 1) * cell_size - inset, c * cell_size + inset : (c + 1) * cell_size - inset] = colors[agent]
    return frame
