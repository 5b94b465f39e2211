"""The PIBT shield on one-shot tasks, where AGVs park at their goals (``on_target="stay"``)."""

import json
import re
import shutil
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_worlds import random_grid

from sb3_agv.cli import main
from sb3_agv.envs import GridMap, make_env
from sb3_agv.envs.actions import DOWN, RIGHT, STOP
from sb3_agv.evaluation import AStarGreedyPolicy, PIBTShield, RandomPolicy, evaluate, load_model
from sb3_agv.experiments.eta_selection import select_eta_below
from sb3_agv.experiments.plans import (
    RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP,
    get_plan,
    one_shot_test_seconds,
    run_cpu_seconds,
)
from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED, evaluation_env
from sb3_agv.experiments.runs import (
    CONFIG_FILE,
    EVAL_FILE,
    FLEETS_EVAL_FILE,
    SHIELD_EVAL_FILE,
    RunSpec,
    load_run,
    read_spec,
    run_status,
    upgrade_evaluation,
)
from sb3_agv.experiments.sweep import plan_sweep, run_sweep
from sb3_agv.experiments.unseen import build_unseen_report
from sb3_agv.experiments.worker import execute_run
from sb3_agv.planners import LifelongPIBT, make_step_planner
from sb3_agv.planners.shield import CollisionShield, sealing_goals

# A one-cell corridor with a single bay above its middle.
BAY = GridMap.from_ascii(
    """
@@.@@
.....
""")

# Two ways from the top-left corner to the top-right one: along the top (4 steps) or round
# the bottom (8 steps).
RING = GridMap.from_ascii(
    """
.....
.@@@.
.....
""")


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 10), st.booleans())
def test_fleets_through_the_one_shot_shield_never_need_the_rule_pool(seed, n_agents, seal_guard):
    """Random moves through the shield, on random maps with random one-shot tasks where AGVs
    park for good at their goals: every step is conflict-free under the env's model (no
    intervention, no executed collision), parked AGVs included."""
    grid = random_grid(seed, n_agents)
    if grid is None:
        return
    env = make_env(grid, task="random", n_agents=n_agents, on_target="stay", max_steps=30)
    fleet = PIBTShield(RandomPolicy(seed), grid, seed=seed, stay=True, seal_guard=seal_guard)
    result = evaluate(fleet, env, n_episodes=2, seed=seed)
    assert result.intervention_rate == 0.0 and result.executed_collisions == 0


def test_pibt_keeps_parked_agvs_and_drives_the_others_around_them():
    # AGV 0 is parked in the top row, on the way AGV 1 would take on the static map
    cells, goals = np.array([RING.index((0, 2)), RING.index((0, 0))]), np.array([RING.index((0, 2)), RING.index((0, 4))])
    pibt = LifelongPIBT(RING, seed=0)
    actions, _ = pibt.plan_cells(cells, goals, parked=np.array([True, False]))
    assert actions.tolist() == [STOP, DOWN]  # round the bottom: the top row is closed
    actions, _ = pibt.plan_cells(cells, goals)
    assert actions.tolist() == [STOP, RIGHT]  # as if AGV 0 could make way


class WithoutOracle:
    """A fleet policy that acts as ``fleet`` does but shows no distance oracle."""

    def __init__(self, fleet):
        self.fleet = fleet

    def act(self, observations, env_state=None, hidden=None, episode_start=False):
        return self.fleet.act(observations, env_state, hidden, episode_start)


def test_the_one_shot_shield_reads_the_fleets_distances_around_parked_agvs_and_steps_as_with_its_own():
    env = make_env("congested", task="random", on_target="stay", distance_map="parked", max_steps=60)
    control = AStarGreedyPolicy(env, seed=0)
    shared = PIBTShield(control, env.grid, seed=0, stay=True)
    assert shared.shield.pibt.parked_oracle is control.oracle
    own = PIBTShield(WithoutOracle(AStarGreedyPolicy(env, seed=0)), env.grid, seed=0, stay=True)
    assert own.shield.pibt.parked_oracle is None

    def episodes(fleet):
        return [{k: v for k, v in e.items() if k != "wall_time"}
                for e in evaluate(fleet, env, n_episodes=4, seed=1_000_000).to_dict()["episodes"]]

    assert episodes(shared) == episodes(own)
    with pytest.raises(ValueError, match="parked_oracle measures another map"):
        LifelongPIBT(BAY, parked_oracle=control.oracle)


def test_pibt_alone_drives_one_shot_tasks_with_the_parked_agvs_kept_on_their_cells():
    # the step planner is the shield with no fleet's choice: the same steps
    env = make_env("congested", task="random", on_target="stay", distance_map="parked", max_steps=60)
    alone = evaluate(make_step_planner("pibt", env, seed=0), env, n_episodes=3, seed=1_000_000)
    assert alone.intervention_rate == 0.0 and alone.success_rate > 0
    shield = evaluate(PIBTShield(NoChoice(), env.grid, seed=0, stay=True), env, n_episodes=3, seed=1_000_000)
    assert [e["sum_of_costs"] for e in alone.to_dict()["episodes"]] == [
        e["sum_of_costs"] for e in shield.to_dict()["episodes"]]
    with pytest.raises(ValueError, match="reads the parked AGVs' cells from the env's global state"):
        observations = env.reset(seed=0)[0]
        planner = LifelongPIBT(env, stay=True)
        observations = np.stack(list(observations.values()))
        observations[0] = 0.0
        planner.act(observations, None, None, True)


class NoChoice:
    """A fleet policy that leaves every move to PIBT."""

    def act(self, observations, env_state=None, hidden=None, episode_start=False):
        return np.full(len(observations), -1, dtype=np.int64), None, None


def test_an_agv_next_to_its_goal_seals_another_only_where_its_goal_closes_the_last_way():
    line = GridMap.from_ascii(".....")
    cells, goals, parked = np.array([0, 2]), np.array([4, 3]), np.array([False, False])
    assert sealing_goals(line, cells, goals, parked).tolist() == [False, True]  # parking on 3 closes 0's way to 4
    assert sealing_goals(line, cells, np.array([1, 3]), parked).tolist() == [False, False]  # 0's goal is on this side
    assert sealing_goals(line, np.array([0, 1]), goals, parked).tolist() == [False, False]  # AGV 1 is two steps away
    # an AGV its goal is already sealed from is not sealed again
    assert sealing_goals(line, np.array([0, 2, 1]), np.array([4, 3, 1]), np.array([False, False, True])).tolist() == [
        False, False, False]


@pytest.mark.parametrize("seal_guard, success, sealed", [(False, False, 1), (True, True, 0)])
def test_the_seal_guard_keeps_an_agv_off_its_goal_until_the_agv_behind_it_has_passed(seal_guard, success, sealed):
    # AGV 1 stands next to its goal (1, 3), which is on AGV 0's only way to (1, 4): parking at
    # once seals AGV 0 in; kept off its goal, AGV 1 gives way into the bay and parks after it
    env = make_env(BAY, task=[((1, 0), (1, 4)), ((1, 2), (1, 3))], on_target="stay", max_steps=12, seed=0)
    fleet = PIBTShield(AStarGreedyPolicy(env, seed=0), BAY, seed=0, stay=True, seal_guard=seal_guard)
    episode = evaluate(fleet, env).to_dict()["episodes"][0]
    assert (episode["success"], episode["sealed"]) == (success, sealed)


def test_the_one_shot_shield_reads_the_parked_agvs_from_the_global_state():
    env = make_env(BAY, task=[((1, 0), (1, 4)), ((1, 2), (1, 3))], on_target="stay", max_steps=12, seed=0)
    observations = env.reset(seed=0)[0]
    observations = env.step_arrays(np.array([STOP, RIGHT]))[0]  # AGV 1 parks
    assert not observations[1].any()
    shield = CollisionShield(BAY, seed=0, stay=True)
    with pytest.raises(ValueError, match=r"parked AGVs' cells from the env's global state: pass env_state=env.state\(\)"):
        shield.resolve(observations, np.array([RIGHT, STOP]))
    wrong_state = env.state().copy()
    wrong_state[8:10] = 0.0  # no AGV on its goal
    with pytest.raises(ValueError, match="0 AGVs on their goals but the observations 1 all-zero rows"):
        shield.resolve(observations, np.array([RIGHT, STOP]), env_state=wrong_state)
    actions, _ = shield.resolve(observations, np.array([RIGHT, STOP]), env_state=env.state())
    assert actions.tolist() == [RIGHT, STOP]
    with pytest.raises(ValueError, match="LifelongPIBT needs every AGV on the map"):
        CollisionShield(BAY, seed=0).resolve(observations, np.array([RIGHT, STOP]), env_state=env.state())
    with pytest.raises(ValueError, match="it needs stay=True"):
        CollisionShield(BAY, seal_guard=True)


def test_evaluate_command_with_the_pibt_shield_on_one_shot_tasks(capsys, tmp_path):
    args = ["evaluate", "astar-greedy", "--layout", "congested", "--task", "random", "--on-target", "stay",
            "--distance-map", "parked", "--max-steps", "100", "--episodes", "2", "--seed", "1000000"]
    assert main(args + ["--pibt-shield", "--json", str(tmp_path / "shield.json")]) == 0
    out = capsys.readouterr().out
    assert "astar-greedy, PIBT shield, patience 1 on congested" in out
    record = json.loads((tmp_path / "shield.json").read_text())
    assert record["fleet"] == "astar-greedy, PIBT shield, patience 1" and len(record["episodes"]) == 2
    assert record["intervention_rate"] == 0.0 and all(episode["interventions"] == 0 for episode in record["episodes"])
    assert re.search(r"Interv\./step\s*│\s*0\.000", out)  # the shield's steps never need the rule pool
    assert main(args + ["--pibt-shield", "--seal-guard"]) == 0
    assert "PIBT shield, patience 1, seal guard on congested" in capsys.readouterr().out
    assert main(args + ["--seal-guard"]) == 2
    assert "the seal guard is the PIBT shield's" in capsys.readouterr().out
    assert main(args[:7] + ["finish", "--pibt-shield"]) == 2
    assert "with --on-target finish they leave it" in capsys.readouterr().out
    assert main(["evaluate", "cbs", "--layout", "simple", "--pibt-shield"]) == 2
    assert "a planner's plan is replayed as planned" in capsys.readouterr().out


# ------------------------------------------------------------------ the shielded test of one-shot sweeps
def one_shot_plan(pibt_shield_tests: bool, fleet_factors: tuple[int, ...] = (1,), test_maps=()):
    """The random-task plan at smoke budgets: 4 training episodes, 3 unseen test tasks, the
    training fleet on its layout alone unless ``fleet_factors`` and ``test_maps`` say more."""
    plan = get_plan("random-tasks").with_episodes(4).with_hyperparameters(
        {"batch_size": 2, "buffer_size": 16, "target_update_interval": 2})
    plan = replace(plan, eval_episodes=3, pibt_shield_tests=pibt_shield_tests)
    return plan.with_fleet_factors(fleet_factors).with_test_maps(test_maps)


def measured(values: dict) -> dict:
    """An eval.json's metrics without the wall times, which no two runs share."""
    return {key: value if key != "episodes" else [{k: v for k, v in e.items() if k != "wall_time"} for e in value]
            for key, value in values.items() if key != "wall_time"}


def test_the_random_task_plan_tests_its_fleets_once_more_through_the_shield():
    runs = {run.method: run for run in get_plan("random-tasks").runs(["congested"], seeds=[0])}
    assert {method for method, run in runs.items() if run.test_pibt_shield} == {"astar-qmix", "mappo", "astar-mappo",
                                                                                 "astar-greedy"}
    assert RunSpec.from_dict(json.loads(json.dumps(runs["astar-qmix"].to_dict()))) == runs["astar-qmix"]
    assert "test_pibt_shield" not in runs["pibt"].to_dict()  # so configs written before the shielded test still match
    nothing = get_plan("random-tasks").with_env_options({"on_target": "nothing"})
    assert not nothing.runs(["simple"], ["astar-greedy"], [0])[0].test_pibt_shield  # parked AGVs need 'stay'
    stay = {"task": "random", "on_target": "stay"}
    for method, env_kwargs in (("cbs", stay), ("pibt", stay), ("astar-greedy", {**stay, "on_target": "nothing"})):
        with pytest.raises(ValueError, match="the shielded test is for learned and control fleets whose AGVs park"):
            RunSpec("simple", method, 0, 0, env_kwargs=env_kwargs, test_pibt_shield=True)


def test_a_one_shot_sweep_adds_the_shielded_test_to_its_complete_runs_as_if_made_with_it(tmp_path):
    root, fresh, fleets = tmp_path / "root", tmp_path / "fresh", ["astar-qmix", "astar-greedy"]
    made = run_sweep(one_shot_plan(False), root, workers=2, layouts=["simple"], methods=[*fleets, "cbs", "pibt"],
                     seeds=[0])
    assert len(made.completed) == 4 and not made.failed
    before = {method: (root / "simple" / method / "seed_0" / EVAL_FILE).read_text() for method in fleets}
    [(_, unshielded, _)] = select_eta_below(root, [0.1, 1], validation_tasks=2)
    assert "pibt_shield_evaluation" not in unshielded
    planned = {run.spec.method: run for run in plan_sweep(one_shot_plan(True), root, ["simple"], [*fleets, "cbs", "pibt"], [0])}
    assert {method: run.status for method, run in planned.items()} == {
        "astar-qmix": "retest", "astar-greedy": "retest", "cbs": "complete", "pibt": "complete"}
    retest = planned["astar-qmix"]
    assert run_cpu_seconds(retest.spec, retest_of=read_spec(retest.folder)) < run_cpu_seconds(retest.spec)  # no training
    modelless = shutil.copytree(retest.folder, tmp_path / "modelless")
    (modelless / "model.zip").unlink()
    with pytest.raises(ValueError, match="its model.zip was not kept, so it cannot be re-tested"):
        execute_run(retest.spec, modelless)
    assert len(run_sweep(one_shot_plan(True), root, workers=2, layouts=["simple"], methods=fleets, seeds=[0]).completed) == 2
    assert len(run_sweep(one_shot_plan(True), fresh, workers=2, layouts=["simple"], methods=fleets, seeds=[0]).completed) == 2
    for method in fleets:
        folder = root / "simple" / method / "seed_0"
        assert (folder / EVAL_FILE).read_text() == before[method]  # the first test is kept as it was
        shielded = json.loads((folder / SHIELD_EVAL_FILE).read_text())
        # the re-test equals the shielded test of the run made with it from the start ...
        assert measured(shielded) == measured(json.loads((fresh / "simple" / method / "seed_0" / SHIELD_EVAL_FILE).read_text()))
        # ... drives the same unseen tasks, and the shield's steps never need the rule pool
        assert shielded["n_episodes"] == 3 and shielded["intervention_rate"] == 0.0 and shielded["executed_collisions"] == 0
        assert ", PIBT shield, patience" in shielded["method"]
        assert load_run(folder).spec == planned[method].spec
    # the shell repeats the control's shielded test: the run's tasks (--seed) and its seed (--method-seed)
    assert main(["evaluate", "astar-greedy", "--layout", "simple", "--task", "random", "--on-target", "stay",
                 "--max-steps", "100", "--episodes", "3", "--seed", str(UNSEEN_TASK_SEED), "--method-seed", "0",
                 "--pibt-shield", "--json", str(tmp_path / "control.json")]) == 0
    shielded = json.loads((root / "simple" / "astar-greedy" / "seed_0" / SHIELD_EVAL_FILE).read_text())
    assert measured(json.loads((tmp_path / "control.json").read_text()))["episodes"] == measured(shielded)["episodes"]
    # the eta chosen before the shielded test existed gets that test at it, as a selection made after it has
    [(_, added, made)] = select_eta_below(root, [0.1, 1], validation_tasks=2)
    [(_, selected, _)] = select_eta_below(fresh, [0.1, 1], validation_tasks=2)
    assert made and {**added, "pibt_shield_evaluation": None} == {**unshielded, "pibt_shield_evaluation": None}
    assert measured(added["pibt_shield_evaluation"]) == measured(selected["pibt_shield_evaluation"])
    rows = {(row["method"], row["validated_eta"], row["pibt_shield"]): row for row in build_unseen_report(root).rows}
    assert set(rows) == {("astar-qmix", False, False), ("astar-qmix", False, True), ("astar-qmix", True, False),
                         ("astar-qmix", True, True), ("astar-greedy", False, False), ("astar-greedy", False, True),
                         ("cbs", False, False), ("pibt", False, False)}
    rows = {(method, shielded): row for (method, validated, shielded), row in rows.items() if not validated}
    assert rows["astar-greedy", True]["label"] == "A*-greedy (no learning), PIBT shield"
    shielded_control = rows["astar-greedy", True]["success"]
    assert rows["astar-qmix", True]["beats_control"] == (rows["astar-qmix", True]["success"] > shielded_control)
    assert main(["report", str(root), "--out", str(tmp_path / "report")]) == 0
    assert "A*-greedy (no learning), PIBT shield" in (tmp_path / "report" / "unseen_tasks.md").read_text()


# ------------------------------------------------------------------ the tests with other fleets of one-shot sweeps
def test_the_random_task_plan_tests_every_fleet_with_twice_its_agvs():
    runs = {run.method: run for run in get_plan("random-tasks").runs(["congested"], seeds=[0])}
    assert {method: run.test_fleets for method, run in runs.items()} == {
        "astar-qmix": (32,), "mappo": (32,), "astar-mappo": (32,), "cbs": (32,), "lacam": (32,), "pibt": (32,),
        "astar-greedy": (32,)}
    assert runs["astar-qmix"].one_shot_tests == (("congested", 16, False), ("congested", 16, True),
                                                 ("congested", 32, False), ("congested", 32, True))
    assert runs["cbs"].fleet_tests == (("congested", 32, False),)  # a planner's plan is never shielded
    assert RunSpec.from_dict(json.loads(json.dumps(runs["cbs"].to_dict()))) == runs["cbs"]
    alone = get_plan("random-tasks").with_fleet_factors([1]).runs(["congested"], ["pibt"], [0])[0]
    assert "test_fleets" not in alone.to_dict()  # so configs written before these tests still match
    random = {"task": "random", "on_target": "stay"}
    with pytest.raises(ValueError, match="other fleets than its training fleet"):
        RunSpec("simple", "astar-greedy", 0, 0, env_kwargs=random, test_fleets=(5, 10))
    with pytest.raises(ValueError, match="a fixed task has the layout's fleet"):
        RunSpec("simple", "astar-greedy", 0, 0, test_fleets=(10,))
    with pytest.raises(ValueError, match="fleet factors must be >= 1"):
        get_plan("random-tasks").with_fleet_factors([0, 2])


def test_test_maps_add_tests_on_other_maps_after_the_test_fleets(tmp_path, capsys):
    warehouse = "warehouse-10-20-10-2-1"
    plan = get_plan("random-tasks").with_test_maps([(warehouse, 32), ("large", 32)])
    runs = {(run.layout, run.method): run for run in plan.runs(["congested", "large"], seeds=[0])}
    assert runs["congested", "astar-greedy"].fleet_tests == (
        ("congested", 32, False), ("congested", 32, True), (warehouse, 32, False), (warehouse, 32, True),
        ("large", 32, False), ("large", 32, True))
    assert runs["large", "cbs"].test_maps == ((warehouse, 32),)  # a run's own layout is its test fleets' business
    assert runs["large", "mappo"].test_maps == ((warehouse, 32),)  # MAPPO's actor too drives any map and fleet
    spec = runs["congested", "astar-qmix"]
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    assert "test_maps" not in get_plan("random-tasks").runs(["simple"], ["pibt"], [0])[0].to_dict()
    # the cost of a test on another map: its AGVs for up to three times the map's height plus width
    assert one_shot_test_seconds(spec, [(warehouse, 32, False)]) == pytest.approx(
        100 * 3 * (63 + 161) * 32 * RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP["qmix"])
    # on another map the episode limit is the env's own, not the one of the run's layout
    env = evaluation_env(spec, "empty-8-8", n_agents=4)
    env.reset(seed=UNSEEN_TASK_SEED)
    longest = max(abs(r - gr) + abs(c - gc) for (r, c), (gr, gc) in zip(env.starts, env.goals))  # an open map
    assert env.max_steps == 3 * longest < 100
    random = {"task": "random", "on_target": "stay"}
    for kwargs, message in (
        ({"test_maps": (("nowhere", 4),)}, "unknown test map 'nowhere'"),
        ({"test_maps": (("simple", 10),)}, "is the run's own layout"),
        ({"test_maps": (("empty-8-8", 0),)}, "must be >= 1 AGV"),
        ({"test_maps": (("empty-8-8", 4), ("empty-8-8", 4))}, "each test map and fleet once"),
        ({"test_maps": ("empty-8-8",)}, "are \\(map, AGVs\\) pairs"),
    ):
        with pytest.raises(ValueError, match=message):
            RunSpec("simple", "astar-greedy", 0, 0, env_kwargs=random, **kwargs)
    with pytest.raises(ValueError, match="test_maps are for runs on random tasks"):
        RunSpec("simple", "astar-greedy", 0, 0, test_maps=(("empty-8-8", 4),))
    assert main(["sweep", "--preset", "random-tasks", "--out", "unused", "--test-maps", warehouse, "--dry-run"]) == 2
    assert "--test-maps takes MAP:AGVS pairs" in " ".join(capsys.readouterr().out.split())
    dry_run = ["sweep", "--preset", "random-tasks", "--out", str(tmp_path), "--layouts", "large", "--methods", "astar-qmix",
               "mappo", "--seeds", "0", "--test-maps", f"{warehouse}:32", "--dry-run"]
    assert main(dry_run) == 0
    out = " ".join(capsys.readouterr().out.split())  # rich wraps the tests cell of astar-qmix
    assert "astar-qmix │ 0 │ 4000 │ missing │ 16, 32," in out and f"{warehouse}:32," in out
    assert "mappo │ 0 │ 4000 │ missing │ 16, 32," in out


def test_a_one_shot_sweep_adds_tests_with_twice_the_agvs_and_on_another_map_to_its_runs_as_if_made_with_them(tmp_path):
    root, fresh, methods = tmp_path / "root", tmp_path / "fresh", ["astar-qmix", "astar-greedy", "cbs", "pibt"]
    assert len(run_sweep(one_shot_plan(True), root, workers=2, layouts=["simple"], methods=methods, seeds=[0]).completed) == 4
    before = {method: (root / "simple" / method / "seed_0" / EVAL_FILE).read_text() for method in methods}
    [(_, chosen, _)] = select_eta_below(root, [0.1, 1], validation_tasks=2)
    doubled = one_shot_plan(True, fleet_factors=(1, 2), test_maps=[("empty-8-8", 4)])
    planned = {run.spec.method: run for run in plan_sweep(doubled, root, ["simple"], methods, [0])}
    assert {run.status for run in planned.values()} == {"retest"}
    retest = planned["cbs"]
    assert run_cpu_seconds(retest.spec, retest_of=read_spec(retest.folder)) == pytest.approx(
        one_shot_test_seconds(retest.spec, [("simple", 10, False), ("empty-8-8", 4, False)]))
    assert len(run_sweep(doubled, root, workers=2, layouts=["simple"], methods=methods, seeds=[0]).completed) == 4
    assert len(run_sweep(doubled, fresh, workers=2, layouts=["simple"], methods=methods, seeds=[0]).completed) == 4
    for method in methods:
        folder = root / "simple" / method / "seed_0"
        assert (folder / EVAL_FILE).read_text() == before[method]  # the first test is kept as it was
        tests = json.loads((folder / FLEETS_EVAL_FILE).read_text())["tests"]
        # the re-test equals the tests of the run made with them from the start: 10 AGVs on simple and 4 on
        # empty-8-8, 3 unseen tasks each
        made = json.loads((fresh / "simple" / method / "seed_0" / FLEETS_EVAL_FILE).read_text())["tests"]
        assert [measured(test) for test in tests] == [measured(test) for test in made]
        assert [(test["layout"], test["n_agents"], test["pibt_shield"]) for test in tests] == list(
            planned[method].spec.fleet_tests)
        assert all(test["n_episodes"] == 3 and test["executed_collisions"] == 0 for test in tests)
        assert load_run(folder).fleet_evaluations == tuple(upgrade_evaluation(test) for test in tests)
    # the eta chosen before the fleet tests existed gets them at it, as a selection made after them has
    [(_, added, made)] = select_eta_below(root, [0.1, 1], validation_tasks=2)
    [(_, selected, _)] = select_eta_below(fresh, [0.1, 1], validation_tasks=2)
    assert made and added["eta"] == chosen["eta"] and added["evaluation"] == chosen["evaluation"]
    assert [measured(test) for test in added["fleet_evaluations"]] == [measured(test) for test in selected["fleet_evaluations"]]
    rows = build_unseen_report(root).rows
    # the 10-AGV block after the 5, then the one on the other map
    assert list(dict.fromkeys((row["map"], row["n_agents"]) for row in rows)) == [
        ("simple", 5), ("simple", 10), ("empty-8-8", 4)]
    cbs_tests = json.loads((root / "simple" / "cbs" / "seed_0" / FLEETS_EVAL_FILE).read_text())["tests"]
    for block, cbs_test in ((("simple", 10), cbs_tests[0]), (("empty-8-8", 4), cbs_tests[1])):
        block_rows = {(row["method"], row["validated_eta"], row["pibt_shield"]): row for row in rows
                      if (row["map"], row["n_agents"]) == block}
        assert set(block_rows) == {("astar-qmix", False, False), ("astar-qmix", False, True), ("astar-qmix", True, False),
                                   ("astar-qmix", True, True), ("astar-greedy", False, False),
                                   ("astar-greedy", False, True), ("cbs", False, False), ("pibt", False, False)}
        learned, control = block_rows["astar-qmix", False, False], block_rows["astar-greedy", False, False]
        assert learned["beats_control"] == (learned["success"] > control["success"])  # against the control there
        assert block_rows["cbs", False, False]["tasks_vs_cbs"] == sum(e["success"] for e in cbs_test["episodes"])
    assert main(["report", str(root), "--out", str(tmp_path / "report")]) == 0
    table = (tmp_path / "report" / "unseen_tasks.md").read_text()
    assert re.search(r"\| simple \| A\*-QMIX \(Full\), PIBT shield \| 10 \|", table)
    assert re.search(r"\| simple -> empty-8-8 \| A\*-greedy \(no learning\) \| 4 \|", table)
    assert (tmp_path / "report" / "figures" / "unseen_tasks.png").is_file()
    # Resumed with fewer tests (the command that began the root), the runs keep all theirs and are complete ...
    configs = {method: (root / "simple" / method / "seed_0" / CONFIG_FILE).read_text() for method in methods}
    resumed = run_sweep(one_shot_plan(False), root, workers=2, layouts=["simple"], methods=methods, seeds=[0])
    assert len(resumed.skipped) == 4 and not resumed.completed
    assert {m: (root / "simple" / m / "seed_0" / CONFIG_FILE).read_text() for m in methods} == configs
    # ... asked fewer and others, they get the others after what they recorded
    other = one_shot_plan(False, test_maps=[("complex", 5)])
    planned = {run.spec.method: run for run in plan_sweep(other, root, ["simple"], ["astar-greedy", "cbs"], [0])}
    assert {run.status for run in planned.values()} == {"retest"}
    assert planned["astar-greedy"].spec == replace(
        read_spec(root / "simple" / "astar-greedy" / "seed_0"), test_maps=(("empty-8-8", 4), ("complex", 5)))
    recorded = {m: json.loads((root / "simple" / m / "seed_0" / FLEETS_EVAL_FILE).read_text())["tests"]
                for m in planned}
    assert len(run_sweep(other, root, workers=2, layouts=["simple"], methods=list(planned), seeds=[0]).completed) == 2
    for method, run in planned.items():
        tests = json.loads((run.folder / FLEETS_EVAL_FILE).read_text())["tests"]
        assert tests[:len(recorded[method])] == recorded[method]
        assert [(t["layout"], t["n_agents"], t["pibt_shield"]) for t in tests[len(recorded[method]):]] == (
            [("complex", 5, False), ("complex", 5, True)] if method == "astar-greedy" else [("complex", 5, False)])
        assert read_spec(run.folder) == run.spec and run_status(run.folder, one_shot_plan(False).runs(
            ["simple"], [method], [0])[0]) == "complete"


def test_a_random_task_mappo_run_is_tested_with_twice_its_agvs_and_on_another_map(tmp_path):
    plan = get_plan("random-tasks").with_episodes(4).with_test_maps([("empty-8-8", 4)])
    spec = replace(plan.runs(["simple"], ["mappo"], [0])[0], eval_episodes=2)
    assert spec.fleet_tests == (("simple", 10, False), ("simple", 10, True), ("empty-8-8", 4, False),
                                ("empty-8-8", 4, True))
    folder = tmp_path / "run"
    execute_run(spec, folder)
    tests = json.loads((folder / FLEETS_EVAL_FILE).read_text())["tests"]
    assert [(test["layout"], test["n_agents"], test["pibt_shield"]) for test in tests] == list(spec.fleet_tests)
    assert all(test["n_episodes"] == 2 and test["executed_collisions"] == 0 for test in tests)
    # the 10-AGV test is the saved model's actor driving 10 AGVs on the run's unseen tasks
    env = evaluation_env(spec, n_agents=10)
    again = evaluate(load_model(folder / "model.zip").policy_for(env), env, n_episodes=2, seed=UNSEEN_TASK_SEED,
                     name="MAPPO")
    assert measured(tests[0]) == measured({**again.to_dict(), "pibt_shield": False})
