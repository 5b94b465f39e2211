"""The test phase of a run: evaluate the trained model (or the run's planner) with
:func:`sb3_agv.evaluation.evaluate` on the layout's default task, greedy, and record what every
AGV did (``eval.json``, ``rollout.json``). Importing it does not import torch, so planner runs
start fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_agv.envs.layouts import load_layout
from sb3_agv.envs.warehouse import WarehouseEnv
from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.runs import EVAL_FILE, ROLLOUT_FILE, RunSpec
from sb3_agv.planners import CBS, LaCAM


class RecordingWarehouseEnv(WarehouseEnv):
    """A :class:`WarehouseEnv` that keeps the cells of every AGV over the current episode.

    Attributes:
        paths: after ``reset``, one list of ``(row, col)`` per AGV, from time 0; each step
            appends the cells after the move.
    """

    def reset(self, seed=None, options=None):
        """Reset as :meth:`WarehouseEnv.reset` and start new paths."""
        result = super().reset(seed=seed, options=options)
        self.paths = [[cell] for cell in self.positions]
        return result

    def step_arrays(self, actions, action_scores=None):
        """Step as :meth:`WarehouseEnv.step_arrays` and extend the paths."""
        result = super().step_arrays(actions, action_scores)
        for path, cell in zip(self.paths, self.positions):
            path.append(cell)
        return result


def evaluation_env(spec: RunSpec, reward_distance: str = "astar") -> RecordingWarehouseEnv:
    """The env a run is tested on: the layout's default task, with the reward distance the
    method trained with (the test metrics do not depend on it)."""
    layout = load_layout(spec.layout)
    return RecordingWarehouseEnv(layout.grid, layout.task, reward_distance=reward_distance, seed=spec.seed, name=layout.name)


def make_planner(spec: RunSpec):
    """The run's planner (``"cbs"`` or ``"lacam"``) built with its hyperparameters."""
    return {"cbs": CBS, "lacam": LaCAM}[spec.method](**spec.hyperparameters)


def evaluate_and_record(spec: RunSpec, folder: Path, method: Any, reward_distance: str = "astar") -> dict:
    """Test ``method`` (the trained model or the run's planner) and write ``eval.json`` and
    ``rollout.json`` (the AGVs' cells in the last test episode) to ``folder``.

    Returns:
        the evaluation metrics as a dict.
    """
    env = evaluation_env(spec, reward_distance)
    values = evaluate(method, env, n_episodes=spec.eval_episodes, seed=spec.seed).to_dict()
    (folder / EVAL_FILE).write_text(json.dumps(values, indent=2, sort_keys=True, default=_json_value) + "\n")
    rollout = {
        "layout": spec.layout,
        "method": spec.method,
        "seed": spec.seed,
        "starts": [list(cell) for cell in env.starts],
        "goals": [list(cell) for cell in env.goals],
        "paths": [[list(cell) for cell in path] for path in env.paths],
    }
    (folder / ROLLOUT_FILE).write_text(json.dumps(rollout) + "\n")
    return values


def _json_value(value: Any):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"evaluation metric of type {type(value).__name__} is not JSON-serialisable")
