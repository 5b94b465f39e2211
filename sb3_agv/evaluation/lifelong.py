"""Lifelong operation: how many goals a fleet reaches per 100 steps when every AGV that reaches
its goal gets a new one (``on_target="restart"``).

The fleet runs through the same evaluation path as in :func:`sb3_agv.evaluation.evaluate` (the
same env step, rule pool and independent check of the executed cells); only the measures
differ, since a lifelong episode has no task to complete:

* **throughput**: deliveries (goals reached) per 100 steps, per episode, then averaged;
* **interventions per step**: rule-pool interventions per AGV-step (0 for
  :class:`~sb3_agv.planners.LifelongPIBT`, whose steps are conflict-free by construction);
* **decision time**: wall-clock milliseconds the method spends choosing one fleet step;
* **executed collisions**: node or swap conflicts in the executed cells (must be 0).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np
from rich.table import Table

from sb3_agv.envs.warehouse import WarehouseEnv
from sb3_agv.evaluation.harness import _episode_runner, _start_episode

#: Column headers of :meth:`LifelongResult.row`, in order.
LIFELONG_COLUMNS = (
    "Method", "Layout", "AGVs", "Steps", "Deliveries", "Throughput /100 steps", "Interv./step", "Decision ms/step",
    "Exec. coll.",
)


@dataclass
class LifelongResult:
    """Lifelong measures of one method on one env, averaged over episodes (see the module docstring).

    Attributes:
        deliveries: goals reached per episode (one entry per episode).
        throughput: mean deliveries per 100 steps; ``throughput_std`` its spread over episodes.
        decision_ms: mean milliseconds of the method's decision per fleet step.
    """

    method: str
    layout: str
    n_agents: int
    n_episodes: int
    steps: int
    throughput: float
    throughput_std: float
    intervention_rate: float
    decision_ms: float
    executed_collisions: int
    wall_time: float
    deliveries: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """All fields as plain Python values, JSON-ready."""
        return dataclasses.asdict(self)

    def row(self) -> list[str]:
        """The result formatted for a table, one string per :data:`LIFELONG_COLUMNS` entry."""
        return [
            self.method, self.layout, str(self.n_agents), str(self.steps), f"{np.mean(self.deliveries):.1f}",
            f"{self.throughput:.1f} ± {self.throughput_std:.1f}", f"{self.intervention_rate:.3f}",
            f"{self.decision_ms:.2f}", str(self.executed_collisions),
        ]


class _TimedPolicy:
    """A fleet policy whose ``act`` calls are timed (the decision time of a step)."""

    def __init__(self, policy: Any):
        self.policy, self.seconds, self.calls = policy, 0.0, 0

    def act(self, *args):
        start = time.perf_counter()
        decision = self.policy.act(*args)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return decision


def evaluate_lifelong(
    method: Any, env: WarehouseEnv, n_episodes: int = 1, seed: Optional[int] = 0, name: Optional[str] = None
) -> LifelongResult:
    """Run a fleet policy for ``n_episodes`` lifelong episodes of ``env.max_steps`` steps each.

    Args:
        method: a fleet policy (``act(observations, env_state, hidden, episode_start) ->
            (actions, scores, hidden)``): :class:`~sb3_agv.planners.LifelongPIBT`, the control
            :class:`~sb3_agv.evaluation.AStarGreedyPolicy`, a QMIX / VDN / MAPPO model.
        env: an env built with ``on_target="restart"`` (its task stream is seeded by the
            reset seeds below).
        n_episodes: episodes to run.
        seed: episode ``k`` resets with ``seed + k``; None resets without a seed.
        name: the method's name in the result (default: its class name).

    Raises:
        ValueError: ``env`` is not lifelong, ``method`` is not a fleet policy (planners solve
            one-shot tasks), or ``n_episodes < 1``.
    """
    if env.on_target != "restart":
        raise ValueError(f"lifelong evaluation needs an env with on_target='restart', got {env.on_target!r}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    if not callable(getattr(method, "act", None)):
        raise ValueError(f"cannot run a {type(method).__name__} lifelong: expected a fleet policy (act); "
                         "for PIBT use sb3_agv.planners.LifelongPIBT")
    timed = _TimedPolicy(method)
    run_episode = _episode_runner(timed)
    started = time.perf_counter()
    deliveries, throughputs, interventions, agent_steps, collisions = [], [], 0, 0, 0
    for episode in range(n_episodes):
        tracker = _start_episode(env, seed, episode, stuck_window=1)
        record = run_episode(timed, tracker)
        deliveries.append(int(tracker.summary["deliveries"]))
        throughputs.append(float(tracker.summary["throughput"]))
        interventions += record.interventions
        agent_steps += record.agent_steps
        collisions += record.executed_collisions
    return LifelongResult(
        method=name or type(method).__name__,
        layout=env.name,
        n_agents=env.n_agents,
        n_episodes=n_episodes,
        steps=env.max_steps,
        throughput=float(np.mean(throughputs)),
        throughput_std=float(np.std(throughputs)),
        intervention_rate=interventions / max(agent_steps, 1),
        decision_ms=1e3 * timed.seconds / max(timed.calls, 1),
        executed_collisions=collisions,
        wall_time=time.perf_counter() - started,
        deliveries=deliveries,
    )


def lifelong_table(results: Sequence[LifelongResult], title: str = "Lifelong operation (on_target='restart')") -> Table:
    """A ``rich`` table with one :meth:`LifelongResult.row` per result."""
    table = Table(title=title)
    for index, header in enumerate(LIFELONG_COLUMNS):
        table.add_column(header, justify="left" if index < 2 else "right")
    for result in results:
        table.add_row(*result.row())
    return table


__all__ = ["LIFELONG_COLUMNS", "LifelongResult", "evaluate_lifelong", "lifelong_table"]
