"""Benchmark data bundled with the package: a few real MovingAI MAPF maps and scenarios.

The files live in ``sb3_agv/data/movingai/`` (see the README there for their source, terms and
format). Each bundled name has a map ``<name>.map`` and a scenario ``<name>-random-1.scen``::

    from sb3_agv.data import load_movingai, movingai_path
    from sb3_agv import make_env

    grid, task = load_movingai("warehouse-10-20-10-2-1", n_agents=100)
    env = make_env("warehouse-10-20-10-2-1", n_agents=100)  # the same map and task
    env = make_env(movingai_path("warehouse-10-20-10-2-1"),
                   task=movingai_path("warehouse-10-20-10-2-1", "scen"), n_agents=100)

Nothing here imports torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, NamedTuple, Optional

from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.scenarios import Scenario, read_scen

#: Names of the bundled MovingAI maps, smallest first.
MOVINGAI_NAMES: tuple[str, ...] = ("empty-8-8", "random-32-32-10", "warehouse-10-20-10-2-1")

_MOVINGAI_DIR = Path(__file__).resolve().parent / "movingai"
_SUFFIXES = {"map": ".map", "scen": "-random-1.scen"}


class MovingAIInstance(NamedTuple):
    """A bundled map with its scenario; unpacks as ``grid, task``."""

    grid: GridMap  #: the map
    task: Scenario  #: the scenario's first ``n_agents`` rows (all by default)


def available_movingai() -> tuple[str, ...]:
    """Names of the bundled MovingAI maps (:data:`MOVINGAI_NAMES`)."""
    return MOVINGAI_NAMES


def movingai_path(name: str, kind: Literal["map", "scen"] = "map") -> Path:
    """Path of a bundled file: the ``.map`` of ``name`` or its ``-random-1.scen`` scenario.

    Useful where a path is expected, e.g. ``make_env(movingai_path(name),
    task=movingai_path(name, "scen"))``.

    Raises:
        ValueError: an unknown name (the bundled ones are listed) or an unknown ``kind``.
    """
    _check_name(name)
    if kind not in _SUFFIXES:
        raise ValueError(f"kind must be 'map' or 'scen', got {kind!r}")
    return _MOVINGAI_DIR / f"{name}{_SUFFIXES[kind]}"


def load_movingai(name: str, n_agents: Optional[int] = None) -> MovingAIInstance:
    """Load a bundled MovingAI map and its scenario.

    Args:
        name: one of :data:`MOVINGAI_NAMES`.
        n_agents: the task holds the scenario's first ``n_agents`` rows (default: all).

    Returns:
        ``(grid, task)`` as a :class:`MovingAIInstance`; the task is checked against the map.

    Raises:
        ValueError: an unknown name (the bundled ones are listed).
        TaskError: ``n_agents`` exceeds the scenario's rows.
    """
    grid = GridMap.from_movingai(movingai_path(name, "map"))
    task = read_scen(movingai_path(name, "scen"), n_agents)
    task.validate(grid)
    return MovingAIInstance(grid, task)


def _check_name(name: str) -> None:
    if name not in MOVINGAI_NAMES:
        raise ValueError(f"unknown MovingAI map {name!r}; the bundled ones are {', '.join(MOVINGAI_NAMES)}")


__all__ = ["MOVINGAI_NAMES", "MovingAIInstance", "available_movingai", "load_movingai", "movingai_path"]
