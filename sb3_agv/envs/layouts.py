"""The paper's four warehouse layouts (section 2.1, Figure 2) and their default tasks.

Each layout ships as a MovingAI ``.map`` file with its default task as a ``.scen`` file in
``sb3_agv/envs/layouts/``; ``tools/make_layouts.py`` is the script that generated them.

| name      | size    | obstacles    | AGVs | character                                        |
|-----------|---------|--------------|------|--------------------------------------------------|
| simple    | 20 x 20 | 96 (24%)     | 5    | 12 regular 2x4 shelf blocks in rows              |
| complex   | 20 x 20 | 96 (24%)     | 5    | irregular, scattered (seeded random shapes)      |
| large     | 30 x 30 | 216 (24%)    | 16   | irregular, scattered (seeded random shapes)      |
| congested | 31 x 31 | 480 (~50%)   | 16   | shelf where r % 3 != 0 and c % 5 != 0: 1-wide aisles |

The default tasks put the starts on the left and the goals on the right in crossed order, as
in a pick-up / drop-off warehouse, so AGVs must cross each other's paths.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.scenarios import Scenario, read_scen

#: Names of the paper's layouts, in the paper's order.
LAYOUTS = ("simple", "complex", "large", "congested")


@dataclass(frozen=True)
class Layout:
    """A named map with its default task."""

    name: str
    grid: GridMap
    task: Scenario

    @property
    def n_agents(self) -> int:
        """Number of AGVs in the default task."""
        return self.task.n_agents


@lru_cache(maxsize=None)
def load_layout(name: str) -> Layout:
    """Load one of :data:`LAYOUTS` with its default task.

    Raises:
        ValueError: for an unknown name (the known names are listed).
    """
    if name not in LAYOUTS:
        raise ValueError(f"unknown layout {name!r}; expected one of {', '.join(LAYOUTS)}")
    folder = resources.files("sb3_agv.envs") / "layouts"
    with resources.as_file(folder / f"{name}.map") as map_path, resources.as_file(folder / f"{name}.scen") as scen_path:
        grid = GridMap.from_movingai(map_path)
        task = read_scen(scen_path)
    task.validate(grid)
    return Layout(name, grid, task)
