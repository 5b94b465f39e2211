"""MAPPO: the SuperSuit vector env and its gap fixes, the split actor-critic, save/load,
budgets, the fleet-policy protocol, and a short training run that beats the random policy."""

import warnings

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from sb3_agv import MAPPO, make_env
from sb3_agv.envs import GridMap, Scenario
from sb3_agv.envs.actions import LEFT, RIGHT, STOP
from sb3_agv.mappo import MAPPO_SETTINGS, PAPER_EPISODES, MAPPOPolicy, centralised_observations, make_vec_env

torch.set_num_threads(1)

# Two AGVs that must pass each other in a 3-row room: random play rarely solves it.
ROOM = GridMap.from_ascii(".....\n.....\n.....")
CROSSING = Scenario(((1, 0), (1, 4)), ((1, 4), (1, 0)))
SMALL = {"n_copies": 4, "n_steps": 32, "batch_size": 64}


def room_env(**kwargs):
    return make_env(ROOM, task=CROSSING, **kwargs)


def reset_rows(env):
    """``env``'s reset observations stacked ``(n_agents, obs_dim)``, as the fleet-policy protocol takes them."""
    observations, _ = env.reset()
    return np.stack([observations[agent] for agent in env.possible_agents])


@pytest.fixture(scope="module")
def room_model():
    """MAPPO after 256 steps on the room (seed 0), for the tests that only act with it."""
    model = MAPPO("MAPPOPolicy", room_env, seed=0, **SMALL)
    model.learn(total_timesteps=256)
    return model


def team_return(policy, episodes=1):
    """Mean team reward per episode of ``policy(observations, state) -> actions`` on the room."""
    env = room_env()
    totals = []
    for _ in range(episodes):
        observations = reset_rows(env)
        total = 0.0
        while env.agents:
            observations, rewards, *_ = env.step_arrays(policy(observations, env.state()))
            total += float(rewards.sum())
        totals.append(total)
    return float(np.mean(totals))


def rollout_observations(venv, n_steps, seed=None):
    if seed is not None:
        venv.seed(seed)
    observations = [venv.reset()]
    actions = np.full(venv.num_envs, RIGHT)
    for _ in range(n_steps):
        observations.append(venv.step(actions)[0])
    return np.stack(observations)


# ----------------------------------------------------------------------------- vector env
def test_vector_env_shapes_and_layout():
    env = make_env("simple")
    venv = make_vec_env(env, n_copies=3, seed=0)
    n = env.n_agents
    assert venv.num_envs == 3 * n
    assert venv.observation_space.shape == (env.obs_dim + env.state_dim + n,)
    observations = venv.reset()
    assert observations.shape == (3 * n, env.obs_dim + env.state_dim + n)
    assert observations.dtype == np.float32

    reference = make_env("simple")
    local, _ = reference.reset()
    local = np.stack([local[agent] for agent in reference.possible_agents])
    expected = centralised_observations(local, reference.state())
    for copy in range(3):
        np.testing.assert_array_equal(observations[copy * n : (copy + 1) * n], expected)
    ids = observations[:, env.obs_dim + env.state_dim :]
    np.testing.assert_array_equal(ids, np.tile(np.eye(n), (3, 1)))


def test_vector_env_steps_each_agv_with_its_own_entry():
    venv = make_vec_env(room_env, n_copies=2, seed=0)
    venv.reset()
    # Copy 0: AGV 0 moves right, AGV 1 stops; copy 1: both stop.
    _, rewards, dones, _ = venv.step(np.array([RIGHT, STOP, STOP, STOP]))
    assert rewards[0] == pytest.approx(1.0 - 0.01)  # one step closer, charged one step
    np.testing.assert_allclose(rewards[1:], -0.01)
    assert not dones.any()
    assert venv.get_attr("positions") == [[(1, 1), (1, 4)]] * 2 + [[(1, 0), (1, 4)]] * 2


def test_seeded_resets_are_reproducible_and_copies_differ():
    def random_task_vec_env(seed):
        return make_vec_env("simple", n_copies=2, seed=seed, task="random", max_steps=4)

    first = rollout_observations(random_task_vec_env(7), 9)  # crosses two auto-resets
    again = rollout_observations(random_task_vec_env(7), 9)
    other = rollout_observations(random_task_vec_env(8), 9)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    n = make_env("simple").n_agents
    assert not np.array_equal(first[:, :n], first[:, n:]), "the two copies replay the same tasks"

    venv = random_task_vec_env(None)
    assert venv.seed(7) == [7] * n + [8] * n
    np.testing.assert_array_equal(rollout_observations(venv, 9), first)


def test_sb3_ppo_accepts_a_seed():
    # SuperSuit alone: PPO(seed=...) calls venv.seed(), which SuperSuit's wrapper lacks.
    model = PPO("MlpPolicy", make_vec_env(room_env, n_copies=2), seed=3, n_steps=8, batch_size=32)
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32


def test_no_render_mode_warning_and_attributes_reach_each_copy():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        venv = make_vec_env(room_env, n_copies=2, seed=0)
    venv.reset()
    assert venv.get_attr("max_steps") == [12] * 4
    assert venv.get_attr("n_agents", indices=3) == [2]
    assert venv.env_method("state", indices=[0])[0].shape == (11,)
    # A method runs once per copy, not once per AGV: one step moves AGV 0 of copy 0 once.
    venv.env_method("step_arrays", np.array([RIGHT, STOP]), indices=[0, 1])
    assert venv.get_attr("positions") == [[(1, 1), (1, 4)]] * 2 + [[(1, 0), (1, 4)]] * 2


def test_time_limit_truncation_is_marked_for_bootstrapping():
    venv = make_vec_env(lambda: room_env(max_steps=2), n_copies=1, seed=0)
    venv.reset()
    _, _, dones, infos = venv.step(np.array([STOP, STOP]))
    assert not dones.any() and not infos[0]["TimeLimit.truncated"]
    _, _, dones, infos = venv.step(np.array([STOP, STOP]))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["is_success"] is False
        assert info["terminal_observation"].shape == venv.observation_space.shape
        assert info["episode"]["l"] == 2


def test_termination_is_not_marked_as_truncation():
    line = GridMap.from_ascii("...")
    task = Scenario(((0, 0), (0, 2)), ((0, 1), (0, 2)))  # AGV 1 starts on its goal
    venv = make_vec_env(lambda: make_env(line, task=task), n_copies=1, seed=0)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.array([RIGHT, STOP]))
    assert dones.all()
    assert [info["TimeLimit.truncated"] for info in infos] == [False, False]
    assert [info["is_success"] for info in infos] == [True, True]
    # VecMonitor's episode statistics are per AGV.
    assert [info["episode"]["r"] for info in infos] == pytest.approx(rewards.tolist())


def test_team_reward_gives_each_agv_the_fleet_sum():
    individual = make_vec_env(room_env, n_copies=1, seed=0)
    team = make_vec_env(room_env, n_copies=1, seed=0, reward="team")
    individual.reset()
    team.reset()
    actions = np.array([RIGHT, STOP])
    own = individual.step(actions)[1]
    shared = team.step(actions)[1]
    np.testing.assert_allclose(shared, [own.sum(), own.sum()])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_copies": 0}, "n_copies"),
        ({"reward": "mean"}, "reward"),
    ],
)
def test_vector_env_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_vec_env("simple", **kwargs)


# A room where AGV 0 is one step from its goal and AGV 1 far from its own: with
# on_target="finish" or "stay" the fleet shrinks before the episode ends.
STAGGERED = Scenario(((1, 0), (0, 0)), ((1, 1), (2, 4)))


@pytest.mark.parametrize("on_target", ["stay", "finish"])
def test_a_parked_agv_gets_zero_observations_and_rewards_until_the_episode_ends(on_target):
    venv = make_vec_env(lambda: make_env(ROOM, task=STAGGERED, on_target=on_target, max_steps=6), n_copies=2, seed=0)
    first = venv.reset()
    assert np.all(first.any(axis=1))
    # AGV 0 of each copy parks (or leaves) at step 1; AGV 1 stands still until the time limit.
    actions = np.array([RIGHT, STOP] * 2)
    observations, rewards, dones, infos = venv.step(actions)
    assert not dones.any(), "the episode ends only when every AGV is done"
    np.testing.assert_allclose(rewards, [1.0 + 1.0 - 0.01, -0.01] * 2)  # closer + arrival - step
    assert not observations[0::2].any(), "the parked AGV's whole row is zero"
    assert observations[1::2].any(axis=1).all()
    assert all(info["TimeLimit.truncated"] is False for info in infos)
    for _ in range(4):
        observations, rewards, dones, infos = venv.step(np.array([RIGHT, STOP] * 2))  # parked AGV 0: action ignored
        assert not dones.any()
        assert not observations[0::2].any() and rewards[0::2].tolist() == [0.0, 0.0]
        assert infos[0] == {} and infos[2] == {}
        assert [positions[0] for positions in venv.get_attr("positions", indices=[0, 2])] == [(1, 1)] * 2
    # Step 6 hits the limit: every entry ends at once; the parked AGV is terminated, not truncated.
    observations, rewards, dones, infos = venv.step(actions)
    assert dones.all() and rewards[0::2].tolist() == [0.0, 0.0]
    assert [info["TimeLimit.truncated"] for info in infos] == [False, True] * 2
    assert [info["is_success"] for info in infos] == [False] * 4
    assert not infos[0]["terminal_observation"].any() and infos[1]["terminal_observation"].any()
    # VecMonitor: each AGV's own return, the fleet's episode length.
    assert [info["episode"]["l"] for info in infos] == [6] * 4
    assert [info["episode"]["r"] for info in infos] == pytest.approx([1.99, -0.06] * 2)
    np.testing.assert_array_equal(observations, first)  # the automatic reset


def test_stay_episode_ends_when_every_agv_is_parked():
    line = GridMap.from_ascii("....")
    task = Scenario(((0, 0), (0, 3)), ((0, 1), (0, 2)))  # each AGV one step from its goal
    venv = make_vec_env(lambda: make_env(line, task=task, on_target="stay"), n_copies=1, seed=0)
    venv.reset()
    _, _, dones, _ = venv.step(np.array([RIGHT, STOP]))
    assert not dones.any()
    _, rewards, dones, infos = venv.step(np.array([RIGHT, LEFT]))  # AGV 0's action is ignored
    assert dones.all() and rewards[0] == 0.0
    assert [info["is_success"] for info in infos] == [True, True]
    assert [info["TimeLimit.truncated"] for info in infos] == [False, False]
    assert [info["episode"]["l"] for info in infos] == [2, 2]
    assert infos[1]["makespan"] == infos[0]["makespan"] == 2


def test_stay_with_every_agv_parked_at_reset_ends_after_one_step():
    line = GridMap.from_ascii("...")
    task = Scenario(((0, 0), (0, 2)), ((0, 0), (0, 2)))
    venv = make_vec_env(lambda: make_env(line, task=task, on_target="stay"), n_copies=1, seed=0)
    assert not venv.reset().any()
    _, rewards, dones, infos = venv.step(np.array([RIGHT, STOP]))
    assert dones.all() and not rewards.any()
    assert [info["is_success"] for info in infos] == [True, True]


def test_env_kwargs_only_with_a_layout():
    with pytest.raises(ValueError, match="max_steps"):
        make_vec_env(room_env(), max_steps=3)
    with pytest.raises(ValueError, match="WarehouseEnv"):
        make_vec_env(lambda: "not an env")


# ---------------------------------------------------------------------------------- policy
@pytest.mark.parametrize("critic", ["central", "local"])
def test_actor_reads_only_the_local_observation(critic):
    env = room_env()
    model = MAPPO("MAPPOPolicy", env, critic=critic, seed=0, **SMALL)
    extractor = model.policy.mlp_extractor
    full_dim = model.observation_space.shape[0]
    assert extractor.policy_net[0].in_features == env.obs_dim
    assert extractor.value_net[0].in_features == (full_dim if critic == "central" else env.obs_dim)

    observations = torch.rand(6, full_dim)
    changed = observations.clone()
    changed[:, env.obs_dim :] = torch.rand(6, full_dim - env.obs_dim)
    with torch.no_grad():
        logits = model.policy.get_distribution(observations).distribution.logits
        logits_changed = model.policy.get_distribution(changed).distribution.logits
        values = model.policy.predict_values(observations)
        values_changed = model.policy.predict_values(changed)
    torch.testing.assert_close(logits, logits_changed)
    assert torch.equal(values, values_changed) == (critic == "local")


def test_policy_bad_input():
    env = room_env()
    with pytest.raises(ValueError, match="critic"):
        MAPPO("MAPPOPolicy", env, critic="global")
    with pytest.raises(ValueError, match="reward"):
        MAPPO("MAPPOPolicy", env, reward="shared")
    with pytest.raises(ValueError, match="local_obs_dim"):
        MAPPO("MAPPOPolicy", env, policy_kwargs={"local_obs_dim": 3})
    with pytest.raises(ValueError, match="pass the WarehouseEnv"):
        MAPPO("MAPPOPolicy", make_vec_env(env))
    space = make_vec_env(env).observation_space
    with pytest.raises(ValueError, match="local_obs_dim"):
        MAPPOPolicy(space, make_env("simple").action_space("agv_0"), lambda _: 3e-4, local_obs_dim=space.shape[0] + 1)


# --------------------------------------------------------------------------------- training
def test_total_timesteps_counts_fleet_env_steps():
    model = MAPPO("MAPPOPolicy", room_env, seed=0, **SMALL)
    model.learn(total_timesteps=200)
    rollout = SMALL["n_steps"] * SMALL["n_copies"]  # fleet env steps per rollout
    assert model.env_steps == 256 == 2 * rollout
    assert model.num_timesteps == 256 * 2  # SB3 counts AGV-steps


def test_total_episodes_stops_at_the_episode_count():
    model = MAPPO("MAPPOPolicy", lambda: room_env(max_steps=2), seed=0, **SMALL)
    model.learn(total_episodes=10)
    # No AGV can arrive in 2 steps: 4 copies end an episode every 2 steps, 10 episodes by step 6.
    assert model.env_steps == 6 * 4
    with pytest.raises(ValueError, match="exactly one"):
        model.learn()
    with pytest.raises(ValueError, match="exactly one"):
        model.learn(total_timesteps=10, total_episodes=1)
    with pytest.raises(ValueError, match="total_episodes"):
        model.learn(total_episodes=0)


def test_training_is_reproducible_with_a_seed():
    def trained():
        model = MAPPO("MAPPOPolicy", room_env, seed=5, **SMALL)
        model.learn(total_timesteps=256)
        return model.policy.state_dict()

    first, second = trained(), trained()
    for name, tensor in first.items():
        torch.testing.assert_close(tensor, second[name], msg=name)


def test_short_training_beats_the_random_policy():
    rng = np.random.default_rng(0)
    random_return = team_return(lambda observations, state: rng.integers(0, 5, 2), episodes=100)
    model = MAPPO("MAPPOPolicy", room_env, seed=0, **SMALL)
    model.learn(total_timesteps=1500)
    learned_return = team_return(lambda observations, state: model.act(observations, state)[0])
    assert learned_return > random_return + 5.0, (learned_return, random_return)


# ------------------------------------------------------------------- protocol, save / load
def test_act_follows_the_fleet_policy_protocol():
    model = MAPPO("MAPPOPolicy", room_env, seed=0, **SMALL)
    env = room_env()
    observations = reset_rows(env)
    actions, scores, hidden = model.act(observations, env.state(), None, True)
    assert actions.dtype == np.int64 and actions.shape == (2,)
    assert scores is None and hidden is None
    np.testing.assert_array_equal(model.act(observations, env.state())[0], actions)  # deterministic
    with pytest.raises(ValueError, match="observations must have shape"):
        model.act(observations[:1], env.state())


def test_greedy_actions_are_the_mode_of_sb3s_predict(room_model):
    """greedy_actions skips SB3's distribution object; it must still pick predict's action."""
    policy = room_model.policy
    policy.set_training_mode(True)  # as learn leaves it
    rng = np.random.default_rng(0)
    full = rng.normal(scale=3.0, size=(256, policy.observation_space.shape[0])).astype(np.float32)
    full[:8] = 0.0  # the all-zero rows of parked AGVs
    expected, _ = policy.predict(full, deterministic=True)
    np.testing.assert_array_equal(policy.greedy_actions(full[:, :policy.local_obs_dim]), expected)
    assert not policy.training


def test_policy_for_drives_another_fleet_on_another_map(room_model):
    from sb3_agv.evaluation import evaluate

    model = room_model
    env = room_env()
    stacked = reset_rows(env)
    np.testing.assert_array_equal(model.policy_for(env).act(stacked)[0], model.act(stacked, env.state())[0])
    # Five AGVs on simple: each one's action is the one its observation gets in the trained fleet.
    bigger = make_env("simple", n_agents=5)
    rows = reset_rows(bigger)
    actions, scores, hidden = model.policy_for(bigger).act(rows, bigger.state())
    assert actions.shape == (5,) and scores is None and hidden is None
    assert actions.tolist() == [int(model.act(np.stack([row, row]))[0][0]) for row in rows]
    result = evaluate(model.policy_for(bigger), bigger, n_episodes=1)
    assert result.n_agents == 5 and result.executed_collisions == 0
    with pytest.raises(ValueError, match="observation='guided'"):
        model.policy_for(room_env(observation="guided"))


@pytest.mark.parametrize("on_target", ["nothing", "finish", "stay"])
def test_predict_runs_the_plain_pettingzoo_loop(on_target, room_model):
    model = room_model
    env = make_env(ROOM, task=STAGGERED, on_target=on_target, max_steps=100)
    observations, infos = env.reset(seed=0)
    fleet_sizes = []
    while env.agents:
        actions, state = model.predict(observations)
        assert state is None
        assert list(actions) == env.agents and all(type(a) is int and 0 <= a < 5 for a in actions.values())
        fleet_sizes.append(len(env.agents))
        observations, rewards, terminations, truncations, infos = env.step(actions)
    assert not env.agents and fleet_sizes[0] == 2
    if on_target != "nothing":
        assert 1 in fleet_sizes  # AGVs parked or left one by one, predict got only the live ones


def test_predict_on_a_dict_matches_act_and_arrays_still_work(room_model):
    model = room_model
    env = room_env()
    observations, _ = env.reset()
    stacked = np.stack([observations[agent] for agent in env.possible_agents])
    greedy, _ = model.predict(observations, deterministic=True)
    assert list(greedy.values()) == model.act(stacked, env.state())[0].tolist()
    # One AGV alone gets the action it gets in the full fleet (the actor reads its own part).
    assert model.predict({"agv_1": observations["agv_1"]}, deterministic=True)[0] == {"agv_1": greedy["agv_1"]}
    full = centralised_observations(stacked, env.state())
    actions, _ = model.predict(full, deterministic=True)
    assert isinstance(actions, np.ndarray) and actions.tolist() == list(greedy.values())
    with pytest.raises(ValueError, match="agv_0..agv_1"):
        model.predict({"agv_2": observations["agv_0"]})
    with pytest.raises(ValueError, match="132 entries"):
        model.predict({"agv_0": observations["agv_0"][:5]})


def test_short_training_runs_with_stay():
    model = MAPPO("MAPPOPolicy", lambda: make_env("simple", on_target="stay", max_steps=40), seed=0, **SMALL)
    model.learn(total_timesteps=256)
    assert model.env_steps == 256
    assert len(model.ep_info_buffer) > 0
    assert all(info["l"] <= 40 for info in model.ep_info_buffer)


def test_act_with_zero_rows_for_parked_agvs_under_stay():
    model = MAPPO("MAPPOPolicy", lambda: room_env(on_target="stay"), seed=0, **SMALL)
    env = make_env(ROOM, task=STAGGERED, on_target="stay", max_steps=100)
    observations = reset_rows(env)
    episode_start = True
    while env.agents:
        actions, _, _ = model.act(observations, env.state(), None, episode_start)
        assert actions.shape == (2,)
        observations, _, _, _, info = env.step_arrays(actions)
        episode_start = False
        assert not observations[~env.acting_mask].any()  # what the harness passes for parked AGVs
    assert info["length"] <= 100


def test_save_load_round_trip(tmp_path):
    model = MAPPO("MAPPOPolicy", room_env, critic="local", reward="team", seed=0, **SMALL)
    model.learn(total_timesteps=128)
    model.save(tmp_path / "mappo")

    env = room_env()
    observations = reset_rows(env)
    with pytest.raises(ValueError, match="drives 2 AGVs"):
        MAPPO.load(tmp_path / "mappo", env=make_env("simple"))
    loaded = MAPPO.load(tmp_path / "mappo", env=room_env())
    assert (loaded.critic, loaded.reward, loaded.n_copies, loaded.n_agents) == ("local", "team", 4, 2)
    assert loaded.policy.critic == "local"
    for name, tensor in model.policy.state_dict().items():
        torch.testing.assert_close(loaded.policy.state_dict()[name], tensor, msg=name)
    np.testing.assert_array_equal(loaded.act(observations, env.state())[0], model.act(observations, env.state())[0])
    loaded.learn(total_timesteps=128)
    assert loaded.env_steps == 128

    without_env = MAPPO.load(tmp_path / "mappo")
    np.testing.assert_array_equal(without_env.act(observations, env.state())[0], model.act(observations, env.state())[0])
    with pytest.raises(ValueError, match="no env"):
        without_env.learn(total_timesteps=10)


def test_mappo_settings_match_the_papers_budget():
    settings = MAPPO_SETTINGS["mappo"]
    env = make_env("simple")
    assert settings.total_timesteps(env) == PAPER_EPISODES * 66  # 3 x the longest distance, 22
    assert settings.model_kwargs["critic"] == "central" and settings.model_kwargs["gamma"] == 0.95
    assert MAPPO_SETTINGS["ippo"].model_kwargs["critic"] == "local"
    assert settings.total_timesteps(make_env("simple", on_target="stay", max_steps=100)) == PAPER_EPISODES * 100
    model = settings.make_model(env, seed=1)
    assert (model.critic, model.gamma, model.n_epochs, model.ent_coef, model.seed) == ("central", 0.95, 4, 0.001, 1)


@pytest.mark.parametrize("method, reward_distance", [("mappo", "manhattan"), ("astar-mappo", "astar")])
def test_a_mappo_run_trains_on_its_methods_reward_distance(tmp_path, method, reward_distance):
    from sb3_agv.experiments.plans import smoke_hyperparameters
    from sb3_agv.experiments.runs import RunSpec
    from sb3_agv.experiments.training import train_and_record
    from sb3_agv.mappo import fleet_copies

    spec = RunSpec(layout="simple", method=method, seed=0, episodes=2, eval_episodes=1,
                   hyperparameters=smoke_hyperparameters("simple", method),
                   env_kwargs={"task": "random", "on_target": "stay", "max_steps": 20})
    model = train_and_record(spec, tmp_path)
    assert {copy.unwrapped.reward_distance for copy in fleet_copies(model.env).copies} == {reward_distance}
    assert (tmp_path / "model.zip").exists() and model.critic == "central"


def test_the_evaluation_harness_runs_a_saved_model(tmp_path):
    from sb3_agv.evaluation import evaluate, load_model

    model = MAPPO("MAPPOPolicy", room_env, seed=0, **SMALL)
    model.learn(total_timesteps=1500)
    model.save(tmp_path / "mappo")
    loaded = load_model(tmp_path / "mappo")
    assert isinstance(loaded, MAPPO)
    result = evaluate(loaded, room_env(), n_episodes=2)

    env = room_env()
    observations = reset_rows(env)
    while env.agents:
        observations, _, _, _, info = env.step_arrays(*loaded.act(observations, env.state())[:2])
    assert (result.n_episodes, result.n_agents) == (2, 2)
    assert result.success_rate == float(info["success"])
    assert result.makespan == info["makespan"]
