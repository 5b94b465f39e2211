"""Tasks: which AGV starts where and must go where.

A task is an ordered list of ``(start, goal)`` pairs; the position in the list is the AGV's id
and its priority (AGV 0 outranks all others). MovingAI ``.scen`` files give ``x`` = column and
``y`` = row; :func:`read_scen` converts them here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Iterable, Optional, Sequence, Union

import numpy as np

from sb3_agv.envs.errors import TaskError, UnreachableGoalError
from sb3_agv.envs.grid import Cell, GridMap


@dataclass(frozen=True)
class Scenario:
    """An ordered multi-AGV task.

    Args:
        starts: start cell of each AGV, ``(row, col)``.
        goals: goal cell of each AGV, ``(row, col)``, same length as ``starts``.
    """

    starts: tuple[Cell, ...]
    goals: tuple[Cell, ...]

    def __post_init__(self):
        starts = tuple((int(r), int(c)) for r, c in self.starts)
        goals = tuple((int(r), int(c)) for r, c in self.goals)
        if len(starts) != len(goals):
            raise TaskError(f"task has {len(starts)} starts but {len(goals)} goals")
        if not starts:
            raise TaskError("task has no agents")
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "goals", goals)

    @classmethod
    def from_pairs(cls, pairs: Iterable[tuple[Cell, Cell]]) -> "Scenario":
        """Build from ``[(start, goal), ...]``."""
        pairs = list(pairs)
        return cls(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))

    @property
    def n_agents(self) -> int:
        """Number of AGVs."""
        return len(self.starts)

    @property
    def pairs(self) -> list[tuple[Cell, Cell]]:
        """``[(start, goal), ...]`` in agent order."""
        return list(zip(self.starts, self.goals))

    def head(self, n_agents: int) -> "Scenario":
        """The task of the first ``n_agents`` AGVs.

        Raises:
            TaskError: if the task has fewer AGVs.
        """
        if not 1 <= n_agents <= self.n_agents:
            raise TaskError(f"asked for {n_agents} agents but the task has {self.n_agents}")
        return Scenario(self.starts[:n_agents], self.goals[:n_agents])

    def validate(self, grid: GridMap) -> None:
        """Check the task against ``grid``.

        Raises:
            TaskError: a start or goal off the map or on an obstacle, duplicate starts or
                goals, or more agents than free cells, naming the agent and cell.
            UnreachableGoalError: an agent's goal is not connected to its start.
        """
        if self.n_agents > grid.n_free:
            raise TaskError(f"task has {self.n_agents} agents but the map has only {grid.n_free} free cells")
        for kind, cells in (("start", self.starts), ("goal", self.goals)):
            seen: dict[Cell, int] = {}
            for agent, cell in enumerate(cells):
                if not grid.in_bounds(cell):
                    raise TaskError(f"agent {agent}: {kind} {cell} is outside the {grid.height}x{grid.width} map")
                if grid.obstacles[cell]:
                    raise TaskError(f"agent {agent}: {kind} {cell} is on an obstacle")
                if cell in seen:
                    raise TaskError(f"agents {seen[cell]} and {agent} share the {kind} {cell}")
                seen[cell] = agent
        labels = grid.components()
        for agent, (start, goal) in enumerate(self.pairs):
            if labels[start] != labels[goal]:
                raise UnreachableGoalError(f"agent {agent}: goal {goal} is unreachable from start {start}")


def read_scen(path: Union[str, PathLike], n_agents: Optional[int] = None) -> Scenario:
    """Read a MovingAI ``.scen`` file; the first ``n_agents`` rows make the task (all by default).

    Raises:
        TaskError: if the file is malformed (the line is named) or has too few rows.
    """
    path = Path(path)
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    if not lines or not lines[0].lower().startswith("version"):
        raise TaskError(f"{path}: a .scen file starts with a 'version' line")
    starts, goals = [], []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split("\t")
        if len(fields) < 8:
            fields = line.split()
        if len(fields) < 8:
            raise TaskError(f"{path}: line {number} has {len(fields)} fields, expected 9: {line!r}")
        try:
            sx, sy, gx, gy = (int(v) for v in fields[4:8])
        except ValueError as exc:
            raise TaskError(f"{path}: line {number}: start/goal coordinates are not integers: {line!r}") from exc
        starts.append((sy, sx))
        goals.append((gy, gx))
        if n_agents is not None and len(starts) == n_agents:
            break
    if n_agents is not None and len(starts) < n_agents:
        raise TaskError(f"{path}: asked for {n_agents} agents but the file has {len(starts)}")
    return Scenario(tuple(starts), tuple(goals))


def write_scen(scenario: Scenario, grid: GridMap, map_name: str) -> str:
    """The task as MovingAI ``.scen`` text (optimal-length column: 4-connected distance)."""
    from sb3_agv.envs.distance import DistanceOracle

    oracle = DistanceOracle(grid)
    lines = ["version 1"]
    for start, goal in scenario.pairs:
        length = oracle.distance(start, goal)
        lines.append(f"0\t{map_name}\t{grid.width}\t{grid.height}\t{start[1]}\t{start[0]}\t{goal[1]}\t{goal[0]}\t{length}")
    return "\n".join(lines) + "\n"


def sample_task(
    grid: GridMap,
    n_agents: int,
    rng: Union[np.random.Generator, int, None] = None,
    max_tries: int = 100,
) -> Scenario:
    """Sample a random task in the largest connected free region of ``grid``: distinct starts,
    distinct goals, no AGV's goal equal to its own start, so every goal is reachable.

    Args:
        grid: the map.
        n_agents: number of AGVs.
        rng: a numpy Generator or a seed.
        max_tries: goal draws before giving up (only a region barely larger than the fleet
            needs more than one).

    Raises:
        TaskError: if the largest region cannot hold ``n_agents`` such pairs.
    """
    rng = np.random.default_rng(rng)
    if n_agents < 1:
        raise TaskError(f"n_agents must be at least 1, got {n_agents}")
    region = grid.largest_component()
    if region.size == 0:
        raise TaskError("the map has no free cell")
    if region.size < max(n_agents, 2):
        raise TaskError(f"cannot place {n_agents} agents in the largest free region ({region.size} cells)")
    starts = rng.choice(region, size=n_agents, replace=False)
    for _ in range(max_tries):
        goals = rng.choice(region, size=n_agents, replace=False)
        if not (goals == starts).any():
            return Scenario(tuple(grid.cell(s) for s in starts.tolist()), tuple(grid.cell(g) for g in goals.tolist()))
    raise TaskError(f"no goal assignment without an AGV starting on its own goal in {max_tries} tries")


def as_scenario(task: Union[Scenario, Sequence[tuple[Cell, Cell]]]) -> Scenario:
    """Accept a :class:`Scenario` or a list of ``(start, goal)`` pairs."""
    return task if isinstance(task, Scenario) else Scenario.from_pairs(task)


__all__ = ["Scenario", "read_scen", "write_scen", "sample_task", "as_scenario"]
