"""Sweep plans: which runs a sweep does (layouts, methods, seeds), with which budgets.

``sb3-agv sweep --preset NAME`` picks one by name:

* ``"paper"``: the experiment of section 4 of the paper. Four layouts; the 2x2 ablation
  (QMIX, A*-Distance Reward only, A*-Guided Selection only, A*-QMIX) plus VDN and MAPPO,
  five seeds each, 2000 training episodes with the Table 1 hyperparameters (learning rate
  1e-4, lowered to 1e-5 on the large and congested layouts as in section 4.1.3); CBS and
  LaCAM once per layout.
* ``"smoke"``: the same pipeline on the simple layout with budgets of a few episodes, so a
  whole sweep and report take about a minute. The tests and the tutorial use it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, Optional, Sequence

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.experiments.runs import RunSpec
from sb3_agv.methods import METHOD_NAMES, PLANNER_METHODS, QMIX_FAMILY, get_method

#: The seed recorded for planner runs (one per layout: the task is fixed, the planners deterministic).
PLANNER_SEED = 0
#: Layouts on which the paper lowers the learning rate from 1e-4 to 1e-5 (section 4.1.3, 4.1.4).
LOW_LEARNING_RATE_LAYOUTS = ("large", "congested")

#: ``f(layout, method) -> dict`` of a run's keyword overrides.
Hyperparameters = Callable[[str, str], dict]


@dataclass(frozen=True)
class SweepPlan:
    """A named plan of runs.

    Args:
        name: the plan's name (``sb3-agv sweep --preset NAME``).
        description: one line shown by ``sb3-agv sweep``.
        layouts: layout names, in report order.
        methods: method names (see :data:`sb3_agv.methods.METHODS`), in report order.
        seeds: training seeds of each learned method.
        episodes: training episodes per learned run.
        eval_episodes: greedy evaluation episodes per run (the default tasks are fixed and
            the greedy policies deterministic, so one episode already says everything).
        hyperparameters: ``f(layout, method) -> dict`` of keyword overrides for the
            method's settings (learned methods) or planner constructor (planners).
    """

    name: str
    description: str
    layouts: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    episodes: int
    eval_episodes: int
    hyperparameters: Hyperparameters = field(repr=False, compare=False)

    def runs(
        self,
        layouts: Optional[Sequence[str]] = None,
        methods: Optional[Sequence[str]] = None,
        seeds: Optional[Sequence[int]] = None,
    ) -> list[RunSpec]:
        """The run specifications of the plan, optionally restricted.

        Learned methods get one run per seed; a planner gets one run per layout (seed
        :data:`~sb3_agv.experiments.runs.PLANNER_SEED`), since the task is fixed and the
        planners deterministic.

        Args:
            layouts: subset of layouts (any known layout, also outside the plan's own).
            methods: subset of methods (any registered method).
            seeds: seeds for the learned methods instead of the plan's.

        Raises:
            ValueError: an unknown layout or method, or an empty selection.
        """
        layouts = tuple(self.layouts if layouts is None else layouts)
        methods = tuple(self.methods if methods is None else methods)
        seeds = tuple(self.seeds if seeds is None else (int(s) for s in seeds))
        for layout in layouts:
            if layout not in LAYOUTS:
                raise ValueError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
        for method in methods:
            get_method(method)  # raises ValueError for an unknown name
        if not (layouts and methods and seeds):
            raise ValueError("the selection is empty: give at least one layout, method and seed")
        specs = []
        for layout in layouts:
            for method in methods:
                planner = not get_method(method).learned
                for seed in (PLANNER_SEED,) if planner else seeds:
                    specs.append(
                        RunSpec(
                            layout=layout,
                            method=method,
                            seed=seed,
                            episodes=0 if planner else self.episodes,
                            eval_episodes=self.eval_episodes,
                            hyperparameters=self.hyperparameters(layout, method),
                        )
                    )
        return specs


def paper_hyperparameters(layout: str, method: str) -> dict:
    """Overrides of the paper plan: Table 1's learning rate per layout for the QMIX family
    (MAPPO keeps its own settings, whose learning rate is PPO's), a 60 s limit per planner
    call; everything else is the method's own defaults (Table 1)."""
    if method in QMIX_FAMILY:
        return {"learning_rate": 1e-5 if layout in LOW_LEARNING_RATE_LAYOUTS else 1e-4}
    if method in PLANNER_METHODS:
        return {"time_limit": 60.0}
    return {}


#: Tiny budgets: a batch of two episodes, so that gradient steps, target updates and the
#: epsilon schedule all run within a handful of episodes.
_SMOKE_OVERRIDES: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        **{method: {"batch_size": 2, "buffer_size": 16, "target_update_interval": 2} for method in QMIX_FAMILY},
        "mappo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1},
        "cbs": {"time_limit": 20.0},
        "lacam": {"time_limit": 20.0},
    }
)


def smoke_hyperparameters(layout: str, method: str) -> dict:
    """Overrides of the smoke plan: small batches and buffers (see ``_SMOKE_OVERRIDES``)."""
    return dict(_SMOKE_OVERRIDES.get(method, {}))


#: The plans by name.
SWEEP_PLANS: Mapping[str, SweepPlan] = MappingProxyType(
    {
        "paper": SweepPlan(
            name="paper",
            description="section 4 of the paper: 4 layouts x 6 learned methods x 5 seeds x 2000 episodes, CBS, LaCAM",
            layouts=LAYOUTS,
            methods=METHOD_NAMES,
            seeds=(0, 1, 2, 3, 4),
            episodes=2000,
            eval_episodes=1,
            hyperparameters=paper_hyperparameters,
        ),
        "smoke": SweepPlan(
            name="smoke",
            description="the whole pipeline in about a minute: simple layout, 2 seeds, 4 episodes per run",
            layouts=("simple",),
            methods=METHOD_NAMES,
            seeds=(0, 1),
            episodes=4,
            eval_episodes=1,
            hyperparameters=smoke_hyperparameters,
        ),
    }
)


def get_plan(name: str) -> SweepPlan:
    """The sweep plan called ``name``.

    Raises:
        ValueError: for an unknown name (the known ones are listed).
    """
    if name not in SWEEP_PLANS:
        raise ValueError(f"unknown sweep plan {name!r}; expected one of {', '.join(SWEEP_PLANS)}")
    return SWEEP_PLANS[name]
