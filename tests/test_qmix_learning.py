"""QMIX learns: a one-AGV corridor in the fast suite, and the paper's claim on a small
warehouse (A*-QMIX reaches greedy success in fewer episodes than plain QMIX) as a slow test;
and a short paper-plan run repeats its recorded returns and losses (speed work must not change
what is learned)."""

import numpy as np
import pytest
import torch as th

from sb3_agv import QMIX
from sb3_agv.envs import GridMap, make_env
from sb3_agv.evaluation import FleetEvalCallback, evaluate
from sb3_agv.experiments.plans import PAPER_ENV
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


#: A short A*-QMIX run of the paper plan on congested (seed 0; batch 4, epsilon falling to 0.45
#: over its 12 episodes): each episode's team return and each of its 9 gradient steps' TD loss,
#: recorded on 2026-12-17 (the same before and after that day's env speed-up). A change that
#: keeps the arithmetic keeps them; one that alters it (bf16, another reduction order) updates
#: them together with a 3-seed comparison of full runs.
REFERENCE_RETURNS = [-27.670006, -32.239998, 3.000011, -93.139984, -64.419998, -114.679985, -140.389954,
                     -113.649994, -81.369987, -168.869934, -109.209991, -105.729988]
REFERENCE_LOSSES = [12.86254, 13.11817, 13.79487, 15.32179, 12.61526, 13.13408, 15.63154, 17.6333, 19.51539]


def test_a_short_paper_run_repeats_its_reference_returns_and_losses():
    model = QMIX.from_preset("astar-qmix", "congested", env_kwargs=dict(PAPER_ENV), seed=0, learning_rate=1e-4,
                             batch_size=4, exploration_decay=0.05)
    losses = []
    train_step = model.learner.train_step

    def recording_train_step(*args, **kwargs):
        result = train_step(*args, **kwargs)
        losses.append(result[0])
        return result

    model.learner.train_step = recording_train_step
    model.learn(total_episodes=12)
    returns = model.replay_buffer.rewards[:12].sum(axis=1)
    np.testing.assert_allclose(returns, REFERENCE_RETURNS, atol=1e-5)
    np.testing.assert_allclose(losses, REFERENCE_LOSSES, rtol=1e-5)
