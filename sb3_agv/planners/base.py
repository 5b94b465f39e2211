"""What every search-based planner shares: the input forms it accepts, the flat-index problem
it searches, the deadline, and the output form (one ``(row, col)`` path per AGV, padded to the
makespan)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Union

import numpy as np

from sb3_agv.envs.config import ONE_SHOT_ON_TARGET
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import Cell, GridMap
from sb3_agv.envs.scenarios import Scenario
from sb3_agv.envs.warehouse import WarehouseEnv


class PlanningFailed(RuntimeError):
    """A planner found no plan.

    Attributes:
        reason: ``"time_limit"``, ``"node_limit"`` or ``"unsolvable"`` (the search proved
            that no plan exists).
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Problem:
    """A task in the flat-index form the planners search.

    Attributes:
        grid: the map.
        oracle: the distance oracle whose fields serve as exact heuristics.
        starts: flat start index of each AGV.
        goals: flat goal index of each AGV.
        successors: ``successors[v]``: the cells reachable from cell ``v`` in one step, the
            wait (``v`` itself) first, then the moves in action order.
        stay: plan under ``on_target="stay"``: an AGV parks at its goal the first time it
            gets there, so it may be there only from its final arrival on.
        distance_map: the distances the env's methods read (its
            :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`; ``"static"`` for a task given
            as a grid), which :class:`~sb3_agv.planners.LaCAM` follows unless told otherwise.
        max_steps: the env's episode length (a plan with a longer makespan fails the episode),
            which :class:`~sb3_agv.planners.LaCAM` tries to keep its plans within; None for a task
            given as a grid.
    """

    grid: GridMap
    oracle: DistanceOracle
    starts: tuple[int, ...]
    goals: tuple[int, ...]
    successors: list[list[int]]
    stay: bool = False
    distance_map: str = "static"
    max_steps: Optional[int] = None

    @property
    def n_agents(self) -> int:
        """Number of AGVs."""
        return len(self.starts)

    def distance_fields(self) -> np.ndarray:
        """Distance of every cell to each AGV's goal, int64 ``(n_agents, cells)``."""
        return np.stack([self.oracle.field(self.grid.cell(g)) for g in self.goals])


class Deadline:
    """Wall-clock limit of one search, in seconds; ``None`` means no limit."""

    def __init__(self, seconds: Optional[float]):
        if seconds is not None and not seconds > 0:
            raise ValueError(f"time_limit must be a positive number of seconds or None, got {seconds!r}")
        self.start = time.perf_counter()
        self.end = None if seconds is None else self.start + seconds

    @property
    def expired(self) -> bool:
        """Whether the limit has passed."""
        return self.end is not None and time.perf_counter() >= self.end

    @property
    def elapsed(self) -> float:
        """Seconds since the search started."""
        return time.perf_counter() - self.start

    def within(self, seconds: float) -> "Deadline":
        """A deadline ``seconds`` from now, or this one's end if that comes first; its
        :attr:`elapsed` counts from this one's start (one part of a search split in attempts)."""
        part = Deadline(None)
        part.start = self.start
        end = time.perf_counter() + seconds
        part.end = end if self.end is None else min(end, self.end)
        return part


class Planner(ABC):
    """Base of the search-based planners.

    Subclasses implement :meth:`_search`. After each :meth:`solve`, :attr:`last_info` holds
    ``time`` (seconds), ``makespan``, ``sum_of_costs`` and the subclass's search counters.

    Args:
        time_limit: seconds per :meth:`solve` call, or None for no limit.
        on_target: the env semantics to plan for, one of ``"nothing"``, ``"finish"`` (both
            plan classical MAPF: an AGV may pass through its goal early) and ``"stay"`` (an
            AGV parks at its goal the first time it gets there and the others must route
            around it, so a plan replays unchanged through ``make_env(...,
            on_target="stay")``). None (default): the env's ``on_target`` when :meth:`solve`
            gets an env, else ``"nothing"``.
    """

    def __init__(self, time_limit: Optional[float] = 60.0, on_target: Optional[str] = None):
        Deadline(time_limit)  # validates the value now rather than at the first solve
        check_optional_choice("on_target", on_target, ONE_SHOT_ON_TARGET)
        self.time_limit = time_limit
        self.on_target = on_target
        self.last_info: dict[str, Any] = {}
        self._oracle: Optional[DistanceOracle] = None

    def solve(
        self,
        grid_or_env: Union[GridMap, WarehouseEnv],
        starts: Optional[Sequence[Cell]] = None,
        goals: Optional[Sequence[Cell]] = None,
    ) -> list[list[Cell]]:
        """Plan collision-free paths.

        Args:
            grid_or_env: a :class:`GridMap` (then ``starts`` and ``goals`` are required), or
                a reset :class:`WarehouseEnv`, whose map, current task and oracle are used.
            starts: start cell of each AGV, ``(row, col)``.
            goals: goal cell of each AGV, ``(row, col)``.

        Returns:
            One path per AGV, each a list of ``(row, col)`` cells from time 0 to the makespan
            (all paths have length makespan + 1; an AGV that arrived early waits on its goal).

        Raises:
            TaskError: a start or goal off the map, on an obstacle, duplicated, or a goal
                unreachable from its start.
            PlanningFailed: the time or node limit ran out, or no plan exists.
            ValueError: an env with ``on_target="restart"`` (lifelong: no task to solve).
        """
        problem = self._problem(grid_or_env, starts, goals)
        deadline = Deadline(self.time_limit)
        self.last_info = {}
        flat_paths = self._search(problem, deadline)
        horizon = max(len(path) for path in flat_paths)
        padded = [path + [path[-1]] * (horizon - len(path)) for path in flat_paths]
        cell = problem.grid.cell
        plan = [[cell(v) for v in path] for path in padded]
        costs = [path_cost(path, goal) for path, goal in zip(padded, problem.goals)]
        self.last_info.update(time=deadline.elapsed, makespan=max(costs), sum_of_costs=sum(costs))
        return plan

    @abstractmethod
    def _search(self, problem: Problem, deadline: Deadline) -> list[list[int]]:
        """Flat-index paths, one per AGV, each ending on its goal (lengths may differ).

        Raises:
            PlanningFailed: no plan within the limits, or none exists.
        """

    def _problem(self, grid_or_env, starts, goals) -> Problem:
        on_target, distance_map, max_steps = self.on_target or "nothing", "static", None
        if isinstance(grid_or_env, WarehouseEnv):
            if starts is not None or goals is not None:
                raise ValueError("pass either an env or a grid with starts and goals, not both")
            grid, task, oracle = grid_or_env.grid, grid_or_env.task, grid_or_env.oracle
            on_target, distance_map = self.on_target or grid_or_env.on_target, grid_or_env.config.distance_map
            max_steps = grid_or_env.max_steps
            if on_target not in ONE_SHOT_ON_TARGET:
                raise ValueError(f"planners solve one-shot tasks; this env runs on_target={on_target!r} (lifelong): "
                                 "drive it step by step with sb3_agv.planners.LifelongPIBT")
        elif isinstance(grid_or_env, GridMap):
            if starts is None or goals is None:
                raise ValueError("solve(grid, starts, goals) needs starts and goals")
            grid, task = grid_or_env, Scenario(tuple(starts), tuple(goals))
            if self._oracle is None or self._oracle.grid != grid:
                self._oracle = DistanceOracle(grid)
            oracle = self._oracle
        else:
            raise ValueError(f"solve() takes a GridMap or a WarehouseEnv, got {type(grid_or_env).__name__}")
        task.validate(grid)
        successors = successor_lists(grid)
        return Problem(
            grid=grid,
            oracle=oracle,
            starts=tuple(grid.index(c) for c in task.starts),
            goals=tuple(grid.index(c) for c in task.goals),
            successors=successors,
            stay=on_target == "stay",
            distance_map=distance_map,
            max_steps=max_steps,
        )


def check_optional_choice(option: str, value: Optional[str], choices: Sequence[str]) -> None:
    """Raise ValueError naming ``option`` unless ``value`` is None or one of ``choices``."""
    if value is not None and value not in choices:
        raise ValueError(f"{option} must be None or {' or '.join(repr(c) for c in choices)}, got {value!r}")


def successor_lists(grid: GridMap) -> list[list[int]]:
    """``successors[v]``: the flat cells reachable from cell ``v`` in one step, the wait (``v``
    itself) first, then the moves in action order (see :attr:`Problem.successors`)."""
    moves = grid.move_table
    return [[v] + [u for u in moves[v, :4].tolist() if u >= 0] for v in range(grid.height * grid.width)]


def path_cost(path: list[int], goal: int) -> int:
    """Cost of one AGV's flat-index path, which ends on ``goal``: the time it last arrives
    there and stays (waiting on the goal at the end costs nothing)."""
    cost = len(path) - 1
    while cost > 0 and path[cost - 1] == goal:
        cost -= 1
    return cost
