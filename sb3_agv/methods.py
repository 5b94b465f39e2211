"""The one registry of methods: every name the CLI, sweeps, evaluation and report accept.

A :class:`Method` says what a method is (its paper label, whether it learns, plans or is the
no-learning control, which algorithm class runs it and with which env reward distance), not
how a run is scheduled. The table is plain data and imports nothing heavy, so planner-only
code stays free of torch; each algorithm package reads its own entries (``QMIX.from_preset``
the QMIX family, ``sb3_agv.planners.make_planner`` the planners,
``sb3_agv.evaluation.controls.make_control`` the controls).

Kinds:

* ``"learned"``: trained, one run per seed (the paper's MARL methods);
* ``"planner"``: search, deterministic on a fixed task, one run per layout;
* ``"control"``: neither trained nor searching (the A*-greedy fleet the paper lacks, which
  shows what the A*-distances alone achieve); it breaks ties at random, so it runs per seed;
* ``"step planner"``: searches one fleet step at a time as a fleet policy (lifelong PIBT, the
  yardstick of lifelong operation), for fleets that stay on the map (``on_target``
  ``"nothing"`` or ``"restart"``) or park at their goals (``"stay"``, one-shot tasks); it breaks
  ties at random, so it runs per seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, Mapping, Optional

MethodKind = Literal["learned", "planner", "control", "step planner"]


@dataclass(frozen=True)
class Method:
    """One method of the paper's experiments.

    Attributes:
        name: the registry key, used on the command line and in run folders.
        label: the name the paper's tables use.
        kind: ``"learned"`` (trained per seed), ``"planner"`` (search, run once per task),
            ``"control"`` (not trained, run per seed for its random tie-break) or ``"step
            planner"`` (one-step search as a fleet policy, run per seed for its tie-break).
        algorithm: the class that runs it: ``"QMIX"``, ``"VDN"``, ``"MAPPO"``, ``"CBS"``,
            ``"LaCAM"``, ``"AStarGreedy"`` or ``"LifelongPIBT"``.
        reward_distance: the env's distance reward term r4 a learned method trains with
            (``"astar"`` or ``"manhattan"``); None for planners and controls.
        guided_exploration: whether action selection adds the A*-distance guidance G
            (the QMIX family only).
        beyond_paper: a learned variant the paper does not have; the paper plan leaves it out.
    """

    name: str
    label: str
    kind: MethodKind
    algorithm: str
    reward_distance: Optional[str] = None
    guided_exploration: bool = False
    beyond_paper: bool = False

    @property
    def learned(self) -> bool:
        """True for a method that is trained."""
        return self.kind == "learned"

    @property
    def seeded(self) -> bool:
        """True for a method whose result depends on its seed, so a sweep runs it per seed
        (learned methods and controls; planners are deterministic on a fixed task)."""
        return self.kind != "planner"


METHODS: Mapping[str, Method] = MappingProxyType(
    {
        method.name: method
        for method in (
            # The paper's 2x2 ablation: reward distance x guided selection (Table 2).
            Method("qmix", "QMIX", "learned", "QMIX", "manhattan", False),
            Method("astar-reward", "A*-Distance Reward only", "learned", "QMIX", "astar", False),
            Method("astar-selection", "A*-Guided Selection only", "learned", "QMIX", "manhattan", True),
            Method("astar-qmix", "A*-QMIX (Full)", "learned", "QMIX", "astar", True),
            # The other learned baselines.
            Method("vdn", "VDN", "learned", "VDN", "manhattan", False),
            Method("mappo", "MAPPO", "learned", "MAPPO", "manhattan", False),
            # Search-based planners (Table 3).
            Method("cbs", "CBS", "planner", "CBS"),
            Method("lacam", "LaCAM", "planner", "LaCAM"),
            # The no-learning control: greedy on exact A*-distances, rule pool re-selection.
            Method("astar-greedy", "A*-greedy (no learning)", "control", "AStarGreedy"),
            # Lifelong operation's yardstick (not in the paper): PIBT, one fleet step at a time.
            Method("pibt", "PIBT", "step planner", "LifelongPIBT"),
            # MAPPO on the A*-distance reward (not in the paper): on random tasks the Manhattan
            # reward lures AGVs into the shelves' pockets.
            Method("astar-mappo", "A*-MAPPO", "learned", "MAPPO", "astar", False, beyond_paper=True),
        )
    }
)
#: Every method name, in the paper's order.
METHOD_NAMES: tuple[str, ...] = tuple(METHODS)
#: Learned (trained) methods, in the paper's order.
LEARNED_METHODS: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.learned)
#: Search-based planners.
PLANNER_METHODS: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.kind == "planner")
#: Controls: untrained fleets every learned method must beat (not in the paper).
CONTROL_METHODS: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.kind == "control")
#: Step planners: one-step search as a fleet policy, for fleets that stay on the map or park.
STEP_PLANNER_METHODS: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.kind == "step planner")
#: The methods of the paper plan's comparison, where AGVs park at their goals
#: (``on_target="stay"``): every method but the step planners (which drive that world too, but
#: the random-task plan is where they are compared) and the learned variants beyond the paper.
PARKING_METHODS: tuple[str, ...] = tuple(
    name for name, method in METHODS.items() if name not in STEP_PLANNER_METHODS and not method.beyond_paper
)
#: Methods run once per seed (learned methods and controls).
SEEDED_METHODS: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.seeded)
#: The QMIX family: what ``QMIX.from_preset`` builds.
QMIX_FAMILY: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.algorithm in ("QMIX", "VDN"))
#: The MAPPO family: what ``sb3_agv.mappo.MAPPO_SETTINGS`` builds.
MAPPO_FAMILY: tuple[str, ...] = tuple(name for name, method in METHODS.items() if method.algorithm == "MAPPO")
#: The four configurations of the ablation (Table 2, Figures 8-27).
ABLATION_METHODS: tuple[str, ...] = ("qmix", "astar-reward", "astar-selection", "astar-qmix")
#: The methods of the comparison figures (Figures 28-31).
COMPARISON_METHODS: tuple[str, ...] = ("astar-qmix", "qmix", "vdn", "mappo")


def get_method(name: str) -> Method:
    """The registered method called ``name``.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; expected one of {', '.join(METHOD_NAMES)}") from None
