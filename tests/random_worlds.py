"""Random maps for the property tests of fleets that drive random tasks."""

from typing import Optional

import numpy as np

from sb3_agv.envs import GridMap


def random_grid(seed: int, n_agents: int) -> Optional[GridMap]:
    """A map of 3-8 x 3-8 cells, each an obstacle with probability 0.25, drawn from ``seed``;
    None where no connected region has room for ``n_agents`` AGVs and one more cell (a random
    task, and with ``on_target="restart"`` a delivered AGV's next goal, need it)."""
    rng = np.random.default_rng(seed)
    height, width = rng.integers(3, 9, size=2)
    grid = GridMap(rng.random((height, width)) < 0.25)
    if grid.n_free == 0 or np.bincount(grid.components()[~grid.obstacles]).max() <= n_agents:
        return None
    return grid
