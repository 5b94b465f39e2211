"""Pictures of an evaluated episode (matplotlib with the Agg backend: files only, no display):
the routes every AGV took, as a 2D map and as a 3D space-time trajectory.

``sb3-agv solve --plot`` and the report's route figures draw with these.
"""

from __future__ import annotations

from os import PathLike
from typing import Sequence, Union

import matplotlib

matplotlib.use("Agg")  # before pyplot: files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from sb3_agv.envs.grid import Cell, GridMap  # noqa: E402
from sb3_agv.envs.render import agent_colors  # noqa: E402

#: Resolution of the PNG files, dots per inch.
DPI = 120


def draw_map(ax, grid: GridMap) -> None:
    """Draw ``grid`` on the matplotlib axes ``ax``: obstacles dark, a light line between
    cells, row 0 at the top."""
    ax.imshow(grid.obstacles, cmap="Greys", vmin=0, vmax=1.4, origin="upper", interpolation="nearest")
    ax.set_xticks(np.arange(0, grid.width, 5))
    ax.set_yticks(np.arange(0, grid.height, 5))
    ax.set_xticks(np.arange(-0.5, grid.width, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, grid.height, 1), minor=True)
    ax.grid(which="minor", color="lightgray", lw=0.3)
    ax.tick_params(which="minor", length=0)
    ax.set_xlabel("column")
    ax.set_ylabel("row")


def draw_task(ax, starts: Sequence[Cell], goals: Sequence[Cell], colors: np.ndarray) -> None:
    """Mark every AGV's start (○) and goal (★) on ``ax``.

    Args:
        ax: matplotlib axes drawn by :func:`draw_map`.
        starts, goals: ``(row, col)`` per AGV.
        colors: RGB in [0, 1], ``(n, 3)``, one row per AGV.
    """
    for agent, ((sr, sc), (gr, gc)) in enumerate(zip(starts, goals)):
        ax.plot(sc, sr, "o", ms=7, color=colors[agent], mec="black", mew=0.6)
        ax.plot(gc, gr, "*", ms=11, color=colors[agent], mec="black", mew=0.6)


def plot_routes(grid: GridMap, rollout: dict, title: str, path: Union[str, PathLike]) -> Union[str, PathLike]:
    """2D route map and 3D space-time trajectory of one episode.

    Args:
        grid: the map.
        rollout: ``starts``, ``goals`` and ``paths`` (one list of ``[row, col]`` per AGV and
            time step), as in a run's ``rollout.json``.
        title: the figure title.
        path: the PNG file to write.

    Returns:
        ``path``.
    """
    paths = [np.asarray(p, dtype=np.float64) for p in rollout["paths"]]
    colors = agent_colors(len(paths)) / 255.0
    fig = plt.figure(figsize=(13, 6))
    ax2d = fig.add_subplot(1, 2, 1)
    draw_map(ax2d, grid)
    for agent, cells in enumerate(paths):
        # Small per-AGV offsets keep overlapping routes apart.
        offset = (agent - (len(paths) - 1) / 2) * min(0.35 / max(len(paths), 1), 0.08)
        ax2d.plot(cells[:, 1] + offset, cells[:, 0] + offset, "-", color=colors[agent], lw=2, alpha=0.9)
    draw_task(ax2d, rollout["starts"], rollout["goals"], colors)
    ax2d.set_title("2D routes (○ start, ★ goal)")
    ax2d.legend(
        handles=[Patch(color=colors[a], label=f"AGV {a}") for a in range(len(paths))],
        fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), ncol=1 + len(paths) // 17,
    )

    ax3d = fig.add_subplot(1, 2, 2, projection="3d")
    rows, cols = np.nonzero(grid.obstacles)
    marker_size = 1500 / max(grid.height, grid.width)  # squares about one cell wide on the floor
    ax3d.scatter(cols, rows, np.zeros(rows.size), marker="s", s=marker_size, color="dimgray", alpha=0.6, depthshade=False)
    for agent, (cells, (goal_row, goal_col)) in enumerate(zip(paths, rollout["goals"])):
        times = np.arange(len(cells))
        ax3d.plot(cells[:, 1], cells[:, 0], times, color=colors[agent], lw=1.8)
        ax3d.scatter([cells[0, 1]], [cells[0, 0]], [0], marker="o", s=25, color=colors[agent], edgecolor="black")
        ax3d.scatter([goal_col], [goal_row], [times[-1]], marker="*", s=60, color=colors[agent], edgecolor="black")
    ax3d.set_xlim(-0.5, grid.width - 0.5)
    ax3d.set_ylim(grid.height - 0.5, -0.5)  # row 0 at the back, as on the map
    ax3d.set_xlabel("column")
    ax3d.set_ylabel("row")
    ax3d.set_zlabel("time step")
    ax3d.set_title("3D space-time trajectories (★ goal at the last step)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
