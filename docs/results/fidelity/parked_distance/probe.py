"""A*-QMIX on congested under the paper plan, with A*-distances that route round parked AGVs.

    python docs/results/fidelity/parked_distance/probe.py VARIANT SEED FOLDER

The paper's A*-distance (and the plan's) is measured on the static map: an AGV parked on its
goal in a one-cell aisle does not lengthen anyone's distance, although no AGV can pass it. Here
a driving AGV's distance is measured on the map with every parked AGV's cell as an obstacle;
where that seals its goal off entirely, its static distance is used.

VARIANT:
  ``guidance``: the guidance ``G`` of the action selection (in training and in the greedy test)
  uses these distances; the A*-distance reward ``r4`` stays the paper's (static).
  ``both``: ``G`` and ``r4`` use them. ``r4 = d_t - d_{t+1}`` compares two distances under the
  same parked set (the one before the step), so an AGV that parks never costs another reward.
FOLDER gets the run's files, as ``sb3-agv sweep`` writes them.
"""

import sys

import numpy as np
import torch

from sb3_agv.envs.distance import UNREACHABLE, DistanceOracle
from sb3_agv.envs.grid import GridMap
from sb3_agv.envs.warehouse import WarehouseEnv
from sb3_agv.experiments.plans import get_plan
from sb3_agv.experiments.worker import execute_run
from sb3_agv.qmix import controller, exploration, runner

blocked_oracles: dict[tuple[int, bytes], DistanceOracle] = {}


def blocked_oracle(oracle, parked_cells):
    """A distance oracle on ``oracle``'s map with ``parked_cells`` (flat, sorted) as obstacles."""
    key = (id(oracle.grid), parked_cells.tobytes())
    blocked = blocked_oracles.get(key)
    if blocked is None:
        if len(blocked_oracles) > 4096:
            blocked_oracles.clear()
        obstacles = oracle.grid.obstacles.copy()
        obstacles.ravel()[parked_cells] = True
        blocked = blocked_oracles[key] = DistanceOracle(GridMap(obstacles))
    return blocked


def around_parked(oracle, parked_cells, positions, goals, static, dest):
    """``static`` (one row per AGV) with each driving AGV's row replaced by the distances from
    its cells ``dest`` to its goal around ``parked_cells``, unless those seal its goal off."""
    if parked_cells.size == 0:
        return static
    blocked = blocked_oracle(oracle, np.unique(parked_cells))
    result = static.copy()
    for i, (cell, goal) in enumerate(zip(positions.tolist(), goals.tolist())):
        if cell == goal:  # parked ("stay"): it may only stop
            continue
        field = blocked.field(blocked.grid.cell(goal))
        if field[cell] != UNREACHABLE:
            result[i] = field[dest[i]]
    return result


def parked_action_distances(oracle, positions, goals, parked_cells):
    """``oracle.action_distances`` around ``parked_cells``; a move into a parked AGV stays put."""
    static = oracle.action_distances(positions, goals)
    if parked_cells.size == 0:
        return static
    dest = oracle.grid.move_table[positions]
    dest = np.where((dest >= 0) & ~np.isin(dest, parked_cells), dest, positions[:, None])
    return around_parked(oracle, parked_cells, positions, goals, static, dest)


def training_guidance_for(oracle, positions, goals, eta):
    """The runner passes every AGV; with ``on_target="stay"`` those on their goals are parked."""
    positions, goals = np.asarray(positions), np.asarray(goals)
    return exploration.guidance(parked_action_distances(oracle, positions, goals, positions[positions == goals]), eta)


test_parked_cells = np.zeros(0, dtype=np.int64)


def test_guidance_for(oracle, positions, goals, eta):
    """The controller passes the driving AGVs; the parked ones come from the env state."""
    return exploration.guidance(parked_action_distances(oracle, np.asarray(positions), np.asarray(goals), test_parked_cells), eta)


fleet_act = controller.FleetPolicy.act


def act_reading_parked(self, observations, env_state=None, hidden=None, episode_start=False):
    """Decode the parked AGVs' cells from the global state (the layout of ``WarehouseEnv.state``:
    cells and goals scaled by the map's size - 1, at-goal flags, time)."""
    global test_parked_cells
    grid = self.controller.grid
    n = self.controller.n_agents
    state = np.asarray(env_state, dtype=np.float64)
    cells = np.rint(state[: 2 * n].reshape(n, 2) * [max(grid.height - 1, 1), max(grid.width - 1, 1)]).astype(np.int64)
    at_goal = state[4 * n : 5 * n] > 0.5
    test_parked_cells = cells[at_goal, 0] * grid.width + cells[at_goal, 1]
    return fleet_act(self, observations, env_state, hidden, episode_start)


static_distances = WarehouseEnv._distances


def parked_distances(self, positions):
    """Each AGV's distance around the AGVs parked so far (0 for the parked ones)."""
    static = static_distances(self, positions)
    parked_cells = self._pos[self._parked]
    return around_parked(self.oracle, parked_cells, positions, self._goal, static, positions)


reset = WarehouseEnv.reset


def reset_remeasuring(self, *args, **kwargs):
    """The env reset, measuring ``d`` with nothing parked, then again with the AGVs that start parked."""
    self._parked = np.zeros(len(self.possible_agents), dtype=bool)
    out = reset(self, *args, **kwargs)
    self._dist = self._distances(self._pos)
    return out


step_arrays = WarehouseEnv.step_arrays


def step_arrays_remeasuring(self, *args, **kwargs):
    """The env step; then ``d`` again under the parked set after it, for the next ``r4``."""
    parked_before = self._parked.copy()
    out = step_arrays(self, *args, **kwargs)
    if (self._parked != parked_before).any():
        self._dist = self._distances(self._pos)
    return out


variant, seed, folder = sys.argv[1], int(sys.argv[2]), sys.argv[3]
if variant not in ("guidance", "both"):
    raise SystemExit(f"unknown variant {variant!r}; expected guidance or both")
runner.guidance_for = training_guidance_for
controller.guidance_for = test_guidance_for
controller.FleetPolicy.act = act_reading_parked
if variant == "both":
    WarehouseEnv._distances = parked_distances
    WarehouseEnv.reset = reset_remeasuring
    WarehouseEnv.step_arrays = step_arrays_remeasuring

(spec,) = get_plan("paper").runs(["congested"], ["astar-qmix"], [seed])
torch.set_num_threads(1)
print(execute_run(spec, folder))
