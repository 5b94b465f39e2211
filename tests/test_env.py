import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

from sb3_agv.envs import (
    LAYOUTS,
    DistanceOracle,
    GridMap,
    Scenario,
    TaskError,
    UnreachableGoalError,
    WarehouseConfig,
    WarehouseEnv,
    fallback_scores,
    live_observations,
    load_layout,
    make_env,
    sealed_agvs,
)
from sb3_agv.envs.actions import DOWN, LEFT, MOVES, RIGHT, STOP, UP
from sb3_agv.envs.warehouse import R_ARRIVAL, R_COLLISION, R_STEP

CORRIDOR = GridMap.from_ascii(
    """
.....
.@@@.
.....
""")


def names(env):
    return env.possible_agents


@pytest.mark.parametrize("layout", LAYOUTS)
def test_parallel_api(layout):
    parallel_api_test(make_env(layout, seed=0), num_cycles=200)


def test_parallel_api_random_tasks_and_finish_mode():
    parallel_api_test(make_env("simple", task="random", on_target="finish", seed=1), num_cycles=200)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_layouts_match_the_paper(layout):
    sizes = {"simple": (20, 96, 5), "complex": (20, 96, 5), "large": (30, 216, 16), "congested": (31, 480, 16)}
    side, obstacles, agents = sizes[layout]
    loaded = load_layout(layout)
    assert loaded.grid.shape == (side, side)
    assert int(loaded.grid.obstacles.sum()) == obstacles
    assert loaded.n_agents == agents
    assert loaded.grid.is_connected()
    assert len(set(loaded.task.starts)) == len(set(loaded.task.goals)) == agents
    crossed = load_layout(layout, "crossed")
    assert crossed.grid == loaded.grid and crossed.n_agents == agents and crossed.task_name == "crossed"
    starts, goals = crossed.task.starts, crossed.task.goals
    assert len(set(starts)) == len(set(goals)) == agents
    # Crossed task: starts on the left half, goals on the right half: paths cross the map.
    assert max(c for _, c in starts) < side / 2 < min(c for _, c in goals)


def task_of(env):
    env.reset()
    return env.task


def test_make_env_offers_both_layout_tasks():
    assert task_of(make_env("large")) == load_layout("large").task == load_layout("large", "paper").task
    assert task_of(make_env("large", task="crossed")) == load_layout("large", "crossed").task
    assert task_of(make_env(load_layout("simple", "crossed"))) == load_layout("simple", "crossed").task
    assert task_of(make_env(load_layout("simple", "crossed"), task="paper")) == load_layout("simple").task
    assert task_of(make_env("congested", task="crossed", n_agents=4)).n_agents == 4
    with pytest.raises(ValueError, match="unknown task 'diagonal' of layout 'simple'"):
        load_layout("simple", "diagonal")
    with pytest.raises(ValueError, match="task 'crossed' names a layout task"):
        make_env(CORRIDOR, task="crossed")


def test_congested_construction():
    grid = load_layout("congested").grid
    rows, cols = np.mgrid[0:31, 0:31]
    np.testing.assert_array_equal(grid.obstacles, (rows % 3 != 0) & (cols % 5 != 0))


def test_rewards_follow_section_3_2():
    # AGV 0 at (0,1) goal (0,3); AGV 1 at (0,4) goal (2,4).
    env = make_env(CORRIDOR, task=[((0, 1), (0, 3)), ((0, 4), (2, 4))])
    env.reset()
    a0, a1 = names(env)
    _, rewards, *_ = env.step({a0: RIGHT, a1: UP})  # AGV 1 runs off the map: r1, no progress
    assert rewards[a0] == pytest.approx(R_STEP + 1)
    assert rewards[a1] == pytest.approx(R_COLLISION + R_STEP + 0)
    _, rewards, *_ = env.step({a0: RIGHT, a1: DOWN})  # AGV 0 arrives: r2 once
    assert rewards[a0] == pytest.approx(R_STEP + 1 + R_ARRIVAL)
    assert rewards[a1] == pytest.approx(R_STEP + 1)
    _, rewards, *_ = env.step({a0: STOP, a1: STOP})  # resting on the goal costs nothing
    assert rewards[a0] == 0.0
    _, rewards, *_ = env.step({a0: LEFT, a1: STOP})  # leaving it costs the distance, no new r2
    assert rewards[a0] == pytest.approx(-1.0)
    _, rewards, *_ = env.step({a0: RIGHT, a1: STOP})
    assert rewards[a0] == pytest.approx(R_STEP + 1)


def test_astar_and_manhattan_rewards_differ_at_a_detour():
    # From (2,1) to (2,3) the wall forces a detour: moving left is progress for A*, not Manhattan.
    grid = GridMap.from_ascii(".....\n.@@@.\n..@..")
    task = [((2, 1), (2, 3))]
    rewards = {}
    for metric in ("astar", "manhattan"):
        env = make_env(grid, task=task, reward_distance=metric)
        env.reset()
        _, r, *_ = env.step({"agv_0": LEFT})
        rewards[metric] = r["agv_0"]
    assert rewards["astar"] == pytest.approx(R_STEP + 1)
    assert rewards["manhattan"] == pytest.approx(R_STEP - 1)


def test_termination_success_makespan_and_sum_of_costs():
    env = make_env(CORRIDOR, task=[((0, 0), (0, 2)), ((2, 0), (2, 1))])
    env.reset()
    _, _, term, trunc, infos = env.step({"agv_0": RIGHT, "agv_1": RIGHT})
    assert not any(term.values()) and "success" not in infos["agv_0"]
    _, _, term, trunc, infos = env.step({"agv_0": RIGHT, "agv_1": STOP})
    assert all(term.values()) and not any(trunc.values())
    assert infos["agv_0"]["success"] and infos["agv_0"]["makespan"] == 2
    assert infos["agv_0"]["sum_of_costs"] == 3 and infos["agv_0"]["arrivals"] == 2
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_truncation_is_not_termination():
    env = make_env(CORRIDOR, task=[((0, 0), (2, 4))], max_steps=3)
    env.reset()
    for _ in range(2):
        _, _, term, trunc, _ = env.step({"agv_0": STOP})
        assert not term["agv_0"] and not trunc["agv_0"]
    _, _, term, trunc, infos = env.step({"agv_0": STOP})
    assert trunc["agv_0"] and not term["agv_0"]
    assert infos["agv_0"]["success"] is False and infos["agv_0"]["makespan"] is None


def test_default_max_steps_is_three_times_longest_distance():
    env = make_env("large")
    env.reset()
    longest = max(env.oracle.distance(s, g) for s, g in zip(env.starts, env.goals))
    assert env.max_steps == 3 * longest


def test_finish_mode_removes_arrived_agvs_from_the_map():
    env = make_env(GridMap.from_ascii("...."), task=[((0, 0), (0, 1)), ((0, 3), (0, 0))], on_target="finish")
    env.reset()
    _, _, term, _, _ = env.step({"agv_0": RIGHT, "agv_1": LEFT})
    assert term == {"agv_0": True, "agv_1": False}
    assert env.agents == ["agv_1"]
    # AGV 1 may now drive through the cell where AGV 0 finished.
    for _ in range(2):
        _, _, term, _, infos = env.step({"agv_1": LEFT})
    assert term == {"agv_1": True} and infos["agv_1"]["success"]
    with pytest.raises(ValueError, match="already finished"):
        env.reset()
        env.step({"agv_0": RIGHT, "agv_1": LEFT})
        env.step({"agv_0": STOP, "agv_1": LEFT})


def test_stay_mode_parks_arrived_agvs_as_obstacles():
    # AGV 0 parks at (0, 1); AGV 1 must go round it through the lower row.
    grid = GridMap.from_ascii("....\n....")
    env = make_env(grid, task=[((0, 0), (0, 1)), ((0, 3), (0, 0))], on_target="stay")
    obs, _ = env.reset()
    obs, rewards, term, trunc, infos = env.step({"agv_0": RIGHT, "agv_1": LEFT})
    assert term == {"agv_0": True, "agv_1": False} and not any(trunc.values())
    assert env.agents == ["agv_1"] and not np.any(obs["agv_0"])  # parked: all-zero row
    assert rewards["agv_0"] == pytest.approx(R_ARRIVAL + R_STEP + 1)
    assert env.parked_mask.tolist() == [True, False] and env.active_mask.all()
    assert env.acting_mask.tolist() == [False, True]
    assert live_observations(obs) == {"agv_1": obs["agv_1"]}
    # AGV 1 at (0, 2) sees the parked AGV in its obstacle channel, not as an AGV.
    fov = obs["agv_1"][:125].reshape(5, 5, 5)
    assert fov[0, 2, 1] == 1 and fov[2, 2, 1] == 0 and fov[3].sum() == 0 and fov[2].sum() == 0
    assert fov[4].sum() == 0  # its goal (under it) is no longer another AGV's goal
    # Driving into the parked AGV is refused like a shelf and charged r1.
    _, rewards, _, _, infos = env.step({"agv_1": LEFT})
    assert infos["agv_1"]["intervened"] and infos["agv_1"]["events"] == 1  # OBSTACLE
    assert env.positions[0] == (0, 1) and env.positions[1] != (0, 1)
    assert rewards["agv_1"] <= R_COLLISION
    # Route round: down, left, left, up.
    env.reset()
    env.step({"agv_0": RIGHT, "agv_1": DOWN})
    for action in (LEFT, LEFT, LEFT):
        env.step({"agv_1": action})
    _, _, term, _, infos = env.step({"agv_1": UP})
    assert term == {"agv_1": True} and env.agents == []
    summary = {key: infos["agv_1"][key] for key in ("success", "arrivals", "makespan", "sum_of_costs", "length")}
    assert summary == {"success": True, "arrivals": 2, "makespan": 5, "sum_of_costs": 6, "length": 5}
    with pytest.raises(ValueError, match="already finished"):
        env.reset()
        env.step({"agv_0": RIGHT, "agv_1": LEFT})
        env.step({"agv_0": STOP, "agv_1": LEFT})


def test_stay_mode_parks_an_agv_that_starts_on_its_goal_and_summarises_truncation():
    env = make_env(CORRIDOR, task=[((0, 0), (0, 0)), ((0, 1), (2, 4))], on_target="stay", max_steps=2)
    obs, _ = env.reset()
    assert env.agents == ["agv_1"] and list(obs) == ["agv_0", "agv_1"] and not np.any(obs["agv_0"])
    _, _, term, trunc, infos = env.step({"agv_1": LEFT})  # into the parked AGV: refused
    assert infos["agv_1"]["intervened"] and env.positions[0] == (0, 0)
    _, _, term, trunc, infos = env.step({"agv_1": RIGHT})
    assert trunc == {"agv_1": True} and term == {"agv_1": False}
    assert (infos["agv_1"]["success"], infos["agv_1"]["arrivals"], infos["agv_1"]["makespan"]) == (False, 1, None)


def test_parked_distance_map_steers_round_a_parked_agv_without_charging_its_parking():
    # AGV 1 parks on (0, 2) in step 1, closing the top aisle on AGV 0's way to (0, 5): around
    # the shelf row it is 10 steps from (0, 1), where the static map says 4.
    loop = GridMap.from_ascii("......\n.@@@@.\n......")
    task = [((0, 0), (0, 5)), ((0, 3), (0, 2))]
    static, parked = (make_env(loop, task=task, on_target="stay", distance_map=m) for m in ("static", "parked"))
    for env in (static, parked):
        env.reset()
    np.testing.assert_array_equal(parked.action_distances(), static.action_distances())  # nothing parked yet
    first = [env.step({"agv_0": RIGHT, "agv_1": LEFT})[1]["agv_0"] for env in (static, parked)]
    assert first[0] == first[1] == pytest.approx(R_STEP + 1)  # r4 of step 1 is measured before the parking
    #                                                  up down left right stop
    assert static.action_distances()[0].tolist() == [4, 4, 5, 3, 4]
    assert parked.action_distances()[0].tolist() == [10, 10, 9, 10, 10]
    back = [env.step({"agv_0": LEFT})[1]["agv_0"] for env in (static, parked)]
    assert back == [pytest.approx(R_STEP - 1), pytest.approx(R_STEP + 1)]  # turning back is progress round the shelf


def test_guided_observation_points_where_the_env_distance_map_leads():
    # The loop of the test above: once AGV 1 parks on (0, 2), the guided observation of AGV 0
    # on (0, 1) points right on the static map and back left round the shelf on the parked one.
    loop = GridMap.from_ascii("......\n.@@@@.\n......")
    task = [((0, 0), (0, 5)), ((0, 3), (0, 2))]
    envs = [make_env(loop, task=task, on_target="stay", distance_map=m, observation="guided") for m in ("static", "parked")]
    paper = make_env(loop, task=task, on_target="stay")
    paper.reset()
    paper_observation = paper.step({"agv_0": RIGHT, "agv_1": LEFT})[0]["agv_0"]
    tails = []
    for env in envs:
        first, _ = env.reset()
        assert env.obs_dim == first["agv_0"].size == 138
        observations, *_ = env.step({"agv_0": RIGHT, "agv_1": LEFT})
        tails.append(observations["agv_0"][-6:].tolist())
        np.testing.assert_array_equal(observations["agv_0"][:132], paper_observation)  # the paper's, then six more
    #                       up    down  left  right stop  1 / (1 + d)
    assert tails[0] == pytest.approx([0.5, 0.5, 0.0, 1.0, 0.5, 1 / 5])
    assert tails[1] == pytest.approx([0.5, 0.5, 1.0, 0.5, 0.5, 1 / 11])


def test_unknown_observation_is_refused_by_name():
    with pytest.raises(ValueError, match="observation must be 'paper' or 'guided', got 'global'"):
        make_env("simple", observation="global")


@pytest.mark.parametrize("observation", ["paper", "guided"])
def test_parallel_api_stay_mode(observation):
    parallel_api_test(make_env("simple", task="random", on_target="stay", seed=2, observation=observation), num_cycles=200)


def test_restart_mode_gives_a_new_goal_at_every_arrival():
    grid = GridMap.from_ascii("....\n....")
    env = make_env(grid, task=[((0, 0), (0, 1)), ((1, 3), (1, 0))], on_target="restart", max_steps=3, seed=5)
    env.reset(seed=5)
    _, rewards, term, trunc, infos = env.step({"agv_0": RIGHT, "agv_1": LEFT})
    # AGV 0 delivered: r2, and a new goal that is neither its cell nor AGV 1's goal
    assert rewards["agv_0"] == pytest.approx(R_ARRIVAL + R_STEP + 1)
    assert env.agents == ["agv_0", "agv_1"] and not any(term.values()) and not any(trunc.values())
    assert env.deliveries == 1 and not infos["agv_0"]["at_goal"]
    new_goal = env.goals[0]
    assert new_goal not in ((0, 1), (1, 0)) and env.starts[0] == (0, 1)  # the new leg starts here
    assert env.goal_indices[0] == env.grid.index(new_goal)
    # the observation carries the new goal: own-goal channel and scaled goal position
    obs = env._observations()[0]
    assert obs[125 + 4: 125 + 6].tolist() == pytest.approx([new_goal[0] / 1, new_goal[1] / 3])
    # the episode runs exactly max_steps and is summarised by deliveries, never success
    env.step({"agv_0": STOP, "agv_1": LEFT})
    _, _, term, trunc, infos = env.step({"agv_0": STOP, "agv_1": LEFT})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []
    summary = infos["agv_1"]
    assert summary["success"] is False and summary["length"] == 3
    assert summary["deliveries"] == env.deliveries == 2  # AGV 1 reached (1, 0) at step 3
    assert summary["throughput"] == pytest.approx(100 * 2 / 3)


def test_restart_task_stream_is_seeded():
    def goals_seen(seed):
        env = make_env("simple", task="random", on_target="restart", max_steps=40, seed=0)
        env.reset(seed=seed)
        rng, seen = np.random.default_rng(0), []
        while env.agents:
            env.step_arrays(rng.integers(0, 5, env.n_agents))
            seen.append(env.goal_indices)
        return np.stack(seen)

    assert (goals_seen(3) == goals_seen(3)).all()
    assert not (goals_seen(3) == goals_seen(4)).all()


def test_planners_refuse_a_lifelong_env():
    from sb3_agv.planners import make_planner

    env = make_env("simple", on_target="restart", max_steps=20)
    env.reset()
    with pytest.raises(ValueError, match="one-shot tasks.*LifelongPIBT"):
        make_planner("cbs").solve(env)


def test_observation_channels():
    grid = GridMap.from_ascii("@....\n.....\n.....")
    env = make_env(grid, task=[((1, 1), (1, 2)), ((1, 3), (2, 1)), ((0, 1), (0, 4))])
    obs, _ = env.reset()
    fov = obs["agv_1"][:125].reshape(5, 5, 5)  # AGV 1 at (1,3): fov cell (i,j) is (i-1, j+1)
    obstacles, own_goal, higher, lower, other_goals = fov
    assert obstacles[0].all() and obstacles[4].all()  # rows -1 and 3 are outside the map
    assert obstacles[:, 4].all()  # column 5 is outside the map
    assert obstacles[1, 0] == 0 and obstacles[2, 2] == 0
    assert own_goal[3, 0] == 1 and own_goal.sum() == 1  # goal (2,1)
    assert higher[2, 0] == 1 and higher.sum() == 1  # AGV 0 at (1,1)
    assert lower[1, 0] == 1 and lower.sum() == 1  # AGV 2 at (0,1)
    assert other_goals[2, 1] == 1 and other_goals[1, 3] == 1  # goals (1,2) and (0,4)
    vector = obs["agv_1"][125:]
    np.testing.assert_allclose(vector, [0.5, 0.75, 0.5, 0.75, 1.0, 0.25, 0.5], rtol=1e-6)
    assert env.observation_space("agv_1").contains(obs["agv_1"])


def test_state_layout():
    env = make_env(CORRIDOR, task=[((0, 0), (2, 4)), ((2, 0), (0, 4))])
    env.reset()
    env.step({"agv_0": RIGHT, "agv_1": STOP})
    state = env.state()
    assert state.shape == (env.state_dim,) == (11,)
    np.testing.assert_allclose(state[:4], [0, 0.25, 1, 0])
    np.testing.assert_allclose(state[4:8], [1, 1, 0, 1])
    assert state[8:10].tolist() == [0, 0] and state[10] == pytest.approx(1 / env.max_steps)


def test_random_tasks_are_seeded_and_valid():
    first = make_env("congested", task="random", seed=3)
    second = make_env("congested", task="random", seed=3)
    for _ in range(3):
        first.reset()
        second.reset()
        assert first.task == second.task
        first.task.validate(first.grid)
    first.reset(seed=9)
    tasks = {first.task}
    first.reset(seed=9)
    assert first.task in tasks


def test_reset_with_a_given_task():
    env = make_env("simple")
    task = Scenario(((0, 0), (0, 1), (0, 2), (0, 3), (0, 4)), ((19, 0), (19, 1), (19, 2), (19, 3), (19, 4)))
    env.reset(options={"task": task})
    assert env.starts == list(task.starts)
    with pytest.raises(TaskError, match="2 agents"):
        env.reset(options={"task": task.head(2)})


@pytest.mark.parametrize(
    ("task", "error", "message"),
    [
        ([((0, 0), (9, 9))], TaskError, r"agent 0: goal \(9, 9\) is outside the 3x5 map"),
        ([((1, 1), (0, 0))], TaskError, r"agent 0: start \(1, 1\) is on an obstacle"),
        ([((0, 0), (2, 4)), ((0, 0), (2, 3))], TaskError, r"agents 0 and 1 share the start \(0, 0\)"),
        ([((0, 0), (2, 4)), ((0, 1), (2, 4))], TaskError, r"agents 0 and 1 share the goal \(2, 4\)"),
    ],
)
def test_bad_tasks_are_named(task, error, message):
    with pytest.raises(error, match=message):
        make_env(CORRIDOR, task=task)


def test_unreachable_goal_and_overfull_map():
    grid = GridMap.from_ascii("..@..")
    with pytest.raises(UnreachableGoalError, match=r"agent 0: goal \(0, 4\) is unreachable from start \(0, 0\)"):
        make_env(grid, task=[((0, 0), (0, 4))])
    with pytest.raises(TaskError, match="4 free cells"):
        make_env(grid, task="random", n_agents=5)


def test_bad_actions_are_named():
    env = make_env(CORRIDOR, task=[((0, 0), (2, 4)), ((2, 0), (0, 4))])
    env.reset()
    with pytest.raises(ValueError, match=r"agent 'agv_1': action 7 is not an integer in 0..4"):
        env.step({"agv_0": 0, "agv_1": 7})
    with pytest.raises(ValueError, match=r"agent 'agv_0': action 1.5"):
        env.step({"agv_0": 1.5, "agv_1": 0})
    with pytest.raises(ValueError, match="no action given for live agent 'agv_1'"):
        env.step({"agv_0": 0})
    with pytest.raises(ValueError, match="unknown agent 'agv_9'"):
        env.step({"agv_0": 0, "agv_1": 0, "agv_9": 0})
    with pytest.raises(ValueError, match=r"\(2, 5\) array"):
        env.step_arrays(np.array([0, 0]), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"agent 'agv_0': action np.int64\(-1\) is not an integer"):
        env.step({"agv_0": np.int64(-1), "agv_1": 0})
    with pytest.raises(ValueError, match=r"actions must be 2 integers in 0..4, got \[-1, 0\]"):
        env.step_arrays(np.array([-1, 0]))
    # integral values of other types are the actions they equal
    _, _, _, _, infos = env.step({"agv_0": np.int64(3), "agv_1": 3.0})
    assert infos["agv_0"]["intended"] == 3 and infos["agv_1"]["intended"] == 3


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["nothing", "finish", "stay"]))
def test_plain_actions_resolve_as_their_fallback_scores(seed, on_target):
    """An action without scores ranks the intended action, stop, then the rest in order: the
    env's lookup of that order and the rule pool given ``fallback_scores`` move AGVs alike."""
    rng = np.random.default_rng(seed)
    plain = make_env("congested", task="random", n_agents=12, on_target=on_target, seed=seed, max_steps=30)
    scored = make_env("congested", task="random", n_agents=12, on_target=on_target, seed=seed, max_steps=30)
    plain.reset()
    scored.reset()
    while plain.agents:
        actions = rng.integers(0, 5, 12)
        a = plain.step_arrays(actions)
        b = scored.step_arrays(actions, fallback_scores(actions))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        for key in ("actions", "events", "intervened"):
            np.testing.assert_array_equal(a[4][key], b[4][key])
    assert not scored.agents


def test_bad_layout_and_options():
    with pytest.raises(ValueError, match="neither a layout"):
        make_env("warehouse")
    with pytest.raises(ValueError, match="no default task"):
        make_env(CORRIDOR)
    with pytest.raises(ValueError, match="reward_distance"):
        make_env("simple", reward_distance="euclid")


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("reward_distance", "euclid", "reward_distance must be 'astar' or 'manhattan'"),
        ("on_target", "park", "on_target must be 'nothing' or 'finish' or 'stay' or 'restart', got 'park'"),
        ("render_mode", "human", "render_mode must be one of"),
        ("oracle_mode", "dijkstra", "unknown oracle mode"),
        ("max_steps", 0, "max_steps must be a positive integer"),
        ("on_target", "restart", "set max_steps"),
        ("distance_map", "dynamic", "distance_map must be 'static' or 'parked'"),
        ("distance_map", "parked", "only on_target='stay' has; got on_target='nothing'"),
    ],
)
def test_config_validates_each_option_in_one_place(option, value, message):
    for build in (
        lambda: WarehouseConfig(**{option: value}),
        lambda: make_env("simple", **{option: value}),
        lambda: WarehouseEnv(CORRIDOR, [((0, 0), (0, 4))], **{option: value}),
    ):
        with pytest.raises(ValueError, match=message):
            build()


def test_env_exposes_its_config():
    env = make_env("simple", reward_distance="manhattan", on_target="finish", max_steps=50, seed=3)
    assert env.config == WarehouseConfig(n_agents=5, reward_distance="manhattan", max_steps=50, on_target="finish",
                                         seed=3, name="simple")
    assert (env.reward_distance, env.on_target, env.name) == ("manhattan", "finish", "simple")
    with pytest.raises(AttributeError):
        env.config.seed = 4  # frozen
    # The same env from a config object, with keywords replacing its options.
    again = make_env("simple", config=env.config)
    assert again.config == env.config
    assert make_env("simple", config=env.config, seed=7).config.seed == 7
    assert WarehouseEnv(env.grid, load_layout("simple").task, config=env.config).config == env.config
    assert make_env(CORRIDOR, task="random", n_agents=2, name="corridor").config.name == "corridor"
    with pytest.raises(TypeError, match="unknown env option.*n_agent.*the options are n_agents"):
        make_env("simple", n_agent=3)


@pytest.mark.parametrize("layout", ["simple", "congested"])
def test_live_observations_are_the_live_agents(layout):
    env = make_env(layout, task="random", on_target="finish", max_steps=300, seed=0)
    rng = np.random.default_rng(0)
    observations, _ = env.reset()
    seen_partial = False
    while env.agents:
        assert list(live_observations(observations)) == env.agents
        observations, *_ = env.step({agent: int(rng.integers(5)) for agent in env.agents})
        seen_partial |= 0 < len(env.agents) < env.n_agents
    assert seen_partial


def test_an_agv_in_the_corner_observes_something():
    # Position, start and goal of AGV 0 all scale to zero except the goal: the field of view
    # still shows the outside of the map as obstacle.
    env = make_env(GridMap.from_ascii("...\n..."), task=[((0, 0), (0, 0)), ((1, 2), (0, 1))])
    observations, _ = env.reset()
    assert list(live_observations(observations)) == ["agv_0", "agv_1"]


def test_movingai_map_and_scenario(movingai):
    env = make_env(movingai / "warehouse-10-20-10-2-1.map", task=movingai / "warehouse-10-20-10-2-1-random-1.scen",
                   n_agents=100)
    obs, _ = env.reset()
    assert len(obs) == 100
    assert env.starts[0] == (57, 143)  # x=143 is the column, y=57 the row
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.step_arrays(rng.integers(0, 5, 100))
    assert len(set(env.positions)) == 100


def test_scores_steer_the_rule_pool():
    # AGV 1 wants to swap with AGV 0; stop is impossible because AGV 0 takes its cell.
    task = [((0, 0), (0, 2)), ((0, 1), (1, 2))]
    env = make_env(GridMap.from_ascii("...\n..."), task=task)
    env.reset()
    _, _, _, _, info = env.step_arrays(np.array([RIGHT, LEFT]))
    assert info["actions"].tolist() == [RIGHT, DOWN]  # fallback order: stop, up, down
    env.reset()
    scores = np.array([[0, 0, 0, 5, 0], [0, 1, 5, 2, 3.0]])  # right ranks above down
    _, _, _, _, info = env.step_arrays(np.array([RIGHT, LEFT]), scores)
    assert info["actions"].tolist() == [RIGHT, RIGHT]
    assert info["intervened"].tolist() == [False, True]


def test_render_modes():
    env = make_env("simple", render_mode="ansi")
    env.reset()
    text = env.render()
    assert len(text.splitlines()) == 20 and " 0 " in text and "g4" in text
    env = make_env("simple", render_mode="rgb_array")
    env.reset()
    frame = env.render()
    assert frame.shape == (320, 320, 3) and frame.dtype == np.uint8


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 12), st.sampled_from(["nothing", "finish", "stay", "restart"]))
def test_no_two_agvs_ever_share_a_cell_or_swap(seed, n_agents, on_target):
    """Also with "stay": parked AGVs hold their cells (nobody enters them) and never move; and
    with "restart": goals stay distinct and free, and a delivered AGV's new goal is elsewhere."""
    rng = np.random.default_rng(seed)
    height, width = rng.integers(3, 9, size=2)
    obstacles = rng.random((height, width)) < 0.25
    grid = GridMap(obstacles)
    if grid.n_free == 0 or np.bincount(grid.components()[~obstacles]).max() < max(n_agents, 2):
        return
    env = make_env(grid, task="random", n_agents=n_agents, on_target=on_target, seed=seed, max_steps=30)
    if on_target == "restart" and np.bincount(grid.components()[~obstacles]).max() == n_agents:
        with pytest.raises(TaskError, match="more free cells than AGVs"):
            env.reset()  # no cell would be left for a delivered AGV's next goal
        return
    env.reset()
    while env.agents:
        before = env.position_indices
        active = env.active_mask
        parked = env.parked_mask
        scores = rng.normal(size=(n_agents, 5)) if rng.random() < 0.5 else None
        env.step_arrays(rng.integers(0, 5, n_agents), scores)
        after = env.position_indices
        live_after = after[active]
        assert len(set(live_after.tolist())) == live_after.size
        assert (after[parked] == before[parked]).all() and (after[parked] == env.goal_indices[parked]).all()
        assert not (env.acting_mask & parked).any()
        if on_target in ("stay", "restart"):
            assert active.all()  # every AGV stays on the map, parked ones included
        if on_target == "restart":
            goals = env.goal_indices
            assert len(set(goals.tolist())) == n_agents and not grid.obstacles.ravel()[goals].any()
            assert not (goals == after).any()  # an arrival is delivered and re-assigned at once
        for i in np.flatnonzero(active):
            for j in np.flatnonzero(active):
                assert not (i != j and after[i] == before[j] and after[j] == before[i]), "swap"
            assert after[i] == before[i] or after[i] in grid.move_table[before[i], :4]


def test_supersuit_vector_env_runs_sb3_ppo():
    import supersuit as ss
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = make_env("simple", seed=0)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    model.learn(total_timesteps=320)
    assert model.num_timesteps >= 320


def observation_by_definition(env, agent):
    """AGV ``agent``'s observation computed cell by cell from the env's documented layout."""
    grid, n = env.grid, env.n_agents
    if not env.acting_mask[agent]:
        return np.zeros(env.obs_dim, dtype=np.float32)
    positions, goals, starts = env.positions, env.goals, env.starts
    acting, parked = env.acting_mask, env.parked_mask
    row, col = positions[agent]
    fov = np.zeros((5, 5, 5), dtype=np.float32)
    for i in range(5):
        for j in range(5):
            cell = (row + i - 2, col + j - 2)
            inside = 0 <= cell[0] < grid.height and 0 <= cell[1] < grid.width
            fov[0, i, j] = not inside or grid.obstacles[cell] or any(
                parked[k] and positions[k] == cell for k in range(n))
            for k in range(n):
                if acting[k] and positions[k] == cell and k != agent:
                    fov[2 if k < agent else 3, i, j] = 1
                if acting[k] and goals[k] == cell:
                    fov[1 if k == agent else 4, i, j] = 1
    scale = np.array([grid.height - 1, grid.width - 1], dtype=np.float32)
    tail = [*(np.float32(positions[agent]) / scale), *(np.float32(starts[agent]) / scale),
            *(np.float32(goals[agent]) / scale), agent / (n - 1)]
    if env.config.observation == "guided":
        # per-query A*, not the cached fields the env reads by default
        astar = DistanceOracle(grid, mode="astar")

        def distance(cell):
            return int(astar.distances(np.array([grid.index(cell)]), np.array([grid.index(goals[agent])]))[0])

        here = distance((row, col))
        for d_row, d_col in MOVES:
            cell = (row + d_row, col + d_col)
            inside = 0 <= cell[0] < grid.height and 0 <= cell[1] < grid.width
            after = distance(cell) if inside and not grid.obstacles[cell] else here
            tail.append((1 + here - after) / 2)
        tail.append(1 / (1 + here))
    return np.concatenate([fov.ravel(), np.array(tail, dtype=np.float32)])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 8), st.sampled_from(["nothing", "finish", "stay", "restart"]),
       st.sampled_from(["paper", "guided"]))
def test_observations_follow_their_definition(seed, n_agents, on_target, observation):
    rng = np.random.default_rng(seed)
    height, width = rng.integers(3, 9, size=2)
    grid = GridMap(rng.random((height, width)) < 0.2)
    if grid.n_free == 0 or np.bincount(grid.components()[~grid.obstacles]).max() <= n_agents:
        return
    env = make_env(grid, task="random", n_agents=n_agents, on_target=on_target, seed=seed, max_steps=12,
                   observation=observation)
    env.reset()
    while env.agents:
        observations, *_ = env.step_arrays(rng.integers(0, 5, n_agents))
        for agent in range(n_agents):
            np.testing.assert_allclose(observations[agent], observation_by_definition(env, agent), atol=1e-6)


def test_an_agv_parked_in_a_one_cell_aisle_seals_the_goals_behind_it():
    aisle = GridMap.from_ascii("....")
    # agv 0 parked on (0, 2): agv 1 on (0, 0) cannot reach (0, 3) any more, agv 2 on (0, 1) still reaches (0, 0)
    cells, goals = np.array([2, 0, 1]), np.array([2, 3, 0])
    parked = np.array([True, False, False])
    assert sealed_agvs(aisle, cells, goals, parked).tolist() == [False, True, False]
    # nothing parked: nothing sealed (driving AGVs are not walls)
    assert not sealed_agvs(aisle, cells, goals, np.zeros(3, dtype=bool)).any()
    # round the shelves of CORRIDOR one parked AGV closes one way of two
    cells, goals = np.array([CORRIDOR.index((0, 2)), CORRIDOR.index((0, 0))]), np.array([CORRIDOR.index((0, 2)),
                                                                                        CORRIDOR.index((0, 4))])
    assert not sealed_agvs(CORRIDOR, cells, goals, np.array([True, False])).any()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(4, 24))
def test_sealed_agvs_are_those_no_search_round_the_parked_agvs_reaches(seed, n_parked):
    """sealed_agvs (component labels) agrees with an A*-distance search on the map whose parked
    AGVs' cells are walls: on congested, 8 driving AGVs of a random task among ``n_parked``
    parked ones on random other cells."""
    env = make_env("congested", task="random", n_agents=8, seed=seed)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    taken = np.concatenate([env.position_indices, env.goal_indices])
    spare = np.setdiff1d(env.grid.largest_component(), taken)
    parked_at = rng.choice(spare, n_parked, replace=False)
    cells = np.concatenate([env.position_indices, parked_at])
    goals = np.concatenate([env.goal_indices, parked_at])
    parked = np.arange(8 + n_parked) >= 8
    walls = env.grid.obstacles.copy()
    walls.ravel()[parked_at] = True
    walled = DistanceOracle(GridMap(walls))
    expected = []
    for cell, goal in zip(env.position_indices.tolist(), env.goal_indices.tolist()):
        try:
            walled.distances(np.array([cell]), np.array([goal]))
            expected.append(False)
        except UnreachableGoalError:
            expected.append(True)
    assert sealed_agvs(env.grid, cells, goals, parked).tolist() == expected + [False] * n_parked
