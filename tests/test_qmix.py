"""QMIX / VDN: networks, buffer, exploration, the SB3 surface (save/load, logger, callbacks,
presets) and the training rules (truncation bootstrapping, target updates, determinism)."""

import csv

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, StopTrainingOnMaxEpisodes
from stable_baselines3.common.logger import configure

from sb3_agv import QMIX, VDN
from sb3_agv.envs import GridMap, make_env, parked_cells
from sb3_agv.envs.actions import DOWN, LEFT, RIGHT, STOP, UP
from sb3_agv.evaluation import FleetEvalCallback
from sb3_agv.methods import QMIX_FAMILY
from sb3_agv.qmix import (
    ABLATION_ARMS,
    Episode,
    EpisodeReplayBuffer,
    FleetEnvs,
    FleetState,
    LinearEpsilon,
    PresetMismatchError,
    QMixer,
    QMixPolicy,
    VDNMixer,
    epsilon_greedy,
    guidance,
)
from sb3_agv.qmix.controller import executed_actions
from sb3_agv.qmix.exploration import available_actions
from sb3_agv.qmix.learner import td_lambda_targets, td_loss
from sb3_agv.qmix.packing import NO_ACTION
from sb3_agv.qmix.policies import AgentNetwork

th.set_num_threads(1)

ROOM = GridMap.from_ascii(
    """
......
.@@.@.
......
.@..@.
......
"""
)
ROOM_TASK = [((0, 0), (4, 5)), ((4, 0), (0, 5)), ((2, 2), (2, 5))]
#: Small training settings: a batch after 4 episodes, a target update every 3.
TINY = dict(batch_size=4, buffer_size=16, target_update_interval=3)


def room_env(**kwargs):
    return make_env(ROOM, task=ROOM_TASK, **kwargs)


def tiny_model(cls=QMIX, env=None, **kwargs):
    return cls("QMixPolicy", room_env() if env is None else env, seed=0, **{**TINY, **kwargs})


def as_rows(observations, env):
    return np.stack([observations[agent] for agent in env.possible_agents])


def dense(batch):
    """The batch's packed observations and previous actions as padded ``(B, T + 1, n, ...)`` arrays."""
    b, t, n = batch.shape
    obs = th.zeros(b * t * n, batch.packed_observations.shape[1])
    obs[batch.packed_index] = batch.packed_observations
    last = th.full((b * t * n,), NO_ACTION, dtype=th.long)
    last[batch.packed_index] = batch.packed_last_actions
    return obs.view(b, t, n, -1), last.view(b, t, n)


def greedy_episode(model, env):
    """Drive ``env`` with ``model.act`` (the fleet-policy protocol); returns the last info."""
    observations, _ = env.reset()
    obs, hidden, start = as_rows(observations, env), None, True
    while env.agents:
        actions, scores, hidden = model.act(obs, env.state(), hidden, start)
        start = False
        obs, _, _, _, info = env.step_arrays(actions, scores)
    return info


# ------------------------------------------------------------------------------- networks
def test_qmix_mixer_is_monotonic_in_every_agent_q():
    th.manual_seed(0)
    mixer = QMixer(n_agents=4, state_dim=9)
    qs = th.randn(256, 4, requires_grad=True)
    states = th.randn(256, 9)
    mixer(qs, states).sum().backward()
    assert qs.grad.shape == (256, 4)
    assert (qs.grad >= 0).all()
    assert (qs.grad > 0).any()


def test_qmix_mixer_shapes_and_state_dependence():
    th.manual_seed(1)
    mixer = QMixer(n_agents=3, state_dim=5, mixing_embed_dim=8, hypernet_embed=16)
    qs = th.randn(2, 7, 3)
    out = mixer(qs, th.randn(2, 7, 5))
    assert out.shape == (2, 7)
    assert not th.allclose(out, mixer(qs, th.randn(2, 7, 5)))


def test_vdn_mixer_is_the_sum():
    qs = th.randn(3, 6, 4)
    assert th.allclose(VDNMixer()(qs, th.randn(3, 6, 2)), qs.sum(-1))


def test_agent_network_sequence_equals_stepping():
    th.manual_seed(2)
    net = AgentNetwork(obs_dim=7, n_agents=3, hidden_dim=16)
    obs = th.randn(2, 5, 3, 7)
    last = th.randint(0, 5, (2, 5, 3))
    last[:, 0] = NO_ACTION
    q_seq = net.sequence(obs, last)
    hidden = net.initial_hidden(6, th.device("cpu"))
    ids = th.arange(3).repeat(2)
    for t in range(5):
        q_step, hidden = net.step(obs[:, t].reshape(6, 7), last[:, t].reshape(6), ids, hidden)
        assert th.allclose(q_step, q_seq[:, t].reshape(6, 5), atol=1e-5)
    # Packed sequences give the same values on the real steps.
    q_packed = net.sequence(obs, last, th.tensor([5, 3]))
    assert th.allclose(q_packed[0], q_seq[0], atol=1e-5)
    assert th.allclose(q_packed[1, :3], q_seq[1, :3], atol=1e-5)


@pytest.mark.parametrize("last_action, agent_id", [(True, True), (True, False), (False, True), (False, False)])
def test_acting_reuses_the_input_table_until_the_parameters_change(last_action, agent_id):
    th.manual_seed(3)
    net = AgentNetwork(obs_dim=4, n_agents=3, hidden_dim=8, obs_last_action=last_action, obs_agent_id=agent_id)
    obs, last, ids = th.randn(6, 4), th.tensor([NO_ACTION, 0, 1, 2, 3, 4]), th.arange(3).repeat(2)
    hidden = net.initial_hidden(6, th.device("cpu"))

    def both():
        with th.no_grad():
            acting = net.step(obs, last, ids, hidden)[0]  # cached table
        return acting, net.step(obs, last, ids, hidden)[0].detach()  # recomputed with gradients on

    acting, training = both()
    assert th.equal(acting, training)
    with th.no_grad():  # an optimizer step changes the parameters in place
        for param in net.parameters():
            param.add_(0.1)
    acting_after, training_after = both()
    assert th.equal(acting_after, training_after)
    assert not th.equal(acting_after, acting)


def test_cached_acting_keeps_the_training_curve():
    """The plain path (table rebuilt at every collected step) gives the same losses and episodes."""

    def run(plain):
        model = tiny_model(learning_starts=4)
        if plain:
            step = model.policy.agent.step

            def rebuilt(*args):
                with th.enable_grad():
                    q, hidden = step(*args)
                return q.detach(), hidden.detach()

            model.policy.agent.step = rebuilt
        losses = []
        train = model.train

        def recorded(gradient_steps, batch_size=64):
            losses.extend(train(gradient_steps=gradient_steps, batch_size=batch_size))
            return losses[-gradient_steps:]

        model.train = recorded
        model.learn(total_episodes=10)
        return losses, [info["r"] for info in model.ep_info_buffer]

    fast, plain = run(False), run(True)
    assert len(fast[0]) == 7
    assert fast == plain


def test_one_hot_inputs_are_a_linear_layer_and_no_action_is_zero():
    net = AgentNetwork(obs_dim=4, n_agents=2, hidden_dim=3)
    assert th.equal(net.last_action_in.weight[NO_ACTION], th.zeros(3))
    bound = 1 / np.sqrt(4 + 5 + 2)  # fan-in of one Linear over [obs, one-hot action, one-hot id]
    for weight in (net.obs_in.weight, net.last_action_in.weight, net.agent_id_in.weight):
        assert weight.abs().max() <= bound


@pytest.mark.parametrize("kwargs", [dict(use_rnn=False), dict(obs_last_action=False, obs_agent_id=False)])
def test_policy_variants_train(kwargs):
    model = tiny_model(policy_kwargs=kwargs)
    model.learn(total_episodes=5)
    assert model._n_updates == 2  # after episodes 4 and 5
    if model.policy.agent.last_action_in is not None:  # "no previous action" stays a zero one-hot
        assert th.equal(model.policy.agent.last_action_in.weight[NO_ACTION], th.zeros(64))
    assert model.policy_kwargs["use_rnn"] == kwargs.get("use_rnn", True)


def test_policy_rejects_bad_settings():
    box = spaces.Box(0, 1, (4,))
    with pytest.raises(ValueError, match="mixer"):
        QMixPolicy(box, spaces.Discrete(5), lambda _: 1e-3, n_agents=2, state_dim=3, mixer="sum")
    with pytest.raises(ValueError, match="hidden_dim"):
        QMixPolicy(box, spaces.Discrete(5), lambda _: 1e-3, n_agents=2, state_dim=3, hidden_dim=0)


# --------------------------------------------------------------------------------- buffer
def make_episode(length, n=2, obs_dim=3, state_dim=4, terminated=True, value=1.0):
    return Episode(
        observations=np.full((length + 1, n, obs_dim), value, np.float32),
        states=np.full((length + 1, state_dim), value, np.float32),
        actions=np.arange(length * n).reshape(length, n) % 5,
        rewards=np.arange(1, length + 1, dtype=np.float32),
        available=np.ones((length + 1, n, 5), bool),
        terminated=terminated,
    )


def test_buffer_masks_padding_and_terminal_flags():
    buffer = EpisodeReplayBuffer(4, n_agents=2, obs_dim=3, state_dim=4, seed=0)
    buffer.add(make_episode(3, terminated=True))
    buffer.add(make_episode(5, terminated=False, value=2.0))
    batch = buffer.batch(np.array([0, 1]))
    assert batch.shape == (2, 6, 2)  # cut to the longest episode: 5 + 1 steps
    assert batch.mask.tolist() == [[1, 1, 1, 0, 0], [1, 1, 1, 1, 1]]
    # Only the last transition of the terminated episode is terminal; the truncated has none.
    assert batch.terminated.tolist() == [[0, 0, 1, 0, 0], [0, 0, 0, 0, 0]]
    assert batch.rewards[0].tolist() == [1, 2, 3, 0, 0]
    assert batch.lengths.tolist() == [3, 5]
    # Packed: only real steps (4 + 6 per agent), longest sequences first at every time step.
    assert batch.packed_observations.shape == ((4 + 6) * 2, 3)
    assert batch.batch_sizes == [4, 4, 4, 4, 2, 2]
    observations, last_actions = dense(batch)
    assert th.all(observations[0, :4] == 1) and th.all(observations[0, 4:] == 0) and th.all(observations[1] == 2)
    assert batch.packed_agent_ids.tolist() == (batch.packed_index % 2).tolist()
    # The previous action is NO_ACTION at t = 0, then the executed action of step t - 1.
    assert th.all(last_actions[:, 0] == NO_ACTION)
    assert th.equal(last_actions[1, 1:], batch.actions[1])
    assert th.equal(last_actions[0, 1:4], batch.actions[0, :3])


def test_buffer_is_circular_and_samples_distinct_episodes():
    buffer = EpisodeReplayBuffer(3, n_agents=2, obs_dim=3, state_dim=4, seed=0)
    for length in (1, 2, 3, 4):
        buffer.add(make_episode(length))
    assert len(buffer) == 3 and buffer.full
    assert sorted(buffer.lengths.tolist()) == [2, 3, 4]  # the first episode was overwritten
    batch = buffer.sample(3)
    assert sorted(batch.lengths.tolist()) == [2, 3, 4]
    with pytest.raises(ValueError, match="cannot sample 4"):
        buffer.sample(4)


def test_buffer_rejects_mismatched_episodes():
    buffer = EpisodeReplayBuffer(3, n_agents=3, obs_dim=3, state_dim=4)
    with pytest.raises(ValueError, match="observations"):
        buffer.add(make_episode(2))
    with pytest.raises(ValueError, match="buffer_size"):
        EpisodeReplayBuffer(0, n_agents=3, obs_dim=3, state_dim=4)


def test_save_and_load_replay_buffer(tmp_path):
    model = tiny_model()
    model.learn(total_episodes=3)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = tiny_model()
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert len(other.replay_buffer) == 3
    index = np.arange(3)
    for name in ("packed_observations", "packed_last_actions", "states", "actions", "rewards", "mask", "terminated",
                 "available"):
        assert th.equal(getattr(other.replay_buffer.batch(index), name), getattr(model.replay_buffer.batch(index), name))
    other.learn(total_episodes=2, reset_num_timesteps=False)  # training resumes on the loaded episodes
    assert other._n_updates == 2  # 3 loaded + 1 fills the batch of 4
    wrong = QMIX("QMixPolicy", make_env(ROOM, task=ROOM_TASK[:2]), **TINY)
    with pytest.raises(ValueError, match="n_agents"):
        wrong.load_replay_buffer(tmp_path / "buffer.pkl")


# ---------------------------------------------------------------------------- exploration
def test_guidance_sign_and_scale():
    # distances after up, down, left, right, stop; d_t = 4 (the stop column)
    g = guidance(np.array([[3, 5, 4, 5, 4], [0, 2, 1, 1, 1]]), eta=0.1)
    np.testing.assert_allclose(g[0], [0.1 / 4, -0.1 / 4, 0, -0.1 / 4, 0])
    # Next to the goal, d_t = 1: max(1, d_t) keeps the scale at eta.
    np.testing.assert_allclose(g[1], [0.1, -0.1, 0, 0, 0])


def test_guidance_uses_the_obstacle_aware_distance():
    # AGV at (2,1), goal (0,1) behind the wall: going up is blocked, going around is not.
    grid = GridMap.from_ascii("...\n.@.\n...")
    env = make_env(grid, task=[((2, 1), (0, 1))])
    env.reset()
    before = env.oracle.queries
    g = guidance(env.action_distances(), eta=0.1)[0]
    assert g[UP] == 0 and g[STOP] == 0  # blocked move = staying
    assert g[LEFT] > 0 and g[RIGHT] > 0  # around the wall gets closer (Manhattan would say not)
    assert g[DOWN] == 0  # off the map
    assert env.oracle.queries - before == 5  # one vectorised lookup: 5 actions x 1 AGV


def test_eta_changed_after_acting_weighs_g_in_the_next_scores():
    env = room_env()
    observations, _ = env.reset()
    rows = as_rows(observations, env)
    model = tiny_model(env=env, guided_exploration=True, eta=0.0)
    _, plain, _ = model.act(rows, episode_start=True)
    model.eta = 10.0  # a test-time choice, after the controller was built
    _, weighted, _ = model.act(rows, episode_start=True)
    np.testing.assert_allclose(weighted - plain, guidance(env.action_distances(), eta=10.0), atol=1e-9)
    model.eta = -1.0  # set directly, not through the constructor: refused where it would act
    with pytest.raises(ValueError, match=r"eta must be in \[0.0, inf\], got -1.0"):
        model.act(rows, episode_start=True)


def test_epsilon_schedule_follows_table_1():
    schedule = LinearEpsilon()
    assert schedule(0) == 1.0
    assert schedule(1) == pytest.approx(0.9995)
    assert schedule(1000) == pytest.approx(0.5)
    assert schedule(1900) == pytest.approx(0.05)
    assert schedule(5000) == pytest.approx(0.05)
    np.testing.assert_allclose(schedule(np.array([0, 100])), [1.0, 0.95])
    with pytest.raises(ValueError, match="final"):
        LinearEpsilon(initial=0.1, final=0.5)
    with pytest.raises(ValueError, match="decay"):
        LinearEpsilon(decay=-1)


def test_epsilon_greedy_and_available_actions():
    rng = np.random.default_rng(0)
    scores = np.tile([0.0, 3.0, 1.0, 2.0, 0.5], (1000, 1))
    assert (epsilon_greedy(scores, 0.0, rng) == DOWN).all()
    random_actions = epsilon_greedy(scores, 1.0, rng)
    assert set(np.unique(random_actions)) == {0, 1, 2, 3, 4}
    available = np.tile([True, False, True, False, True], (1000, 1))
    assert (epsilon_greedy(scores, 0.0, rng, available) == LEFT).all()
    assert set(np.unique(epsilon_greedy(scores, 1.0, rng, available))) == {UP, LEFT, STOP}
    again = epsilon_greedy(scores, 0.5, np.random.default_rng(3))
    assert np.array_equal(again, epsilon_greedy(scores, 0.5, np.random.default_rng(3)))
    corner = available_actions(ROOM.move_table, np.array([ROOM.index((0, 0))]))
    assert corner.tolist() == [[False, True, False, True, True]]


def test_executed_actions_are_recovered_from_observations():
    env = room_env()
    observations, _ = env.reset()
    obs = as_rows(observations, env)
    rng = np.random.default_rng(0)
    for _ in range(30):
        previous = env.position_indices
        obs, _, _, _, info = env.step_arrays(rng.integers(0, 5, 3))
        assert np.array_equal(executed_actions(previous, obs, ROOM), info["actions"])
        if not env.agents:
            break
    with pytest.raises(ValueError, match="no single action"):
        executed_actions(np.array([ROOM.index((4, 5))] * 3), obs, ROOM)


# ---------------------------------------------------------------------- training rules
def test_truncated_episodes_bootstrap_and_terminal_ones_do_not():
    rewards = th.tensor([[1.0, 1.0], [1.0, 1.0]])
    terminated = th.tensor([[0.0, 1.0], [0.0, 0.0]])  # episode 0 ends in a goal state, 1 is cut
    mask = th.ones(2, 2)
    next_values = th.tensor([[10.0, 20.0], [10.0, 20.0]])
    one_step = td_lambda_targets(rewards, terminated, mask, next_values, gamma=0.5, lam=0.0)
    assert one_step.tolist() == [[6.0, 1.0], [6.0, 11.0]]
    # TD(lambda): a truncated episode's last return is r + gamma V(final state) as well.
    lam = td_lambda_targets(rewards, terminated, mask, next_values, gamma=0.5, lam=0.5)
    assert lam[1, 1] == pytest.approx(11.0) and lam[0, 1] == pytest.approx(1.0)
    assert lam[1, 0] == pytest.approx(1 + 0.5 * (0.5 * 10 + 0.5 * 11))
    # Padding after a short episode: its last real step bootstraps from V, not from padding.
    short = td_lambda_targets(rewards, th.zeros(2, 2), th.tensor([[1.0, 0.0], [1.0, 1.0]]), next_values, 0.5, 1.0)
    assert short[0, 0] == pytest.approx(1 + 0.5 * 10)


def test_env_truncation_is_stored_as_non_terminal():
    model = tiny_model(env=room_env(max_steps=3), exploration_initial_eps=0.0, exploration_final_eps=0.0)
    model.learn(total_episodes=1)
    assert model.replay_buffer.lengths[0] == 3 and not model.replay_buffer.terminated[0]
    # An AGV one step from its goal under strong guidance terminates the episode.
    one = make_env(ROOM, task=[((0, 0), (0, 1))])
    model = QMIX("QMixPolicy", one, seed=0, eta=100.0, exploration_initial_eps=0.0, exploration_final_eps=0.0, **TINY)
    model.learn(total_episodes=1)
    assert model.replay_buffer.lengths[0] == 1 and model.replay_buffer.terminated[0]


def test_truncated_loss_uses_the_target_value_of_the_final_state():
    model = tiny_model(env=room_env(max_steps=2), double_q=False, td_lambda=0.0)
    model.learn(total_episodes=1)
    batch = model.replay_buffer.batch(np.array([0]))
    observations, last_actions = dense(batch)
    with th.no_grad():
        q = model.policy.agent_target.sequence(observations, last_actions)
        q = q.masked_fill(~batch.available, -th.inf)  # the max runs over available moves only
        v_final = model.policy.mixer_target(q[:, 2].max(-1).values, batch.states[:, 2])
        q_online = model.policy.agent.sequence(observations, last_actions)
        taken = th.gather(q_online[:, 1], -1, batch.actions[:, 1, :, None]).squeeze(-1)
        q_tot = model.policy.mixer(taken, batch.states[:, 1])
        target_q = model.learner.target_q(model.policy.agent_target, model.replay_buffer, batch)
        loss, _ = td_loss(model.policy, batch, target_q, model.gamma, model.td_lambda, model.double_q)
    q_first = model.policy.mixer(
        th.gather(q_online[:, 0], -1, batch.actions[:, 0, :, None]).squeeze(-1), batch.states[:, 0]
    )
    v_second = model.policy.mixer_target(q[:, 1].max(-1).values, batch.states[:, 1])
    target_first = batch.rewards[:, 0] + model.gamma * v_second
    target_last = batch.rewards[:, 1] + model.gamma * v_final  # bootstrapped: not a terminal state
    expected = ((q_first - target_first) ** 2 + (q_tot - target_last) ** 2) / 2
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)


def test_cached_target_q_equals_a_fresh_target_pass():
    model = tiny_model()
    model.learn(total_episodes=8)
    batch = model.replay_buffer.sample(4)
    cache, buffer, policy = model.learner.target_q, model.replay_buffer, model.policy
    observations, last_actions = dense(batch)
    valid = th.arange(batch.shape[1])[None] <= batch.lengths[:, None]

    def fresh():
        with th.no_grad():
            return policy.agent_target.sequence(observations, last_actions, batch.lengths + 1)

    assert th.allclose(cache(policy.agent_target, buffer, batch)[valid], fresh()[valid], atol=1e-5)
    # A hard update invalidates the cache: the values follow the new target network.
    version = cache.version
    with th.no_grad():
        for param in policy.agent.parameters():
            param.add_(0.1)
    model.learner.update_target()
    assert cache.version == version + 1
    assert th.allclose(cache(policy.agent_target, buffer, batch)[valid], fresh()[valid], atol=1e-5)
    # Overwriting a buffer slot invalidates that slot's entry.
    slot = int(batch.index[0])
    buffer.pos = slot
    buffer.add(make_episode(2, n=3, obs_dim=model.obs_dim, state_dim=model.state_dim))
    short = buffer.batch(np.array([slot]))
    with th.no_grad():
        expected = policy.agent_target.sequence(*dense(short))
    assert th.allclose(cache(policy.agent_target, buffer, short), expected, atol=1e-5)


def test_gradient_steps_and_hard_target_updates_follow_episodes():
    model = tiny_model()
    model.learn(total_episodes=7)
    assert model._n_updates == 4  # one step per episode once the buffer holds a batch (4..7)
    # Hard updates every 3 episodes, checked at each gradient step: at episodes 4 and 7.
    assert model._last_target_update == 7 and model.learner.target_q.version == 2
    for online, target in zip(model.policy.agent.parameters(), model.policy.agent_target.parameters()):
        assert th.equal(online, target)


def test_training_is_deterministic_for_a_seed():
    def run():
        env = make_env(ROOM, task="random", n_agents=3)
        model = QMIX("QMixPolicy", env, seed=3, n_envs=2, **TINY)
        model.learn(total_episodes=7)
        return model, [p.detach().clone() for p in model.policy.parameters()]

    (first, params_a), (second, params_b) = run(), run()
    assert all(th.equal(a, b) for a, b in zip(params_a, params_b))
    assert list(first.ep_info_buffer) == list(second.ep_info_buffer)
    # The two env copies draw different tasks.
    starts = first.replay_buffer.observations[:2, 0, :, -7:-5]
    assert not np.array_equal(starts[0], starts[1])


# ------------------------------------------------------------------- the SB3 surface
def test_save_and_load_give_identical_greedy_actions(tmp_path):
    model = tiny_model()
    model.learn(total_episodes=6)
    model.save(tmp_path / "fleet")
    loaded = QMIX.load(tmp_path / "fleet.zip")  # no env: everything comes from the file
    assert type(loaded) is QMIX and loaded.env is None
    assert (loaded.n_agents, loaded.obs_dim, loaded.state_dim) == (3, model.obs_dim, model.state_dim)
    assert loaded.policy_kwargs["mixing_embed_dim"] == 32 and loaded.policy_kwargs["mixer"] == "qmix"
    env_a, env_b = room_env(), room_env()
    observations, _ = env_a.reset()
    env_b.reset()
    obs_a = obs_b = as_rows(observations, env_a)
    state_a = state_b = None
    for _ in range(12):
        actions_a, state_a = model.predict(obs_a, state_a, deterministic=True)
        actions_b, state_b = loaded.predict(obs_b, state_b, deterministic=True)
        assert np.array_equal(actions_a, actions_b)
        np.testing.assert_array_equal(state_a.hidden, state_b.hidden)
        obs_a, *_ = env_a.step_arrays(actions_a)
        obs_b, *_ = env_b.step_arrays(actions_b)
        if not env_a.agents:
            break
    for a, b in zip(model.policy.state_dict().values(), loaded.policy.state_dict().values()):
        assert th.equal(a, b)
    # With an env the loaded model trains on; its counters continue.
    resumed = QMIX.load(tmp_path / "fleet.zip", env=room_env())
    resumed.learn(total_episodes=1, reset_num_timesteps=False)
    assert resumed._episode_num == 7


def test_load_returns_the_saved_class_and_rejects_other_files(tmp_path):
    vdn = tiny_model(VDN)
    vdn.save(tmp_path / "vdn.zip")
    assert type(QMIX.load(tmp_path / "vdn.zip")) is VDN
    assert isinstance(VDN.load(tmp_path / "vdn.zip").policy.mixer, VDNMixer)
    tiny_model().save(tmp_path / "qmix.zip")
    with pytest.raises(ValueError, match="holds a QMIX model"):
        VDN.load(tmp_path / "qmix.zip")
    (tmp_path / "junk.zip").write_text("not a model")
    with pytest.raises(ValueError, match="not a QMIX/VDN model file"):
        QMIX.load(tmp_path / "junk.zip")
    with pytest.raises(ValueError, match="n_agents, obs_dim, state_dim"):
        QMIX.load(tmp_path / "qmix.zip", env=make_env(ROOM, task=ROOM_TASK[:2]))


def test_vdn_uses_the_sum_mixer():
    model = tiny_model(VDN)
    assert isinstance(model.policy.mixer, VDNMixer) and model.policy_kwargs["mixer"] == "vdn"
    with pytest.raises(ValueError, match="sum mixer"):
        VDN("QMixPolicy", room_env(), policy_kwargs={"mixer": "qmix"})


def test_predict_and_act_follow_the_fleet_protocol():
    model = tiny_model()
    env = room_env()
    observations, _ = env.reset()
    obs = as_rows(observations, env)
    actions, scores, hidden = model.act(obs, env.state(), None, True)
    assert actions.dtype == np.int64 and actions.shape == (3,)
    assert scores.shape == (3, 5) and isinstance(hidden, FleetState) and hidden.hidden.shape == (3, 64)
    assert hidden.cells.tolist() == env.position_indices.tolist()
    available = available_actions(ROOM.move_table, env.position_indices)
    assert np.array_equal(actions, np.where(available, scores, -np.inf).argmax(1))
    predicted, state = model.predict(obs, None, episode_start=np.array([True]), deterministic=True)
    assert np.array_equal(predicted, actions)
    # episode_start resets the recurrent state; a state from another episode is refused.
    assert np.array_equal(model.predict(obs, state, episode_start=True, deterministic=True)[0], actions)
    with pytest.raises(ValueError, match="shape"):
        model.predict(obs[:2])
    with pytest.raises(ValueError, match="unknown agents"):
        model.predict({"robot": obs[0]})
    info = greedy_episode(model, env)
    assert "success" in info


@pytest.mark.parametrize("on_target", ["nothing", "finish"])
def test_predict_runs_the_plain_pettingzoo_loop(on_target):
    # Strong guidance: the greedy fleet heads for the goals, so AGVs arrive (and leave) at different steps.
    model = tiny_model(env=room_env(on_target=on_target), eta=100.0)
    model.learn(total_episodes=2)
    env = room_env(on_target=on_target)
    obs, infos = env.reset(seed=0)
    state, steps, left_early = None, 0, False
    while env.agents:
        actions, state = model.predict(obs, state=state, deterministic=True)
        assert sorted(actions) == sorted(env.agents) and all(isinstance(a, int) for a in actions.values())
        obs, rewards, terms, truncs, infos = env.step(actions)
        left_early |= 0 < len(env.agents) < env.n_agents
        steps += 1
    assert steps == next(iter(infos.values()))["length"]
    # The dict path is the array path: a rerun through step_arrays takes the same actions.
    arrays = room_env(on_target=on_target)
    observations, _ = arrays.reset(seed=0)
    rows, state = as_rows(observations, arrays), None
    for _ in range(steps):
        actions, state = model.predict(rows, state=state, deterministic=True)
        rows, *_ = arrays.step_arrays(actions)
    assert not arrays.agents
    assert left_early == (on_target == "finish")


def test_predict_defaults_to_epsilon_greedy():
    model = tiny_model()  # exploration_rate 1.0 before training: every action random
    obs = as_rows(room_env().reset(seed=0)[0], room_env())
    greedy = model.predict(obs, deterministic=True)[0]
    draws = [model.predict(obs)[0] for _ in range(20)]
    assert any(not np.array_equal(draw, greedy) for draw in draws)
    assert all(np.array_equal(model.predict(obs, deterministic=True)[0], greedy) for _ in range(5))


def test_guidance_at_evaluation_is_switchable():
    scores_with = tiny_model().act(*_first_step(), None, True)[1]
    scores_without = tiny_model(guide_at_eval=False).act(*_first_step(), None, True)[1]
    env = room_env()
    env.reset()
    g = guidance(env.action_distances(), 0.1)
    np.testing.assert_allclose(scores_with - scores_without, g, atol=1e-6)


def test_a_model_on_the_parked_distance_map_guides_round_parked_agvs_at_test_time_as_in_training(tmp_path):
    # AGV 1 parks on (0, 2) in the first step, closing the top aisle on AGV 0's way to (0, 5).
    loop = GridMap.from_ascii("......\n.@@@@.\n......")
    env = make_env(loop, task=[((0, 0), (0, 5)), ((0, 3), (0, 2))], on_target="stay", distance_map="parked")
    env.reset()
    observations = env.step({"agv_0": RIGHT, "agv_1": LEFT})[0]
    obs, state = as_rows(observations, env), env.state()
    assert parked_cells(state, env.grid, 2).tolist() == [loop.index((0, 2))]
    guided, unguided = tiny_model(env=env), tiny_model(env=env, guide_at_eval=False)
    assert guided.distance_map == "parked"
    difference = guided.act(obs, state, None, True)[1] - unguided.act(obs, state, None, True)[1]
    # the training runner's G, from the env: round the shelf row for AGV 0; none for the parked AGV 1
    np.testing.assert_allclose(difference[0], guidance(env.action_distances(), 0.1)[0], atol=1e-6)
    assert difference[0].argmax() == LEFT and not difference[1].any()
    with pytest.raises(ValueError, match="distance_map='parked'.*env_state=env.state"):
        guided.predict(obs, deterministic=True)
    guided.save(tmp_path / "parked")
    loaded = QMIX.load(tmp_path / "parked")
    assert loaded.distance_map == "parked"
    np.testing.assert_array_equal(loaded.act(obs, state, None, True)[1], guided.act(obs, state, None, True)[1])
    # driving a static-map env, the same model measures G on that env's map
    static_env = make_env(loop, task=[((0, 0), (0, 5)), ((0, 3), (0, 2))], on_target="stay")
    static_env.reset()
    static_obs = as_rows(static_env.step({"agv_0": RIGHT, "agv_1": LEFT})[0], static_env)
    difference = guided.policy_for(static_env).act(static_obs)[1] - unguided.policy_for(static_env).act(static_obs)[1]
    np.testing.assert_allclose(difference[0], guidance(static_env.action_distances(), 0.1)[0], atol=1e-6)
    assert difference[0].argmax() == RIGHT


def _first_step():
    env = room_env()
    observations, _ = env.reset()
    return as_rows(observations, env), env.state()


def test_presets_build_the_ablation_arms():
    assert tuple(ABLATION_ARMS) == QMIX_FAMILY == ("qmix", "astar-reward", "astar-selection", "astar-qmix", "vdn")
    for name, spec in ABLATION_ARMS.items():
        model = QMIX.from_preset(name, ROOM, env_kwargs={"task": ROOM_TASK}, seed=0, **TINY)
        assert model.env.envs[0].reward_distance == spec.reward_distance
        assert model.guided_exploration == spec.guided_exploration
        assert type(model).__name__ == spec.algorithm
    model = QMIX.from_preset("astar-qmix", "simple", seed=1, learning_rate=1e-5)
    assert model.learning_rate == 1e-5 and model.n_agents == 5
    with pytest.raises(PresetMismatchError, match="reward_distance='manhattan'"):
        QMIX.from_preset("qmix", room_env(reward_distance="astar"))
    with pytest.raises(PresetMismatchError, match="guided_exploration"):
        QMIX.from_preset("astar-qmix", ROOM, env_kwargs={"task": ROOM_TASK}, guided_exploration=False)
    with pytest.raises(PresetMismatchError, match="cannot be"):
        VDN.from_preset("qmix", ROOM, env_kwargs={"task": ROOM_TASK})
    with pytest.raises(ValueError, match="unknown preset"):
        QMIX.from_preset("astar", "simple")


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="gamma"):
        QMIX("QMixPolicy", room_env(), gamma=1.5)
    with pytest.raises(ValueError, match="buffer_size"):
        QMIX("QMixPolicy", room_env(), buffer_size=8, batch_size=64)
    with pytest.raises(ValueError, match="WarehouseEnv"):
        QMIX("QMixPolicy", "simple")
    with pytest.raises(ValueError, match="MlpPolicy"):
        QMIX("MlpPolicy", room_env())
    model = tiny_model()
    with pytest.raises(ValueError, match="exactly one budget"):
        model.learn()
    with pytest.raises(ValueError, match="exactly one budget"):
        model.learn(total_timesteps=10, total_episodes=1)


def test_logger_writes_one_csv_row_per_episode(tmp_path):
    model = tiny_model()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_episodes=6, log_interval=1)
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert [int(row["time/episodes"]) for row in rows] == [1, 2, 3, 4, 5, 6]
    for key in ("rollout/team_reward", "rollout/success", "rollout/arrivals", "rollout/ep_length",
                "rollout/epsilon", "rollout/oracle_queries", "train/loss", "time/time_elapsed"):
        assert key in rows[0], key
    assert rows[2]["train/loss"] == "" and float(rows[3]["train/loss"]) > 0  # training starts at episode 4
    assert float(rows[1]["rollout/epsilon"]) == pytest.approx(0.9995)
    assert float(rows[0]["rollout/oracle_queries"]) == float(rows[0]["rollout/ep_length"]) * 3 * (5 + 1)
    lengths = [int(float(row["rollout/ep_length"])) for row in rows]
    assert int(rows[-1]["time/total_timesteps"]) == sum(lengths) == model.num_timesteps


class EpisodeEndInfos(BaseCallback):
    """Keeps the env info of every episode end the runner hands to the callbacks."""

    def __init__(self):
        super().__init__()
        self.ends = []

    def _on_step(self) -> bool:
        self.ends += [info for info, done in zip(self.locals["infos"], self.locals["dones"]) if done]
        return True


def test_a_lifelong_run_logs_each_episodes_deliveries(tmp_path):
    env = make_env(ROOM, task="random", n_agents=3, on_target="restart", max_steps=30, seed=0)
    model = tiny_model(env=env)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    ends = EpisodeEndInfos()
    model.learn(total_episodes=4, log_interval=1, callback=ends)
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    logged = [float(row["rollout/deliveries"]) for row in rows]
    assert logged == [float(info["deliveries"]) for info in ends.ends]
    assert sum(logged) > 0  # random walks on a 6 x 5 room reach goals within 30 steps
    # one-shot episodes have no deliveries to log
    one_shot = tiny_model()
    one_shot.set_logger(configure(str(tmp_path / "one_shot"), ["csv"]))
    one_shot.learn(total_episodes=2, log_interval=1)
    assert "rollout/deliveries" not in next(csv.DictReader(open(tmp_path / "one_shot" / "progress.csv")))


class Interventions(BaseCallback):
    """Counts the collected steps and those where the env's rule pool re-selected an action."""

    def __init__(self):
        super().__init__()
        self.steps = self.intervened = 0

    def _on_step(self) -> bool:
        for info in filter(None, self.locals["infos"]):
            self.steps += 1
            self.intervened += int(np.any(info["intervened"]))
        return True


def test_training_through_the_pibt_shield_never_needs_the_rule_pool(tmp_path):
    # 8 AGVs exploring at random in the 6 x 5 room meet all the time; the shield makes every
    # collected step conflict-free before the env sees it
    counts = {}
    for shield in (False, True):
        env = make_env(ROOM, task="random", n_agents=8, on_target="restart", max_steps=30, seed=0)
        model = tiny_model(env=env, n_envs=2, pibt_shield=shield, shield_patience=2)
        counts[shield] = Interventions()
        model.learn(total_episodes=6, callback=counts[shield])
    assert counts[False].intervened > 0
    assert counts[True].steps == 6 * 30 and counts[True].intervened == 0
    model.save(tmp_path / "shielded.zip")
    loaded = QMIX.load(tmp_path / "shielded.zip", env=env)
    assert (loaded.pibt_shield, loaded.shield_patience) == (True, 2)


@pytest.mark.parametrize("distance_map", ["static", "parked"])
def test_one_shot_training_through_the_pibt_shield_keeps_parked_agvs_and_never_needs_the_rule_pool(distance_map):
    # AGVs that park at their goals: the shield keeps them on their cells (read from the env's state)
    env = make_env(ROOM, task="random", n_agents=8, on_target="stay", max_steps=30, seed=0, distance_map=distance_map)
    counts = Interventions()
    tiny_model(env=env, n_envs=2, pibt_shield=True, shield_patience=2).learn(total_episodes=6, callback=counts)
    assert counts.steps > 0 and counts.intervened == 0


def test_the_pibt_shield_needs_agvs_that_stay_on_the_map_or_park():
    with pytest.raises(ValueError, match="pibt_shield drives fleets that stay on the map .* or park at their goals "
                                         ".*on_target='finish'"):
        tiny_model(env=room_env(on_target="finish"), pibt_shield=True)
    with pytest.raises(ValueError, match="patience must be an integer >= 1"):
        tiny_model(pibt_shield=True, shield_patience=0)


def test_log_interval_averages_over_the_episodes(tmp_path):
    model = tiny_model()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_episodes=4, log_interval=2)
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert [int(row["time/episodes"]) for row in rows] == [2, 4]
    assert float(rows[0]["rollout/epsilon"]) == pytest.approx((1.0 + 0.9995) / 2)


class CountSteps(BaseCallback):
    def __init__(self, stop_after=None):
        super().__init__()
        self.stop_after = stop_after
        self.started = self.ended = False

    def _on_training_start(self):
        self.started = True

    def _on_step(self):
        return self.stop_after is None or self.n_calls < self.stop_after

    def _on_training_end(self):
        self.ended = True


def test_callbacks_progress_bar_and_timestep_budget():
    model = tiny_model()
    counter = CountSteps()
    model.learn(total_timesteps=30, callback=[counter], progress_bar=True)
    assert counter.started and counter.ended
    assert counter.n_calls == model.num_timesteps >= 30  # one call per lockstep step, whole episodes
    stopper = CountSteps(stop_after=5)
    model.learn(total_episodes=3, callback=stopper)
    assert model.num_timesteps == 5 and model._episode_num == 0  # stopped inside the first episode


def test_stock_sb3_callbacks_work(tmp_path):
    model = tiny_model()
    checkpoints = CheckpointCallback(save_freq=20, save_path=str(tmp_path), name_prefix="fleet")
    model.learn(total_episodes=10, callback=[StopTrainingOnMaxEpisodes(max_episodes=3), checkpoints])
    assert model._episode_num == 3
    saved = sorted(tmp_path.glob("fleet_*.zip"))
    assert saved and type(QMIX.load(saved[0])) is QMIX


def test_lockstep_copies_and_factories():
    model = QMIX("QMixPolicy", room_env, n_envs=3, seed=0, **TINY)  # a zero-argument factory
    assert isinstance(model.get_env(), FleetEnvs) and model.get_env().num_envs == 3
    model.learn(total_episodes=7)  # rounds of 3, 3, 1 episodes
    assert model._episode_num == 7 and len(model.replay_buffer) == 7
    assert model._n_updates == 4
    with pytest.raises(ValueError, match="factory must return a WarehouseEnv"):
        QMIX("QMixPolicy", lambda: "simple")


def test_evaluation_harness_and_periodic_evaluation(tmp_path):
    from sb3_agv.evaluation import evaluate

    model = tiny_model()
    callback = FleetEvalCallback(room_env(), eval_freq=3, n_eval_episodes=1, best_model_save_path=str(tmp_path), verbose=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_episodes=6, callback=callback, log_interval=1)
    assert [episode for episode, _ in callback.evaluations] == [3, 6]
    assert (tmp_path / "best_model.zip").exists()
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert rows[2]["eval/success_rate"] != "" and rows[0]["eval/success_rate"] == ""
    result = evaluate(model, room_env(), n_episodes=2)
    assert result.n_episodes == 2 and 0.0 <= result.success_rate <= 1.0
    assert result.executed_collisions == 0
    assert result.oracle_queries > 0  # the guidance lookups of the model's own oracle are counted


def test_tensorboard_log(tmp_path):
    pytest.importorskip("tensorboard")
    model = tiny_model(tensorboard_log=str(tmp_path))
    model.learn(total_episodes=2, log_interval=1)
    assert list(tmp_path.rglob("events.out.tfevents.*"))


def test_finish_mode_agents_leave_the_map():
    from sb3_agv.evaluation import evaluate

    model = tiny_model(env=room_env(on_target="finish"))
    model.learn(total_episodes=5)
    result = evaluate(model, room_env(on_target="finish"), n_episodes=1)
    assert result.executed_collisions == 0


@pytest.mark.parametrize("on_target", ["stay", "finish"])
def test_agvs_that_act_no_more_may_only_stop(on_target):
    # A parked or departed AGV observes zeros and always stops: the TD target's maximum must not
    # range over the other Q-values of that input, which training never touches.
    task = [((0, 0), (0, 0)), ((4, 0), (0, 5)), ((2, 2), (2, 3))]  # AGV 0 starts on its goal, AGV 2 next to it
    model = tiny_model(env=make_env(ROOM, task=task, on_target=on_target, max_steps=30))
    model.learn(total_episodes=2)
    buffer = model.replay_buffer
    inactive = ~buffer.observations[:2].any(axis=-1)  # (episodes, steps + 1, n): zero rows
    rows = np.concatenate([buffer.available[e, : buffer.lengths[e] + 1][inactive[e, : buffer.lengths[e] + 1]]
                           for e in range(2)])
    assert len(rows) and (rows == (np.arange(5) == STOP)).all()
    live = np.concatenate([buffer.available[e, : buffer.lengths[e]][~inactive[e, : buffer.lengths[e]]] for e in range(2)])
    assert live[:, :STOP].any(axis=1).all()  # an AGV still driving has at least one move


def test_a_model_without_agent_ids_drives_other_maps_and_fleet_sizes():
    from sb3_agv.evaluation import evaluate

    world = dict(task="random", on_target="stay", max_steps=30)
    model = QMIX.from_preset("astar-qmix", "simple", env_kwargs=world, seed=0, batch_size=2, buffer_size=8,
                             policy_kwargs={"obs_agent_id": False})
    model.learn(total_episodes=3)
    # on its own env, policy_for acts exactly as act does
    env = make_env("simple", seed=4, **world)
    own = evaluate(model, env, n_episodes=2, seed=4, record_paths=True)
    same = evaluate(model.policy_for(env), env, n_episodes=2, seed=4, record_paths=True)
    assert [e.paths for e in own.episodes] == [e.paths for e in same.episodes]
    # twice the fleet, on another map: every AGV acts, and the fleet stays collision-free
    bigger = make_env("complex", n_agents=10, seed=1, **world)
    result = evaluate(model.policy_for(bigger), bigger, n_episodes=2, seed=1)
    assert result.n_agents == 10 and result.executed_collisions == 0 and result.oracle_queries > 0
    # a network with agent ids is tied to its fleet size, and observations must match
    with_ids = QMIX.from_preset("astar-qmix", "simple", env_kwargs=world, seed=0, batch_size=2, buffer_size=8)
    with pytest.raises(ValueError, match="trained for 5 AGVs and feeds agent ids.*obs_agent_id"):
        with_ids.policy_for(bigger)
    assert with_ids.policy_for(make_env("complex", **world)).controller.n_agents == 5
    with pytest.raises(ValueError, match=r"have 138 \(observation='guided'\) entries, the model's 132 \(observation='paper'\)"):
        model.policy_for(make_env("simple", observation="guided", **world))


def test_a_model_on_guided_observations_trains_saves_and_drives_guided_envs_only(tmp_path):
    from sb3_agv.evaluation import evaluate

    world = dict(task="random", on_target="stay", max_steps=30, observation="guided")
    model = QMIX.from_preset("astar-qmix", "simple", env_kwargs=world, seed=0, batch_size=2, buffer_size=8,
                             policy_kwargs={"obs_agent_id": False})
    assert model.obs_dim == 138 and model.policy.agent.obs_in.in_features == 138
    model.learn(total_episodes=3)
    model.save(tmp_path / "guided.zip")
    loaded = QMIX.load(tmp_path / "guided.zip")
    bigger = make_env("complex", n_agents=10, seed=1, **world)
    result = evaluate(loaded.policy_for(bigger), bigger, n_episodes=2, seed=1)
    assert result.n_agents == 10 and result.executed_collisions == 0
    with pytest.raises(ValueError, match="build the env with the observation the model trained with"):
        loaded.policy_for(make_env("simple", task="random", on_target="stay", max_steps=30))
