"""What a run is: a method trained (or a planner or control run) on one layout with one seed and
the plan's env options, its folder, its files and, once complete, its record. The bottom layer of :mod:`sb3_agv.experiments`:
doing a run is :mod:`~sb3_agv.experiments.worker`'s job, planning many
:mod:`~sb3_agv.experiments.plans`', reading them :mod:`~sb3_agv.experiments.report`'s.

A run's folder, ``<root>/<layout>/<method>/seed_<seed>/``, holds:

* ``config.json``: the :class:`RunSpec` (written first);
* ``progress.csv``: one row per training episode (columns
  :data:`sb3_agv.experiments.metrics.PROGRESS_COLUMNS`), learned methods only;
* ``model.zip``: the trained model (SB3 format), learned methods only;
* ``eval.json``: the evaluation harness's metrics of the greedy policy (epsilon = 0), of the
  control or of the planner's plan, see :func:`sb3_agv.evaluation.evaluate`;
* ``rollout.json``: the cells every AGV visits in one greedy episode (for the route figures);
  a lifelong run (:attr:`RunSpec.lifelong`) has none, and its ``eval.json`` holds throughput
  tests instead (:func:`sb3_agv.experiments.rollout.evaluate_lifelong_and_record`);
* ``pibt_shield_eval.json``: a one-shot run's second test (:attr:`RunSpec.test_pibt_shield`),
  the same metrics on the same tasks with the fleet driven through the PIBT shield
  (:func:`sb3_agv.experiments.rollout.evaluate_through_shield_and_record`);
* ``fleets_eval.json``: a one-shot random-task run's tests with other fleet sizes than its
  training fleet (:attr:`RunSpec.test_fleets`) and on other maps (:attr:`RunSpec.test_maps`),
  ``{"tests": [metrics, ...]}`` in :attr:`RunSpec.fleet_tests` order, each with ``layout`` (the
  map) and ``pibt_shield`` saying whether it went through the shield
  (:func:`sb3_agv.experiments.rollout.evaluate_fleets_and_record`);
* ``complete.json``: the completion marker, written last. A folder without it is an
  interrupted run and is redone from scratch by the next sweep. A complete run that a plan
  now asks more tests of (:meth:`RunSpec.extends_tests_of`) is re-tested from its model,
  keeping what it recorded (:func:`sb3_agv.experiments.worker.execute_run`); one asked fewer
  keeps them all (:func:`resumed_spec`);
* ``eta_selection.json``: a guided random-task run's test-time eta chosen on validation tasks
  and its test at that eta, written after the run by ``sb3-agv select-eta``
  (:mod:`~sb3_agv.experiments.eta_selection`); most runs have none.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field, replace
from os import PathLike
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping, Optional, Union

import numpy as np

from sb3_agv.data import MOVINGAI_NAMES
from sb3_agv.envs.config import ON_MAP_ON_TARGET, OPTION_NAMES, PIBT_ON_TARGET
from sb3_agv.envs.layouts import LAYOUTS, load_layout
from sb3_agv.experiments.metrics import Progress, read_progress
from sb3_agv.methods import METHOD_NAMES, Method, get_method

CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
MODEL_FILE = "model.zip"
EVAL_FILE = "eval.json"
ROLLOUT_FILE = "rollout.json"
COMPLETE_FILE = "complete.json"
ETA_SELECTION_FILE = "eta_selection.json"
SHIELD_EVAL_FILE = "pibt_shield_eval.json"
FLEETS_EVAL_FILE = "fleets_eval.json"

RunStatus = Literal["complete", "interrupted", "missing", "retest"]
#: The method kinds a one-shot run may test through the PIBT shield (:attr:`RunSpec.test_pibt_shield`):
#: fleets that choose their own moves; planners and step planners step conflict-free already.
SHIELDED_TEST_KINDS = ("learned", "control")
#: A lifelong test: ``(map, AGVs, through the PIBT shield, the shield's progress patience or
#: None)``; the map is the run's layout but for the tests of :attr:`RunSpec.test_maps`.
LifelongTest = tuple[str, int, bool, Optional[int]]
#: A one-shot test: ``(map, AGVs, through the PIBT shield)``; the map is the run's layout but for
#: the tests of :attr:`RunSpec.test_maps`.
OneShotTest = tuple[str, int, bool]
#: The maps a random-task run may be tested on besides its layout (:attr:`RunSpec.test_maps`):
#: the other paper layouts and the bundled MovingAI maps.
TEST_MAPS: tuple[str, ...] = (*LAYOUTS, *MOVINGAI_NAMES)
#: Env options a plan may set for all its runs: ``make_env``'s ``task`` and the
#: :class:`~sb3_agv.envs.WarehouseConfig` options, except the ones each run sets itself
#: (``seed``: the run's seed; ``reward_distance``: the method's; ``name``: the layout's) or
#: that only concern display (``render_mode``).
ENV_OPTIONS: tuple[str, ...] = ("task", *(n for n in OPTION_NAMES if n not in ("seed", "reward_distance", "name", "render_mode")))


def fleet_size(layout: str, env_kwargs: Mapping[str, Any]) -> int:
    """The AGVs of an env of ``layout`` with the env options ``env_kwargs``: their ``n_agents``,
    else the layout's task size."""
    return int(env_kwargs.get("n_agents") or load_layout(layout).n_agents)


class RunConflictError(ValueError):
    """A run folder holds a run with a different configuration than the one asked for."""


@dataclass(frozen=True)
class RunSpec:
    """What a run is: a method on a layout with a seed, hyperparameters and env options.

    Args:
        layout: one of :data:`sb3_agv.envs.LAYOUTS`.
        method: a name of the registry :data:`sb3_agv.methods.METHODS`.
        seed: seed of the method (weights, exploration; the control's tie-break) and of the env.
        episodes: training episodes (0 for planners and controls, which are not trained).
        eval_episodes: greedy evaluation episodes.
        hyperparameters: keyword overrides of the method's preset (learned methods), of the
            planner's or of the control's constructor; JSON-serialisable values.
        env_kwargs: env options (names in :data:`ENV_OPTIONS`, e.g. ``{"on_target": "finish"}``)
            of every env the run makes: for training and for the test. Empty: the env's
            defaults. JSON-serialisable values.
        test_steps: a lifelong run's (:attr:`lifelong`) steps per test stream; None (default):
            the env's ``max_steps``, as in training.
        test_fleets: a lifelong run's fleet sizes (AGVs) to test, each on its own
            ``eval_episodes`` streams; a one-shot random-task run's other fleet sizes than its
            training fleet, each tested after the training fleet's test on its own
            ``eval_episodes`` unseen tasks (with :attr:`test_pibt_shield` through the shield
            too; ``fleets_eval.json``); empty (default): the training fleet alone.
        test_maps: a random-task run's ``(map, AGVs)`` tests on other maps than its layout
            (names in :data:`TEST_MAPS`, e.g. ``("warehouse-10-20-10-2-1", 32)``), each after
            the tests on its layout. A one-shot run's on ``eval_episodes`` unseen tasks of that
            map and fleet (the same reset seeds), as it is and with :attr:`test_pibt_shield`
            through the shield, into ``fleets_eval.json``; the episode limit there is the env's
            own (three times the task's longest start-goal distance): the run's ``max_steps`` is
            for its layout. A lifelong run's on its ``eval_episodes`` unseen streams of
            :attr:`lifelong_steps` steps, with the shield settings of its other tests, into
            ``eval.json``. Empty (default): no other map.
        test_progress_patience: a shielded lifelong run's third test per fleet size, through
            the PIBT shield with this progress patience (see
            :class:`sb3_agv.planners.CollisionShield`); None (default): no such test. Not for
            a step planner, which is never shielded.
        test_pibt_shield: a one-shot run whose AGVs park (``on_target="stay"``, not lifelong)
            of a learned method or the control: after its test, the same tasks again with the
            fleet driven through the PIBT shield (``pibt_shield_eval.json``); False (default):
            the one test. Not for planners and step planners, whose steps are conflict-free.

    Raises:
        ValueError: an unknown layout or method, a negative budget, a learned method with
            no training episodes (or another with some), hyperparameters or env options that
            are not JSON values, an env option not in :data:`ENV_OPTIONS`, a step planner in
            a world whose AGVs leave the map, a planner in a lifelong world, test steps or a
            progress patience for a run that is not lifelong (or below 1), test fleets for a
            fixed-task one-shot run (or below 1; of a one-shot run, its training fleet or one
            twice), test maps for a run that is not on random tasks (or an unknown map, the run's
            layout, a fleet below 1, one twice), a progress patience for a step planner, or a
            shielded test of a run that is not a learned or control run whose AGVs park.
    """

    layout: str
    method: str
    seed: int
    episodes: int
    eval_episodes: int = 1
    hyperparameters: Mapping[str, Any] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    test_steps: Optional[int] = None
    test_fleets: tuple[int, ...] = ()
    test_maps: tuple[tuple[str, int], ...] = ()
    test_progress_patience: Optional[int] = None
    test_pibt_shield: bool = False

    def __post_init__(self):
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}; expected one of {', '.join(LAYOUTS)}")
        get_method(self.method)  # raises ValueError for an unknown name
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1, got {self.eval_episodes}")
        if self.is_trained != (self.episodes > 0) or self.episodes < 0:
            kind = "a learned method needs a positive number of" if self.is_trained else f"a {self.method_entry.kind} takes 0"
            raise ValueError(f"run {self.method} on {self.layout}: {kind} training episodes, got {self.episodes}")
        unknown = sorted(set(self.env_kwargs) - set(ENV_OPTIONS))
        if unknown:
            raise ValueError(f"run {self.method} on {self.layout}: unknown env option(s) {', '.join(unknown)}; "
                             f"a plan may set {', '.join(ENV_OPTIONS)}")
        on_target = self.env_kwargs.get("on_target", "nothing")
        if self.method_entry.kind == "step planner" and on_target not in PIBT_ON_TARGET:
            raise ValueError(f"run {self.method} on {self.layout}: a step planner drives fleets that stay on the map "
                             f"(on_target {', '.join(ON_MAP_ON_TARGET)} or stay), not on_target={on_target!r}")
        if self.test_pibt_shield and (on_target != "stay" or self.method_entry.kind not in SHIELDED_TEST_KINDS):
            raise ValueError(f"run {self.method} on {self.layout}: the shielded test is for learned and control fleets "
                             f"whose AGVs park at their goals (on_target='stay'), not a {self.method_entry.kind} with "
                             f"on_target={on_target!r}")
        if self.is_planner and self.lifelong:
            raise ValueError(f"run {self.method} on {self.layout}: a planner solves one-shot tasks, and a lifelong "
                             "world (on_target='restart') has none; its yardstick is the step planner pibt")
        object.__setattr__(self, "test_fleets", tuple(int(n) for n in self.test_fleets))
        for name in ("test_steps", "test_progress_patience"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, int(getattr(self, name)))
        if (self.test_steps is not None or self.test_progress_patience is not None) and not self.lifelong:
            raise ValueError(f"run {self.method} on {self.layout}: test_steps and test_progress_patience are for "
                             "lifelong runs (on_target='restart')")
        if self.test_fleets and not (self.lifelong or self.random_tasks):
            raise ValueError(f"run {self.method} on {self.layout}: test_fleets are for lifelong runs and runs on "
                             "random tasks (task='random'); a fixed task has the layout's fleet")
        if not self.lifelong and (self.training_fleet in self.test_fleets or len(set(self.test_fleets)) < len(self.test_fleets)):
            raise ValueError(f"run {self.method} on {self.layout}: a one-shot run's test_fleets are other fleets than "
                             f"its training fleet ({self.training_fleet} AGVs, tested in {EVAL_FILE}), each once; got "
                             f"{list(self.test_fleets)}")
        if self.test_progress_patience is not None and self.method_entry.kind == "step planner":
            raise ValueError(f"run {self.method} on {self.layout}: a step planner is not shielded, so it takes no "
                             "test_progress_patience")
        if any(n is not None and n < 1 for n in (self.test_steps, self.test_progress_patience, *self.test_fleets)):
            raise ValueError(f"run {self.method} on {self.layout}: test steps, fleet sizes and progress patience must "
                             f"be >= 1, got {self.test_steps}, {list(self.test_fleets)} and {self.test_progress_patience}")
        self._check_test_maps()
        for name in ("hyperparameters", "env_kwargs"):
            try:
                # Stored as its JSON form, so a spec read back from config.json compares equal.
                normalised = json.loads(json.dumps(dict(getattr(self, name))))
            except TypeError as exc:
                raise ValueError(f"run {self.method} on {self.layout}: {name} must be JSON values: {exc}") from None
            object.__setattr__(self, name, normalised)

    def _check_test_maps(self) -> None:
        """Normalise :attr:`test_maps` to ``(str, int)`` pairs and refuse bad ones (see the class)."""
        try:
            maps = tuple((str(name), int(n_agents)) for name, n_agents in self.test_maps)
        except (TypeError, ValueError):
            raise ValueError(f"run {self.method} on {self.layout}: test_maps are (map, AGVs) pairs, got "
                             f"{list(self.test_maps)}") from None
        object.__setattr__(self, "test_maps", maps)
        if not maps:
            return
        where = f"run {self.method} on {self.layout}"
        if not self.random_tasks:
            raise ValueError(f"{where}: test_maps are for runs on random tasks (task='random'); a fixed task "
                             "belongs to its layout")
        for name, n_agents in maps:
            if name not in TEST_MAPS:
                raise ValueError(f"{where}: unknown test map {name!r}; expected one of {', '.join(TEST_MAPS)}")
            if name == self.layout:
                raise ValueError(f"{where}: the test map {name!r} is the run's own layout; its other fleets are "
                                 "test_fleets")
            if n_agents < 1:
                raise ValueError(f"{where}: a test map's fleet must be >= 1 AGV, got {n_agents} on {name}")
        if len(set(maps)) < len(maps):
            raise ValueError(f"{where}: each test map and fleet once, got {[list(m) for m in maps]}")

    @property
    def method_entry(self) -> Method:
        """The method's registry entry (label, kind, algorithm, reward distance)."""
        return get_method(self.method)

    @property
    def is_trained(self) -> bool:
        """Whether the method is trained (a learned method: the run has a progress file and a model)."""
        return self.method_entry.learned

    @property
    def is_planner(self) -> bool:
        """Whether the method is a search-based planner (no training, one run per layout)."""
        return self.method_entry.kind == "planner"

    @property
    def random_tasks(self) -> bool:
        """Whether the run trains and tests on random tasks (``env_kwargs["task"] == "random"``)."""
        return self.env_kwargs.get("task") == "random"

    @property
    def lifelong(self) -> bool:
        """Whether the run trains and tests lifelong (``env_kwargs["on_target"] == "restart"``):
        its test measures throughput (:mod:`sb3_agv.experiments.throughput`), not success."""
        return self.env_kwargs.get("on_target") == "restart"

    @property
    def training_fleet(self) -> int:
        """The run's AGVs in training (:func:`fleet_size`)."""
        return fleet_size(self.layout, self.env_kwargs)

    @property
    def lifelong_fleets(self) -> tuple[int, ...]:
        """The fleet sizes a lifelong run is tested with: :attr:`test_fleets`, or the training
        fleet alone (:attr:`training_fleet`)."""
        return self.test_fleets or (self.training_fleet,)

    @property
    def lifelong_steps(self) -> int:
        """Steps of each of a lifelong run's test streams, on every map: :attr:`test_steps`, or
        the training episodes' ``max_steps``."""
        return self.test_steps or int(self.env_kwargs["max_steps"])

    @property
    def lifelong_tests(self) -> tuple[LifelongTest, ...]:
        """The tests of a lifelong run, in ``eval.json``'s order: per fleet size of
        :attr:`lifelong_fleets` on its layout, then per ``(map, AGVs)`` of :attr:`test_maps`, the
        fleet as it is, then (unless a step planner) through the PIBT shield, then with
        :attr:`test_progress_patience` through the shield with that progress patience."""
        shields: list[tuple[bool, Optional[int]]] = [(False, None)]
        if self.method_entry.kind != "step planner":
            shields.append((True, None))
            if self.test_progress_patience is not None:
                shields.append((True, self.test_progress_patience))
        worlds = [(self.layout, n_agents) for n_agents in self.lifelong_fleets] + list(self.test_maps)
        return tuple((name, n_agents, *shield) for name, n_agents in worlds for shield in shields)

    @property
    def one_shot_tests(self) -> tuple[OneShotTest, ...]:
        """The tests of a one-shot run: the training fleet's (``eval.json``), with
        :attr:`test_pibt_shield` its shielded one (``pibt_shield_eval.json``), then
        :attr:`fleet_tests`."""
        own = ((self.layout, self.training_fleet, False),)
        if self.test_pibt_shield:
            own += ((self.layout, self.training_fleet, True),)
        return own + self.fleet_tests

    @property
    def fleet_tests(self) -> tuple[OneShotTest, ...]:
        """A one-shot run's tests with other fleets (``fleets_eval.json``'s order): per fleet of
        :attr:`test_fleets` on its layout, then per ``(map, AGVs)`` of :attr:`test_maps`, the fleet
        as it is, then with :attr:`test_pibt_shield` through the shield."""
        shields = (False, True) if self.test_pibt_shield else (False,)
        worlds = [(self.layout, n_agents) for n_agents in self.test_fleets] + list(self.test_maps)
        return tuple((name, n_agents, shield) for name, n_agents in worlds for shield in shields)

    @property
    def tests(self) -> tuple[Union[LifelongTest, OneShotTest], ...]:
        """The run's tests: :attr:`lifelong_tests` of a lifelong run, else :attr:`one_shot_tests`."""
        return self.lifelong_tests if self.lifelong else self.one_shot_tests

    def extends_tests_of(self, stored: "RunSpec") -> bool:
        """Whether this run is ``stored`` with more tests and otherwise the same (training, test
        tasks or streams and their length): a lifelong run with a superset of its
        :attr:`lifelong_tests` (from more fleet sizes, maps or a progress patience), or a one-shot run
        with a superset of its :attr:`one_shot_tests` (the shielded test, other fleet sizes or maps).
        Such a complete run is re-tested from its model instead of made again (status
        ``"retest"`` of :func:`run_status`)."""
        return self._same_but_tests(stored) and set(stored.tests) <= set(self.tests)

    def with_tests_of(self, stored: "RunSpec") -> Optional["RunSpec"]:
        """This run asking every test ``stored`` recorded as well: ``stored``'s fleets and maps
        first (in its order, so that its files keep theirs), then this run's others, the shielded
        test if either has it, the progress patience of whichever has one; ``stored`` itself when
        that adds no test to it. None when the two differ in more than their tests (training,
        test tasks or streams and their length) or in their progress patience (both set,
        unequal): no run holds both."""
        patience = {self.test_progress_patience, stored.test_progress_patience} - {None}
        if not self._same_but_tests(stored) or len(patience) > 1:
            return None

        def union(recorded: Iterable, asked: Iterable) -> tuple:
            recorded = tuple(recorded)
            return recorded + tuple(item for item in asked if item not in recorded)

        recorded_fleets, asked_fleets = ((stored.lifelong_fleets, self.lifelong_fleets) if self.lifelong
                                         else (stored.test_fleets, self.test_fleets))
        fleets = union(recorded_fleets, asked_fleets) if self.test_fleets or stored.test_fleets else ()
        merged = replace(stored, test_fleets=fleets,
                         test_maps=union(stored.test_maps, self.test_maps),
                         test_progress_patience=next(iter(patience), None),
                         test_pibt_shield=self.test_pibt_shield or stored.test_pibt_shield)
        return stored if set(merged.tests) == set(stored.tests) else merged

    def _same_but_tests(self, other: "RunSpec") -> bool:
        """Whether the two runs differ in their tests alone (which fleets, maps, shield and
        progress patience), not in training, test tasks or streams."""
        test_fields = {"test_fleets": None, "test_maps": None, "test_progress_patience": None, "test_pibt_shield": None}
        return self.lifelong == other.lifelong and {**self.to_dict(), **test_fields} == {**other.to_dict(), **test_fields}

    @property
    def label(self) -> str:
        """The method's name in the paper's tables."""
        return self.method_entry.label

    @property
    def relative_path(self) -> Path:
        """``<layout>/<method>/seed_<seed>``, the run's folder below the sweep root."""
        return Path(self.layout) / self.method / f"seed_{self.seed}"

    def to_dict(self) -> dict:
        """JSON-ready dict (the content of ``config.json``)."""
        return {
            "layout": self.layout,
            "method": self.method,
            "seed": self.seed,
            "episodes": self.episodes,
            "eval_episodes": self.eval_episodes,
            "hyperparameters": dict(self.hyperparameters),
            "env_kwargs": dict(self.env_kwargs),
            **({"test_steps": self.test_steps, "test_fleets": list(self.test_fleets),
                "test_progress_patience": self.test_progress_patience} if self.lifelong else {}),
            # only when set, so that the configs of runs made before these tests still match
            **({"test_fleets": list(self.test_fleets)} if self.test_fleets and not self.lifelong else {}),
            **({"test_maps": [list(test) for test in self.test_maps]} if self.test_maps else {}),
            **({"test_pibt_shield": True} if self.test_pibt_shield else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RunSpec":
        """Inverse of :meth:`to_dict`. A config without ``env_kwargs`` (written before plans had
        env options) was made with the env's defaults: it reads as no env options.

        Raises:
            ValueError: a missing field (named) or a bad value.
        """
        missing = [key for key in ("layout", "method", "seed", "episodes") if key not in data]
        if missing:
            raise ValueError(f"run config lacks field(s) {', '.join(missing)}")
        return cls(
            layout=data["layout"],
            method=data["method"],
            seed=int(data["seed"]),
            episodes=int(data["episodes"]),
            eval_episodes=int(data.get("eval_episodes", 1)),
            hyperparameters=data.get("hyperparameters", {}),
            env_kwargs=data.get("env_kwargs", {}),
            test_steps=data.get("test_steps"),
            test_fleets=tuple(data.get("test_fleets", ())),
            test_maps=tuple(data.get("test_maps", ())),
            test_progress_patience=data.get("test_progress_patience"),
            test_pibt_shield=bool(data.get("test_pibt_shield", False)),
        )


def read_spec(folder: Union[str, PathLike]) -> RunSpec:
    """The :class:`RunSpec` stored in ``folder/config.json``.

    Raises:
        ValueError: the file is missing or not a run config (the path is named).
    """
    path = Path(folder) / CONFIG_FILE
    try:
        return RunSpec.from_dict(json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{path} is not a readable run config: {exc}") from exc


def resumed_spec(folder: Union[str, PathLike], spec: RunSpec) -> RunSpec:
    """The spec a sweep gives the run ``spec`` in ``folder``: for a complete run made with
    other tests and otherwise the same, every test it recorded and ``spec``'s others
    (:meth:`RunSpec.with_tests_of`), so that a sweep never drops a recorded test: resumed with
    fewer tests than a run has (the command that began the root, say) it skips the run, asked
    others it adds them. Else ``spec`` (which :func:`run_status` then refuses if the folder's run
    was made with other training settings)."""
    folder = Path(folder)
    if not (folder / COMPLETE_FILE).exists():
        return spec
    return spec.with_tests_of(read_spec(folder)) or spec


def run_status(folder: Union[str, PathLike], spec: Optional[RunSpec] = None) -> RunStatus:
    """Whether the run in ``folder`` is ``"complete"`` (its marker exists), ``"interrupted"``
    (the folder exists without a marker), ``"missing"``, or ``"retest"``: a complete run that
    ``spec`` asks more tests of (:meth:`RunSpec.extends_tests_of`).

    Args:
        folder: the run folder.
        spec: when given, a complete run must have been made with this spec, or with more tests
            and otherwise the same (complete too), or be one to retest, and on the task its env
            gets today (the starts and goals its ``rollout.json`` recorded), so that a change
            of a layout's default task is not mistaken for the same run.

    Raises:
        RunConflictError: a complete run in ``folder`` was made with another spec or on
            another task, so skipping it would mix configurations (use another sweep root
            or delete it).
    """
    folder = Path(folder)
    if not folder.exists():
        return "missing"
    if not (folder / COMPLETE_FILE).exists():
        return "interrupted"
    stored = read_spec(folder) if spec is not None else None
    if stored is not None and stored != spec:
        if spec.extends_tests_of(stored):
            return "retest"
        if not stored.extends_tests_of(spec):
            # Name the fields that differ (hyperparameters, env options, budgets) before the configs.
            old, new = stored.to_dict(), spec.to_dict()
            differ = ", ".join(key for key in new if old.get(key) != new[key])
            raise RunConflictError(
                f"{folder} holds a complete run made with other {differ}: config {old}, "
                f"not the requested {new}; use another output folder or delete this run"
            )
    if spec is not None:
        _check_task(folder, spec)
    return "complete"


def _check_task(folder: Path, spec: RunSpec) -> None:
    """Raise RunConflictError when the run's recorded starts and goals are not those of the
    task ``spec``'s env has now (skipped for random tasks and runs without a rollout)."""
    rollout = folder / ROLLOUT_FILE
    if spec.random_tasks or not rollout.exists():
        return
    from sb3_agv.envs.warehouse import make_env

    env = make_env(spec.layout, **spec.env_kwargs)
    env.reset(seed=spec.seed)
    recorded = read_json(rollout)
    expected = {"starts": [list(cell) for cell in env.starts], "goals": [list(cell) for cell in env.goals]}
    if any(recorded.get(key) != value for key, value in expected.items()):
        raise RunConflictError(
            f"{folder} holds a complete run made on another task of {spec.layout} than the one its env has now "
            f"(env options {dict(spec.env_kwargs) or 'none'}): the layout's default task may have changed; "
            "set the plan's env_kwargs task to the one the run used, or use another output folder"
        )


def write_run_files(folder: Union[str, PathLike], files: Mapping[str, bytes]) -> None:
    """Write a run's files (from :func:`sb3_agv.experiments.worker.execute_run_to_files`) into
    ``folder``, replacing what was there; the completion marker goes last.

    Raises:
        ValueError: ``files`` has no completion marker or a name that is not a plain file name.
    """
    if COMPLETE_FILE not in files:
        raise ValueError(f"run files lack the completion marker {COMPLETE_FILE}")
    for name in files:
        if Path(name).name != name or name in ("", ".", ".."):
            raise ValueError(f"run file name {name!r} is not a plain file name")
    folder = Path(folder)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name in sorted(files, key=lambda n: n == COMPLETE_FILE):
        (folder / name).write_bytes(files[name])


@dataclass(frozen=True)
class RunRecord:
    """A complete run, loaded for the report.

    Attributes:
        folder: the run folder.
        spec: its configuration.
        progress: the training progress columns (None for planners and controls).
        evaluation: the ``eval.json`` metrics, in the current definitions
            (:func:`upgrade_evaluation`); a lifelong run's throughput tests as written.
        rollout: the ``rollout.json`` content: ``starts``, ``goals`` and ``paths`` (one list
            of ``[row, col]`` per AGV), or None when the rollout is missing.
        seconds: wall time of the whole run (training, saving, testing), from ``complete.json``;
            None when the marker does not say.
        eta_selection: the ``eta_selection.json`` content (the test-time eta chosen on
            validation tasks and the test at it, see
            :func:`sb3_agv.experiments.eta_selection.select_eta`), or None when there is none.
        shield_evaluation: the ``pibt_shield_eval.json`` metrics (the test through the PIBT
            shield, :attr:`RunSpec.test_pibt_shield`), in the current definitions, or None when
            the run has none.
        fleet_evaluations: the ``fleets_eval.json`` tests (other fleet sizes and maps,
            :attr:`RunSpec.fleet_tests`), each the metrics in the current definitions with
            ``pibt_shield``; empty when the run has none.
    """

    folder: Path
    spec: RunSpec
    progress: Optional[Progress]
    evaluation: dict
    rollout: Optional[dict]
    seconds: Optional[float] = None
    eta_selection: Optional[dict] = None
    shield_evaluation: Optional[dict] = None
    fleet_evaluations: tuple[dict, ...] = ()


def load_run(folder: Union[str, PathLike]) -> RunRecord:
    """Load a complete run.

    Raises:
        ValueError: the run is not complete or one of its files is unreadable (named).
    """
    folder = Path(folder)
    if run_status(folder) != "complete":
        raise ValueError(f"{folder} is not a complete run (no {COMPLETE_FILE})")
    spec = read_spec(folder)
    progress = read_progress(folder / PROGRESS_FILE) if spec.is_trained else None
    rollout_path, shield_path, fleets_path = folder / ROLLOUT_FILE, folder / SHIELD_EVAL_FILE, folder / FLEETS_EVAL_FILE
    return RunRecord(
        folder=folder,
        spec=spec,
        progress=progress,
        evaluation=read_json(folder / EVAL_FILE) if spec.lifelong else upgrade_evaluation(read_json(folder / EVAL_FILE)),
        rollout=read_json(rollout_path) if rollout_path.exists() else None,
        seconds=read_json(folder / COMPLETE_FILE).get("seconds"),
        eta_selection=read_eta_selection(folder),
        shield_evaluation=upgrade_evaluation(read_json(shield_path)) if shield_path.exists() else None,
        fleet_evaluations=tuple(upgrade_evaluation(test) for test in read_json(fleets_path)["tests"])
        if fleets_path.exists() else (),
    )


def read_eta_selection(folder: Union[str, PathLike]) -> Optional[dict]:
    """The ``eta_selection.json`` of the run in ``folder``, or None when it has none.

    Raises:
        ValueError: the file is there but unreadable (named).
    """
    path = Path(folder) / ETA_SELECTION_FILE
    return read_json(path) if path.exists() else None


def upgrade_evaluation(values: Mapping[str, Any]) -> dict:
    """``eval.json``'s metrics in the current definitions (see :mod:`sb3_agv.evaluation.harness`).

    Files written before the paper's deadlock definition was adopted have no ``stuck_rate``:
    their ``deadlock_rate`` was what is now the stuck rate, so it moves to ``stuck_rate``,
    ``deadlock_rate`` becomes the paper's 1 - ``arrival_rate``, and ``intervention_rate``,
    which they did not measure, is None (shown as missing, never guessed). Their
    ``collision_rate`` already had the paper's definition and stays. ``legacy_metrics`` says
    whether the file was such an old one. Episode entries are left as they are (in old files
    an episode's ``deadlocked`` counts stuck AGVs).
    """
    values = dict(values)
    legacy = "stuck_rate" not in values
    if legacy:
        values["stuck_rate"] = values.pop("deadlock_rate", None)
        arrival = values.get("arrival_rate")
        values["deadlock_rate"] = None if arrival is None else 1.0 - float(arrival)
        values["intervention_rate"] = None
    values["legacy_metrics"] = legacy
    return values


def find_runs(root: Union[str, PathLike]) -> tuple[list[Path], list[Path]]:
    """The run folders below ``root``: ``(complete, interrupted)``, each sorted.

    Raises:
        ValueError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder of runs")
    folders = sorted(path.parent for path in root.glob(f"*/*/seed_*/{CONFIG_FILE}"))
    complete = [f for f in folders if (f / COMPLETE_FILE).exists()]
    interrupted = [f for f in folders if not (f / COMPLETE_FILE).exists()]
    return complete, interrupted


@dataclass
class TableReport:
    """A sweep's report that is one table (the random-task and lifelong sweeps').

    Attributes:
        root: the sweep root.
        records: the complete runs.
        interrupted: folders of runs without a completion marker (left out).
        rows: the table, one dict per row.
    """

    root: Path
    records: list[RunRecord] = field(repr=False)
    interrupted: list[Path]
    rows: list[dict]


def load_sweep(root: Union[str, PathLike]) -> tuple[list[RunRecord], list[Path]]:
    """``(records, interrupted)``: every complete run below ``root``, loaded, and the folders of
    the interrupted ones.

    Raises:
        ValueError: ``root`` is not a folder, or a run file is unreadable (named).
    """
    complete, interrupted = find_runs(root)
    return [load_run(folder) for folder in complete], interrupted


def group_runs(records: Iterable[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Runs by ``(layout, method)``, in layout then registry order, each list by seed."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    order = sorted(records, key=lambda r: (LAYOUTS.index(r.spec.layout), METHOD_NAMES.index(r.spec.method), r.spec.seed))
    for record in order:
        groups.setdefault((record.spec.layout, record.spec.method), []).append(record)
    return groups


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` to ``path`` as indented JSON with sorted keys, NumPy scalars and arrays
    as plain values (how ``config.json``, ``eval.json`` and ``complete.json`` are written)."""
    path.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_value) + "\n")


def _json_value(value: Any):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"a value of type {type(value).__name__} is not JSON-serialisable")


def read_json(path: Path) -> dict:
    """The JSON content of a run file.

    Raises:
        ValueError: the file is missing or not JSON (the path is named).
    """
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable JSON: {exc}") from exc
