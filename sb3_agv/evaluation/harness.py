"""One evaluation path for every method: learned fleets, random fleets, plain callables and
search-based planners all run through the same env and are measured the same way.

Metrics, per episode and then averaged. The first four are the paper's Table 2 columns with
the paper's definitions (section 4.1.5: "the success rate is the fraction of episodes in
which all AGVs reach their goals, whereas the arrival, deadlock, and collision rates are
per-AGV averages"; in its Table 2 arrival + deadlock = 100% and the collision rates are
multiples of one AGV in 80):

* **success** (``success_rate``): every AGV is on its goal when the episode ends (before the
  time limit).
* **arrival** (``arrival_rate``): the fraction of AGVs on their goal at the end.
* **collision** (``collision_rate``): the fraction of AGVs whose intended action, at least
  once in the episode, would have hit an obstacle or another AGV, so that the env's rule pool
  had to replace it (the steps where the paper's collision penalty r1 fires). Because the
  rule pool intercepts every such action, none of them is executed.
* **deadlock** (``deadlock_rate``): the fraction of AGVs that did not arrive, 1 - arrival.

Three finer measures of our own, under their own names (not the paper's columns):

* **interventions per step** (``intervention_rate``): rule-pool interventions per AGV-step on
  the map, so an AGV blocked for ten steps counts ten times, not once.
* **stuck** (``stuck_rate``): the fraction of AGVs that are not on their goal at the end and
  did not move during the last ``stuck_window`` steps. An AGV that still wanders at the end
  (a livelock) is not stuck, so stuck rate <= deadlock rate. (Before the paper's definition
  was adopted, ``eval.json`` files stored this number as ``deadlock_rate``; see
  :func:`sb3_agv.experiments.runs.upgrade_evaluation`, which reads old files.)
* **sealed** (``sealed_rate``): the fraction of AGVs that did not arrive because AGVs parked
  on their goals (``on_target="stay"``) closed every way to theirs by the episode's end
  (:func:`~sb3_agv.envs.sealed_agvs`): the order of parking made the task unsolvable. Always 0
  for the other ``on_target`` modes, where nothing parks; sealed rate <= deadlock rate.

And:

* **executed collisions**: checked independently of the env's own bookkeeping, from the AGVs'
  executed cells, by the same :func:`sb3_agv.planners.validation.find_conflicts` that checks
  plans: two AGVs in one cell, or two AGVs that swapped cells (an AGV that left the map takes
  no part). The conflict model guarantees zero for every method; a non-zero count is a bug.
* **makespan** (the paper's path length): the time the last AGV arrives, averaged over the
  successful episodes only (None when there are none); **sum of costs** likewise, each AGV's
  cost being the time it last arrives at its goal and stays.
* **wall time**: seconds for the whole evaluation, planning included.
* **oracle work**: ``oracle_queries``, the distance lookups answered by the env's oracle and
  by the method's own (a QMIX model's ``oracle``), which is the number of A* calls the paper's
  implementation would make for the same work; ``fields_built``, the distance fields (one
  reverse search each) those oracles built, which is how the planners read distances.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

import numpy as np
from rich.table import Table

from sb3_agv.envs.actions import N_ACTIONS, STOP, action_between
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.grid import Cell
from sb3_agv.envs.warehouse import WarehouseEnv, sealed_agvs
from sb3_agv.planners.base import PlanningFailed
from sb3_agv.planners.validation import find_conflicts, validate_paths

#: Steps without moving after which an AGV that has not arrived counts as stuck.
STUCK_WINDOW = 5

#: Column headers of :meth:`EvaluationResult.row`, in order: the paper's Table 2 columns
#: (Collision: AGVs with a blocked action; Deadlock: AGVs that did not arrive), then ours
#: (Stuck: AGVs off goal that stopped moving; Sealed: AGVs that parked AGVs cut off from their goals;
#: Interv./step: rule-pool interventions per AGV-step).
TABLE2_COLUMNS = (
    "Method", "Layout", "Success", "Arrival", "Collision", "Deadlock", "Stuck", "Sealed", "Interv./step", "Path length",
    "SoC", "Time (s)", "A* calls", "Exec. coll.",
)


@dataclass
class EpisodeRecord:
    """What happened in one evaluation episode.

    Attributes:
        success: every AGV on its goal at the end.
        arrivals: AGVs on their goal at the end.
        collided: AGVs whose intended action the rule pool had to replace at least once.
        deadlocked: AGVs that did not arrive (the paper's deadlock).
        stuck: AGVs off their goal that did not move in the last ``stuck_window`` steps.
        sealed: AGVs off their goal with every way to it closed by parked AGVs at the end.
        interventions: rule-pool interventions, summed over AGVs and steps.
        agent_steps: steps taken by AGVs on the map, summed over AGVs.
        executed_collisions: node or swap conflicts actually executed (must be 0).
        length: steps taken.
        makespan, sum_of_costs: as the env reports them (None unless ``success``).
        planned_makespan: a planner's makespan (None for policies and failed plans).
        planning_failure: the planner's :class:`PlanningFailed` message, or None.
        wall_time: seconds, planning included.
        paths: with ``evaluate(..., record_paths=True)``, the cells every AGV visited: one
            list of ``(row, col)`` per AGV, from time 0 to the last step (an AGV that left
            the map keeps its goal cell); None otherwise.
    """

    success: bool
    arrivals: int
    collided: int
    deadlocked: int
    stuck: int
    sealed: int
    interventions: int
    agent_steps: int
    executed_collisions: int
    length: int
    makespan: Optional[int]
    sum_of_costs: Optional[int]
    planned_makespan: Optional[int]
    planning_failure: Optional[str]
    wall_time: float
    paths: Optional[list[list[Cell]]] = None


@dataclass
class EvaluationResult:
    """The paper's Table 2 metrics of one method on one env (see the module docstring).

    Rates are fractions in [0, 1]; the per-AGV rates average over episodes and AGVs.
    ``makespan`` is the paper's path length.
    """

    method: str
    layout: str
    n_agents: int
    n_episodes: int
    success_rate: float
    arrival_rate: float
    collision_rate: float
    deadlock_rate: float
    stuck_rate: float
    sealed_rate: float
    intervention_rate: float
    makespan: Optional[float]
    makespan_std: Optional[float]
    sum_of_costs: Optional[float]
    wall_time: float
    oracle_queries: int
    fields_built: int
    executed_collisions: int
    planning_failures: int
    episodes: list[EpisodeRecord] = field(default_factory=list)

    def to_dict(self, paths: bool = False) -> dict[str, Any]:
        """All fields as plain Python values (episodes as a list of dicts), JSON-ready.

        Args:
            paths: keep each episode's ``paths``; by default they are left out, so the dict
                holds the metrics only.
        """
        values = dataclasses.asdict(self)
        if not paths:
            for episode in values["episodes"]:
                del episode["paths"]
        return values

    def row(self) -> list[str]:
        """The result formatted for a table, one string per :data:`TABLE2_COLUMNS` entry."""
        path_length = "N/A" if self.makespan is None else f"{self.makespan:.1f} ± {self.makespan_std:.1f}"
        soc = "N/A" if self.sum_of_costs is None else f"{self.sum_of_costs:.1f}"
        return [
            self.method,
            self.layout,
            _percent(self.success_rate),
            _percent(self.arrival_rate),
            _percent(self.collision_rate),
            _percent(self.deadlock_rate),
            _percent(self.stuck_rate),
            _percent(self.sealed_rate),
            f"{self.intervention_rate:.3f}",
            path_length,
            soc,
            f"{self.wall_time:.2f}",
            str(self.oracle_queries),
            str(self.executed_collisions),
        ]


def results_table(
    results: Sequence[EvaluationResult], title: str = "Evaluation (paper Table 2 metrics)", vertical: bool = False
) -> Table:
    """A ``rich`` table with one :meth:`EvaluationResult.row` per result.

    Args:
        results: the results.
        title: the table's title.
        vertical: one column per result and one row per metric instead, which stays readable
            in a narrow terminal (``sb3-agv evaluate`` shows its one result so).
    """
    table = Table(title=title)
    if vertical:
        table.add_column("Metric")
        for _ in results:
            table.add_column("", justify="right")
        for index, header in enumerate(TABLE2_COLUMNS):
            table.add_row(header, *(result.row()[index] for result in results))
        return table
    for index, header in enumerate(TABLE2_COLUMNS):
        table.add_column(header, justify="left" if index < 2 else "right")
    for result in results:
        table.add_row(*result.row())
    return table


class RandomPolicy:
    """A fleet that picks every AGV's action uniformly at random (the fleet-policy protocol).

    Args:
        seed: seed of its random generator.
    """

    def __init__(self, seed: Optional[int] = None):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def act(self, observations: np.ndarray, env_state: np.ndarray, hidden: Any = None, episode_start: bool = False):
        """Random actions for the ``(n, obs_dim)`` observations.

        Returns:
            ``(actions int64 (n,), None, None)``: no scores, so the rule pool uses its
            fallback order; no recurrent state.
        """
        return self.rng.integers(0, N_ACTIONS, size=len(observations), dtype=np.int64), None, None


def evaluate(
    method: Any,
    env: WarehouseEnv,
    n_episodes: int = 1,
    seed: Optional[int] = 0,
    stuck_window: int = STUCK_WINDOW,
    name: Optional[str] = None,
    record_paths: bool = False,
) -> EvaluationResult:
    """Run ``method`` for ``n_episodes`` on ``env`` and measure it.

    Args:
        method: one of
            * a planner (anything with ``solve(env) -> paths``, e.g. ``CBS``, ``LaCAM``): each
              episode it plans the env's task, and the plan is replayed through
              ``env.step_arrays`` one step at a time with the actions that join consecutive
              cells; after the plan ends the AGVs stop. The plan is checked with
              :func:`validate_paths` first; a valid plan replays unchanged and succeeds with
              exactly its makespan (unless that exceeds ``env.max_steps``; with
              ``on_target="finish"`` an AGV leaves the map at its first arrival, so a plan
              that passes a goal early may end sooner). A :class:`PlanningFailed` counts as
              a failed episode in which no AGV moves.
            * a fleet policy (anything with ``act(observations, env_state, hidden,
              episode_start) -> (actions, scores, hidden)``: QMIX, VDN, MAPPO models,
              :class:`RandomPolicy`, the control
              :class:`~sb3_agv.evaluation.controls.AStarGreedyPolicy`), run greedily;
            * a plain callable ``f(observations (n, obs_dim)) -> actions (n,)``.
        env: the env; it is reset before every episode.
        n_episodes: episodes to run (a fixed task gives the same episode each time for a
            deterministic method; every planner episode plans again).
        seed: episode ``k`` resets with ``seed + k`` (matters for ``task="random"``); None
            resets without a seed.
        stuck_window: steps without moving after which an AGV off its goal is stuck.
        name: the method's name in the result (default: its class or function name).
        record_paths: keep the cells every AGV visited in each :class:`EpisodeRecord`'s
            ``paths`` (the route figures draw them).

    Returns:
        :class:`EvaluationResult`.

    Raises:
        ValueError: ``method`` is none of the above, bad arguments, or a lifelong env
            (``on_target="restart"``: see :func:`sb3_agv.evaluation.lifelong.evaluate_lifelong`).
        InvalidPlanError: a planner returned a plan that breaks the conflict model.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    if env.on_target == "restart":
        raise ValueError("evaluate measures one-shot tasks; a lifelong env (on_target='restart') has no task to "
                         "complete: use sb3_agv.evaluation.lifelong.evaluate_lifelong")
    if stuck_window < 1:
        raise ValueError(f"stuck_window must be at least 1, got {stuck_window}")
    run_episode = _episode_runner(method)
    oracles = _oracles(method, env)
    queries_before = sum(oracle.queries for oracle in oracles)
    fields_before = sum(oracle.fields_built for oracle in oracles)
    started = time.perf_counter()
    episodes = []
    for episode in range(n_episodes):
        episode_start = time.perf_counter()
        tracker = _start_episode(env, seed, episode, stuck_window)
        # Act: the method drives the env through the tracker until the episode ends.
        record = run_episode(method, tracker)
        # Record: the tracker's tallies, timed with the planning.
        record.wall_time = time.perf_counter() - episode_start
        if record_paths:
            record.paths = tracker.paths()
        episodes.append(record)
    wall_time = time.perf_counter() - started
    return _summarise(
        name or getattr(method, "__name__", type(method).__name__),
        env,
        episodes,
        wall_time,
        sum(oracle.queries for oracle in oracles) - queries_before,
        sum(oracle.fields_built for oracle in oracles) - fields_before,
    )


# ------------------------------------------------------------------------------ episodes
def _episode_runner(method: Any) -> Callable[[Any, "_Tracker"], EpisodeRecord]:
    if callable(getattr(method, "solve", None)):
        return _planner_episode
    if callable(getattr(method, "act", None)):
        return _policy_episode
    if callable(method):
        return _callable_episode
    raise ValueError(
        f"cannot evaluate a {type(method).__name__}: expected a planner (solve), a fleet policy (act) "
        "or a callable observations -> actions"
    )


def _oracles(method: Any, env: WarehouseEnv) -> list[DistanceOracle]:
    own = getattr(method, "oracle", None) if callable(getattr(method, "act", None)) else None
    return [env.oracle] + ([own] if isinstance(own, DistanceOracle) and own is not env.oracle else [])


def _start_episode(env: WarehouseEnv, seed: Optional[int], episode: int, stuck_window: int) -> "_Tracker":
    """Reset ``env`` for episode ``episode`` and track it. Episode k resets with ``seed + k``, so
    a random task differs per episode yet repeats per call (None: no reseeding)."""
    observations, _ = env.reset(seed=None if seed is None else seed + episode)
    return _Tracker(env, np.stack([observations[agent] for agent in env.possible_agents]), stuck_window)


def _policy_episode(policy: Any, tracker: "_Tracker") -> EpisodeRecord:
    env = tracker.env
    observations = tracker.observations
    hidden, episode_start = None, True
    while env.agents:
        actions, scores, hidden = policy.act(observations, env.state(), hidden, episode_start)
        episode_start = False
        observations = tracker.step(actions, scores)
    return tracker.record()


def _callable_episode(function: Callable, tracker: "_Tracker") -> EpisodeRecord:
    observations = tracker.observations
    while tracker.env.agents:
        observations = tracker.step(function(observations), None)
    return tracker.record()


def _planner_episode(planner: Any, tracker: "_Tracker") -> EpisodeRecord:
    env = tracker.env
    try:
        plan = planner.solve(env)
    except PlanningFailed as failure:
        return tracker.record(planning_failure=str(failure))
    planned_makespan = validate_paths(env.grid, env.starts, env.goals, plan, on_target=env.on_target).makespan
    horizon = max(len(path) for path in plan)
    for t in range(horizon - 1):
        if not env.agents:
            break
        actions = np.array([action_between(path[t], path[t + 1]) if t + 1 < len(path) else STOP for path in plan])
        tracker.step(actions, None)
    while env.agents:
        tracker.step(np.full(env.n_agents, STOP, dtype=np.int64), None)
    return tracker.record(planned_makespan=planned_makespan)


class _Tracker:
    """Steps the env and keeps what one episode needs for its record: the AGVs' cells after
    every step, which were on the map during it, and which had an action replaced."""

    def __init__(self, env: WarehouseEnv, observations: np.ndarray, stuck_window: int):
        self.env = env
        self.stuck_window = stuck_window
        self.observations = observations
        self.collided = np.zeros(env.n_agents, dtype=bool)
        self.interventions = 0
        self.last_move = np.zeros(env.n_agents, dtype=np.int64)
        self.cells = [env.position_indices]  # flat cell of every AGV, one array per time
        self.active: list[np.ndarray] = []  # the AGVs on the map, one array per step
        self.summary: Optional[dict] = None

    def step(self, actions, scores) -> np.ndarray:
        """Step the env with ``actions`` (int ``(n,)``) and optional ``scores``; returns the new
        observations ``(n, obs_dim)``."""
        env = self.env
        before = self.cells[-1]
        self.active.append(env.active_mask)
        observations, _, _, _, info = env.step_arrays(np.asarray(actions, dtype=np.int64), scores)
        after = env.position_indices
        self.cells.append(after)
        self.collided |= info["intervened"]
        self.interventions += int(info["intervened"].sum())
        self.last_move[before != after] = env.time
        if "success" in info:
            self.summary = info
        self.observations = observations
        return observations

    def paths(self) -> list[list[Cell]]:
        """The cells every AGV visited, one list of ``(row, col)`` per AGV from time 0."""
        grid = self.env.grid
        return [[grid.cell(index) for index in row] for row in np.stack(self.cells, axis=1).tolist()]

    def record(self, planned_makespan: Optional[int] = None, planning_failure: Optional[str] = None) -> EpisodeRecord:
        """The episode's :class:`EpisodeRecord` (``wall_time`` 0, set by the caller)."""
        env = self.env
        on_goal = env.position_indices == env.goal_indices
        if self.summary is None:  # no step was taken: a planner failed
            summary = {"success": False, "arrivals": int(on_goal.sum()), "makespan": None, "sum_of_costs": None,
                       "length": 0}
            stuck = int((~on_goal).sum())
        else:
            summary = self.summary
            arrived = on_goal | ~env.active_mask
            still = env.time - self.last_move >= min(self.stuck_window, env.time)
            stuck = int((~arrived & still).sum())
        sealed = 0
        if env.config.on_target == "stay" and not on_goal.all():
            sealed = int(sealed_agvs(env.grid, env.position_indices, env.goal_indices, env.parked_mask).sum())
        active = np.stack(self.active, axis=1) if self.active else np.ones((env.n_agents, 0), dtype=bool)
        return EpisodeRecord(
            success=bool(summary["success"]),
            arrivals=int(summary["arrivals"]),
            collided=int(self.collided.sum()),
            deadlocked=env.n_agents - int(summary["arrivals"]),
            stuck=stuck,
            sealed=sealed,
            interventions=self.interventions,
            agent_steps=int(active.sum()),
            # Checked from the executed cells alone, not from the env's own bookkeeping.
            executed_collisions=len(find_conflicts(np.stack(self.cells, axis=1), active)),
            length=int(summary["length"]),
            makespan=summary["makespan"],
            sum_of_costs=summary["sum_of_costs"],
            planned_makespan=planned_makespan,
            planning_failure=planning_failure,
            wall_time=0.0,
        )


def _summarise(name: str, env: WarehouseEnv, episodes: list[EpisodeRecord], wall_time: float, queries: int,
               fields_built: int) -> EvaluationResult:
    n_agents = env.n_agents
    agent_episodes = n_agents * len(episodes)
    solved = [e for e in episodes if e.success]
    makespans = np.array([e.makespan for e in solved], dtype=np.float64)
    return EvaluationResult(
        method=name,
        layout=getattr(env, "name", "custom"),
        n_agents=n_agents,
        n_episodes=len(episodes),
        success_rate=len(solved) / len(episodes),
        arrival_rate=sum(e.arrivals for e in episodes) / agent_episodes,
        collision_rate=sum(e.collided for e in episodes) / agent_episodes,
        deadlock_rate=sum(e.deadlocked for e in episodes) / agent_episodes,
        stuck_rate=sum(e.stuck for e in episodes) / agent_episodes,
        sealed_rate=sum(e.sealed for e in episodes) / agent_episodes,
        intervention_rate=sum(e.interventions for e in episodes) / max(1, sum(e.agent_steps for e in episodes)),
        makespan=float(makespans.mean()) if solved else None,
        makespan_std=float(makespans.std()) if solved else None,
        sum_of_costs=float(np.mean([e.sum_of_costs for e in solved])) if solved else None,
        wall_time=wall_time,
        oracle_queries=int(queries),
        fields_built=int(fields_built),
        executed_collisions=sum(e.executed_collisions for e in episodes),
        planning_failures=sum(e.planning_failure is not None for e in episodes),
        episodes=episodes,
    )


def _percent(value: float) -> str:
    return f"{100 * value:.1f}%"
