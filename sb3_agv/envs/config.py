"""WarehouseConfig: every option of the warehouse env, documented and validated in one place.

:class:`~sb3_agv.envs.warehouse.WarehouseEnv` and :func:`~sb3_agv.envs.warehouse.make_env`
take these options as keyword arguments (``make_env("simple", on_target="finish", seed=0)``)
or as a ready-made ``config=WarehouseConfig(...)``; the env keeps its own as ``env.config``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal, Optional

#: Values of :attr:`WarehouseConfig.reward_distance`.
REWARD_DISTANCES = ("astar", "manhattan")
#: Values of :attr:`WarehouseConfig.on_target`.
ON_TARGET = ("nothing", "finish", "stay", "restart")
#: The values of :attr:`WarehouseConfig.on_target` of one-shot tasks, which planners solve
#: and :func:`~sb3_agv.planners.validate_paths` checks (``"restart"`` never ends a task).
ONE_SHOT_ON_TARGET = ("nothing", "finish", "stay")
#: The ``on_target`` modes whose AGVs all stay on the map and act every step.
ON_MAP_ON_TARGET = ("nothing", "restart")
#: The ``on_target`` modes PIBT drives (as a step planner and as a collision shield): AGVs that
#: stay on the map, or park at their goals and keep their cells (``"stay"``); not ``"finish"``.
PIBT_ON_TARGET = (*ON_MAP_ON_TARGET, "stay")
#: Values of :attr:`WarehouseConfig.render_mode` other than None.
RENDER_MODES = ("ansi", "rgb_array")
#: Values of :attr:`WarehouseConfig.oracle_mode`.
ORACLE_MODES = ("field", "astar")
#: Values of :attr:`WarehouseConfig.distance_map`.
DISTANCE_MAPS = ("static", "parked")
#: Values of :attr:`WarehouseConfig.observation`.
OBSERVATIONS = ("paper", "guided")


@dataclass(frozen=True)
class WarehouseConfig:
    """The options of a warehouse env (everything but its map and task).

    Raises:
        ValueError: on construction, for any value outside the ones listed below (the option
            is named).
    """

    #: Number of AGVs: with a fixed task, its first ``n_agents`` (None: all of them);
    #: required with ``task="random"``. ``env.config`` holds the number the env runs with.
    n_agents: Optional[int] = None
    #: Distance of the progress reward r4: ``"astar"`` (obstacle-aware A*-distance, default)
    #: or ``"manhattan"``.
    reward_distance: Literal["astar", "manhattan"] = "astar"
    #: Episode length limit (truncation), a positive integer. None (default): three times the
    #: longest start-to-goal A*-distance of the episode's task.
    max_steps: Optional[int] = None
    #: What happens to an AGV that arrives at its goal. ``"nothing"`` (default) keeps it in
    #: play, as classical MAPF (it may leave again). ``"finish"`` removes it from the map and
    #: from ``env.agents``. ``"stay"`` parks it: it leaves ``env.agents`` as with
    #: ``"finish"`` (terminated, no more actions, rewards or observations: its observation
    #: row is all zeros), but keeps its cell for good, so the rule pool treats it as an
    #: obstacle that no AGV may enter and the other AGVs see it in the obstacle channel of
    #: their field of view; an AGV that starts on its goal is parked from the reset. This is
    #: the semantics CBS and LaCAM plan for with ``on_target="stay"``; success is every AGV
    #: parked (or, with ``"finish"``, gone; with ``"nothing"``, on its goal at once).
    #: ``"restart"`` is lifelong operation: an AGV that reaches its goal delivers (and earns
    #: r2) and at once gets a new goal from the env's seeded task stream (a uniformly drawn
    #: free cell of its region that is no other AGV's goal); no AGV ever leaves, the episode
    #: runs exactly ``max_steps`` steps (which must be set) and is measured by its deliveries
    #: (``throughput``: deliveries per 100 steps), never by success.
    on_target: Literal["nothing", "finish", "stay", "restart"] = "nothing"
    #: Seed of the task sampler, used at the first reset without a seed (only matters with
    #: ``task="random"``).
    seed: Optional[int] = None
    #: ``None`` (default), ``"ansi"`` (text frames) or ``"rgb_array"`` (uint8 images).
    render_mode: Optional[str] = None
    #: How the distance oracle answers: ``"field"`` (default, one cached BFS field per goal)
    #: or ``"astar"`` (one A* search per query), see :class:`~sb3_agv.envs.DistanceOracle`.
    oracle_mode: Literal["field", "astar"] = "field"
    #: The map the A*-distances are measured on: those of the progress reward r4 (with
    #: ``reward_distance="astar"``) and of the guidance G that a guided QMIX adds to its
    #: Q-values (:meth:`WarehouseEnv.action_distances`). ``"static"`` (default, the paper's):
    #: the shelves alone. ``"parked"`` (needs ``on_target="stay"``): the shelves and every
    #: parked AGV, so a driving AGV is steered round an aisle that a parked AGV has closed
    #: (an AGV whose goal the parked AGVs seal off keeps its static distance, see
    #: :meth:`~sb3_agv.envs.DistanceOracle.around_parked`). Beyond the paper: on the congested
    #: layout the static distance rates a closed aisle as good as an open one
    #: (docs/paper_fidelity.md). r4 compares the distances before and after a step under one
    #: parked set (the one before the step), so an AGV parking never costs another AGV reward.
    distance_map: Literal["static", "parked"] = "static"
    #: What each AGV observes. ``"paper"`` (default): the 5x5 field of view and the scaled
    #: cells and priority of section 3.1 (length 132). ``"guided"``, beyond the paper: the same
    #: and then 6 entries of A*-distance (on the :attr:`distance_map`) that do not depend on the
    #: map's size: for each of the five actions ``(1 + d_t - d_{t+1}(a)) / 2`` (1: the move
    #: brings the AGV one step closer, 0.5: as far as now, e.g. a move into a shelf, 0: one
    #: step farther), then ``1 / (1 + d_t)`` (length 138). The network then sees where the
    #: exact distance leads instead of having to learn it from cell coordinates.
    observation: Literal["paper", "guided"] = "paper"
    #: A label for the map, shown in ``repr`` and used by the experiment tools;
    #: :func:`~sb3_agv.envs.make_env` sets the layout name or the map file's stem.
    name: str = "custom"

    def __post_init__(self):
        _check_choice("reward_distance", self.reward_distance, REWARD_DISTANCES)
        _check_choice("on_target", self.on_target, ON_TARGET)
        if self.render_mode not in (None, *RENDER_MODES):
            raise ValueError(f"render_mode must be one of None, 'ansi', 'rgb_array', got {self.render_mode!r}")
        if self.oracle_mode not in ORACLE_MODES:
            raise ValueError(f"unknown oracle mode {self.oracle_mode!r}; expected 'field' or 'astar'")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps}")
        _check_choice("distance_map", self.distance_map, DISTANCE_MAPS)
        _check_choice("observation", self.observation, OBSERVATIONS)
        if self.distance_map == "parked" and self.on_target != "stay":
            raise ValueError(f"distance_map='parked' measures distances around AGVs parked on their goals, which "
                             f"only on_target='stay' has; got on_target={self.on_target!r}")
        if self.on_target == "restart" and self.max_steps is None:
            raise ValueError("on_target='restart' (lifelong) episodes run a fixed number of steps: set max_steps")

    @classmethod
    def build(cls, config: Optional["WarehouseConfig"] = None, **options: Any) -> "WarehouseConfig":
        """``config`` (default: the defaults) with the given options replaced.

        Raises:
            TypeError: an option that is not a field (the fields are listed).
            ValueError: a bad value, see the class docstring.
        """
        unknown = sorted(set(options) - set(OPTION_NAMES))
        if unknown:
            raise TypeError(f"unknown env option(s) {', '.join(unknown)}; the options are {', '.join(OPTION_NAMES)}")
        return dataclasses.replace(config or cls(), **options)


#: The option names, in field order.
OPTION_NAMES: tuple[str, ...] = tuple(field.name for field in dataclasses.fields(WarehouseConfig))


def _check_choice(option: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{option} must be {' or '.join(repr(c) for c in choices)}, got {value!r}")


__all__ = [
    "WarehouseConfig", "OPTION_NAMES", "REWARD_DISTANCES", "ON_TARGET", "ONE_SHOT_ON_TARGET", "ON_MAP_ON_TARGET", "PIBT_ON_TARGET",
    "RENDER_MODES",
    "ORACLE_MODES", "DISTANCE_MAPS", "OBSERVATIONS",
]
