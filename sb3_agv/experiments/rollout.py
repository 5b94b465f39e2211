"""The test phase of a run: evaluate the trained model (or the run's planner or control) with
:func:`sb3_agv.evaluation.evaluate` on the layout's default task (or, for a run that trains on
random tasks, on unseen ones: :data:`UNSEEN_TASK_SEED`), greedy, and write what it
measured (``eval.json``) and the cells every AGV visited (``rollout.json``), both recorded by
the harness. Importing it does not import torch, so planner runs start fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

from sb3_agv.envs.warehouse import WarehouseEnv, make_env
from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.runs import EVAL_FILE, ROLLOUT_FILE, RunSpec, write_json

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


def evaluation_env(spec: RunSpec) -> WarehouseEnv:
    """The env a run is tested on: the layout's default task, seeded with the run's seed, with
    the reward distance the method trained with (:data:`DEFAULT_REWARD_DISTANCE` for planners
    and controls) and the plan's env options (``spec.env_kwargs``, as in training)."""
    reward_distance = spec.method_entry.reward_distance or DEFAULT_REWARD_DISTANCE
    return make_env(spec.layout, reward_distance=reward_distance, seed=spec.seed, **spec.env_kwargs)


def run_control(spec: RunSpec, env: Optional[WarehouseEnv] = None):
    """The control of a control run (``spec`` of a control method), built as its sweep run
    builds it: on the run's test env (its map and distance map; ``env`` when the caller has
    built it already, default :func:`evaluation_env` of ``spec``), its tie-break seeded with
    the run's seed, with the run's options."""
    from sb3_agv.evaluation.controls import make_control

    return make_control(spec.method, env if env is not None else evaluation_env(spec), seed=spec.seed, **spec.hyperparameters)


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
