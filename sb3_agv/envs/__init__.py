"""The warehouse world: maps, tasks, the A*-distance oracle, the conflict rule pool and the
PettingZoo env. Nothing here imports torch."""

from sb3_agv.envs.actions import ACTION_NAMES, MOVES, N_ACTIONS
from sb3_agv.envs.config import WarehouseConfig
from sb3_agv.envs.conflicts import Resolution, fallback_scores, resolve_conflicts
from sb3_agv.envs.distance import DistanceOracle, distance_field, manhattan
from sb3_agv.envs.errors import MapFormatError, TaskError, UnreachableGoalError
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.layouts import LAYOUTS, TASKS, Layout, load_layout
from sb3_agv.envs.scenarios import Scenario, read_scen, sample_task, write_scen
from sb3_agv.envs.warehouse import (
    WarehouseEnv,
    agent_names,
    live_actions,
    live_observations,
    make_env,
    observation_cells,
    observation_rows,
    parked_cells,
    sealed_agvs,
)

__all__ = [
    "ACTION_NAMES",
    "MOVES",
    "N_ACTIONS",
    "DistanceOracle",
    "GridMap",
    "LAYOUTS",
    "Layout",
    "MapFormatError",
    "Resolution",
    "Scenario",
    "TASKS",
    "TaskError",
    "UnreachableGoalError",
    "WarehouseConfig",
    "WarehouseEnv",
    "agent_names",
    "distance_field",
    "fallback_scores",
    "live_actions",
    "live_observations",
    "observation_rows",
    "load_layout",
    "make_env",
    "manhattan",
    "observation_cells",
    "parked_cells",
    "read_scen",
    "resolve_conflicts",
    "sample_task",
    "sealed_agvs",
    "write_scen",
]
