"""The paper's four warehouse layouts (section 2.1, Figure 2) and their default tasks.

Each layout ships as a MovingAI ``.map`` file with its default task as a ``.scen`` file in
``sb3_agv/envs/layouts/``; ``tools/make_layouts.py`` is the script that generated them.

| name      | size    | obstacles    | AGVs | character                                        |
|-----------|---------|--------------|------|--------------------------------------------------|
| simple    | 20 x 20 | 96 (24%)     | 5    | 12 regular 2x4 shelf blocks in rows              |
| complex   | 20 x 20 | 96 (24%)     | 5    | irregular, scattered (seeded random shapes)      |
| large     | 30 x 30 | 216 (24%)    | 16   | irregular, scattered (seeded random shapes)      |
| congested | 31 x 31 | 480 (~50%)   | 16   | shelf where r % 3 != 0 and c % 5 != 0: 1-wide aisles |

Each layout has two tasks (``tools/make_layouts.py`` generated both):

* ``"paper"`` (the default, ``<name>.scen``): seeded random starts and goals chosen so that
  the optimal CBS makespan equals the paper's Table 3 (simple 22, complex 20, large 16,
  congested 13), LaCAM's makespan matches it too (22, 20, 18, 24: how much the AGVs get in
  each other's way), and the start-to-goal distance sums fit the paper's converged final
  rewards (simple: A* 90, Manhattan = A* for every AGV; complex: A* 73, Manhattan 65; large:
  A* 141 = Manhattan; congested: Manhattan 82). On complex, where the paper's Manhattan-reward
  learners all succeed, no AGV can be drawn into a dead-end pocket by Manhattan progress
  (:func:`sb3_agv.envs.distance.manhattan_lure` at most 2). No paper task has an AGV whose
  every shortest route another seals by parking on its goal first
  (:func:`sb3_agv.envs.distance.parking_traps`; asked of congested, whose first task had one).
* ``"crossed"`` (``<name>-crossed.scen``), the package's first default: starts on the left,
  goals on the right in crossed order, as in a pick-up / drop-off warehouse, so AGVs must
  cross each other's paths; longer and more crossed than the paper's (CBS makespan 27, 32,
  28, 26). Kept so that older results stay comparable.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.scenarios import Scenario, read_scen

#: Names of the paper's layouts, in the paper's order.
LAYOUTS = ("simple", "complex", "large", "congested")
#: Names of each layout's tasks; the first is the default.
TASKS = ("paper", "crossed")


@dataclass(frozen=True)
class Layout:
    """A named map with one of its tasks (``task_name``, one of :data:`TASKS`)."""

    name: str
    grid: GridMap
    task: Scenario
    task_name: str = "paper"

    @property
    def n_agents(self) -> int:
        """Number of AGVs in the default task."""
        return self.task.n_agents


@lru_cache(maxsize=None)
def load_layout(name: str, task: str = "paper") -> Layout:
    """Load one of :data:`LAYOUTS` with one of its :data:`TASKS` (default: the paper task).

    Raises:
        ValueError: for an unknown layout or task name (the known names are listed).
    """
    if name not in LAYOUTS:
        raise ValueError(f"unknown layout {name!r}; expected one of {', '.join(LAYOUTS)}")
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r} of layout {name!r}; expected one of {', '.join(TASKS)}")
    folder = resources.files("sb3_agv.envs") / "layouts"
    scen_name = f"{name}.scen" if task == "paper" else f"{name}-{task}.scen"
    with resources.as_file(folder / f"{name}.map") as map_path, resources.as_file(folder / scen_name) as scen_path:
        grid = GridMap.from_movingai(map_path)
        scenario = read_scen(scen_path)
    scenario.validate(grid)
    return Layout(name, grid, scenario, task)
