"""The evaluation harness: planner replay, fleet policies, the no-learning control, callables,
metric definitions."""

import json

import numpy as np
import pytest
from rich.console import Console

from sb3_agv.envs import LAYOUTS, DistanceOracle, GridMap, Scenario, make_env, observation_cells
from sb3_agv.envs.actions import LEFT, RIGHT, STOP, UP
from sb3_agv.evaluation import (
    TABLE2_COLUMNS,
    AStarGreedyPolicy,
    EpsilonGreedyFleet,
    RandomPolicy,
    StandoffBreaker,
    evaluate,
    make_control,
    results_table,
)
from sb3_agv.methods import CONTROL_METHODS, LEARNED_METHODS, SEEDED_METHODS, get_method
from sb3_agv.planners import CBS, LaCAM
from sb3_agv.planners.validation import find_conflicts

OPEN = GridMap.from_ascii("""
.....
.....
.....
""")


def greedy_policy(grid):
    """A callable fleet: each AGV steps to the neighbour closest to its goal."""
    oracle = DistanceOracle(grid)

    def greedy(observations):
        positions, goals = observation_cells(observations, grid)
        return oracle.action_distances(positions, goals).argmin(axis=1)

    return greedy


@pytest.mark.parametrize("layout", LAYOUTS)
def test_plans_replay_through_the_env_with_their_makespan(layout):
    env = make_env(layout)
    planners = [LaCAM(time_limit=30), LaCAM(time_limit=1, anytime=True, seed=1)]
    if layout in ("simple", "complex"):
        planners.append(CBS(time_limit=30))
    for planner in planners:
        result = evaluate(planner, env)
        record = result.episodes[0]
        assert result.success_rate == result.arrival_rate == 1.0
        assert result.collision_rate == result.deadlock_rate == 0.0 and result.executed_collisions == 0
        assert record.makespan == record.planned_makespan == record.length == planner.last_info["makespan"]
        assert record.sum_of_costs == planner.last_info["sum_of_costs"] == result.sum_of_costs
        assert result.makespan == record.makespan and result.makespan_std == 0.0
        assert result.fields_built >= 0 and result.planning_failures == 0


@pytest.mark.slow
def test_cbs_plan_replays_on_congested():
    env = make_env("congested")
    planner = CBS(time_limit=120)
    result = evaluate(planner, env)
    assert result.success_rate == 1.0 and result.collision_rate == 0.0
    assert result.episodes[0].makespan == planner.last_info["makespan"]


def test_replay_in_finish_mode():
    env = make_env("complex", on_target="finish")
    planner = LaCAM()
    result = evaluate(planner, env)
    assert result.success_rate == 1.0 and result.executed_collisions == 0
    assert result.episodes[0].makespan == planner.last_info["makespan"]


def test_random_policy_is_seeded_and_executes_no_collision():
    env = make_env("congested", task="random", n_agents=16, seed=0)
    first = evaluate(RandomPolicy(seed=3), env, n_episodes=2, seed=5)
    second = evaluate(RandomPolicy(seed=3), env, n_episodes=2, seed=5)
    strip = lambda r: [(e.arrivals, e.collided, e.stuck, e.interventions, e.length) for e in r.episodes]  # noqa: E731
    assert strip(first) == strip(second)
    assert first.executed_collisions == 0
    assert first.collision_rate > 0.5  # random moves keep hitting shelves and other AGVs
    assert first.success_rate == 0.0 and first.makespan is None and first.sum_of_costs is None
    assert first.deadlock_rate == pytest.approx(1.0 - first.arrival_rate)  # the paper's: did not arrive
    assert 0.0 <= first.stuck_rate <= first.deadlock_rate
    # Interventions per AGV-step: each AGV on the map takes one action per step.
    agent_steps = sum(e.agent_steps for e in first.episodes)
    assert agent_steps == sum(16 * e.length for e in first.episodes)
    assert first.intervention_rate == pytest.approx(sum(e.interventions for e in first.episodes) / agent_steps)
    assert 0.0 < first.intervention_rate < first.collision_rate  # not blocked every step
    assert first.n_episodes == 2 and first.method == "RandomPolicy" and first.oracle_queries > 0


def test_callable_policy_solves_a_single_agv_task():
    grid = GridMap.from_ascii("....\n.@@.\n....")
    env = make_env(grid, task=Scenario(((0, 0),), ((2, 3),)))
    result = evaluate(greedy_policy(grid), env, n_episodes=2)
    assert result.method == "greedy"
    assert result.success_rate == 1.0 and result.makespan == 5.0 and result.sum_of_costs == 5.0
    assert result.collision_rate == 0.0


def test_deadlock_is_not_arriving_and_stuck_counts_only_agvs_that_stopped():
    task = Scenario(((1, 1), (1, 3)), ((0, 0), (2, 4)))
    env = make_env(OPEN, task=task, max_steps=12)
    stopped = evaluate(lambda observations: np.full(2, STOP), env, name="stop")
    assert stopped.success_rate == stopped.arrival_rate == 0.0 and stopped.deadlock_rate == stopped.stuck_rate == 1.0
    assert stopped.collision_rate == stopped.intervention_rate == 0.0 and stopped.makespan is None

    steps = iter(range(10**6))

    def oscillate(observations):
        return np.full(2, LEFT if next(steps) % 2 == 0 else RIGHT)

    wandering = evaluate(oscillate, env, name="oscillate")
    # The paper's deadlock counts every AGV that did not arrive; a livelock is not stuck.
    assert wandering.arrival_rate == 0.0 and wandering.deadlock_rate == 1.0 and wandering.stuck_rate == 0.0
    assert wandering.episodes[0].length == 12 and wandering.episodes[0].deadlocked == 2


def test_collision_rate_is_the_share_of_agvs_with_a_blocked_action():
    # AGV 0 runs into the wall on every step; AGV 1 walks to its goal unblocked.
    task = Scenario(((0, 0), (2, 0)), ((1, 0), (2, 4)))
    env = make_env(OPEN, task=task, max_steps=4)
    result = evaluate(lambda observations: np.array([LEFT, RIGHT]), env, name="wall")
    assert result.collision_rate == 0.5  # one AGV of two, however often it was blocked
    record = result.episodes[0]
    assert record.collided == 1 and record.interventions == record.length == 4 and record.agent_steps == 8
    assert result.intervention_rate == 0.5 and result.deadlock_rate == 0.5 and result.stuck_rate == 0.5


class RecordingFleet:
    """A fleet-policy that checks the protocol and keeps its own oracle."""

    def __init__(self, grid):
        self.oracle = DistanceOracle(grid)
        self.calls = []

    def act(self, observations, env_state, hidden, episode_start):
        self.calls.append((episode_start, hidden, observations.shape, env_state.shape))
        positions, goals = observation_cells(observations, self.oracle.grid)
        distances = self.oracle.action_distances(positions, goals)
        scores = -distances.astype(float)
        return scores.argmax(axis=1), scores, (hidden or 0) + 1


def test_fleet_policy_protocol_and_oracle_work():
    env = make_env("simple")
    fleet = RecordingFleet(env.grid)
    result = evaluate(fleet, env, n_episodes=2)
    starts = [call for call in fleet.calls if call[0]]
    assert len(starts) == 2 and all(call[1] is None for call in starts)  # hidden resets each episode
    assert fleet.calls[1][1] == 1  # the hidden state returned is passed back
    assert fleet.calls[0][2] == (5, env.obs_dim) and fleet.calls[0][3] == (env.state_dim,)
    steps = len(fleet.calls)
    # The fleet's own lookups (5 per AGV per step) are counted with the env's reward lookups.
    assert result.oracle_queries >= steps * 5 * 5
    assert result.executed_collisions == 0


def test_planning_failure_is_a_failed_episode():
    env = make_env("congested")
    result = evaluate(CBS(max_nodes=1), env, name="CBS")
    record = result.episodes[0]
    assert result.planning_failures == 1 and "max_nodes" in record.planning_failure
    assert result.success_rate == 0.0 and result.arrival_rate == 0.0 and result.deadlock_rate == 1.0
    assert record.length == 0 and result.makespan is None


def executed(before, after, active):
    """Conflicts of one step from flat cells before and after it."""
    return len(find_conflicts(np.stack([before, after], axis=1), np.asarray(active)[:, None]))


def test_executed_collisions_follow_the_conflict_model():
    active = np.ones(3, dtype=bool)
    assert executed(np.array([0, 1, 9]), np.array([1, 2, 9]), active) == 0  # following
    assert executed(np.array([0, 1, 2]), np.array([1, 2, 0]), active) == 0  # 3-rotation
    assert executed(np.array([0, 2, 9]), np.array([1, 1, 9]), active) == 1  # node
    assert executed(np.array([0, 1, 9]), np.array([1, 0, 9]), active) == 1  # swap
    assert executed(np.array([0, 1, 2]), np.array([3, 3, 3]), active) == 3  # three in one cell: three pairs
    # An AGV that left the map (on_target="finish") does not collide.
    assert executed(np.array([0, 2, 1]), np.array([1, 2, 1]), np.array([True, True, False])) == 0


def test_find_conflicts_orders_conflicts_as_a_plan_check_names_them():
    # AGVs 0 and 1 swap in the step to time 1; AGVs 1 and 2 share cell 5 at time 2.
    flat = np.array([[0, 1, 1], [1, 0, 5], [4, 4, 5]])
    assert find_conflicts(flat) == [("swap", 1, (0, 1)), ("node", 2, (1, 2))]
    assert find_conflicts(flat, np.array([[True, True], [True, False], [True, True]])) == [("swap", 1, (0, 1))]


def test_recorded_paths_are_the_cells_every_agv_visited():
    env = make_env("simple")
    result = evaluate(LaCAM(), env, n_episodes=2, record_paths=True)
    for record in result.episodes:
        assert len(record.paths) == env.n_agents and all(len(path) == record.length + 1 for path in record.paths)
        assert [path[0] for path in record.paths] == env.starts and [path[-1] for path in record.paths] == env.goals
    assert "paths" not in result.to_dict()["episodes"][0]  # the metrics alone, as eval.json holds them
    assert len(result.to_dict(paths=True)["episodes"][0]["paths"]) == env.n_agents
    assert evaluate(LaCAM(), env).episodes[0].paths is None


def test_result_formats_as_table_row_and_json():
    env = make_env("simple")
    lacam = LaCAM()
    results = [evaluate(lacam, env), evaluate(RandomPolicy(0), env, name="random")]
    for result in results:
        assert len(result.row()) == len(TABLE2_COLUMNS)
        json.dumps(result.to_dict())
    path_length = TABLE2_COLUMNS.index("Path length")
    assert results[0].row()[2] == "100.0%" and results[0].row()[path_length] == f"{lacam.last_info['makespan']:.1f} ± 0.0"
    assert results[1].row()[path_length] == "N/A"
    assert {"Collision", "Deadlock", "Stuck", "Interv./step"} <= set(TABLE2_COLUMNS)
    assert {"stuck_rate", "intervention_rate", "deadlock_rate"} <= set(results[1].to_dict())
    console = Console(record=True, width=200)
    console.print(results_table(results))
    text = console.export_text()
    assert "LaCAM" in text and "random" in text and "Path length" in text


def test_evaluate_rejects_bad_arguments():
    env = make_env("simple")
    with pytest.raises(ValueError, match="cannot evaluate a int"):
        evaluate(42, env)
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate(RandomPolicy(0), env, n_episodes=0)
    with pytest.raises(ValueError, match="stuck_window"):
        evaluate(RandomPolicy(0), env, stuck_window=0)


# ----------------------------------------------------------------------------- the no-learning control
def test_control_is_registered_as_an_untrained_seeded_method():
    entry = get_method("astar-greedy")
    assert CONTROL_METHODS == ("astar-greedy",) and entry.kind == "control" and not entry.learned and entry.seeded
    assert "astar-greedy" not in LEARNED_METHODS and "astar-greedy" in SEEDED_METHODS
    assert "no learning" in entry.label
    assert isinstance(make_control("astar-greedy", make_env("simple"), seed=1), AStarGreedyPolicy)
    with pytest.raises(ValueError, match="unknown control method"):
        make_control("qmix", make_env("simple"))


def test_control_follows_the_astar_distance_and_avoids_walls():
    grid = GridMap.from_ascii("....\n.@@.\n....")
    env = make_env(grid, task=Scenario(((0, 0),), ((2, 3),)))
    result = evaluate(AStarGreedyPolicy(env, seed=0), env)
    assert result.success_rate == 1.0 and result.makespan == 5.0  # the A*-distance, no detour
    assert result.collision_rate == 0.0 and result.oracle_queries > 0  # the control's own lookups count
    # On its goal it stops: every move increases the distance.
    observations, _ = env.reset()
    policy = AStarGreedyPolicy(grid, seed=0)
    actions, scores, hidden = policy.act(np.stack(list(observations.values())))
    assert hidden is None and scores.shape == (1, 5)
    assert scores[0, actions[0]] == scores.max() and scores[0, actions[0]] >= 1.0


def test_control_on_the_parked_distance_map_goes_round_a_parked_agv():
    # AGV 1 parks on (0, 2) in the first step, closing the top aisle on AGV 0's way to (0, 5).
    loop = GridMap.from_ascii("......\n.@@@@.\n......")
    task = Scenario(((0, 0), (0, 3)), ((0, 5), (0, 2)))
    chosen = {}
    for distance_map in ("static", "parked"):
        env = make_env(loop, task=task, on_target="stay", distance_map=distance_map)
        env.reset()
        rows = np.stack(list(env.step({"agv_0": RIGHT, "agv_1": LEFT})[0].values()))
        chosen[distance_map] = int(AStarGreedyPolicy(env, seed=0).act(rows, env.state())[0][0])
    assert chosen == {"static": RIGHT, "parked": LEFT}  # into the parked AGV, or back and round the shelf
    with pytest.raises(ValueError, match="distance_map='parked'.*env_state=env.state"):
        AStarGreedyPolicy(env, seed=0).act(rows)
    # Around parked AGVs the control solves large, which it fails on the static map with seed 2.
    results = [evaluate(AStarGreedyPolicy(env, seed=2), env).success_rate
               for env in (make_env("large", on_target="stay", max_steps=100, distance_map=m) for m in ("static", "parked"))]
    assert results == [0.0, 1.0]


def test_control_reads_its_envs_oracle_and_acts_as_with_its_own():
    def world():
        return make_env("congested", task="random", on_target="stay", max_steps=100, distance_map="parked", seed=0)

    env, other = world(), world()
    control = AStarGreedyPolicy(env, seed=3)
    assert control.oracle is env.oracle
    assert AStarGreedyPolicy(env, oracle_mode="astar").oracle is not env.oracle  # another mode keeps its own
    # the same seeded control with an oracle of its own takes the same steps
    alone = AStarGreedyPolicy(other, seed=3)
    alone.oracle = DistanceOracle(other.grid)
    shared, own = (evaluate(fleet, e, n_episodes=3, seed=5, record_paths=True) for fleet, e in ((control, env), (alone, other)))
    assert [e.paths for e in shared.episodes] == [e.paths for e in own.episodes]
    # the static fields are built once for both, where two oracles built each twice
    assert shared.oracle_queries == own.oracle_queries and 2 * shared.fields_built == own.fields_built


def test_control_is_seeded_and_breaks_ties_at_random():
    env = make_env("simple", seed=0)
    runs = [evaluate(AStarGreedyPolicy(env, seed=seed), env, record_paths=True) for seed in (1, 1, 2, 3, 4)]
    paths = [run.episodes[0].paths for run in runs]
    assert paths[0] == paths[1]  # the same seed, the same episode
    assert any(other != paths[0] for other in paths[2:])  # other seeds break ties otherwise
    assert all(run.executed_collisions == 0 for run in runs)


def test_epsilon_control_explores_feasible_moves_only():
    grid = GridMap.from_ascii("....\n.@@.\n....")
    observations = make_env(grid, task=Scenario(((0, 1),), ((2, 3),))).reset()[0]
    rows = np.stack(list(observations.values()))
    greedy = AStarGreedyPolicy(grid, seed=0).act(rows)[0]
    explorer = AStarGreedyPolicy(grid, seed=0, epsilon=1.0)
    chosen = {int(explorer.act(rows)[0][0]) for _ in range(200)}
    assert chosen == {2, 3, 4}  # left, right, stop: never up (off the map) or down (into the shelf)
    assert chosen != {int(greedy[0])}
    with pytest.raises(ValueError, match="epsilon"):
        AStarGreedyPolicy(grid, epsilon=1.5)
    # More exploration, fewer successes within the time limit: the measurement behind PAPER_ENV.
    env = make_env("simple", on_target="stay", max_steps=100)
    rates = [evaluate(AStarGreedyPolicy(env, seed=0, epsilon=eps), env, n_episodes=10).success_rate
             for eps in (0.0, 0.9)]
    assert rates[0] == 1.0 > rates[1]


@pytest.mark.parametrize("on_target", ["nothing", "finish"])
def test_control_solves_complex_with_every_on_target_mode(on_target):
    env = make_env("complex", on_target=on_target, seed=0)
    result = evaluate(AStarGreedyPolicy(env, seed=0), env, n_episodes=2)
    assert result.success_rate == 1.0 and result.executed_collisions == 0
    if on_target == "finish":  # AGVs that left the map observe zeros: they get stop and zero scores
        observations = np.zeros((2, env.obs_dim), dtype=np.float32)
        actions, scores, _ = AStarGreedyPolicy(env).act(observations)
        assert (actions == STOP).all() and (scores == 0).all()


# Two AGVs head-on in a one-cell aisle with a niche: greedy, neither ever backs into it.
AISLE = GridMap.from_ascii("""
#..##
.....
""")


def test_epsilon_greedy_fleet_breaks_standoffs_that_hold_the_greedy_fleet():
    env = make_env(AISLE, task=Scenario(((1, 0), (1, 4)), ((1, 4), (1, 0))), on_target="stay", max_steps=100)
    greedy = evaluate(AStarGreedyPolicy(env, seed=0), env, n_episodes=10)
    noisy = evaluate(EpsilonGreedyFleet(AStarGreedyPolicy(env, seed=0), AISLE, 0.2, seed=0), env, n_episodes=10)
    assert greedy.success_rate == 0.0 and greedy.stuck_rate == 1.0
    assert greedy.sealed_rate == 0.0  # held up by each other, not by parked AGVs
    assert noisy.success_rate >= 0.8 and noisy.executed_collisions == 0
    assert noisy.oracle_queries > 0  # the wrapped control's lookups are counted through the wrapper


def test_an_agv_that_parks_in_front_of_another_seals_its_goal():
    # agv 0 drives to (0, 2) and parks there at once; agv 1, from (0, 0), can then never reach (0, 3)
    env = make_env(GridMap.from_ascii("...."), task=Scenario(((0, 1), (0, 0)), ((0, 2), (0, 3))), on_target="stay",
                   max_steps=10)
    result = evaluate(AStarGreedyPolicy(env, seed=0), env, n_episodes=1)
    assert result.success_rate == 0.0 and result.arrival_rate == 0.5
    assert result.sealed_rate == result.deadlock_rate == 0.5 and result.episodes[0].sealed == 1
    assert "Sealed" in TABLE2_COLUMNS and result.row()[TABLE2_COLUMNS.index("Sealed")] == "50.0%"
    # the same task with AGVs that leave the map at their goals: nothing parks, nothing is sealed
    leaving = make_env(GridMap.from_ascii("...."), task=Scenario(((0, 1), (0, 0)), ((0, 2), (0, 3))),
                       on_target="finish", max_steps=10)
    assert evaluate(AStarGreedyPolicy(leaving, seed=0), leaving).sealed_rate == 0.0


def test_epsilon_greedy_fleet_moves_at_random_only_onto_free_cells_and_is_seeded():
    env = make_env("large", task="random", on_target="stay", seed=0)
    observations, _ = env.reset(seed=4)
    obs = np.stack([observations[agent] for agent in env.possible_agents])
    greedy_actions = AStarGreedyPolicy(env, seed=0).act(obs, env.state())[0]
    positions, _ = observation_cells(obs, env.grid)
    free = env.grid.move_table[positions] >= 0

    class FixedFleet:  # the same actions at every step
        def act(self, observations, env_state=None, hidden=None, episode_start=False):
            return greedy_actions.copy(), None, None

    def draws(epsilon, seed, steps=200):
        fleet = EpsilonGreedyFleet(FixedFleet(), env.grid, epsilon, seed=seed)
        return np.stack([fleet.act(obs, env.state())[0] for _ in range(steps)])

    assert (draws(0.0, 1) == greedy_actions).all()
    random_moves = draws(1.0, 1)
    assert free[np.arange(env.n_agents), random_moves].all()  # never off the map or into a shelf
    # every free move of every AGV is drawn, at random (200 draws of at most 5 moves each)
    assert all(set(random_moves[:, i]) == set(np.flatnonzero(free[i])) for i in range(env.n_agents))
    assert (draws(1.0, 1) == random_moves).all() and not (draws(1.0, 2) == random_moves).all()
    share = (draws(0.25, 3) != greedy_actions).mean()
    assert 0.1 < share < 0.25  # a random move picks the greedy one too, one time in (free moves)
    with pytest.raises(ValueError, match="epsilon must be in"):
        EpsilonGreedyFleet(FixedFleet(), env.grid, 1.5)


def test_standoff_breaker_moves_an_agv_that_stood_still_for_patience_steps():
    env = make_env(OPEN, task=Scenario(((1, 2), (0, 0)), ((1, 4), (0, 0))), on_target="nothing", max_steps=10)
    observations, _ = env.reset()
    obs = np.stack([observations[agent] for agent in env.possible_agents])
    preference = np.array([[0.1, 0.3, 0.5, 0.2, 1.0], [0.0, 0.0, 0.0, 0.0, 1.0]])  # both rank stop first

    class WaitingFleet:  # waits for ever; AGV 1 stands on its goal
        def act(self, observations, env_state=None, hidden=None, episode_start=False):
            return np.full(2, STOP), preference.copy(), "state"

    breaker = StandoffBreaker(WaitingFleet(), env.grid, patience=2)
    steps = [breaker.act(obs, env.state(), None, episode_start=(k == 0)) for k in range(4)]
    assert [int(actions[0]) for actions, _, _ in steps] == [STOP, STOP, LEFT, LEFT]  # still 0, 1, then 2 and 3 steps
    actions, scores, hidden = steps[2]
    assert scores[0, STOP] < scores[0, :STOP].min() and (scores[0, :STOP] == preference[0, :STOP]).all()
    assert actions[1] == STOP and (scores[1] == preference[1]).all()  # on its goal: left to wait
    assert hidden == "state"
    # a new episode counts again; a fleet without scores is ranked by its actions (stop next)
    assert breaker.act(obs, env.state(), None, episode_start=True)[0][0] == STOP

    class ActionFleet:
        def act(self, observations, env_state=None, hidden=None, episode_start=False):
            return np.full(2, STOP), None, None

    breaker = StandoffBreaker(ActionFleet(), env.grid, patience=1)
    breaker.act(obs, env.state(), None, episode_start=True)
    actions, scores, _ = breaker.act(obs, env.state())
    assert actions[0] == UP and scores[0, STOP] < scores[0, :STOP].min()  # the first move in action order
    for patience in (0, 1.5, True):
        with pytest.raises(ValueError, match="patience must be an integer >= 1"):
            StandoffBreaker(ActionFleet(), env.grid, patience=patience)


def test_standoff_breaker_frees_the_control_from_standoffs_on_congested():
    from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED

    # unseen tasks 7-11 of the experiments: the greedy control leaves AGVs stuck in two of them
    env = make_env("congested", task="random", on_target="stay", max_steps=100, distance_map="parked", seed=0)
    plain = evaluate(AStarGreedyPolicy(env, seed=0), env, n_episodes=5, seed=UNSEEN_TASK_SEED + 7)
    freed = evaluate(StandoffBreaker(AStarGreedyPolicy(env, seed=0), env.grid, patience=6), env, n_episodes=5,
                     seed=UNSEEN_TASK_SEED + 7)
    assert [e.success for e in plain.episodes] == [True, False, True, True, False]
    assert [e.stuck for e in plain.episodes][1] > 0 and [e.stuck for e in plain.episodes][4] > 0
    assert freed.success_rate == 1.0 and freed.executed_collisions == 0
    assert freed.oracle_queries > 0  # the wrapped control's lookups are counted through the wrapper
