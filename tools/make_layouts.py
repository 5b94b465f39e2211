"""Regenerate the four paper layouts and their tasks in sb3_agv/envs/layouts/.

Run from the repository root: ``python tools/make_layouts.py`` (add ``--search`` to redo the
task search from candidate 0 instead of starting at the recorded :data:`FIRST_MATCH`). The
output is deterministic; the committed files are its output.

Maps: ``complex`` and ``large`` place random rectangular shelf pieces from a fixed seed,
keeping only placements that leave the free cells connected, until the obstacle count is
exact; ``simple`` and ``congested`` are regular.

Each layout has two tasks:

* ``<name>.scen``, the paper task (the default): seeded random ``(start, goal)`` pairs drawn
  until the task reproduces the paper's Table 3 (optimal CBS makespan 22 / 20 / 16 / 13,
  LaCAM makespan 22 / 20 / 18 / 24) and the start-to-goal distance sums implied by the
  paper's converged final rewards, on complex no AGV with a Manhattan lure above 2, and on
  congested no AGV that another seals in by parking on its goal (see :data:`PAPER_TASKS`).
  Candidate ``k`` of a layout is drawn from ``numpy.random.default_rng([TASK_SEED, layout
  number, k])``; the first one that meets every target is kept.
* ``<name>-crossed.scen``, the task the package shipped first: starts on the left, goals on
  the right in crossed order, so AGVs must cross each other's paths (longer and more crossed
  than the paper's; kept so that older results stay comparable). The large task spreads its
  16 AGVs over the map's height: packed into one block behind a single-cell gap, it was out
  of reach of optimal CBS.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Optional

import numpy as np

from sb3_agv.envs.distance import DistanceOracle, manhattan_lure, parking_traps
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.scenarios import Scenario, write_scen
from sb3_agv.planners import CBS, LaCAM, PlanningFailed

OUT = Path(__file__).resolve().parents[1] / "sb3_agv" / "envs" / "layouts"
PIECES = [(1, 1), (1, 2), (2, 1), (2, 2), (1, 3), (3, 1), (2, 3), (3, 2), (1, 4), (4, 1)]
TASK_SEED = 2026  #: root seed of the paper-task search


@dataclass(frozen=True)
class TaskSpec:
    """The targets of one layout's paper task.

    Attributes:
        n_agents: fleet size (paper section 4.1).
        makespan: optimal CBS makespan, Table 3 (met exactly).
        lacam_makespan: LaCAM's makespan, Table 3.
        lacam_tolerance: how far LaCAM's makespan may miss it (0 everywhere today; an exact
            24 on congested is rare: candidate 2635 is the first).
        astar_sum: sum over AGVs of the start-to-goal A*-distance, or None for no target.
        manhattan_sum: sum of the start-to-goal Manhattan distances.
        tolerance: how far each sum may miss its target.
        exact_manhattan: every AGV's Manhattan distance equals its A*-distance.
        min_distance: shortest start-to-goal A*-distance drawn.
        max_distances: an AGV's longest A*-distance is drawn from these (uniformly).
        max_lure: the largest :func:`~sb3_agv.envs.distance.manhattan_lure` an AGV may have
            (None: any). Complex has 2: the paper's Manhattan-reward learners (QMIX, VDN,
            MAPPO) all solve its complex task, so no AGV there is drawn into a pocket by
            Manhattan progress; on our first complex task one was (lure 8) and every
            Manhattan learner failed it (docs/paper_fidelity.md).
        no_parking_traps: the task may hold no :func:`~sb3_agv.envs.distance.parking_traps`
            pair (an AGV whose every shortest route is sealed once another parks on its goal).
            Congested has it: on our first congested task one AGV was so trapped, and every
            learner and the no-learning control failed on it, where the paper's A*-QMIX
            solves congested (docs/paper_fidelity.md). The other three tasks have no trap
            without being asked (tests/test_planners.py checks all four).
    """

    n_agents: int
    makespan: int
    lacam_makespan: int
    lacam_tolerance: int
    astar_sum: Optional[int]
    manhattan_sum: int
    tolerance: int
    exact_manhattan: bool
    min_distance: int
    max_distances: tuple[int, ...]
    max_lure: Optional[int] = None
    no_parking_traps: bool = False


#: Final reward ~= sum of start distances + n - 0.01 * sum of costs (r4 telescopes), so the
#: paper's converged rewards (simple 93.4 for every arm; complex 76.2 with A*-rewards, 68.3
#: with Manhattan ones; large 154.4 / 154.3; congested ~104-109 with Manhattan rewards) give
#: the distance sums below.
PAPER_TASKS = {
    "simple": TaskSpec(5, 22, 22, 0, 89, 89, 1, True, 12, (22,)),
    "complex": TaskSpec(5, 20, 20, 0, 72, 64, 1, False, 8, (20,), max_lure=2),
    "large": TaskSpec(16, 16, 18, 0, 140, 140, 1, True, 3, (16,)),
    "congested": TaskSpec(16, 13, 24, 0, None, 82, 1, False, 1, (5, 8, 13), no_parking_traps=True),
}
#: The candidate of each layout's committed paper task. ``--search`` finds the same ones
#: again except on complex: there it stops at candidate 1 (A* 72, Manhattan 64), which meets
#: today's targets too; candidate 12 stays, as the complex runs in docs/results were made on it.
FIRST_MATCH = {"simple": 3, "complex": 12, "large": 24, "congested": 2635}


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
    """Random rectangular shelf pieces from ``seed``, keeping the free cells connected."""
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


def crossed_tasks(grids: dict[str, GridMap]) -> dict[str, Scenario]:
    """The crossed tasks (the package's first default tasks)."""
    spread = [round(k * 29 / 15) for k in range(16)]  # 16 rows spread over the height
    wishes = {
        "simple": ([(r, 0) for r in (5, 7, 9, 11, 13)], [(r, 19) for r in (13, 11, 9, 7, 5)]),
        "complex": ([(r, 0) for r in (5, 7, 9, 11, 13)], [(r, 19) for r in (13, 11, 9, 7, 5)]),
        # neighbours swap rows, so their paths cross
        "large": ([(r, 8) for r in spread], [(spread[k ^ 1], 21) for k in range(16)]),
        "congested": ([(r, c) for r in (9, 12, 15, 18) for c in (6, 7, 8, 9)],
                      [(r, c) for r in (18, 15, 12, 9) for c in (21, 22, 23, 24)]),
    }
    return {name: Scenario(nearest_free_cells(grids[name], starts), nearest_free_cells(grids[name], goals))
            for name, (starts, goals) in wishes.items()}


class TaskSampler:
    """Draws candidate paper tasks on one map that meet a :class:`TaskSpec`'s distance targets."""

    def __init__(self, grid: GridMap, spec: TaskSpec):
        self.grid, self.spec = grid, spec
        self.free = grid.free_cells()
        oracle = DistanceOracle(grid)
        flat = np.array([grid.index(c) for c in self.free])
        self.astar = np.stack([oracle.field(c).ravel()[flat] for c in self.free])  # free i -> free j
        cells = np.array(self.free)
        self.manhattan = np.abs(cells[:, None, :] - cells[None, :, :]).sum(axis=2)

    def draw(self, rng: np.random.Generator) -> Scenario:
        """The first draw of ``rng`` whose distance sums are within tolerance, whose lures within
        ``max_lure``, and without parking traps where the spec forbids them."""
        spec, n_free = self.spec, len(self.free)
        while True:
            starts = rng.choice(n_free, size=spec.n_agents, replace=False)
            goals: list[int] = []
            for start in starts.tolist():
                distance = self.astar[start]
                allowed = (distance >= spec.min_distance) & (distance <= rng.choice(spec.max_distances))
                if spec.exact_manhattan:
                    allowed &= distance == self.manhattan[start]
                allowed[goals] = False  # goals are distinct (a goal may be another AGV's start)
                options = np.flatnonzero(allowed)
                if options.size == 0:
                    break
                goals.append(int(rng.choice(options)))
            else:
                if self.meets_targets(starts, goals):
                    return Scenario(tuple(self.free[i] for i in starts.tolist()), tuple(self.free[g] for g in goals))

    def meets_targets(self, starts: np.ndarray, goals: list[int]) -> bool:
        """Whether the task of free-cell indices ``starts`` -> ``goals`` meets the spec's distance
        sums, lure bound and parking-trap rule (the cheap checks first)."""
        spec = self.spec
        if abs(int(self.manhattan[starts, goals].sum()) - spec.manhattan_sum) > spec.tolerance:
            return False
        if spec.astar_sum is not None and abs(int(self.astar[starts, goals].sum()) - spec.astar_sum) > spec.tolerance:
            return False
        start_cells, goal_cells = [self.free[i] for i in starts.tolist()], [self.free[g] for g in goals]
        if spec.max_lure is not None and max(map(partial(manhattan_lure, self.grid), start_cells, goal_cells)) > spec.max_lure:
            return False
        return not (spec.no_parking_traps and parking_traps(self.grid, start_cells, goal_cells))


def planner_makespans(grid: GridMap, task: Scenario) -> tuple[Optional[int], int]:
    """``(CBS makespan or None when CBS needs more than 20000 nodes, LaCAM makespan)``; both
    planners run without a time limit, so the answer does not depend on the machine."""
    cbs = CBS(time_limit=None, max_nodes=20_000)
    try:
        cbs.solve(grid, task.starts, task.goals)
    except PlanningFailed:
        return None, -1
    lacam = LaCAM(time_limit=None)
    lacam.solve(grid, task.starts, task.goals)
    return cbs.last_info["makespan"], lacam.last_info["makespan"]


def paper_task(name: str, grid: GridMap, first: int = 0, verbose: bool = False) -> tuple[int, Scenario]:
    """``(k, task)``: the first candidate ``k >= first`` of layout ``name`` that meets its targets."""
    spec = PAPER_TASKS[name]
    sampler = TaskSampler(grid, spec)
    number = list(PAPER_TASKS).index(name)
    k = first
    while True:
        task = sampler.draw(np.random.default_rng([TASK_SEED, number, k]))
        makespan, lacam_makespan = planner_makespans(grid, task)
        if verbose and makespan == spec.makespan:
            print(f"  {name} candidate {k}: CBS {makespan}, LaCAM {lacam_makespan}")
        if makespan == spec.makespan and abs(lacam_makespan - spec.lacam_makespan) <= spec.lacam_tolerance:
            return k, task
        k += 1


def layout_grids() -> dict[str, GridMap]:
    """The four maps, in the paper's order."""
    return {
        "simple": GridMap(simple_obstacles()),
        "complex": GridMap(irregular_obstacles(20, 20, 96, seed=7)),
        "large": GridMap(irregular_obstacles(30, 30, 216, seed=11)),
        "congested": GridMap(congested_obstacles()),
    }


def main() -> None:
    """Write every ``.map``, paper ``.scen`` and crossed ``.scen`` file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--search", action="store_true", help="search the paper tasks from candidate 0")
    parser.add_argument("--only", choices=list(PAPER_TASKS), help="regenerate one layout only")
    args = parser.parse_args()
    grids = layout_grids()
    crossed = crossed_tasks(grids)
    for name, grid in grids.items():
        if args.only and name != args.only:
            continue
        k, task = paper_task(name, grid, 0 if args.search else FIRST_MATCH[name], verbose=args.search)
        oracle = DistanceOracle(grid)
        for label, scen in (("paper", task), ("crossed", crossed[name])):
            scen.validate(grid)
            lengths = [oracle.distance(s, g) for s, g in scen.pairs]
            manhattan = sum(abs(s[0] - g[0]) + abs(s[1] - g[1]) for s, g in scen.pairs)
            print(f"{name} {label}: {grid!r}, {scen.n_agents} AGVs, A* sum {sum(lengths)}, Manhattan sum "
                  f"{manhattan}" + (f", candidate {k}" if label == "paper" else ""))
        (OUT / f"{name}.map").write_text(grid.to_movingai())
        (OUT / f"{name}.scen").write_text(write_scen(task, grid, f"{name}.map"))
        (OUT / f"{name}-crossed.scen").write_text(write_scen(crossed[name], grid, f"{name}.map"))


if __name__ == "__main__":
    main()
