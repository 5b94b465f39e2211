"""Regenerate the four paper layouts and their default tasks in sb3_agv/envs/layouts/.

Run from the repository root: ``python tools/make_layouts.py``. The output is deterministic;
the committed files are its output. The large task spreads its 16 AGVs over the map's
height: packed into one block behind a single-cell gap, the task was out of reach of
optimal CBS. ``complex`` and ``large`` place random rectangular shelf
pieces from a fixed seed, keeping only placements that leave the free cells connected, until
the obstacle count is exact.
"""

from pathlib import Path

import numpy as np

from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.scenarios import Scenario, write_scen

OUT = Path(__file__).resolve().parents[1] / "sb3_agv" / "envs" / "layouts"
PIECES = [(1, 1), (1, 2), (2, 1), (2, 2), (1, 3), (3, 1), (2, 3), (3, 2), (1, 4), (4, 1)]


def simple_obstacles() -> np.ndarray:
    """12 shelf blocks of 2 x 4 in four rows of three."""
    obstacles = np.zeros((20, 20), dtype=bool)
    for r0 in (2, 7, 12, 17):
        for c0 in (2, 8, 14):
            obstacles[r0 : r0 + 2, c0 : c0 + 4] = True
    return obstacles


def congested_obstacles() -> np.ndarray:
    """Shelf where r % 3 != 0 and c % 5 != 0: 480 obstacles, one-cell-wide aisles."""
    rows, cols = np.mgrid[0:31, 0:31]
    return (rows % 3 != 0) & (cols % 5 != 0)


def irregular_obstacles(height: int, width: int, n_obstacles: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obstacles = np.zeros((height, width), dtype=bool)
    while obstacles.sum() < n_obstacles:
        rows, cols = PIECES[rng.integers(len(PIECES))]
        r0, c0 = rng.integers(0, height - rows + 1), rng.integers(0, width - cols + 1)
        candidate = obstacles.copy()
        candidate[r0 : r0 + rows, c0 : c0 + cols] = True
        if candidate.sum() <= n_obstacles and GridMap(candidate).is_connected():
            obstacles = candidate
    return obstacles


def nearest_free_cells(grid: GridMap, wishes: list) -> tuple:
    """For each wished cell in turn, the nearest (Manhattan) free cell not yet taken."""
    taken: list = []
    for wish in wishes:
        options = [c for c in grid.free_cells() if c not in taken]
        taken.append(min(options, key=lambda c: abs(c[0] - wish[0]) + abs(c[1] - wish[1])))
    return tuple(taken)


def main() -> None:
    spread = [round(k * 29 / 15) for k in range(16)]  # 16 rows spread over the height
    layouts = {
        "simple": (simple_obstacles(), [(r, 0) for r in (5, 7, 9, 11, 13)], [(r, 19) for r in (13, 11, 9, 7, 5)]),
        "complex": (
            irregular_obstacles(20, 20, 96, seed=7),
            [(r, 0) for r in (5, 7, 9, 11, 13)],
            [(r, 19) for r in (13, 11, 9, 7, 5)],
        ),
        "large": (
            irregular_obstacles(30, 30, 216, seed=11),
            [(r, 8) for r in spread],
            [(spread[k ^ 1], 21) for k in range(16)],  # neighbours swap rows, so their paths cross
        ),
        "congested": (
            congested_obstacles(),
            [(r, c) for r in (9, 12, 15, 18) for c in (6, 7, 8, 9)],
            [(r, c) for r in (18, 15, 12, 9) for c in (21, 22, 23, 24)],
        ),
    }
    for name, (obstacles, start_wishes, goal_wishes) in layouts.items():
        grid = GridMap(obstacles)
        task = Scenario(nearest_free_cells(grid, start_wishes), nearest_free_cells(grid, goal_wishes))
        task.validate(grid)
        oracle = DistanceOracle(grid)
        lengths = [oracle.distance(s, g) for s, g in task.pairs]
        print(f"{name}: {grid!r}, {task.n_agents} AGVs, start-goal distances {lengths}")
        (OUT / f"{name}.map").write_text(grid.to_movingai())
        (OUT / f"{name}.scen").write_text(write_scen(task, grid, f"{name}.map"))


if __name__ == "__main__":
    main()
