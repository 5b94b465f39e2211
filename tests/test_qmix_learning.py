"""QMIX learns: a one-AGV corridor in the fast suite, and the paper's claim on a small
warehouse (A*-QMIX reaches greedy success in fewer episodes than plain QMIX) as a slow test."""

import pytest
import torch as th

from sb3_agv import QMIX
from sb3_agv.envs import GridMap, make_env
from sb3_agv.evaluation import FleetEvalCallback, evaluate
from sb3_agv.methods import get_method

th.set_num_threads(1)

#: 8x8 with 3 AGVs whose routes cross.
WAREHOUSE = GridMap.from_ascii(
    """
........
.@@..@@.
........
..@..@..
..@..@..
........
.@@..@@.
........
"""
)
WAREHOUSE_TASK = [((0, 0), (7, 7)), ((7, 0), (0, 7)), ((3, 3), (7, 4))]
#: Table 1 except for the budget: the epsilon schedule, learning rate and target interval are
#: scaled to a 300-episode run; batch 32 episodes.
SMALL_RUN = dict(batch_size=32, exploration_decay=3e-3, learning_rate=1e-3, target_update_interval=20)


def test_plain_qmix_learns_a_corridor():
    corridor = GridMap.from_ascii("......\n.@@@@.")
    env = make_env(corridor, task=[((0, 0), (0, 5))], reward_distance="manhattan")
    model = QMIX.from_preset(
        "qmix", env, seed=0, batch_size=8, buffer_size=200, learning_rate=3e-3, exploration_decay=1 / 40,
        target_update_interval=10,
    )
    assert evaluate(model, env).success_rate == 0.0  # the untrained greedy fleet does not get there
    model.learn(total_episodes=60)
    result = evaluate(model, env)
    assert result.success_rate == 1.0 and result.makespan == 5


def episodes_to_stable_success(preset: str, seed: int, episodes: int) -> int | None:
    """First evaluation episode (every 10) from which greedy success holds for 3 evaluations."""
    env = make_env(WAREHOUSE, task=WAREHOUSE_TASK, reward_distance=_reward_distance(preset))
    model = QMIX.from_preset(preset, env, seed=seed, **SMALL_RUN)
    callback = FleetEvalCallback(
        make_env(WAREHOUSE, task=WAREHOUSE_TASK, reward_distance=_reward_distance(preset)),
        eval_freq=10,
        n_eval_episodes=1,
        verbose=0,
    )
    model.learn(total_episodes=episodes, callback=callback)
    successes = [(episode, metrics.success_rate == 1.0) for episode, metrics in callback.evaluations]
    for i in range(len(successes) - 2):
        if all(ok for _, ok in successes[i : i + 3]):
            return successes[i][0]
    return None


def _reward_distance(preset: str) -> str:
    return get_method(preset).reward_distance


@pytest.mark.slow
def test_astar_qmix_reaches_greedy_success_before_plain_qmix():
    astar = episodes_to_stable_success("astar-qmix", seed=0, episodes=300)
    plain = episodes_to_stable_success("qmix", seed=0, episodes=300)
    assert astar is not None and astar <= 200, f"A*-QMIX: {astar}"
    assert plain is None or astar < plain, f"A*-QMIX {astar}, QMIX {plain}"
