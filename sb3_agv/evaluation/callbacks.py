"""Periodic evaluation during training, beside the evaluation harness (as SB3 keeps ``EvalCallback``
next to ``evaluate_policy``).

The callback reads the model's episode counter (``model._episode_num``) because fleet
budgets are counted in episodes.
"""

from __future__ import annotations

import dataclasses
import os
from numbers import Real
from typing import Any, Optional

from stable_baselines3.common.callbacks import BaseCallback

from sb3_agv.evaluation.harness import evaluate


class FleetEvalCallback(BaseCallback):
    """Evaluate the model every ``eval_freq`` training episodes with :func:`sb3_agv.evaluation.evaluate`.

    The fleet counterpart of SB3's ``EvalCallback``: it goes through the package's one
    evaluation path (greedy, epsilon = 0), records every numeric metric under ``eval/``
    in the model's logger, keeps the best model by success rate (ties: shorter makespan), and
    can stop training once a success rate is reached.

    Args:
        eval_env: the env to evaluate on (a separate ``WarehouseEnv``; not the training env).
        eval_freq: evaluate every this many training episodes.
        n_eval_episodes: episodes per evaluation.
        seed: passed to ``evaluate`` so every evaluation sees the same tasks.
        best_model_save_path: folder where ``best_model.zip`` is written on improvement.
        stop_at_success_rate: stop training once an evaluation reaches this success rate.
        verbose: 1 prints each evaluation.

    Attributes:
        evaluations: list of ``(episode, metrics)`` for every evaluation run.
        best_success_rate: best success rate seen.
    """

    def __init__(
        self,
        eval_env,
        eval_freq: int = 100,
        n_eval_episodes: int = 5,
        seed: Optional[int] = None,
        best_model_save_path: Optional[str] = None,
        stop_at_success_rate: Optional[float] = None,
        verbose: int = 1,
    ):
        super().__init__(verbose)
        if eval_freq < 1 or n_eval_episodes < 1:
            raise ValueError(f"eval_freq and n_eval_episodes must be positive, got {eval_freq} and {n_eval_episodes}")
        self.eval_env = eval_env
        self.eval_freq = int(eval_freq)
        self.n_eval_episodes = int(n_eval_episodes)
        self.seed = seed
        self.best_model_save_path = best_model_save_path
        self.stop_at_success_rate = stop_at_success_rate
        self.evaluations: list[tuple[int, Any]] = []
        self.best_success_rate = -1.0
        self._best_makespan = float("inf")
        self._next_eval = 0

    def _init_callback(self) -> None:
        self._next_eval = self.model._episode_num + self.eval_freq
        if self.best_model_save_path is not None:
            os.makedirs(self.best_model_save_path, exist_ok=True)

    def _on_step(self) -> bool:
        if self.model._episode_num < self._next_eval:
            return True
        self._next_eval = self.model._episode_num + self.eval_freq
        return self.evaluate_now()

    def evaluate_now(self) -> bool:
        """Run one evaluation, log it, save the best model; False asks training to stop."""
        kwargs = {"n_episodes": self.n_eval_episodes}
        if self.seed is not None:
            kwargs["seed"] = self.seed
        metrics = evaluate(self.model, self.eval_env, **kwargs)
        values = _numeric_fields(metrics)
        self.evaluations.append((self.model._episode_num, metrics))
        for name, value in values.items():
            self.logger.record(f"eval/{name}", value)
        success = float(values.get("success_rate", 0.0))
        makespan = float(values.get("makespan", values.get("path_length", float("inf"))))
        if self.verbose >= 1:
            print(f"Eval at episode {self.model._episode_num}: success rate {success:.2f}, makespan {makespan}")
        improved = success > self.best_success_rate or (success == self.best_success_rate and makespan < self._best_makespan)
        if improved:
            self.best_success_rate, self._best_makespan = success, makespan
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
        return self.stop_at_success_rate is None or success < self.stop_at_success_rate


def _numeric_fields(metrics) -> dict[str, float]:
    """The real-valued fields (bools included) of a metrics dataclass or mapping; None and the rest dropped."""
    if dataclasses.is_dataclass(metrics):
        items = dataclasses.asdict(metrics).items()
    elif isinstance(metrics, dict):
        items = metrics.items()
    else:
        items = vars(metrics).items()
    return {name: float(value) for name, value in items if isinstance(value, Real)}
