"""The test phase of a run: evaluate the trained model (or the run's planner or control) with
:func:`sb3_agv.evaluation.evaluate` on the layout's default task (or, for a run that trains on
random tasks, on unseen ones: :data:`UNSEEN_TASK_SEED`), greedy, and write what it
measured (``eval.json``) and the cells every AGV visited (``rollout.json``), both recorded by
the harness. A run with :attr:`~sb3_agv.experiments.runs.RunSpec.test_pibt_shield` is tested
again through the PIBT shield, one with :attr:`~sb3_agv.experiments.runs.RunSpec.test_fleets`
with those fleet sizes too, one with :attr:`~sb3_agv.experiments.runs.RunSpec.test_maps` on those
maps (:func:`evaluate_one_shot`). A lifelong run
(``on_target="restart"``) is tested for throughput instead (:func:`evaluate_lifelong_and_record`),
on its layout and its test maps.
Importing it does not import torch, so planner runs start fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional, Sequence

from sb3_agv.envs.warehouse import WarehouseEnv, make_env
from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.runs import (
    EVAL_FILE,
    FLEETS_EVAL_FILE,
    ROLLOUT_FILE,
    SHIELD_EVAL_FILE,
    LifelongTest,
    OneShotTest,
    RunSpec,
    write_json,
)

#: The env's reward distance when a method has none (planners, controls): the test metrics
#: do not depend on it, only the rewards the env hands out do.
DEFAULT_REWARD_DISTANCE = "astar"


#: Reset seed of the first test episode of a run that trains on random tasks
#: (``env_kwargs["task"] == "random"``); episode ``k`` resets with ``UNSEEN_TASK_SEED + k``.
#: A training env draws its tasks from the one stream of the run's seed and never reseeds, so
#: the test tasks are ones no training episode saw, and every method of a plan (planners and
#: control included) is tested on the same tasks.
UNSEEN_TASK_SEED = 1_000_000


def evaluation_seed(spec: RunSpec) -> int:
    """The reset seed of a run's first test episode: the run's seed, or :data:`UNSEEN_TASK_SEED`
    for random-task runs."""
    return UNSEEN_TASK_SEED if spec.random_tasks else spec.seed


def evaluation_env(spec: RunSpec, layout: Optional[str] = None, **overrides: Any) -> WarehouseEnv:
    """The env a run is tested on: the layout's default task, seeded with the run's seed, with
    the reward distance the method trained with (:data:`DEFAULT_REWARD_DISTANCE` for planners
    and controls) and the plan's env options (``spec.env_kwargs``, as in training), with
    ``overrides`` on top (a lifelong test's fleet size and stream length); on the map ``layout``
    (default: the run's layout), with the env's own episode limit unless ``overrides`` set one
    (the run's ``max_steps`` is for its layout's size)."""
    reward_distance = spec.method_entry.reward_distance or DEFAULT_REWARD_DISTANCE
    options = dict(spec.env_kwargs)
    if layout is not None and layout != spec.layout:
        options["max_steps"] = None
    options.update(overrides)
    return make_env(layout or spec.layout, reward_distance=reward_distance, seed=spec.seed, **options)


def untrained_fleet(spec: RunSpec, env: Optional[WarehouseEnv] = None):
    """The fleet policy of a control or step-planner run, built as its sweep run builds it: on
    the run's test env (its map and distance map; ``env`` when the caller has built it already,
    default :func:`evaluation_env` of ``spec``), its tie-break seeded with the run's seed, a
    control with the run's options."""
    env = env if env is not None else evaluation_env(spec)
    if spec.method_entry.kind == "step planner":
        from sb3_agv.planners import make_step_planner

        return make_step_planner(spec.method, env, seed=spec.seed)
    from sb3_agv.evaluation.controls import make_control

    return make_control(spec.method, env, seed=spec.seed, **spec.hyperparameters)


def fleet_on(spec: RunSpec, env: WarehouseEnv, model: Any = None):
    """The fleet policy that drives ``env`` in a run's test: ``model``'s for ``env``'s fleet
    (through ``policy_for`` where it has one; a planner as it is), or for a run without a model
    its control or step planner (:func:`untrained_fleet`)."""
    if model is None:
        return untrained_fleet(spec, env)
    return model.policy_for(env) if hasattr(model, "policy_for") else model


def fleet_for_test(spec: RunSpec, env: WarehouseEnv, model: Any, pibt_shield: bool,
                   progress_patience: Optional[int] = None) -> tuple[Any, str]:
    """The fleet of one of a run's tests on ``env`` and the suffix of its name: :func:`fleet_on`,
    as it is or through the PIBT shield (:func:`~sb3_agv.evaluation.pibt_shield.with_stuck_agv_help`:
    seeded with the run's seed, default patience, ``progress_patience``, its AGVs parking where
    ``env``'s ``on_target`` says). Built anew for every test, so that a control's tie-breaks are
    drawn afresh from the run's seed: no test depends on the ones before it, a re-test adds what
    a run made with it would hold, and ``sb3-agv evaluate`` or ``sb3-agv lifelong`` with ``--seed
    1000000 --method-seed SEED`` repeats it."""
    from sb3_agv.evaluation.pibt_shield import with_stuck_agv_help

    return with_stuck_agv_help(fleet_on(spec, env, model), env.grid, spec.seed, None, pibt_shield, progress_patience,
                               stay=env.on_target == "stay")


def evaluate_and_record(spec: RunSpec, folder: Path, method: Any) -> dict:
    """Test ``method`` (the trained model, the run's planner or control) for ``spec.eval_episodes``
    episodes and write ``eval.json`` and ``rollout.json`` (the AGVs' cells in the last test
    episode) to ``folder``.

    Returns:
        the evaluation metrics as a dict (the content of ``eval.json``).
    """
    env = evaluation_env(spec)
    result = evaluate(method, env, n_episodes=spec.eval_episodes, seed=evaluation_seed(spec), record_paths=True)
    values = result.to_dict()
    write_json(folder / EVAL_FILE, values)
    rollout = {
        "layout": spec.layout,
        "method": spec.method,
        "seed": spec.seed,
        "starts": [list(cell) for cell in env.starts],
        "goals": [list(cell) for cell in env.goals],
        "paths": [[list(cell) for cell in path] for path in result.episodes[-1].paths],
    }
    (folder / ROLLOUT_FILE).write_text(json.dumps(rollout) + "\n")
    return values


def evaluate_one_shot(spec: RunSpec, test: OneShotTest, method: Any = None) -> dict:
    """One of a one-shot run's tests after its first
    (:attr:`~sb3_agv.experiments.runs.RunSpec.one_shot_tests`): the run's fleet (:func:`fleet_on`
    of ``method``) with ``test``'s AGVs on ``test``'s map (:func:`evaluation_env`), on the run's
    unseen tasks for that map and fleet (the first test's reset seeds), through the PIBT shield
    for AGVs that park where ``test`` says (:class:`sb3_agv.evaluation.PIBTShield` with
    ``stay=True``, seeded with the run's seed, default patience).

    Args:
        spec: the run.
        test: ``(map, AGVs, through the PIBT shield)``.
        method: the trained model of a learned run (at its current eta), the planner of a
            planner run; None for a control or step planner.

    Returns:
        the evaluation metrics as a dict (as in ``eval.json``).
    """
    layout, n_agents, pibt_shield = test
    env = evaluation_env(spec, layout, n_agents=n_agents)
    fleet, suffix = fleet_for_test(spec, env, method, pibt_shield)
    return evaluate(fleet, env, n_episodes=spec.eval_episodes, seed=evaluation_seed(spec),
                    name=spec.label + suffix).to_dict()


def evaluate_through_shield_and_record(spec: RunSpec, folder: Path, model: Any = None) -> dict:
    """The run's shielded test of its training fleet (:func:`evaluate_one_shot`), written to
    ``folder/pibt_shield_eval.json``; returns its content."""
    values = evaluate_one_shot(spec, (spec.layout, spec.training_fleet, True), model)
    write_json(folder / SHIELD_EVAL_FILE, values)
    return values


def evaluate_fleets(spec: RunSpec, method: Any = None, recorded: Sequence[dict] = ()) -> list[dict]:
    """A one-shot run's tests with other fleets or on other maps
    (:attr:`~sb3_agv.experiments.runs.RunSpec.fleet_tests`, :func:`evaluate_one_shot` each), in
    that order, each metrics dict with ``pibt_shield`` added; the tests in ``recorded`` (entries
    made before, a re-test) are kept as they are and not run again."""
    done = {one_shot_test_key(test): test for test in recorded}
    return [done.get(test) or {**evaluate_one_shot(spec, test, method), "pibt_shield": test[2]}
            for test in spec.fleet_tests]


def evaluate_fleets_and_record(spec: RunSpec, folder: Path, method: Any = None, recorded: Sequence[dict] = ()) -> dict:
    """:func:`evaluate_fleets`, written to ``folder/fleets_eval.json`` as ``{"tests": [...]}``;
    returns its content."""
    values = {"tests": evaluate_fleets(spec, method, recorded)}
    write_json(folder / FLEETS_EVAL_FILE, values)
    return values


def one_shot_test_key(test: dict) -> OneShotTest:
    """Which of :attr:`~sb3_agv.experiments.runs.RunSpec.fleet_tests` an entry of
    ``fleets_eval.json`` (or of an eta selection's ``fleet_evaluations``) is: its map (the env's
    name, ``layout``), AGVs and whether it went through the shield."""
    return test["layout"], test["n_agents"], test["pibt_shield"]


def lifelong_test_key(test: dict) -> LifelongTest:
    """Which of :attr:`~sb3_agv.experiments.runs.RunSpec.lifelong_tests` an entry of a lifelong
    ``eval.json`` is: its map (the env's name, ``layout``), AGVs, shield and progress patience (an
    entry written before the progress patience existed had none)."""
    return test["layout"], test["n_agents"], test["pibt_shield"], test.get("progress_patience")


def evaluate_lifelong_and_record(spec: RunSpec, folder: Path, model: Any = None, recorded: Sequence[dict] = ()) -> dict:
    """Test a lifelong run (:attr:`~sb3_agv.experiments.runs.RunSpec.lifelong`) and write ``eval.json``.

    Each test of :attr:`~sb3_agv.experiments.runs.RunSpec.lifelong_tests` runs a fresh fleet of
    the run (:func:`fleet_for_test`: ``model`` driving a fleet of that size through ``policy_for``
    where it has one, or the run's control or step planner, :func:`untrained_fleet`) on the test's map (the run's layout
    or one of its test maps, :func:`evaluation_env`) on ``spec.eval_episodes`` unseen task
    streams of :attr:`~sb3_agv.experiments.runs.RunSpec.lifelong_steps` steps (reset seeds from
    :data:`UNSEEN_TASK_SEED`, the same streams for every method) with
    :func:`sb3_agv.evaluation.lifelong.evaluate_lifelong`:
    as it is, through the PIBT shield (:class:`sb3_agv.evaluation.PIBTShield`, seeded with the
    run's seed, default patience), which made the learned fleets' best lifelong steps
    (docs/results/README.md), and with ``spec.test_progress_patience`` through the shield with
    that progress patience. A step planner runs the first alone.

    Args:
        spec: the run.
        folder: the run folder.
        model: the trained model of a learned run; None for a control or step planner.
        recorded: tests this run recorded before (entries of its ``eval.json``, a re-test):
            they are kept as they are, and only the others run.

    Returns:
        the content of ``eval.json``: ``{"lifelong": [test, ...]}``, one
        :meth:`~sb3_agv.evaluation.lifelong.LifelongResult.to_dict` per test, with
        ``pibt_shield`` and ``progress_patience`` saying which.
    """
    from sb3_agv.evaluation.lifelong import evaluate_lifelong

    done = {lifelong_test_key(test): test for test in recorded}
    tests = []
    for world in dict.fromkeys(test[:2] for test in spec.lifelong_tests):
        world_tests = [test for test in spec.lifelong_tests if test[:2] == world]
        if any(test not in done for test in world_tests):
            layout, n_agents = world
            env = evaluation_env(spec, layout, n_agents=n_agents, max_steps=spec.lifelong_steps)
        for test in world_tests:
            if test not in done:
                *_, pibt_shield, progress_patience = test
                helped, suffix = fleet_for_test(spec, env, model, pibt_shield, progress_patience)
                result = evaluate_lifelong(helped, env, n_episodes=spec.eval_episodes, seed=UNSEEN_TASK_SEED,
                                           name=spec.label + suffix)
                done[test] = {**result.to_dict(), "pibt_shield": pibt_shield, "progress_patience": progress_patience}
            tests.append(done[test])
    values = {"lifelong": tests}
    write_json(folder / EVAL_FILE, values)
    return values
