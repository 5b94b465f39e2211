"""Search-based multi-AGV path planners and plan validation.

``CBS`` is optimal in sum of costs; ``LaCAM`` (with PIBT) is fast and complete, and with
``anytime=True`` (LaCAM*) keeps improving its plan. Both plan on a ``GridMap`` with start and
goal cells or on a reset ``WarehouseEnv``, and return one ``(row, col)`` path per AGV padded
to the makespan; ``validate_paths`` checks any plan against the env's conflict model.
``make_planner`` builds a planner by its name in the method registry (``sb3_agv.methods``),
``make_step_planner`` a step planner (``"pibt"``).
``LifelongPIBT`` plans one step at a time, as a fleet policy, for lifelong operation
(``on_target="restart"``), where goals change as AGVs reach them, and (``stay=True``) for
one-shot tasks whose AGVs park at their goals; ``CollisionShield`` makes any
fleet's intended moves one conflict-free step by PIBT (at test time through
``sb3_agv.evaluation.PIBTShield``, in training through ``QMIX(..., pibt_shield=True)``).
"""

from sb3_agv.envs.config import PIBT_ON_TARGET
from sb3_agv.envs.warehouse import WarehouseEnv
from sb3_agv.methods import PLANNER_METHODS, STEP_PLANNER_METHODS, get_method
from sb3_agv.planners.base import Planner, PlanningFailed
from sb3_agv.planners.cbs import CBS
from sb3_agv.planners.lacam import LaCAM
from sb3_agv.planners.pibt import PIBT, LifelongPIBT
from sb3_agv.planners.shield import CollisionShield
from sb3_agv.planners.validation import (
    EarlyArrivalError,
    EndpointError,
    IllegalMoveError,
    InvalidPlanError,
    NodeConflictError,
    PlanCost,
    SwapConflictError,
    validate_paths,
)

#: The class behind each ``Method.algorithm`` of the registry's planners.
_PLANNER_CLASSES: dict[str, type[Planner]] = {"CBS": CBS, "LaCAM": LaCAM}
#: The class behind each ``Method.algorithm`` of the registry's step planners.
_STEP_PLANNER_CLASSES: dict[str, type[LifelongPIBT]] = {"LifelongPIBT": LifelongPIBT}


def make_planner(name: str, **kwargs) -> Planner:
    """The planner registered as ``name`` in :data:`sb3_agv.methods.METHODS`, built with
    ``kwargs`` (e.g. ``make_planner("lacam", time_limit=10, anytime=True)``).

    Args:
        name: a planner method, one of :data:`sb3_agv.methods.PLANNER_METHODS`
            (``"cbs"``, ``"lacam"``).
        kwargs: the planner class's arguments, see :class:`CBS` and :class:`LaCAM`.

    Raises:
        ValueError: ``name`` is not a registered planner (the known ones are listed).
    """
    if name not in PLANNER_METHODS:
        raise ValueError(f"unknown planner {name!r}; expected one of {', '.join(PLANNER_METHODS)}")
    return _PLANNER_CLASSES[get_method(name).algorithm](**kwargs)


def make_step_planner(name: str, world, seed=0) -> LifelongPIBT:
    """The step planner registered as ``name`` in :data:`sb3_agv.methods.METHODS`: a fleet policy
    that plans one step at a time (``make_step_planner("pibt", env, seed=0)``).

    Args:
        name: a step planner, one of :data:`sb3_agv.methods.STEP_PLANNER_METHODS` (``"pibt"``).
        world: the env (its map is used) or the :class:`~sb3_agv.envs.GridMap` it drives.
        seed: seed of its random tie-breaking.

    Returns:
        the step planner; on an env whose AGVs park at their goals (``on_target="stay"``) it
        keeps the parked AGVs on their cells (``LifelongPIBT(..., stay=True)``).

    Raises:
        ValueError: ``name`` is not a registered step planner (the known ones are listed), or
            ``world`` is an env whose AGVs leave the map at their goals (``on_target="finish"``).
    """
    if name not in STEP_PLANNER_METHODS:
        raise ValueError(f"unknown step planner {name!r}; expected one of {', '.join(STEP_PLANNER_METHODS)}")
    if isinstance(world, WarehouseEnv) and world.on_target not in PIBT_ON_TARGET:
        raise ValueError(f"{name} drives fleets that stay on the map or park at their goals; this env's AGVs leave "
                         f"it at their goals (on_target={world.on_target!r})")
    stay = isinstance(world, WarehouseEnv) and world.on_target == "stay"
    return _STEP_PLANNER_CLASSES[get_method(name).algorithm](world, seed=seed, stay=stay)

__all__ = [
    "CBS",
    "CollisionShield",
    "EarlyArrivalError",
    "EndpointError",
    "IllegalMoveError",
    "InvalidPlanError",
    "LaCAM",
    "LifelongPIBT",
    "NodeConflictError",
    "PIBT",
    "PlanCost",
    "Planner",
    "PlanningFailed",
    "SwapConflictError",
    "make_planner",
    "make_step_planner",
    "validate_paths",
]
