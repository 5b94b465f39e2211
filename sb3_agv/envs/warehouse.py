"""WarehouseEnv: the paper's multi-AGV warehouse (sections 2.1, 3.1, 3.2) as a PettingZoo
ParallelEnv.

Every step, each AGV's intended action goes through the priority-based rule pool
(:func:`sb3_agv.envs.conflicts.resolve_conflicts`), so the executed joint move never puts two
AGVs in one cell and never swaps two AGVs.

Reward of AGV i per step (section 3.2), summed:

* r1 = -0.5 when its intended action would hit an obstacle or another AGV, that is, when the
  rule pool replaced it;
* r2 = +1 the first time it reaches its goal (with ``on_target="restart"``: each goal of its
  task stream);
* r3 = -0.01 on every step it starts away from its goal (waiting included). An AGV resting on
  its goal is not charged: its reward then depends on its own conduct, not on how long its
  slowest teammate takes; r4 still charges it -1 for leaving the goal;
* r4 = d_t - d_{t+1}, with d the A*-distance (``reward_distance="astar"``) or the Manhattan
  distance (``"manhattan"``) from its cell to its goal.
"""

from __future__ import annotations

import dataclasses
from os import PathLike
from pathlib import Path
from typing import Any, Literal, Mapping, Optional, Sequence, Union

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_agv.envs.actions import N_ACTIONS, STOP
from sb3_agv.envs.config import RENDER_MODES, WarehouseConfig
from sb3_agv.envs.conflicts import FALLBACK_ORDER, preference_order, resolve_in_order
from sb3_agv.envs.distance import DistanceOracle
from sb3_agv.envs.errors import TaskError
from sb3_agv.envs.grid import Cell, GridMap
from sb3_agv.envs.layouts import LAYOUTS, TASKS, Layout, load_layout
from sb3_agv.envs.render import render_ansi, render_rgb
from sb3_agv.envs.scenarios import Scenario, as_scenario, read_scen, sample_task

R_COLLISION = -0.5
R_ARRIVAL = 1.0
R_STEP = -0.01

FOV = 5  #: side of the square field of view
N_CHANNELS = 5  #: obstacles, own goal, higher-priority AGVs, lower-priority AGVs, other goals
#: Entries that ``observation="guided"`` appends: the distance change of each of the five
#: actions, then the closeness ``1 / (1 + d_t)`` (:attr:`WarehouseConfig.observation`).
GUIDED_FEATURES = N_ACTIONS + 1
_PAPER_LENGTH = FOV * FOV * N_CHANNELS + 7  # the field of view, the scaled cells and the priority
#: Observation length of each :attr:`WarehouseConfig.observation`.
OBSERVATION_LENGTHS = {"paper": _PAPER_LENGTH, "guided": _PAPER_LENGTH + GUIDED_FEATURES}
_HALF = FOV // 2
#: Keys of :meth:`WarehouseEnv.episode_summary`, added to every info at episode end.
SUMMARY_KEYS = ("success", "arrivals", "makespan", "sum_of_costs", "length")
#: Keys :meth:`WarehouseEnv.episode_summary` adds with ``on_target="restart"``.
LIFELONG_SUMMARY_KEYS = ("deliveries", "throughput")


class WarehouseEnv(ParallelEnv):
    """Multi-AGV path finding on a static grid, PettingZoo parallel API.

    Args:
        grid: the map.
        task: a :class:`Scenario` (or list of ``(start, goal)`` pairs) used every episode, or
            ``"random"`` to sample a new task at every reset.
        config: a :class:`WarehouseConfig`; default: the defaults.
        options: options of :class:`WarehouseConfig` (``n_agents``, ``reward_distance``,
            ``max_steps``, ``on_target``, ``seed``, ``render_mode``, ``oracle_mode``,
            ``name``), each documented there; they replace the ones of ``config``.

    Raises:
        TypeError: an unknown option.
        ValueError: a bad option value (see :class:`WarehouseConfig`), ``task`` neither a
            task nor ``"random"``, ``task="random"`` without ``n_agents``.
        TaskError: a task or ``n_agents`` that does not fit the map.

    Observation of each AGV (flat float32, length ``5 * 5 * 5 + 7``): the 5x5 field of view
    centred on it with five channels (obstacles, where outside the map counts as obstacle;
    its own goal; higher-priority AGVs; lower-priority AGVs; other AGVs' goals), then its
    current, start and goal ``(row, col)`` scaled to [0, 1], then its priority ``i / (n - 1)``
    (0 is the highest). With ``observation="guided"`` six entries follow, from the A*-distance
    on the env's distance map: ``(1 + d_t - d_{t+1}(a)) / 2`` for each action ``a`` (a move
    into a shelf or off the map counts as a stop) and ``1 / (1 + d_t)``; length
    ``5 * 5 * 5 + 7 + 6``. An AGV that has left the map (``on_target="finish"``) or parked on its
    goal (``on_target="stay"``) observes all zeros, which an acting AGV never does (at cell
    ``(0, 0)`` its field of view holds the outside of the map; elsewhere its position is
    non-zero); :func:`live_observations` uses this to drop the entries ``step`` returns for
    AGVs that just finished or parked.

    A parked AGV appears in the other AGVs' fields of view in the obstacle channel, not as an
    AGV: it never moves again and the rule pool treats its cell exactly like a shelf (an
    intended move into it is replaced and charged r1), so the obstacle channel is what tells a
    policy which moves are infeasible; the priority channels keep meaning "AGVs that compete
    for cells under the priority rule". Its goal (its own cell) leaves the other-goals channel,
    as a finished AGV's does.

    Global state (:meth:`state`, for the QMIX mixer): every AGV's scaled position, scaled
    goal and at-goal flag, then the elapsed fraction of ``max_steps``; length ``5 n + 1``.
    """

    metadata = {"name": "sb3_agv_warehouse_v0", "render_modes": list(RENDER_MODES), "is_parallelizable": True}

    def __init__(
        self,
        grid: GridMap,
        task: Union[Scenario, list, Literal["random"]],
        *,
        config: Optional[WarehouseConfig] = None,
        **options: Any,
    ):
        config = WarehouseConfig.build(config, **options)
        n_agents = config.n_agents
        self.grid = grid
        self.oracle = DistanceOracle(grid, mode=config.oracle_mode)
        self.render_mode = config.render_mode
        self._rng = np.random.default_rng(config.seed)
        if isinstance(task, str):
            if task != "random":
                raise ValueError(f"task must be a Scenario, a list of (start, goal) pairs or 'random', got {task!r}")
            if n_agents is None:
                raise ValueError("task='random' needs n_agents")
            self._fixed_task = None
            self._n = int(n_agents)
            if not 1 <= self._n <= grid.n_free:
                raise TaskError(f"n_agents={self._n} does not fit a map with {grid.n_free} free cells")
        else:
            fixed = as_scenario(task)
            if n_agents is not None:
                fixed = fixed.head(n_agents)
            fixed.validate(grid)
            self._fixed_task = fixed
            self._n = fixed.n_agents
        self._config = dataclasses.replace(config, n_agents=self._n)

        self.possible_agents = agent_names(self._n)
        self.agent_name_mapping = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._guided = config.observation == "guided"
        self.obs_dim = OBSERVATION_LENGTHS[config.observation]
        self.state_dim = 5 * self._n + 1
        box = spaces.Box(0.0, 1.0, shape=(self.obs_dim,), dtype=np.float32)
        self.observation_spaces = {agent: box for agent in self.possible_agents}
        self.action_spaces = {agent: spaces.Discrete(N_ACTIONS) for agent in self.possible_agents}
        self.state_space = spaces.Box(0.0, 1.0, shape=(self.state_dim,), dtype=np.float32)

        # Static lookups for the hot path.
        h, w = grid.shape
        n = self._n
        self._scale = cell_scale(grid).astype(np.float32)
        # Fields of view read the map padded by _HALF cells of outside (obstacle), through flat
        # indices: the window of the AGV on flat cell k is _padded_cell[k] + _fov_offsets.
        pw = w + 2 * _HALF
        self._obstacle_pad = np.pad(grid.obstacles, _HALF, constant_values=True).astype(np.float32).ravel()
        rows, cols = np.divmod(np.arange(h * w), w)
        self._padded_cell = (rows + _HALF) * pw + cols + _HALF
        fov_rows, fov_cols = np.meshgrid(np.arange(FOV) - _HALF, np.arange(FOV) - _HALF, indexing="ij")
        self._fov_offsets = (fov_rows * pw + fov_cols).ravel()
        # Channels 1-4 of AGV i's view of a cell follow from who stands on it (nobody, a higher-
        # or a lower-priority AGV: code 0, 1, 2) and whose goal it is (nobody, i's own, another
        # AGV's: code 0, 3, 6); the codes are looked up at row (k + 1) * n + i for agent k, row i
        # for nobody, and their sum picks the row of _view_channels.
        others = np.arange(-1, n)[:, None]
        me = np.arange(n)[None, :]
        self._rank_code = (1 * ((others >= 0) & (others < me)) + 2 * (others > me)).ravel()
        self._goal_code = (3 * (others == me) + 6 * ((others >= 0) & (others != me))).ravel()
        goal, rank = np.divmod(np.arange(9), 3)  # row = rank code + 3 * goal code
        self._view_channels = np.stack([goal == 1, rank == 1, rank == 2, goal == 2], axis=1).astype(np.float32)
        # Who stands on / aims at each padded cell, as the row offset (k + 1) * n of agent k (0: nobody).
        self._table_offset = (np.arange(n) + 1) * n
        self._occupant = np.zeros((h + 2 * _HALF) * pw, dtype=np.int64)
        self._goal_of = np.zeros_like(self._occupant)
        # Each cell's scaled (row, col), the tail's first two entries.
        self._cell_features = np.stack([rows.astype(np.float32) / self._scale[0],
                                        cols.astype(np.float32) / self._scale[1]], axis=1)
        self._priority = (np.arange(n) / max(n - 1, 1)).astype(np.float32)
        self._agent_ids = np.arange(n)
        self._goal_marks = np.zeros(0, dtype=np.int64)  # the padded cells _goal_of marks
        self._action_distances: Optional[np.ndarray] = None  # this step's, once looked up
        self.agents: list[str] = []
        self._task: Optional[Scenario] = None
        # lifelong operation draws each new goal from the delivering AGV's connected region
        self._region = grid.components().ravel() if config.on_target == "restart" else None

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        """Observation space of ``agent`` (all AGVs share one Box)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(5)``: 0 up, 1 down, 2 left, 3 right, 4 stop."""
        return self.action_spaces[agent]

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Start an episode.

        Args:
            seed: reseeds the task sampler (only matters with ``task="random"``).
            options: ``{"task": Scenario}`` runs this episode on the given task instead.

        Returns:
            ``(observations, infos)`` dicts keyed by agent name.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        task = (options or {}).get("task")
        if task is not None:
            task = as_scenario(task)
            if task.n_agents != self._n:
                raise TaskError(f"options['task'] has {task.n_agents} agents, the env has {self._n}")
            task.validate(self.grid)
        elif self._fixed_task is not None:
            task = self._fixed_task
        else:
            task = sample_task(self.grid, self._n, self._rng)
        self._task = task
        index = self.grid.index
        self._start = np.array([index(c) for c in task.starts], dtype=np.int64)
        self._goal = np.array([index(c) for c in task.goals], dtype=np.int64)
        self._goal_cells = np.array(task.goals, dtype=np.int64)
        self._start_cells = np.array(task.starts, dtype=np.int64)
        self._pos = self._start.copy()
        if self._config.max_steps is not None:
            self.max_steps = self._config.max_steps
        else:
            self.max_steps = max(1, 3 * int(self.oracle.distances(self._start, self._goal).max()))
        self._t = 0
        self._at_goal = self._pos == self._goal
        # _active: the AGV still acts; _parked: it keeps its goal cell without acting ("stay").
        self._parked = self._at_goal.copy() if self.on_target == "stay" else np.zeros(self._n, dtype=bool)
        self._active = ~self._parked
        self._dist = self._distances(self._pos)  # under the parked set, for distance_map="parked"
        self._reached = self._at_goal.copy()
        self._arrival = np.where(self._at_goal, 0, -1)
        self._deliveries = 0
        self._walls = self._obstacle_pad
        self._blocked = None
        self._park(self._parked)
        self._task_changed()
        self._acting_changed()
        if self.on_target == "restart":
            self._check_room_for_new_goals()
            self._assign_new_goals(self._at_goal)  # an AGV that starts on its goal starts its next leg
        self.agents = list(self._acting_names)
        observations = self._observations()
        infos = {agent: {"at_goal": bool(self._at_goal[i])} for i, agent in enumerate(self.possible_agents)}
        return {agent: observations[i] for i, agent in enumerate(self.possible_agents)}, infos

    def step(self, actions: dict[str, int], action_scores: Optional[dict[str, np.ndarray]] = None):
        """Advance one time step.

        Args:
            actions: intended action of every live AGV, keyed by agent name.
            action_scores: optional preference scores per live AGV, shape ``(5,)`` each
                (higher is better), e.g. Q-values from a value-based learner. When an AGV's
                intended action is infeasible, the rule pool re-selects its best-scored safe
                action. Without scores the fallback order is: intended action, stop, then the
                rest in action order.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)`` dicts for the AGVs
            that were live before the step. Each info holds the executed ``action``, the
            ``intended`` one, conflict ``events`` (bit flags, see ``conflicts``), whether the
            rule pool ``intervened``, and ``at_goal`` (with ``on_target="restart"`` also
            ``delivered``: it reached its goal in this step, and ``at_goal`` then refers to its
            new goal, so it is False); at episode end also ``success``,
            ``arrivals``, ``makespan``, ``sum_of_costs`` (None unless every AGV arrived) and
            ``length``, see :meth:`episode_summary` (with ``on_target="restart"`` also
            ``deliveries`` and ``throughput``).

        Raises:
            ValueError: an action for an unknown or finished agent, a missing action, or an
                action that is not an integer in 0..4 (the agent is named).
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        live, live_rows = self.agents, self._acting_rows
        if actions.keys() != self._acting_set:
            self._check_action_keys(actions)
        values = [actions[agent] for agent in live]
        given = np.array(values)
        if given.dtype.kind not in "iub" or min(values) < 0 or max(values) >= N_ACTIONS:
            values = [_check_action(agent, value) for agent, value in zip(live, values)]  # names a bad one
            given = np.array(values)
        if given.dtype == np.int64 and self._acting_ids.size == self._n:  # every AGV acts
            action_array = given
        else:
            action_array = np.full(self._n, STOP, dtype=np.int64)
            action_array[live_rows] = given
        if action_scores is None:
            obs, rewards, terminated, truncated, info = self._advance(action_array, [FALLBACK_ORDER[a] for a in values])
        else:
            score_array = np.zeros((self._n, N_ACTIONS))
            for agent in live:
                if agent not in action_scores:
                    raise ValueError(f"action_scores has no entry for live agent {agent!r}")
                score_array[self.agent_name_mapping[agent]] = action_scores[agent]
            obs, rewards, terminated, truncated, info = self.step_arrays(action_array, score_array)
        done_by_goal = terminated if self.on_target != "nothing" else np.full(self._n, terminated.all())
        done = done_by_goal[live_rows].tolist()
        observations = dict(zip(live, obs[live_rows]))
        reward_dict = dict(zip(live, rewards[live_rows].tolist()))
        terminations = dict(zip(live, done))
        truncations = dict(zip(live, [not d for d in done])) if truncated else dict.fromkeys(live, False)
        columns = [info[key][live_rows].tolist() for key in ("actions", "intended", "events", "intervened")]
        entries = [
            {"action": action, "intended": intended, "events": events, "intervened": intervened, "at_goal": at_goal}
            for action, intended, events, intervened, at_goal in zip(*columns, self._at_goal[live_rows].tolist())
        ]
        if "delivered" in info:
            for entry, delivered in zip(entries, info["delivered"][live_rows].tolist()):
                entry["delivered"] = delivered
        if "success" in info:
            summary = {key: info[key] for key in (*SUMMARY_KEYS, *LIFELONG_SUMMARY_KEYS) if key in info}
            for entry in entries:
                entry.update(summary)
        infos = dict(zip(live, entries))
        return observations, reward_dict, terminations, truncations, infos

    # -------------------------------------------------------------- array API (hot path)
    def step_arrays(self, actions: np.ndarray, action_scores: Optional[np.ndarray] = None):
        """The step of :meth:`step` on arrays over all ``n`` AGVs, for learners that batch.

        Entries of AGVs that already finished (``on_target="finish"``) or parked
        (``on_target="stay"``) are ignored.

        Args:
            actions: int array ``(n,)``, intended actions.
            action_scores: optional float array ``(n, 5)``, preference scores.

        Returns:
            ``(observations (n, obs_dim) float32, rewards (n,) float32, terminated (n,) bool,
            truncated bool, info dict of arrays)``. ``terminated[i]`` is True when AGV i is on
            its goal and the episode (on_target="nothing") or the AGV (on_target="finish" or
            "stay") is over; for on_target="nothing" the episode terminates when every entry
            is True. With "stay", a parked AGV's cell counts as an obstacle for the others.
            With "restart", ``terminated`` is all False and the info also holds ``delivered``
            (bool ``(n,)``: the AGV reached its goal in this step and got a new one).
        """
        if not self.agents:
            raise RuntimeError("step_arrays() called on a finished episode; call reset() first")
        n = self._n
        actions = np.array(actions, dtype=np.int64)  # a copy: it is returned as info["intended"]
        if actions.shape != (n,) or np.count_nonzero(actions.view(np.uint64) >= N_ACTIONS):  # negatives wrap high
            raise ValueError(f"actions must be {n} integers in 0..4, got {actions.tolist()}")
        if action_scores is None:
            order = [FALLBACK_ORDER[a] for a in actions[self._acting_rows].tolist()]
        else:
            scores = np.array(action_scores, dtype=np.float64)
            if scores.shape != (n, N_ACTIONS) or not np.isfinite(scores).all():
                raise ValueError(f"action_scores must be a finite ({n}, 5) array, got shape {scores.shape}")
            scores[self._agent_ids, actions] = np.inf  # the intended action ranks first
            order = preference_order(scores[self._acting_rows])
        return self._advance(actions, order)

    def _advance(self, actions: np.ndarray, order):
        """:meth:`step_arrays` on checked input: ``actions (n,)`` int64 (returned as
        ``info["intended"]``, so not to be reused) and the acting AGVs' actions from best to
        worst, ``order`` (:func:`resolve_in_order`'s)."""
        n, acting = self._n, self._acting_rows
        resolution = resolve_in_order(self.grid.move_table, self._pos[acting], order, blocked=self._blocked)
        if self._acting_ids.size == n:
            executed, events, intervened = resolution.actions, resolution.events, resolution.intervened
        else:
            executed = np.full(n, STOP, dtype=np.int64)  # finished and parked AGVs stay where they are
            executed[acting] = resolution.actions
            events = np.zeros(n, dtype=np.uint8)
            events[acting] = resolution.events
            intervened = np.zeros(n, dtype=bool)
            intervened[acting] = resolution.intervened

        # move, then measure
        was_at_goal = self._at_goal
        self._pos = self.grid.move_table[self._pos, executed]
        self._t += 1
        new_dist = self._distances(self._pos)
        self._at_goal = at_goal = self._pos == self._goal
        first_arrival = at_goal & ~self._reached
        self._reached |= at_goal
        self._arrival[at_goal & ~was_at_goal] = self._t
        self._arrival[~at_goal] = -1

        # rewards (section 3.2)
        rewards = (
            R_COLLISION * intervened
            + R_ARRIVAL * first_arrival
            + R_STEP * ~was_at_goal
            + (self._dist - new_dist)
        ).astype(np.float32)
        if self._acting_ids.size < n:
            rewards[~self._active] = 0.0
        self._dist = new_dist

        # arrivals: deliver and re-assign, leave the map, or park
        delivered = None
        if self.on_target == "restart":
            delivered = at_goal.copy()
            self._deliveries += int(delivered.sum())
            self._assign_new_goals(delivered)
            terminated = np.zeros(n, dtype=bool)
            episode_over = False
        elif self.on_target != "nothing":
            terminated = at_goal.copy()
            arrived = self._active & at_goal
            if np.count_nonzero(arrived):
                if self.on_target == "stay":
                    self._parked |= arrived
                    self._park(arrived)
                    if self._config.distance_map == "parked":
                        self._dist = self._distances(self._pos)  # the next step's r4 starts from the new parked set
                self._active &= ~arrived
                self._acting_changed()
            episode_over = self._acting_ids.size == 0
        else:
            terminated = np.full(n, bool(at_goal.all()))
            episode_over = bool(terminated[0])
        truncated = self._t >= self.max_steps and not episode_over
        info: dict[str, Any] = {"actions": executed, "intended": actions, "events": events, "intervened": intervened}
        if delivered is not None:
            info["delivered"] = delivered
        if episode_over or truncated:
            info.update(self.episode_summary())
            self.agents = []
        else:
            self.agents = list(self._acting_names)
        return self._observations(), rewards, terminated, truncated, info

    def episode_summary(self) -> dict[str, Any]:
        """``success`` (every AGV on its goal, or gone or parked there), ``arrivals`` (how many
        are), ``makespan`` and ``sum_of_costs`` (each AGV's cost is the time it last reached its
        goal and stayed, for "finish" and "stay" the time it finished or parked; both None
        unless every AGV arrived), ``length`` (steps taken).

        With ``on_target="restart"`` there is no final task to complete: ``success`` is False,
        ``arrivals`` 0 and ``makespan``, ``sum_of_costs`` None; the measures are ``deliveries``
        (goals reached in the episode) and ``throughput`` (deliveries per 100 steps)."""
        if self.on_target == "restart":
            return {"success": False, "arrivals": 0, "makespan": None, "sum_of_costs": None, "length": self._t,
                    "deliveries": self._deliveries, "throughput": 100.0 * self._deliveries / max(self._t, 1)}
        arrived = self._at_goal if self.on_target == "nothing" else ~self._active | self._at_goal
        success = bool(arrived.all())
        return {
            "success": success,
            "arrivals": int(arrived.sum()),
            "makespan": int(self._arrival.max()) if success else None,
            "sum_of_costs": int(self._arrival.sum()) if success else None,
            "length": self._t,
        }

    # ------------------------------------------------------------------ views of the state
    def state(self) -> np.ndarray:
        """Global state for the mixer, float32 ``(5 n + 1,)``, see the class docstring."""
        n = self._n
        state = np.empty(self.state_dim, dtype=np.float32)
        state[: 2 * n] = self._cell_features[self._pos].ravel()
        state[2 * n : 4 * n] = self._leg_features[:, 2:4].ravel()  # the scaled goals
        state[4 * n : 5 * n] = self._at_goal
        state[-1] = self._t / self.max_steps
        return state

    @property
    def task(self) -> Scenario:
        """The current episode's task (with ``on_target="restart"``: the one it started with)."""
        self._require_reset()
        return self._task

    @property
    def starts(self) -> list[Cell]:
        """Start cells of the current task, in agent order (with ``on_target="restart"``: where
        each AGV's current leg began)."""
        self._require_reset()
        return [(int(r), int(c)) for r, c in self._start_cells]

    @property
    def goals(self) -> list[Cell]:
        """Goal cells of the current task, in agent order (with ``on_target="restart"``: each
        AGV's current goal)."""
        self._require_reset()
        return [(int(r), int(c)) for r, c in self._goal_cells]

    @property
    def deliveries(self) -> int:
        """Goals reached so far in the episode with ``on_target="restart"`` (0 otherwise)."""
        self._require_reset()
        return self._deliveries

    @property
    def positions(self) -> list[Cell]:
        """Current cell of every AGV (a finished AGV keeps its goal cell)."""
        self._require_reset()
        return [self.grid.cell(i) for i in self._pos.tolist()]

    @property
    def position_indices(self) -> np.ndarray:
        """Current flat cell index of every AGV, int64 ``(n,)`` (a copy)."""
        self._require_reset()
        return self._pos.copy()

    @property
    def goal_indices(self) -> np.ndarray:
        """Flat goal index of every AGV, int64 ``(n,)`` (a copy)."""
        self._require_reset()
        return self._goal.copy()

    def action_distances(self) -> np.ndarray:
        """Every AGV's A*-distance to its goal from the cell each action leads to, on the env's
        :attr:`~sb3_agv.envs.WarehouseConfig.distance_map`: int64 ``(n, 5)`` in action order,
        the stop column being the current distance (see
        :meth:`~sb3_agv.envs.DistanceOracle.action_distances`). The guidance G of a guided
        QMIX is computed from it (and with ``observation="guided"`` the observation's last six
        entries); it is looked up once per step however often it is asked for."""
        self._require_reset()
        if self._action_distances is None:
            self._action_distances = self.oracle.action_distances(self._pos, self._goal, parked=self._distance_obstacles())
        return self._action_distances.copy()

    @property
    def active_mask(self) -> np.ndarray:
        """Boolean ``(n,)``: the AGV is still on the map, holding a cell (always all True for
        on_target='nothing' and 'stay': a parked AGV keeps its cell); see :attr:`acting_mask`."""
        return self._active | self._parked

    @property
    def acting_mask(self) -> np.ndarray:
        """Boolean ``(n,)``: the AGV still takes actions, i.e. is in ``env.agents`` (False once
        it finished or parked)."""
        return self._active.copy()

    @property
    def parked_mask(self) -> np.ndarray:
        """Boolean ``(n,)``: the AGV is parked on its goal (only with on_target='stay')."""
        return self._parked.copy()

    @property
    def time(self) -> int:
        """Steps taken in the current episode."""
        return self._t

    @property
    def n_agents(self) -> int:
        """Number of AGVs."""
        return self._n

    @property
    def config(self) -> WarehouseConfig:
        """The options this env was built with (``n_agents`` resolved to the fleet size);
        ``WarehouseEnv(env.grid, task, config=env.config)`` builds the same env."""
        return self._config

    @property
    def reward_distance(self) -> str:
        """``config.reward_distance``: the distance of the reward term r4."""
        return self._config.reward_distance

    @property
    def on_target(self) -> str:
        """``config.on_target``: what happens to an AGV that arrives."""
        return self._config.on_target

    @property
    def name(self) -> str:
        """``config.name``: the map's label."""
        return self._config.name

    def render(self):
        """The current frame: a string (``"ansi"``) or a uint8 RGB array (``"rgb_array"``)."""
        if self.render_mode is None:
            return None
        self._require_reset()
        args = (self.grid, self.positions, self.goals, self._active | self._parked)
        return render_ansi(*args) if self.render_mode == "ansi" else render_rgb(*args)

    def close(self):
        """Nothing to release."""

    def __repr__(self) -> str:
        task = "random" if self._fixed_task is None else "fixed"
        return f"WarehouseEnv({self.name}, {self.grid!r}, n_agents={self._n}, task={task}, reward_distance={self.reward_distance})"

    __str__ = __repr__  # PettingZoo's __str__ would print only the metadata name

    # -------------------------------------------------------------------------- internals
    def _check_action_keys(self, actions: Mapping[str, Any]) -> None:
        """Name the first agent of ``actions`` that is unknown or finished, or the first live
        agent it lacks."""
        for agent in actions:
            if agent not in self.agent_name_mapping:
                raise ValueError(f"action given for unknown agent {agent!r}")
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action given for live agent {agent!r}")
        for agent in actions:
            if agent not in self.agents:
                raise ValueError(f"action given for agent {agent!r}, which has already finished")

    def _require_reset(self) -> None:
        if self._task is None:
            raise RuntimeError("the env has no episode yet; call reset() first")

    def _check_room_for_new_goals(self) -> None:
        """Lifelong operation needs, in every region with AGVs, a cell beyond their goals (a
        delivered AGV's next goal is no other AGV's goal and not its own cell)."""
        regions = self._region[self._pos]
        for region in np.unique(regions).tolist():
            size, fleet = int((self._region == region).sum()), int((regions == region).sum())
            if size <= fleet:
                raise TaskError(f"on_target='restart' needs more free cells than AGVs in a region: "
                                f"{fleet} AGVs share a region of {size} cells, so a delivered AGV has no new goal")

    def _assign_new_goals(self, arrived: np.ndarray) -> None:
        """Lifelong operation: each AGV in ``arrived (n,)`` starts a new leg from its cell, to a
        free cell of its own region that is no AGV's goal, drawn from the env's seeded stream."""
        if not arrived.any():
            return
        for i in np.flatnonzero(arrived).tolist():
            here = self._pos[i]
            taken = np.zeros(self._region.shape, dtype=bool)
            taken[self._goal] = True
            taken[here] = True
            candidates = np.flatnonzero((self._region == self._region[here]) & ~taken)
            goal = int(self._rng.choice(candidates))
            self._goal[i] = goal
            self._goal_cells[i] = divmod(goal, self.grid.width)
            self._start_cells[i] = divmod(int(here), self.grid.width)
        self._at_goal = self._pos == self._goal
        self._reached[arrived] = False
        self._arrival[arrived] = -1
        self._dist = self._distances(self._pos)
        self._task_changed()
        self._mark_goals()

    def _task_changed(self) -> None:
        """Refresh the observation tail's per-leg entries: scaled start and goal, priority."""
        self._leg_features = np.concatenate(
            [self._start_cells.astype(np.float32) / self._scale, self._goal_cells.astype(np.float32) / self._scale,
             self._priority[:, None]], axis=1)

    def _acting_changed(self) -> None:
        """Refresh what follows from the set of acting AGVs: their indices and names (the
        next ``env.agents``) and the goals their fields of view show."""
        self._acting_ids = np.flatnonzero(self._active)
        # selects the acting AGVs' rows of an (n, ...) array; a view while all act
        self._acting_rows = slice(None) if self._acting_ids.size == self._n else self._acting_ids
        self._acting_names = [self.possible_agents[i] for i in self._acting_ids.tolist()]
        self._acting_set = frozenset(self._acting_names)
        self._mark_goals()

    def _mark_goals(self) -> None:
        """Mark the acting AGVs' goals in the padded goal table (and unmark the old marks)."""
        self._goal_of[self._goal_marks] = 0
        self._goal_marks = self._padded_cell[self._goal[self._acting_ids]]
        self._goal_of[self._goal_marks] = self._table_offset[self._acting_ids]

    def _park(self, parking: np.ndarray) -> None:
        """The AGVs in ``parking (n,)`` (already in ``_parked``) become obstacles: for the rule
        pool (blocked cells) and for the others' fields of view (the obstacle channel)."""
        if not parking.any():
            return
        if self._walls is self._obstacle_pad:
            self._walls = self._obstacle_pad.copy()
        self._walls[self._padded_cell[self._pos[parking]]] = 1.0
        self._blocked = self._pos[self._parked]

    def _distances(self, positions: np.ndarray) -> np.ndarray:
        """r4's distance of every AGV from ``positions`` to its goal, on the env's distance map."""
        if self.reward_distance == "astar":
            return self.oracle.distances(positions, self._goal, parked=self._distance_obstacles())
        rows, cols = np.divmod(positions, self.grid.width)
        return np.abs(rows - self._goal_cells[:, 0]) + np.abs(cols - self._goal_cells[:, 1])

    def _distance_obstacles(self) -> Optional[np.ndarray]:
        """The parked AGVs' flat cells with ``distance_map="parked"``, else None (the static map)."""
        return self._pos[self._parked] if self._config.distance_map == "parked" else None

    def _observations(self) -> np.ndarray:
        """Observations of all AGVs, float32 ``(n, obs_dim)``; zeros for finished or parked AGVs."""
        n, pos, acting = self._n, self._pos, self._acting_rows
        window = self._padded_cell[pos][:, None] + self._fov_offsets  # (n, 25) flat padded cells
        here = self._padded_cell[pos[acting]]
        self._occupant[here] = self._table_offset[acting]
        obs = np.empty((n, self.obs_dim), dtype=np.float32)
        cells = FOV * FOV
        fov = obs[:, : N_CHANNELS * cells].reshape(n, N_CHANNELS, cells)  # a view of obs
        fov[:, 0] = self._walls[window]
        ids = self._agent_ids[:, None]
        code = self._rank_code.take(self._occupant[window] + ids) + self._goal_code.take(self._goal_of[window] + ids)
        fov[:, 1:].transpose(0, 2, 1)[...] = self._view_channels.take(code, axis=0)
        self._occupant[here] = 0
        base = N_CHANNELS * cells
        obs[:, base : base + 2] = self._cell_features[pos]
        obs[:, base + 2 : base + 7] = self._leg_features
        self._action_distances = None  # the cells, goals or parked set have just changed
        if self._guided:
            distances = self.action_distances()
            now = distances[:, STOP : STOP + 1]
            obs[:, base + 7 : base + 7 + N_ACTIONS] = (1.0 + np.clip(now - distances, -1, 1)) / 2.0
            obs[:, base + 7 + N_ACTIONS] = 1.0 / (1.0 + now[:, 0])
        if self._acting_ids.size < n:
            obs[~self._active] = 0.0
        return obs


def agent_names(n_agents: int) -> list[str]:
    """The agent names of a fleet of ``n_agents``, in priority order: ``agv_0``, ``agv_1``, ..."""
    return [f"agv_{i}" for i in range(n_agents)]


def live_observations(observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The entries of an observation dict whose AGV is still on the map.

    ``step`` returns an observation for every AGV that was live before the step, so with
    ``on_target="finish"`` or ``"stay"`` it includes the AGVs that just left or parked, whose
    observation is all zeros (see :class:`WarehouseEnv`); this keeps the others, which are
    ``env.agents``.
    """
    return {agent: obs for agent, obs in observations.items() if np.any(obs)}


def observation_rows(observations: Mapping[str, np.ndarray], agents: Sequence[str], obs_dim: int) -> np.ndarray:
    """An observation dict as float32 rows ``(len(agents), obs_dim)`` in the order of ``agents``.

    Agents missing from the dict (they left the map or parked) get all-zero rows, as the env
    gives them, so a row is live exactly when it is non-zero (see :func:`live_actions`).

    Raises:
        ValueError: for names that are not among ``agents`` (they are listed), or an
            observation whose length is not ``obs_dim``.
    """
    unknown = sorted(set(observations) - set(agents))
    if unknown:
        fleet = f"{agents[0]}..{agents[-1]}" if agents else "none"
        raise ValueError(f"observations for unknown agents {unknown}; the fleet's agents are {fleet}")
    wrong = sorted(agent for agent, obs in observations.items() if np.size(obs) != obs_dim)
    if wrong:
        raise ValueError(f"each observation must have {obs_dim} entries; those of {wrong} do not")
    rows = np.zeros((len(agents), obs_dim), dtype=np.float32)
    for i, agent in enumerate(agents):
        if agent in observations:
            rows[i] = observations[agent]
    return rows


def live_actions(actions: np.ndarray, agents: Sequence[str], rows: np.ndarray) -> dict[str, int]:
    """``actions (n,)`` as an ``env.step`` dict over the live agents: those whose observation
    row in ``rows (n, obs_dim)`` is non-zero, which are ``env.agents``."""
    live = rows.any(axis=1)
    return {agent: int(actions[i]) for i, agent in enumerate(agents) if live[i]}


def cell_scale(grid: GridMap) -> np.ndarray:
    """What observations and the global state divide a cell's (row, col) by: ``(height - 1,
    width - 1)``, at least 1 each, so every coordinate lies in [0, 1]."""
    return np.array([max(grid.height - 1, 1), max(grid.width - 1, 1)])


def _unscaled_cells(scaled: np.ndarray, grid: GridMap) -> np.ndarray:
    """Flat cell indices of scaled ``(row, col)`` pairs, float ``(n, 2)`` -> int64 ``(n,)``."""
    cells = np.rint(np.asarray(scaled, dtype=np.float64) * cell_scale(grid)).astype(np.int64)
    return cells[:, 0] * grid.width + cells[:, 1]


def parked_cells(state: Optional[np.ndarray], grid: GridMap, n_agents: int) -> np.ndarray:
    """The flat cells of the AGVs parked on their goals, read from the env's global state.

    With ``on_target="stay"`` an AGV on its goal is parked there, and :meth:`WarehouseEnv.state`
    holds every AGV's scaled cell and its at-goal flag: this is how a fleet policy that is given
    the state (:meth:`sb3_agv.QMIX.act`, the A*-greedy control) measures its distances around
    the parked AGVs (``distance_map="parked"``), as a warehouse's control system knows which
    AGVs have delivered.

    Args:
        state: float ``(5 n + 1,)``, a :meth:`WarehouseEnv.state` of ``grid``.
        grid: the env's map.
        n_agents: the env's AGVs ``n``.

    Returns:
        int64 ``(p,)`` flat cells, in agent order.

    Raises:
        ValueError: no state (None), or a state of another length than ``5 n_agents + 1``.
    """
    if state is None:
        raise ValueError("distances around parked AGVs (distance_map='parked') need the parked AGVs' cells, "
                         "which come from the env's global state: act through act(observations, env_state=env.state())")
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (5 * n_agents + 1,):
        raise ValueError(f"a global state of {n_agents} AGVs has shape ({5 * n_agents + 1},), got {state.shape}")
    at_goal = state[4 * n_agents : 5 * n_agents] > 0.5
    return _unscaled_cells(state[: 2 * n_agents].reshape(n_agents, 2), grid)[at_goal]


def sealed_agvs(grid: GridMap, cells: np.ndarray, goals: np.ndarray, parked: np.ndarray) -> np.ndarray:
    """Which AGVs the parked ones have sealed off from their goals.

    With ``on_target="stay"`` an AGV parks for good on the cell where it arrives, so the order
    in which a fleet parks can close every way to a goal that an AGV still driving has not
    reached: the task has become unsolvable, whatever the fleet does next. Here the parked AGVs'
    cells are walls and the driving ones are not (they can move out of the way).

    Args:
        grid: the map.
        cells: int ``(n,)`` flat cell of every AGV.
        goals: int ``(n,)`` flat goal cell of every AGV.
        parked: bool ``(n,)``, the AGVs parked on their goals.

    Returns:
        bool ``(n,)``: True for each AGV not parked with no way left from its cell to its goal.
    """
    cells, goals, parked = np.asarray(cells), np.asarray(goals), np.asarray(parked, dtype=bool)
    walls = grid.obstacles.copy()
    walls.ravel()[cells[parked]] = True
    labels = GridMap(walls).components().ravel()
    return ~parked & (labels[cells] != labels[goals])


def observation_length_mismatch(env_length: int, model_length: int) -> str:
    """The error message for a model whose observations have ``model_length`` entries on an env
    whose have ``env_length``, naming the :attr:`WarehouseConfig.observation` of each length."""
    names = {length: name for name, length in OBSERVATION_LENGTHS.items()}

    def described(length: int) -> str:
        return f"{length} (observation={names[length]!r})" if length in names else str(length)

    return (f"the env's observations have {described(env_length)} entries, the model's {described(model_length)}: "
            "build the env with the observation the model trained with")


def observation_cells(observations: np.ndarray, grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
    """Recover each AGV's current cell and goal cell from its observation.

    The observation carries both, scaled to [0, 1]; a decentralised policy (such as the
    guided action selection) can use them with the static map and nothing else.

    Args:
        observations: float array ``(n, obs_dim)`` as returned by the env.
        grid: the map the observations come from.

    Returns:
        ``(positions, goals)``: flat cell indices, int64 arrays ``(n,)``.
    """
    observations = np.asarray(observations, dtype=np.float64)
    base = FOV * FOV * N_CHANNELS
    return _unscaled_cells(observations[:, base : base + 2], grid), _unscaled_cells(observations[:, base + 4 : base + 6], grid)


def _check_action(agent: str, action) -> int:
    try:
        value = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"agent {agent!r}: action {action!r} is not an integer in 0..4") from None
    if value != action or not 0 <= value < N_ACTIONS:
        raise ValueError(f"agent {agent!r}: action {action!r} is not an integer in 0..4")
    return value


def load_map(layout_or_grid: Union[str, PathLike, GridMap, Layout]) -> tuple[str, GridMap, Optional[Scenario]]:
    """The map :func:`make_env` builds its env on: ``(name, grid, default task)``.

    Args:
        layout_or_grid: as in :func:`make_env`: a layout name (its ``"paper"`` task), a bundled
            MovingAI map's name (its ``-random-1.scen`` scenario), a path to a ``.map`` (or
            ASCII) file (the ``.scen`` file of the same name beside it, if any; named by its
            stem), a :class:`GridMap` (``"custom"``, no task) or a :class:`Layout`.

    Returns:
        the map's name, its grid and its default task (None where it has none).

    Raises:
        ValueError: a name that is neither a layout, a bundled MovingAI map nor an existing
            file, or a bad map or scenario file (named).
    """
    from sb3_agv.data import MOVINGAI_NAMES, load_movingai  # here: sb3_agv.data imports sb3_agv.envs

    if isinstance(layout_or_grid, Layout):
        return layout_or_grid.name, layout_or_grid.grid, layout_or_grid.task
    if isinstance(layout_or_grid, GridMap):
        return "custom", layout_or_grid, None
    if isinstance(layout_or_grid, str) and layout_or_grid in LAYOUTS:
        layout = load_layout(layout_or_grid)
        return layout.name, layout.grid, layout.task
    if isinstance(layout_or_grid, str) and layout_or_grid in MOVINGAI_NAMES:
        grid, task = load_movingai(layout_or_grid)
        return layout_or_grid, grid, task
    path = Path(layout_or_grid)
    if not path.exists():
        raise ValueError(f"{layout_or_grid!r} is neither a layout ({', '.join(LAYOUTS)}), a bundled MovingAI map "
                         f"({', '.join(MOVINGAI_NAMES)}) nor an existing map file")
    scen = path.with_suffix(".scen")
    return path.stem, GridMap.load(path), read_scen(scen) if scen.exists() else None


def make_env(
    layout_or_grid: Union[str, PathLike, GridMap, Layout],
    *,
    task: Union[str, PathLike, Scenario, list] = "default",
    config: Optional[WarehouseConfig] = None,
    **options: Any,
) -> WarehouseEnv:
    """Build a :class:`WarehouseEnv`.

    Args:
        layout_or_grid: a layout name from :data:`LAYOUTS`, the name of a bundled MovingAI map
            (:data:`sb3_agv.data.MOVINGAI_NAMES`, e.g. ``"warehouse-10-20-10-2-1"``), a path to a
            MovingAI ``.map`` (or ASCII) file, a :class:`GridMap`, or a :class:`Layout`.
        task: ``"default"`` (the layout's task: for a layout name its ``"paper"`` task, for
            a :class:`Layout` its own task, for a bundled MovingAI map its ``-random-1.scen``
            scenario; a ``.map`` path looks for a ``.scen`` file of the same name beside it), a layout task name from :data:`TASKS` (``"paper"``,
            ``"crossed"``; only with a layout), ``"random"`` (a new task every reset), a path
            to a ``.scen`` file, a :class:`Scenario`, or a list of ``(start, goal)`` pairs.
        config: a :class:`WarehouseConfig`; default: the defaults.
        options: options of :class:`WarehouseConfig` (``n_agents``, ``reward_distance``,
            ``max_steps``, ``on_target``, ``seed``, ``render_mode``, ``oracle_mode``,
            ``name``), each documented there; they replace the ones of ``config``. Here
            ``n_agents`` also picks the first rows of a ``.scen`` file, and with
            ``task="random"`` defaults to the size of the layout's default task. ``name``
            defaults to the layout name or the map file's stem.

    Raises:
        TypeError: an unknown option.
        ValueError: unknown layout, a ``"default"`` task on a map that has none, a layout task
            name with a map that is not a layout, a bad option value, or any bad map or task
            (the offending cell or agent is named).
    """
    config = WarehouseConfig.build(config, **options)
    n_agents = config.n_agents
    name, grid, default_task = load_map(layout_or_grid)
    if isinstance(task, str) and task in TASKS:
        if not (isinstance(layout_or_grid, Layout) or (isinstance(layout_or_grid, str) and layout_or_grid in LAYOUTS)) \
                or name not in LAYOUTS:
            raise ValueError(f"task {task!r} names a layout task; the map {name!r} is not one of {', '.join(LAYOUTS)}")
        default_task = load_layout(name, task).task
        task = "default"
    if isinstance(task, (str, PathLike)) and str(task) == "default":
        if default_task is None:
            raise ValueError(f"map {name!r} has no default task; pass task='random', a .scen path or a Scenario")
        task = default_task
    elif isinstance(task, (str, PathLike)) and str(task) != "random":
        task = read_scen(task, n_agents)
    elif task == "random" and n_agents is None:
        n_agents = default_task.n_agents if default_task is not None else None
    if "name" not in options and config.name == WarehouseConfig.name:
        config = dataclasses.replace(config, name=name)  # no label given: the map's own
    return WarehouseEnv(grid, task, config=dataclasses.replace(config, n_agents=n_agents))
