"""Sweep plans: which runs a sweep does (layouts, methods, seeds), with which budgets and env
options, and what they cost.

``sb3-agv sweep --preset NAME`` picks one by name:

* ``"paper"``: the experiment of section 4 of the paper. Four layouts; the 2x2 ablation
  (QMIX, A*-Distance Reward only, A*-Guided Selection only, A*-QMIX) plus VDN and MAPPO,
  five seeds each, 2000 training episodes with the Table 1 hyperparameters (learning rate
  1e-4 on every layout: the paper's 1e-5 on large and congested does not learn here, see
  ``QMIX_LEARNING_RATE``); CBS and LaCAM once per layout; the no-learning A*-greedy control
  (not in the paper) per seed.
* ``"random-tasks"``: beyond the paper, fleets that solve tasks they never saw. A*-QMIX and
  MAPPO train on a new random task every episode (``task="random"``, otherwise the paper
  plan's world and settings) for :data:`RANDOM_TASK_EPISODES` episodes; then every method,
  CBS (10 s per task), LaCAM, step-by-step PIBT and the control included, is tested on the
  same 100 unseen tasks (see :data:`sb3_agv.experiments.rollout.UNSEEN_TASK_SEED`), the
  learned fleets and the control once more through the PIBT shield
  (:attr:`SweepPlan.pibt_shield_tests`), and every method all over again with twice the
  training fleet (:data:`RANDOM_TASK_FLEET_FACTORS`).
* ``"parked-distance"``: beyond the paper, the paper plan's three guided or A*-rewarded arms
  and the control with A*-distances measured around parked AGVs (:data:`PARKED_DISTANCE_ENV`,
  which the control follows too): on congested the static distance of the paper rates an
  aisle that a parked AGV has closed as good as an open one, and every QMIX arm of the paper
  plan fails there on that (docs/paper_fidelity.md).
* ``"lifelong"``: beyond the paper, lifelong operation (``on_target="restart"``: an AGV that
  reaches its goal gets a new one). A*-QMIX trains on the guided observation for
  :data:`LIFELONG_EPISODES` 100-step episodes from random starts (:data:`LIFELONG_ENV`, the
  random-task plan's settings); then A*-QMIX, the control and step-by-step PIBT run the same
  100 unseen task streams of :data:`LIFELONG_TEST_STEPS` steps with 1, 2 and 4 times the
  training fleet (:data:`LIFELONG_FLEET_FACTORS`), the fleets without and with the PIBT
  shield; ``sb3-agv report`` gives throughput against PIBT
  (:mod:`sb3_agv.experiments.throughput`).
* ``"smoke"``: the same pipeline on the simple layout with budgets of a few episodes, so a
  whole sweep and report take about a minute. The tests and the tutorial use it.

A plan's ``env_kwargs`` go to every env of every run of the plan, training and test alike,
and are recorded in each run's ``config.json`` (``sb3-agv sweep --env KEY=VALUE`` adds to them,
:meth:`SweepPlan.with_env_options`; ``--set KEY=VALUE`` does the same for the learned runs'
settings, :meth:`SweepPlan.with_hyperparameters`, and ``--episodes N`` sets their budget,
:meth:`SweepPlan.with_episodes`). Every plan builds on :data:`PAPER_ENV`: AGVs park at
their goals (``on_target="stay"``) and an episode lasts at most 100 steps. The paper states
neither; both are inferred by measurement (docs/paper_fidelity.md): with AGVs that keep acting
on their goals, or with the env's default limit of three times the longest distance, even a
perfect epsilon-greedy fleet cannot reach the 90% training success the paper reports at
epsilon 0.57.

:data:`RUN_CPU_SECONDS` holds the measured cost of a run, from which ``sb3-agv sweep
--dry-run`` estimates a plan's CPU time and wall time (:func:`estimate_sweep`), and
:data:`LIFELONG_RUN_CPU_SECONDS` and :data:`LIFELONG_TEST_SECONDS_PER_STEP` that of a
lifelong run.
"""

from __future__ import annotations

import heapq
import os
from dataclasses import dataclass, field, replace
from functools import partial
from types import MappingProxyType
from typing import Any, Callable, Mapping, Optional, Sequence, Union

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.envs.warehouse import load_map
from sb3_agv.experiments.runs import SHIELDED_TEST_KINDS, OneShotTest, RunSpec, fleet_size
from sb3_agv.methods import MAPPO_FAMILY, PARKING_METHODS, PLANNER_METHODS, QMIX_FAMILY, get_method

#: CPU seconds of one run (train 2000 episodes, save, test) per (layout, method family), one
#: core, the paper plan's settings (PAPER_ENV: AGVs park, 100-step episodes). Measured on the
#: 2-core development machine with two runs at a time (docs/results/paper): the QMIX family
#: (QMIX, its ablation arms, VDN) 355-376 s on simple, 312-389 s on complex, 1,013 s on large
#: and 1,006 s on congested (A*-QMIX, lr 1e-5, which never succeeds there, so every episode
#: runs the full 100 steps); MAPPO 34 s on simple, 27-30 s on complex, 56-83 s on large and
#: 280-343 s on congested (where it never succeeds), measured with three or four runs on the
#: two cores. Update these when runs get faster; nothing else holds run costs.
RUN_CPU_SECONDS: Mapping[tuple[str, str], float] = MappingProxyType(
    {
        ("simple", "qmix"): 370.0,
        ("complex", "qmix"): 350.0,
        ("large", "qmix"): 1013.0,
        ("congested", "qmix"): 1006.0,
        ("simple", "mappo"): 34.0,
        ("complex", "mappo"): 30.0,
        ("large", "mappo"): 70.0,
        ("congested", "mappo"): 300.0,
    }
)
#: CPU seconds of a random-task run (``task="random"``) per :data:`MEASURED_EPISODES` training
#: episodes, per (layout, method family), the layout's own fleet: the median over the 4,000-episode
#: runs committed in docs/results (random_tasks*, the paper and the guided observation, static
#: and around-parked distances, through the shield or not), timed in sweeps of two workers on the
#: 2-core development machine, often beside a third process: the QMIX family 833-1,368 s on
#: simple (8 runs), 779-1,539 s on complex (7), 2,094-6,596 s on large (7) and 2,430-5,899 s on
#: congested (9); MAPPO 111-116 s on simple, 297 s on complex, 370 s on large, 640 s on congested.
#: Random tasks cost more than the paper's fixed one: a fleet that has learned its one task
#: runs short episodes, one that meets a new task every episode keeps running long ones.
RANDOM_TASK_RUN_CPU_SECONDS: Mapping[tuple[str, str], float] = MappingProxyType(
    {
        ("simple", "qmix"): 610.0,
        ("complex", "qmix"): 630.0,
        ("large", "qmix"): 2385.0,
        ("congested", "qmix"): 1720.0,
        ("simple", "mappo"): 57.0,
        ("complex", "mappo"): 150.0,
        ("large", "mappo"): 185.0,
        ("congested", "mappo"): 320.0,
    }
)
#: Training episodes behind :data:`RUN_CPU_SECONDS` and :data:`RANDOM_TASK_RUN_CPU_SECONDS`; a
#: run's cost scales with its budget.
MEASURED_EPISODES = 2000
#: CPU seconds of a run that is not trained (a planner or the control on any paper layout:
#: about 1 s, mostly starting the run's interpreter); also the floor of a trained run's cost.
UNTRAINED_RUN_SECONDS = 1.0

#: The seed recorded for planner runs (one per layout: the task is fixed, the planners deterministic).
PLANNER_SEED = 0
#: Learning rate of the QMIX family on every layout. The paper lowers it from 1e-4 to 1e-5 on
#: large and congested (sections 4.1.3, 4.1.4); measured here (seed 0, PAPER_ENV), A*-QMIX at
#: 1e-5 never succeeds on large in 2000 episodes (7 of 16 AGVs arrive in the greedy test) while
#: at 1e-4 it solves large with CBS's optimal makespan 16 and 100% training success over its
#: last 100 episodes, so the plan keeps 1e-4 (docs/paper_fidelity.md).
QMIX_LEARNING_RATE = 1e-4

#: Env options of the paper plan (see the module docstring for why).
PAPER_ENV: Mapping[str, Any] = MappingProxyType({"on_target": "stay", "max_steps": 100})

#: Env options of the parked-distance plan: the paper plan's world, with the A*-distances of
#: r4 and G measured on the map with every parked AGV as an obstacle
#: (:attr:`sb3_agv.envs.WarehouseConfig.distance_map`).
PARKED_DISTANCE_ENV: Mapping[str, Any] = MappingProxyType({**PAPER_ENV, "distance_map": "parked"})

#: Env options of the random-task plan: a new task every episode, in the paper plan's world.
RANDOM_TASK_ENV: Mapping[str, Any] = MappingProxyType({"task": "random", **PAPER_ENV})
#: Training episodes of the random-task plan: twice the paper's budget, so that after the
#: Table 1 epsilon schedule has reached its floor (episode 1,900) as many episodes again train
#: at epsilon 0.05 on tasks that keep changing.
RANDOM_TASK_EPISODES = 4000
#: Time limit (seconds) of CBS and LaCAM per unseen task in the random-task plan.
RANDOM_TASK_PLANNER_SECONDS = 10.0
#: The random-task plan's fleet sizes, as multiples of the training fleet: its own, then the
#: same unseen tasks' seeds with twice the AGVs (issue 13: "the same model on 2x its AGVs"; the
#: observation holds no agent id, so the trained network drives any fleet).
RANDOM_TASK_FLEET_FACTORS = (1, 2)

#: Env options of the lifelong plan: the random-task plan's world (100-step training episodes),
#: but every AGV that reaches its goal gets a new one, and the AGVs see the guided observation
#: (static A*-distances; with the paper's observation a lifelong fleet would have to learn every
#: cell pair's distance).
LIFELONG_ENV: Mapping[str, Any] = MappingProxyType(
    {"task": "random", "on_target": "restart", "max_steps": 100, "observation": "guided"}
)
#: Training episodes of the lifelong plan (as ``examples/train_lifelong.py``'s runs).
LIFELONG_EPISODES = 3000
#: Steps of each unseen task stream of a lifelong test.
LIFELONG_TEST_STEPS = 500
#: A lifelong test's fleet sizes, as multiples of the training fleet (16, 32 and 64 AGVs on
#: large and congested): the observation is local, so one network drives any fleet size.
LIFELONG_FLEET_FACTORS = (1, 2, 4)
#: CPU seconds of training a lifelong run per :data:`MEASURED_EPISODES` episodes, per (layout,
#: method family) (every episode runs its 100 steps), from the lifelong sweep in
#: docs/results/lifelong (3,000 episodes with 16 AGVs, two runs on the two cores): A*-QMIX
#: 2,013-2,507 s on congested and 1,993-2,481 s on large; MAPPO 502-547 s on congested and
#: 485-540 s on large. A layout or family missing here counts as the family's dearest.
LIFELONG_RUN_CPU_SECONDS: Mapping[tuple[str, str], float] = MappingProxyType(
    {
        ("congested", "qmix"): 1670.0,
        ("large", "qmix"): 1645.0,
        ("congested", "mappo"): 365.0,
        ("large", "mappo"): 335.0,
    }
)
#: Share of a learned run's training cost that grows with its fleet, per method family (the
#: rest does not), measured: MAPPO trained lifelong on congested with 32 AGVs took 645-668 s of
#: CPU for 3,000 episodes, with 16 AGVs 502-547 s (docs/results/lifelong_fleet32 and lifelong;
#: 1.25x for twice the fleet); A*-QMIX trained on congested's random tasks through the one-shot
#: shield with 32 AGVs took 6,382 s for 4,000 episodes, with 16 2,400-2,425 s
#: (docs/results/random_tasks_guided; 2.6x, its episodes longer too), so all of QMIX's counts.
TRAINING_FLEET_SHARE: Mapping[str, float] = MappingProxyType({"qmix": 1.0, "mappo": 0.25})
#: CPU seconds per step of one lifelong test (one entry of
#: :attr:`~sb3_agv.experiments.runs.RunSpec.lifelong_tests`) as ``(per step, per AGV-step)``: a
#: fleet step costs the first plus the second times its AGVs. Per cost family (a learned method's
#: family, else the method's kind), fitted by least squares to the wall time of every test of
#: docs/results/lifelong (100 streams of 500 steps with 16, 32 and 64 AGVs on congested and
#: large, 32 and 64 on the MovingAI warehouse, without and with the shield; two runs on the two
#: cores) and docs/results/lifelong_fleet32 (32, 64 and 128 AGVs): 90 A*-QMIX tests, 117 MAPPO,
#: 90 control and 39 PIBT ones. The fit's run totals are 0.91-1.08 times the measured ones for
#: A*-QMIX, 0.87-1.58 for MAPPO, 0.92-1.11 for the control and 0.70-1.66 for PIBT (the 32-AGV
#: root's runs the high ends), where one rate per AGV-step
#: (45, 25 and 30 us for learned, control and PIBT) had made the 32-AGV MAPPO runs' tests 3.5
#: times dearer than measured: a fleet step's cost grows far more slowly than its fleet (MAPPO
#: as it is: 0.83 ms per step with 16 AGVs, 0.65 ms with 128).
LIFELONG_TEST_SECONDS_PER_STEP: Mapping[str, tuple[float, float]] = MappingProxyType(
    {
        "qmix": (1.00e-3, 11.3e-6),
        "mappo": (1.15e-3, 3.5e-6),
        "control": (0.42e-3, 11.1e-6),
        "step planner": (0.61e-3, 5.0e-6),
    }
)
#: CPU seconds per AGV-step of a random-task run's test (one core), per method kind, over the
#: test's upper bound of AGV-steps (tasks x episode limit x AGVs), from the runs of
#: docs/results/random_tasks_guided/parked/runs (guided observation, distances around parked AGVs:
#: the dearest random-task world): for 100 tasks of 100 steps with 16 AGVs CBS took 68 s on
#: congested and 39 s on large, LaCAM 81 s and 44 s, the control 13 s and 15 s, PIBT 9 s and 8 s;
#: with 5 AGVs on simple and complex at most 6 s, 13 s, 4 s and 3 s. A learned run's training
#: dwarfs its first test (not costed); its tests with other fleets
#: (:attr:`~sb3_agv.experiments.runs.RunSpec.test_fleets`) cost the learned rate: A*-QMIX with 32
#: AGVs took 23-25 s for 100 tasks on congested and large (the same root's re-test with twice
#: each fleet, 2026-12-24, two runs on the two cores). That re-test also shows what one rate per
#: kind misses: CBS with 32 AGVs took 810 s on congested and 466 s on large (most tasks run into
#: the 10 s limit), LaCAM 450 s and 117 s, 3-8 times the planner rate's 160 s. On another map
#: (:attr:`~sb3_agv.experiments.runs.RunSpec.test_maps`, whose bound is :func:`test_agent_steps`')
#: the rates run about 2x high: on the MovingAI warehouse (100 tasks, the same root, 2026-12-24)
#: A*-QMIX took 99-103 s with 32 AGVs and 269-278 s with 64 (46-65 us per AGV-step of the bound,
#: through the shield too), the control 55-63 s and 151-169 s, PIBT 77-82 s and 234-262 s, LaCAM
#: 111 s and 438 s, CBS 410 s with 32 and 921 s with 64 (estimated at 2,150 s); the congested
#: models there 126-152 s with 32 and 252-320 s with 64, through the shield too (2,553 s for the
#: three runs' four tests each, estimated at 3,871 s); the congested root's PIBT, CBS and LaCAM
#: there with 32 and 64 AGVs 334-364 s a PIBT seed, 1,286 s and 582 s (about 2,900 s in all,
#: estimated at 7,516 s). LaCAM has rates of its own (below).
#: Per cost family (:func:`cost_family`: a learned method's family, else the method's kind): the
#: rates above are the QMIX family's; MAPPO's tests beyond the first in that root (MAPPO and
#: A*-MAPPO, seeds 0-2 on each layout, 84 of them, with twice the fleets, on the MovingAI
#: warehouse and on congested; two runs on the two cores) took 2,489 s, 27.6 us per AGV-step of
#: their bound (11-134 us), A*-QMIX's there 61.5 us (42 tests).
RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP: Mapping[str, float] = MappingProxyType(
    {"planner": 500e-6, "control": 90e-6, "step planner": 55e-6, "qmix": 100e-6, "mappo": 30e-6}
)
#: CPU seconds per AGV-step of LaCAM's random-task tests around the parked AGVs
#: (``distance_map="parked"``, whose search reads the distances round them and seldom runs into
#: its limit), over the same bound: the runs of docs/results/random_tasks_guided/parked/runs made
#: again with the restarts (2026-12-24, one per core) took 566 s for large's six tests (16 and 32
#: AGVs, the warehouse with 32 and 64, congested with 16 and 32) and 553 s for congested's four,
#: 72 and 78 us per AGV-step (before the restarts 499 s and 465 s); 7 s for 100 congested tasks
#: with 16 AGVs, 53 s with 32.
LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP = 75e-6
#: CPU seconds per AGV-step of LaCAM's random-task tests on the static distances, over the same
#: bound: its plans there often run past the episode, and a task no attempt plans within it takes
#: the whole time limit (:class:`~sb3_agv.planners.LaCAM` restarts until one fits). The LaCAM runs
#: of docs/results/random_tasks/runs made again with the restarts (2026-12-24, one per core):
#: simple 5 s, complex 25 s, large 475 s, congested 1,030 s for 150,000, 150,000, 480,000 and
#: 480,000 AGV-steps, 1.2 ms per AGV-step over the four (the planner rate estimated 630 s).
LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP = 1.2e-3
#: CPU seconds per AGV-step of a one-shot test through the PIBT shield, env step included, from
#: ``python benchmarks/bench_shield.py`` (the shielded control; 2026-12-24, beside two other
#: processes on the two cores): 82 us on congested with 16 AGVs, 64 us with 32, 148 us on the
#: MovingAI warehouse with 64 (an idle machine before the control shared the env's oracle: 95,
#: 77 and 164 us). Per cost family of the fleets the shield drives (learned and control): the
#: same rate but MAPPO's, whose 60 shielded tests in docs/results/random_tasks_guided/parked/runs
#: (MAPPO and A*-MAPPO, two runs on the two cores) took 4,093 s, 46.6 us per AGV-step of their
#: bound (15-76 us; A*-QMIX's there 64.3 us, the control's 31.0 us).
SHIELDED_TEST_SECONDS_PER_AGV_STEP: Mapping[str, float] = MappingProxyType(
    {"qmix": 100e-6, "control": 100e-6, "mappo": 50e-6}
)
#: The PIBT shield's progress patience of the lifelong plan's third test per fleet size (see
#: :class:`sb3_agv.planners.CollisionShield`): 8 ended seed 2's jams with 64 AGVs on congested
#: (docs/results/lifelong).
LIFELONG_PROGRESS_PATIENCE = 8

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
            method's settings (learned methods) or the planner's or control's constructor.
        env_kwargs: env options of every run (see :data:`sb3_agv.experiments.runs.ENV_OPTIONS`),
            for training and test alike; empty (default): the env's defaults.
        test_steps: steps per test stream of the plan's lifelong runs (``on_target="restart"``);
            None (default): the training episodes' ``max_steps``.
        fleet_factors: fleet sizes of the lifelong runs' tests, as multiples of the training
            fleet, and of a random-task plan's one-shot runs (each factor other than 1 a test
            with that many times the training fleet after the training fleet's own,
            :attr:`~sb3_agv.experiments.runs.RunSpec.test_fleets`). Empty (default): the
            training fleet alone.
        test_maps: ``(map, AGVs)`` tests of a random-task plan's runs (one-shot or lifelong) on
            other maps than their layout (:attr:`~sb3_agv.experiments.runs.RunSpec.test_maps`; a
            map that is a run's own layout is left out of that run's). Empty (default): none.
        progress_patience: the shield's progress patience of a third test per fleet size of
            the lifelong runs that are shielded (not step planners); None (default): none.
        pibt_shield_tests: test the plan's one-shot learned and control runs whose AGVs park
            (``on_target="stay"``) a second time, through the PIBT shield
            (:attr:`~sb3_agv.experiments.runs.RunSpec.test_pibt_shield`); False (default): not.
    """

    name: str
    description: str
    layouts: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    episodes: int
    eval_episodes: int
    hyperparameters: Hyperparameters = field(repr=False, compare=False)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    test_steps: Optional[int] = None
    fleet_factors: tuple[int, ...] = ()
    test_maps: tuple[tuple[str, int], ...] = ()
    progress_patience: Optional[int] = None
    pibt_shield_tests: bool = False

    def with_env_options(self, options: Mapping[str, Any]) -> "SweepPlan":
        """The plan with ``options`` added to (or replacing) its env options, for every run.

        ``sb3-agv sweep --env KEY=VALUE`` uses it, e.g. the paper plan with A*-distances around
        parked AGVs: ``--preset paper --env distance_map=parked``.

        With ``on_target="restart"`` the runs are lifelong: they are tested for throughput
        (the ``"lifelong"`` plan is such a plan).

        Raises:
            TypeError: an option that is not an env option (they are listed).
            ValueError: a bad value (see :class:`sb3_agv.envs.WarehouseConfig`).
        """
        from sb3_agv.envs.config import WarehouseConfig

        merged = {**self.env_kwargs, **options}
        WarehouseConfig.build(**{key: value for key, value in merged.items() if key != "task"})
        return replace(self, env_kwargs=MappingProxyType(merged))

    def with_hyperparameters(self, overrides: Mapping[str, Any]) -> "SweepPlan":
        """The plan with ``overrides`` added to (or replacing) the settings of every learned run.

        ``sb3-agv sweep --set KEY=VALUE`` uses it, e.g. the paper's one-step target:
        ``--preset paper --set td_lambda=0``. Planners and the control keep theirs. Whether a
        method takes a setting is checked when its runs are planned
        (:func:`sb3_agv.experiments.training.check_settings`).
        """
        if not overrides:
            return self
        return replace(self, hyperparameters=partial(_overridden, self.hyperparameters, MappingProxyType(dict(overrides))))

    def with_episodes(self, episodes: int) -> "SweepPlan":
        """The plan with ``episodes`` training episodes per learned run instead of its own.

        ``sb3-agv sweep --episodes N`` uses it, e.g. a larger budget for the random-task plan:
        ``--preset random-tasks --episodes 10000``. The epsilon schedule is per episode, so a
        larger budget adds episodes at the schedule's floor.

        Raises:
            ValueError: ``episodes`` below 1.
        """
        if int(episodes) < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        return replace(self, episodes=int(episodes))

    def with_fleet_factors(self, factors: Sequence[int]) -> "SweepPlan":
        """The plan with ``factors`` as its :attr:`fleet_factors` (``sb3-agv sweep --fleet-factors``),
        e.g. the random-task plan's unseen tasks with the training fleet alone: ``(1,)``.

        Raises:
            ValueError: a factor below 1.
        """
        factors = tuple(int(f) for f in factors)
        if any(f < 1 for f in factors):
            raise ValueError(f"fleet factors must be >= 1, got {list(factors)}")
        return replace(self, fleet_factors=factors)

    def with_test_maps(self, tests: Sequence[tuple[str, int]]) -> "SweepPlan":
        """The plan with ``tests`` (``(map, AGVs)`` pairs) as its :attr:`test_maps`
        (``sb3-agv sweep --test-maps MAP:AGVS ...``), e.g. the random-task plan's fleets on the
        MovingAI warehouse: ``[("warehouse-10-20-10-2-1", 32), ("warehouse-10-20-10-2-1", 64)]``.
        Each run's :class:`~sb3_agv.experiments.runs.RunSpec` checks them (:meth:`runs` raises
        ValueError for a plan that is not on random tasks, an unknown map, ...)."""
        return replace(self, test_maps=tuple((str(name), int(n_agents)) for name, n_agents in tests))

    def runs(
        self,
        layouts: Optional[Sequence[str]] = None,
        methods: Optional[Sequence[str]] = None,
        seeds: Optional[Sequence[int]] = None,
    ) -> list[RunSpec]:
        """The run specifications of the plan, optionally restricted.

        Learned methods, controls and step planners get one run per seed (the latter two with
        no training episodes); a planner gets one run per layout (seed :data:`PLANNER_SEED`),
        since the task is fixed and the planners deterministic. Every run gets the plan's
        ``env_kwargs``, a lifelong run the plan's test steps, fleet sizes and (unless a step
        planner) progress patience, a one-shot random-task run the fleet sizes of
        :attr:`fleet_factors` other than its training fleet and the :attr:`test_maps` other than
        its layout, and with :attr:`pibt_shield_tests` a one-shot learned or control run whose
        AGVs park the shielded test.

        Args:
            layouts: subset of layouts (any known layout, also outside the plan's own).
            methods: subset of methods (any registered method).
            seeds: seeds for the learned methods, controls and step planners instead of the plan's.

        Raises:
            ValueError: an unknown layout or method, an empty selection, or a method that cannot
                run in the plan's world (see :class:`~sb3_agv.experiments.runs.RunSpec`).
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
        lifelong = self.env_kwargs.get("on_target") == "restart"
        shielded = self.pibt_shield_tests and self.env_kwargs.get("on_target") == "stay"
        specs = []
        for layout in layouts:
            fleet = fleet_size(layout, self.env_kwargs)
            fleets = tuple(f * fleet for f in self.fleet_factors if lifelong or f != 1)
            maps = tuple(test for test in self.test_maps if test[0] != layout)
            for method in methods:
                entry = get_method(method)
                tests = {"test_fleets": fleets, "test_maps": maps}
                if lifelong:
                    tests["test_steps"] = self.test_steps
                progress = {"test_progress_patience": self.progress_patience} if lifelong and entry.kind != "step planner" else {}
                shield = {"test_pibt_shield": True} if shielded and entry.kind in SHIELDED_TEST_KINDS else {}
                for seed in seeds if entry.seeded else (PLANNER_SEED,):
                    specs.append(
                        RunSpec(
                            layout=layout,
                            method=method,
                            seed=seed,
                            episodes=self.episodes if entry.learned else 0,
                            eval_episodes=self.eval_episodes,
                            hyperparameters=self.hyperparameters(layout, method),
                            env_kwargs=self.env_kwargs,
                            **tests,
                            **progress,
                            **shield,
                        )
                    )
        return specs


def _overridden(base: Hyperparameters, overrides: Mapping[str, Any], layout: str, method: str) -> dict:
    """``base``'s settings of a run, with ``overrides`` on top for a learned method."""
    settings = base(layout, method)
    return {**settings, **overrides} if get_method(method).learned else settings


def run_cpu_seconds(spec: RunSpec, retest_of: Optional[RunSpec] = None) -> float:
    """Estimated CPU seconds of a run: :data:`RUN_CPU_SECONDS` (on random tasks
    :data:`RANDOM_TASK_RUN_CPU_SECONDS`) scaled to its training budget and to its fleet against
    the layout's own (the networks and the env step grow with the AGVs; at least
    :data:`UNTRAINED_RUN_SECONDS`), or for planners, controls and step planners
    :data:`UNTRAINED_RUN_SECONDS` (on random tasks their test's AGV-steps at
    :data:`RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP`, if more), plus its further one-shot tests
    (:func:`one_shot_test_seconds`; a re-test of the complete run ``retest_of`` costs the tests
    it lacks alone); a lifelong run's is :func:`lifelong_run_cpu_seconds`. A layout or family
    missing from the table counts as the dearest known run of its family (a pessimistic guess)."""
    if spec.lifelong:
        return lifelong_run_cpu_seconds(spec, retest_of)
    recorded = set(retest_of.tests) if retest_of is not None else set(spec.tests[:1])  # the first test: below
    further = one_shot_test_seconds(spec, [test for test in spec.tests if test not in recorded])
    if retest_of is not None:
        return max(UNTRAINED_RUN_SECONDS, further)
    if not spec.is_trained:
        per_step = test_seconds_per_agent_step(spec) if spec.random_tasks else 0.0
        return max(UNTRAINED_RUN_SECONDS, test_agent_steps(spec) * per_step) + further
    table = RANDOM_TASK_RUN_CPU_SECONDS if spec.random_tasks else RUN_CPU_SECONDS
    return max(UNTRAINED_RUN_SECONDS, training_cpu_seconds(table, spec)) + further


def training_cpu_seconds(table: Mapping[tuple[str, str], float], spec: RunSpec) -> float:
    """Estimated CPU seconds of training ``spec``: ``table``'s cost of :data:`MEASURED_EPISODES`
    episodes for its (layout, method family) (``"mappo"`` or ``"qmix"``; a pair missing from the
    table counts as the family's dearest), scaled by :func:`training_scale`."""
    family = cost_family(spec)
    known = [seconds for (_, name), seconds in table.items() if name == family]
    return table.get((spec.layout, family), max(known)) * training_scale(spec)


def cost_family(spec: RunSpec) -> str:
    """What a run's costs are measured by: ``"mappo"`` or ``"qmix"`` (QMIX and VDN) for a learned
    run, else its method's kind (``"control"``, ``"step planner"``, ``"planner"``)."""
    entry = spec.method_entry
    if not entry.learned:
        return entry.kind
    return "mappo" if spec.method in MAPPO_FAMILY else "qmix"


def one_shot_test_seconds(spec: RunSpec, tests: Sequence[OneShotTest]) -> float:
    """Estimated CPU seconds of one-shot tests of ``spec`` (entries of
    :attr:`~sb3_agv.experiments.runs.RunSpec.one_shot_tests`): their AGV-steps, at
    :data:`SHIELDED_TEST_SECONDS_PER_AGV_STEP` of its cost family through the shield, else at
    :func:`test_seconds_per_agent_step`."""
    rate = test_seconds_per_agent_step(spec)
    family = cost_family(spec)
    return sum(test_agent_steps(spec, n_agents, test_map) * (SHIELDED_TEST_SECONDS_PER_AGV_STEP[family] if shielded else rate)
               for test_map, n_agents, shielded in tests)


def test_seconds_per_agent_step(spec: RunSpec) -> float:
    """CPU seconds per AGV-step of a random-task run's tests as its method makes them (not through
    the shield): LaCAM's own, :data:`LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP` around the
    parked AGVs and :data:`LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP` on the static distances, else
    its cost family's :data:`RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP`."""
    if spec.method == "lacam":
        if spec.env_kwargs.get("distance_map") == "parked":
            return LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP
        return LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP
    return RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP[cost_family(spec)]


def training_scale(spec: RunSpec) -> float:
    """A learned run's training cost over the measured run's: its episodes over
    :data:`MEASURED_EPISODES`, times its AGVs over the layout's own fleet for its family's
    :data:`TRAINING_FLEET_SHARE` of the cost."""
    share = TRAINING_FLEET_SHARE[cost_family(spec)]
    fleet = spec.training_fleet / fleet_size(spec.layout, {})
    return spec.episodes / MEASURED_EPISODES * (1.0 - share + share * fleet)


def test_agent_steps(spec: RunSpec, n_agents: Optional[int] = None, test_map: Optional[str] = None) -> int:
    """The most AGV-steps a one-shot run's test can take: its test episodes x their step limit
    x its AGVs (``n_agents``; default: the training fleet). The step limit on the run's layout is
    its ``max_steps`` (the paper plan's 100 where the run sets none); on another map
    (``test_map``, :attr:`~sb3_agv.experiments.runs.RunSpec.test_maps`) three times the map's
    height plus width, a bound of the env's own limit (three times the task's longest start-goal
    distance) on warehouse maps, whose distances are close to the Manhattan ones."""
    if test_map is None or test_map == spec.layout:
        steps = int(spec.env_kwargs.get("max_steps") or PAPER_ENV["max_steps"])
    else:
        _, grid, _ = load_map(test_map)
        steps = 3 * (grid.height + grid.width)
    return spec.eval_episodes * steps * (n_agents or spec.training_fleet)


def lifelong_run_cpu_seconds(spec: RunSpec, retest_of: Optional[RunSpec] = None) -> float:
    """Estimated CPU seconds of a lifelong run: training at :data:`LIFELONG_RUN_CPU_SECONDS`
    (:func:`training_cpu_seconds`) for a learned run, plus its tests' steps at
    :data:`LIFELONG_TEST_SECONDS_PER_STEP`, at least :data:`UNTRAINED_RUN_SECONDS`. A re-test
    of the complete run ``retest_of`` costs the tests it lacks alone."""
    training = training_cpu_seconds(LIFELONG_RUN_CPU_SECONDS, spec) if spec.is_trained and retest_of is None else 0.0
    recorded = set(retest_of.tests) if retest_of is not None else set()
    per_step, per_agent_step = LIFELONG_TEST_SECONDS_PER_STEP[cost_family(spec)]
    # a test is (map, AGVs, shield, progress patience); a stream costs about the same per step on any map
    fleets = [test[1] for test in spec.tests if test not in recorded]
    steps = spec.eval_episodes * spec.lifelong_steps
    return max(UNTRAINED_RUN_SECONDS, training + steps * (per_step * len(fleets) + per_agent_step * sum(fleets)))


def available_cores() -> int:
    """CPU cores this process may use (its affinity where the OS tells it, else ``os.cpu_count()``)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def estimate_sweep(specs: Sequence[Union[RunSpec, float]], workers: int, cores: Optional[int] = None) -> tuple[float, float]:
    """``(cpu_seconds, wall_seconds)`` of doing ``specs`` with ``workers`` runs at a time.

    ``specs``: the runs, or their CPU seconds where the caller knows better (a re-test,
    :func:`run_cpu_seconds` with ``retest_of``). CPU time is the sum of :func:`run_cpu_seconds`.
    Wall time schedules the runs dearest first, each on the worker free soonest; with more workers than ``cores`` (default:
    :func:`available_cores`) the workers share the cores, so every run takes
    ``workers / cores`` times longer.

    Raises:
        ValueError: ``workers`` below 1.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    costs = sorted((spec if isinstance(spec, (int, float)) else run_cpu_seconds(spec) for spec in specs), reverse=True)
    finish = [0.0] * min(workers, max(1, len(costs)))
    for cost in costs:
        heapq.heappush(finish, heapq.heappop(finish) + cost)
    slowdown = max(1.0, workers / (cores or available_cores()))
    return float(sum(costs)), max(finish) * slowdown


def paper_hyperparameters(layout: str, method: str) -> dict:
    """Overrides of the paper plan: :data:`QMIX_LEARNING_RATE` for the QMIX family (MAPPO keeps
    its own settings, whose learning rate is PPO's), a 60 s limit per planner
    call; everything else is the method's own defaults (Table 1)."""
    if method in QMIX_FAMILY:
        return {"learning_rate": QMIX_LEARNING_RATE}
    if method in PLANNER_METHODS:
        return {"time_limit": 60.0}
    return {}  # MAPPO and the control: their own defaults


#: Tiny budgets: a batch of two episodes, so that gradient steps, target updates and the
#: epsilon schedule all run within a handful of episodes.
_SMOKE_OVERRIDES: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        **{method: {"batch_size": 2, "buffer_size": 16, "target_update_interval": 2} for method in QMIX_FAMILY},
        **{method: {"n_steps": 32, "batch_size": 32, "n_epochs": 1} for method in MAPPO_FAMILY},
        "cbs": {"time_limit": 20.0},
        "lacam": {"time_limit": 20.0},
    }
)


def random_task_hyperparameters(layout: str, method: str) -> dict:
    """Overrides of the random-task plan: the paper plan's, with
    :data:`RANDOM_TASK_PLANNER_SECONDS` per planner call, and a QMIX agent network without the
    agent-id input: with a new task every episode an AGV's index says nothing about its role
    (its priority is in its observation), and without it the trained network drives a fleet
    of any size (:meth:`sb3_agv.QMIX.policy_for`)."""
    if method in PLANNER_METHODS:
        return {"time_limit": RANDOM_TASK_PLANNER_SECONDS}
    if method in QMIX_FAMILY:
        return {**paper_hyperparameters(layout, method), "policy_kwargs": {"obs_agent_id": False}}
    return paper_hyperparameters(layout, method)


def smoke_hyperparameters(layout: str, method: str) -> dict:
    """Overrides of the smoke plan: small batches and buffers (see ``_SMOKE_OVERRIDES``)."""
    return dict(_SMOKE_OVERRIDES.get(method, {}))


#: The plans by name.
SWEEP_PLANS: Mapping[str, SweepPlan] = MappingProxyType(
    {
        "paper": SweepPlan(
            name="paper",
            description="section 4 of the paper: 4 layouts x 6 learned methods x 5 seeds x 2000 episodes, CBS, LaCAM, "
            "and the A*-greedy control x 5 seeds",
            layouts=LAYOUTS,
            methods=PARKING_METHODS,
            seeds=(0, 1, 2, 3, 4),
            episodes=2000,
            eval_episodes=1,
            hyperparameters=paper_hyperparameters,
            env_kwargs=PAPER_ENV,
        ),
        "random-tasks": SweepPlan(
            name="random-tasks",
            description=f"train on random tasks ({RANDOM_TASK_EPISODES} episodes), test on 100 unseen tasks beside CBS, "
            "LaCAM, PIBT and the A*-greedy control, the fleets once more through the PIBT shield, and all of it again "
            "with twice the AGVs",
            layouts=LAYOUTS,
            methods=("astar-qmix", "mappo", "astar-mappo", "cbs", "lacam", "pibt", "astar-greedy"),
            seeds=(0, 1, 2),
            episodes=RANDOM_TASK_EPISODES,
            eval_episodes=100,
            hyperparameters=random_task_hyperparameters,
            env_kwargs=RANDOM_TASK_ENV,
            fleet_factors=RANDOM_TASK_FLEET_FACTORS,
            pibt_shield_tests=True,
        ),
        "parked-distance": SweepPlan(
            name="parked-distance",
            description="the paper plan's A*-QMIX, A*-Guided Selection only, A*-Distance Reward only and the "
            "A*-greedy control with A*-distances around parked AGVs: 4 layouts x 5 seeds x 2000 episodes",
            layouts=LAYOUTS,
            methods=("astar-qmix", "astar-selection", "astar-reward", "astar-greedy"),
            seeds=(0, 1, 2, 3, 4),
            episodes=2000,
            eval_episodes=1,
            hyperparameters=paper_hyperparameters,
            env_kwargs=PARKED_DISTANCE_ENV,
        ),
        "lifelong": SweepPlan(
            name="lifelong",
            description=f"lifelong operation: A*-QMIX and MAPPO trained {LIFELONG_EPISODES} episodes with a new goal "
            f"at every arrival, then both, the A*-greedy control and PIBT on 100 unseen {LIFELONG_TEST_STEPS}-step task "
            "streams with 1, 2 and 4 times the fleet, without and with the PIBT shield (and its progress patience "
            f"{LIFELONG_PROGRESS_PATIENCE})",
            layouts=("congested", "large"),
            methods=("astar-qmix", "mappo", "astar-greedy", "pibt"),
            seeds=(0, 1, 2),
            episodes=LIFELONG_EPISODES,
            eval_episodes=100,
            hyperparameters=random_task_hyperparameters,
            env_kwargs=LIFELONG_ENV,
            test_steps=LIFELONG_TEST_STEPS,
            fleet_factors=LIFELONG_FLEET_FACTORS,
            progress_patience=LIFELONG_PROGRESS_PATIENCE,
        ),
        "smoke": SweepPlan(
            name="smoke",
            description="the whole pipeline in about a minute: simple layout, 2 seeds, 4 episodes per run",
            layouts=("simple",),
            methods=PARKING_METHODS,
            seeds=(0, 1),
            episodes=4,
            eval_episodes=1,
            hyperparameters=smoke_hyperparameters,
            env_kwargs=PAPER_ENV,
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
