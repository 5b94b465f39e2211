"""Experiments: metric definitions on hand-made progress files, run folders and resume logic,
the report and claims on hand-made runs, and the smoke sweep end to end (local, and Ray when
it is installed)."""

import csv
import importlib.util
import io
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from scipy.stats import ttest_ind

from sb3_agv.cli import main as cli_main
from sb3_agv.experiments import (
    PROGRESS_COLUMNS,
    BackendUnavailable,
    RunConflictError,
    RunSpec,
    SweepPlan,
    build_report,
    episodes_to_success,
    final_reward,
    get_plan,
    global_average_reward,
    mcnemar_p_value,
    mean_std,
    plan_sweep,
    read_progress,
    rolling_rate,
    run_status,
    run_sweep,
    training_metrics,
    welch_p_value,
)
from sb3_agv.experiments.plans import (
    LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP,
    LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP,
    MEASURED_EPISODES,
    RANDOM_TASK_RUN_CPU_SECONDS,
    RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP,
    RUN_CPU_SECONDS,
    SHIELDED_TEST_SECONDS_PER_AGV_STEP,
    estimate_sweep,
    one_shot_test_seconds,
    run_cpu_seconds,
    training_cpu_seconds,
)
from sb3_agv.experiments.runs import COMPLETE_FILE, CONFIG_FILE, load_run, upgrade_evaluation, write_run_files
from sb3_agv.methods import get_method


# ----------------------------------------------------------------------------- helpers
def write_progress(path, rewards, success, loss=None, epsilon=None, queries=None):
    """A progress.csv with the given per-episode columns (others filled plainly)."""
    n = len(rewards)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=PROGRESS_COLUMNS)
        writer.writeheader()
        for i in range(n):
            writer.writerow(
                {
                    "episode": i + 1,
                    "team_reward": rewards[i],
                    "success": int(success[i]),
                    "arrivals": 5 if success[i] else 3,
                    "length": 20,
                    "epsilon": "" if epsilon is None else epsilon[i],
                    "loss": "" if loss is None or math.isnan(loss[i]) else loss[i],
                    "oracle_queries": 0 if queries is None else queries[i],
                    "wall_time": 0.5 * (i + 1),
                }
            )


def make_run(root, layout, method, seed, *, rewards=None, success=None, evaluation=None, complete=True, episodes=None):
    """A run folder as a sweep writes it, from hand-made numbers (``eval.json`` in the old
    format, without ``stuck_rate``, unless ``evaluation`` gives it)."""
    trained = get_method(method).learned
    episodes = (episodes or len(rewards)) if trained else 0
    spec = RunSpec(layout, method, seed, episodes)
    folder = root / spec.relative_path
    folder.mkdir(parents=True)
    (folder / CONFIG_FILE).write_text(json.dumps(spec.to_dict()))
    if trained:
        write_progress(folder / "progress.csv", rewards, success, epsilon=np.linspace(1, 0.9, len(rewards)))
    metrics = {
        "success_rate": 1.0, "arrival_rate": 1.0, "collision_rate": 0.0, "deadlock_rate": 0.0,
        "makespan": 22.0, "executed_collisions": 0,
    }
    metrics.update(evaluation or {})
    (folder / "eval.json").write_text(json.dumps(metrics))
    (folder / "rollout.json").write_text(
        json.dumps({"starts": [[0, 0], [0, 1]], "goals": [[1, 0], [1, 1]], "paths": [[[0, 0], [1, 0]], [[0, 1], [1, 1]]]})
    )
    if complete:
        (folder / COMPLETE_FILE).write_text("{}")
    return folder


# ----------------------------------------------------------------------------- metrics
def test_metric_definitions_on_a_hand_made_progress_file(tmp_path):
    # Rewards 1..250; no success in the first 100 episodes, then every episode succeeds: the
    # window ending at episode e holds e - 100 successes, so 90 of 100 first at episode 190.
    rewards = np.arange(1, 251, dtype=float)
    success = np.r_[np.zeros(100), np.ones(150)]
    loss = np.r_[np.full(10, np.nan), np.ones(240)]
    path = tmp_path / "progress.csv"
    write_progress(path, rewards, success, loss=loss, queries=np.full(250, 7))
    progress = read_progress(path)
    assert np.isnan(progress["loss"][:10]).all() and progress["loss"][10] == 1.0
    metrics = training_metrics(progress)
    assert metrics.global_average_reward == pytest.approx(125.5)
    assert metrics.final_reward == pytest.approx(np.mean(np.arange(151, 251)))
    assert metrics.episodes_to_90 == 190
    assert metrics.final_success_rate == 1.0
    assert metrics.n_episodes == 250
    assert metrics.training_seconds == pytest.approx(125.0)
    assert metrics.oracle_queries == 7 * 250


def test_episodes_to_success_window_edges():
    assert episodes_to_success(np.ones(100)) == 100  # the earliest possible answer: a full window
    assert episodes_to_success(np.ones(99)) is None  # the window is never full
    exactly = np.r_[np.zeros(10), np.ones(90)]  # 90 of 100, exactly the threshold
    assert episodes_to_success(exactly) == 100
    assert episodes_to_success(np.r_[np.zeros(11), np.ones(89)]) is None
    # A window of 10 at threshold 0.5: episodes 1-4 fail, 5-10 succeed -> 6 of 10 at episode 10,
    # but 5 of 10 already at... the window ending at 10 is the first full one.
    assert episodes_to_success(np.r_[np.zeros(4), np.ones(6)], threshold=0.5, window=10) == 10
    assert episodes_to_success(np.r_[np.zeros(15), np.ones(5)], threshold=0.5, window=10) == 20
    with pytest.raises(ValueError, match="threshold"):
        episodes_to_success(np.ones(5), threshold=0.0)


def test_final_reward_of_a_short_run_averages_every_episode():
    assert final_reward([1.0, 2.0, 6.0]) == pytest.approx(3.0)
    assert final_reward(np.arange(200.0)) == pytest.approx(np.mean(np.arange(100.0, 200.0)))
    assert global_average_reward([1.0, 2.0, 6.0]) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="empty"):
        global_average_reward([])


def test_rolling_rate_is_a_trailing_mean_with_a_growing_start():
    np.testing.assert_allclose(rolling_rate([1, 0, 1, 1], window=2), [1.0, 0.5, 0.5, 1.0])


def test_statistics_mean_std_and_welch():
    assert mean_std([1.0, 2.0, 3.0]) == pytest.approx((2.0, 1.0))  # sample std
    assert mean_std([4.0]) == (4.0, 0.0)
    a, b = [55.0, 56.2, 54.9, 57.1, 55.7], [61.3, 60.8, 61.9, 61.0, 61.5]
    assert welch_p_value(a, b) == pytest.approx(ttest_ind(a, b, equal_var=False).pvalue)
    assert welch_p_value([1.0], [2.0, 3.0]) is None
    assert welch_p_value([2.0, 2.0], [2.0, 2.0]) == 1.0
    assert welch_p_value([1.0, 1.0], [2.0, 2.0]) == 0.0


def test_mcnemar_counts_only_the_tasks_one_fleet_alone_solves():
    # 10 tasks both solve, 8 only ours, 1 only theirs, 1 neither: the binomial test of 8 of 9
    ours = [True] * 10 + [True] * 8 + [False] + [False]
    theirs = [True] * 10 + [False] * 8 + [True] + [False]
    assert mcnemar_p_value(ours, theirs) == pytest.approx(2 * 10 / 2**9)  # (1 + 9) / 2**9, both tails
    assert mcnemar_p_value(theirs, ours) == mcnemar_p_value(ours, theirs)
    assert mcnemar_p_value([True, False], [True, False]) == 1.0  # no discordant task
    with pytest.raises(ValueError, match="same tasks: 2 results against 3"):
        mcnemar_p_value([True, False], [True, False, True])


def test_read_progress_names_bad_files(tmp_path):
    missing = tmp_path / "missing.csv"
    missing.write_text("episode,team_reward\n1,2\n")
    with pytest.raises(ValueError, match="lacks column"):
        read_progress(missing)
    bad = tmp_path / "bad.csv"
    write_progress(bad, [1.0, 2.0], [0, 1])
    bad.write_text(bad.read_text().replace("\n2,2.0", "\n2,lots"))
    with pytest.raises(ValueError, match="line 3.*team_reward"):
        read_progress(bad)


def test_p_values_are_shown_in_two_digits_and_an_underflow_is_not_shown_as_zero():
    from sb3_agv.experiments.formatting import format_p

    assert [format_p(p) for p in (0.41, 3.2e-05, 0.0, None)] == ["0.41", "3.2e-05", "< 1e-300", "n/a"]


def test_progress_files_written_before_the_deliveries_column_read_as_empty_deliveries(tmp_path):
    old = tmp_path / "old.csv"
    write_progress(old, [1.0, 2.0], [0, 1])
    lines = old.read_text().splitlines()
    old.write_text("\n".join(line.rsplit(",", 1)[0] for line in lines) + "\n")  # drop the last column
    assert "deliveries" not in old.read_text()
    progress = read_progress(old)
    assert np.isnan(progress["deliveries"]).all() and list(progress["team_reward"]) == [1.0, 2.0]


# ----------------------------------------------------------------------------- runs
def test_run_spec_validation_and_round_trip():
    spec = RunSpec("large", "astar-qmix", 3, 2000, hyperparameters={"learning_rate": 1e-5})
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    assert str(spec.relative_path) == "large/astar-qmix/seed_3"
    with pytest.raises(ValueError, match="unknown method"):
        RunSpec("simple", "dqn", 0, 10)
    with pytest.raises(ValueError, match="unknown layout"):
        RunSpec("tiny", "qmix", 0, 10)
    with pytest.raises(ValueError, match="training episodes"):
        RunSpec("simple", "qmix", 0, 0)
    with pytest.raises(ValueError, match="training episodes"):
        RunSpec("simple", "cbs", 0, 10)
    with pytest.raises(ValueError, match="JSON"):
        RunSpec("simple", "qmix", 0, 10, hyperparameters={"device": object()})
    tupled = RunSpec("simple", "qmix", 0, 10, hyperparameters={"policy_kwargs": {"net_arch": (64, 64)}})
    assert RunSpec.from_dict(json.loads(json.dumps(tupled.to_dict()))) == tupled


def test_sweep_plans_follow_the_paper():
    paper = get_plan("paper")
    runs = paper.runs()
    learned = [r for r in runs if r.is_trained]
    assert len(learned) == 4 * 6 * 5 and all(r.episodes == 2000 for r in learned)
    assert len([r for r in runs if r.is_planner]) == 4 * 2
    controls = [r for r in runs if r.method == "astar-greedy"]
    assert len(controls) == 4 * 5 and all(r.episodes == 0 and not r.is_planner for r in controls)
    assert {r.seed for r in controls} == {0, 1, 2, 3, 4}
    assert all(r.env_kwargs == {"on_target": "stay", "max_steps": 100} for r in runs)  # AGVs park; 100-step episodes
    assert "astar-greedy" in get_plan("smoke").methods
    rates = {(r.layout, r.method): r.hyperparameters.get("learning_rate") for r in learned}
    # 1e-4 everywhere: the paper's 1e-5 on large and congested does not learn (QMIX_LEARNING_RATE)
    assert rates[("simple", "astar-qmix")] == 1e-4 and rates[("large", "qmix")] == 1e-4
    assert rates[("congested", "vdn")] == 1e-4 and rates[("congested", "mappo")] is None
    with pytest.raises(ValueError, match="unknown sweep plan"):
        get_plan("huge")
    with pytest.raises(ValueError, match="unknown method"):
        paper.runs(methods=["qmix", "dqn"])


def test_run_status_and_resume_rules(tmp_path):
    spec = RunSpec("simple", "qmix", 0, 3)
    folder = tmp_path / spec.relative_path
    assert run_status(folder, spec) == "missing"
    folder.mkdir(parents=True)
    (folder / CONFIG_FILE).write_text(json.dumps(spec.to_dict()))
    assert run_status(folder, spec) == "interrupted"
    (folder / COMPLETE_FILE).write_text("{}")
    assert run_status(folder, spec) == "complete"
    with pytest.raises(RunConflictError, match="another output folder"):
        run_status(folder, RunSpec("simple", "qmix", 0, 5))


def test_write_run_files_puts_the_marker_last(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "stale.txt").write_text("from an interrupted run")
    write_run_files(folder, {COMPLETE_FILE: b"{}", "config.json": b"{}", "eval.json": b"{}"})
    assert sorted(p.name for p in folder.iterdir()) == ["complete.json", "config.json", "eval.json"]
    newest = max(folder.iterdir(), key=lambda p: p.stat().st_mtime_ns)
    assert newest.name == COMPLETE_FILE
    with pytest.raises(ValueError, match="completion marker"):
        write_run_files(folder, {"config.json": b"{}"})
    with pytest.raises(ValueError, match="plain file name"):
        write_run_files(folder, {COMPLETE_FILE: b"{}", "../escape": b""})


def test_plan_env_options_reach_every_run_and_are_recorded(tmp_path):
    plan = SweepPlan(name="stay", description="parked AGVs", layouts=("simple",), methods=("qmix", "cbs", "astar-greedy"),
                     seeds=(0, 1), episodes=3, eval_episodes=1, hyperparameters=lambda layout, method: {},
                     env_kwargs={"on_target": "finish"})
    runs = plan.runs()
    assert len(runs) == 2 + 1 + 2 and all(r.env_kwargs == {"on_target": "finish"} for r in runs)
    spec = runs[0]
    assert spec.to_dict()["env_kwargs"] == {"on_target": "finish"} and RunSpec.from_dict(spec.to_dict()) == spec
    # A config written before plans had env options reads as the env's defaults.
    old = {k: v for k, v in spec.to_dict().items() if k != "env_kwargs"}
    assert RunSpec.from_dict(old).env_kwargs == {}
    with pytest.raises(ValueError, match="unknown env option"):
        RunSpec("simple", "qmix", 0, 3, env_kwargs={"seed": 3})  # the run's own seed is not a plan option
    with pytest.raises(ValueError, match="takes 0 training episodes"):
        RunSpec("simple", "astar-greedy", 0, 5)
    # A complete run made with other env options is a conflict, named as such.
    folder = tmp_path / spec.relative_path
    folder.mkdir(parents=True)
    (folder / CONFIG_FILE).write_text(json.dumps(RunSpec("simple", "qmix", 0, 3).to_dict()))
    (folder / COMPLETE_FILE).write_text("{}")
    with pytest.raises(RunConflictError, match="other env_kwargs"):
        run_status(folder, spec)


def test_a_run_made_on_another_task_is_a_conflict(tmp_path):
    spec = RunSpec("simple", "cbs", 0, 0)
    folder = make_run(tmp_path, "simple", "cbs", 0)  # its rollout.json holds a made-up task
    with pytest.raises(RunConflictError, match="another task"):
        run_status(folder, spec)
    from sb3_agv.envs import make_env

    env = make_env("simple")
    env.reset()
    rollout = {"starts": [list(c) for c in env.starts], "goals": [list(c) for c in env.goals], "paths": []}
    (folder / "rollout.json").write_text(json.dumps(rollout))
    assert run_status(folder, spec) == "complete"


def test_cost_table_and_sweep_estimate():
    paper = get_plan("paper")
    qmix_simple = RunSpec("simple", "qmix", 0, 2000)
    assert run_cpu_seconds(qmix_simple) == RUN_CPU_SECONDS[("simple", "qmix")]
    assert run_cpu_seconds(RunSpec("simple", "vdn", 0, 1000)) == RUN_CPU_SECONDS[("simple", "qmix")] / 2
    assert run_cpu_seconds(RunSpec("simple", "mappo", 0, 2000)) == RUN_CPU_SECONDS[("simple", "mappo")]
    assert run_cpu_seconds(RunSpec("congested", "cbs", 0, 0)) == run_cpu_seconds(RunSpec("large", "astar-greedy", 3, 0))
    # on random tasks an untrained run's 100 test tasks cost what its kind costs per AGV-step, with
    # 16 AGVs and then with 32
    random_tasks = {run.method: run for run in get_plan("random-tasks").runs(["congested"], seeds=[0])}
    assert run_cpu_seconds(random_tasks["cbs"]) == pytest.approx(100 * 100 * (16 + 32) * RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP["planner"])
    assert run_cpu_seconds(random_tasks["cbs"]) > run_cpu_seconds(random_tasks["astar-greedy"]) > run_cpu_seconds(
        random_tasks["pibt"]) > run_cpu_seconds(RunSpec("congested", "cbs", 0, 0))
    # LaCAM costs rates of its own on the static distances and around the parked AGVs
    assert run_cpu_seconds(random_tasks["lacam"]) == pytest.approx(100 * 100 * (16 + 32) * LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP)
    around = {method: replace(run, env_kwargs={**run.env_kwargs, "distance_map": "parked"})
              for method, run in random_tasks.items()}
    assert run_cpu_seconds(around["lacam"]) == pytest.approx(100 * 100 * (16 + 32) * LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP)
    assert run_cpu_seconds(around["cbs"]) == run_cpu_seconds(random_tasks["cbs"])
    # a learned random-task run costs the random-task table's rate, scaled to its fleet, and its
    # further tests (shielded, 32 AGVs as they are and shielded) their AGV-steps
    learned = random_tasks["astar-qmix"]
    tests = one_shot_test_seconds(learned, learned.one_shot_tests[1:])
    assert tests == pytest.approx(100 * 100 * ((16 + 32) * SHIELDED_TEST_SECONDS_PER_AGV_STEP["qmix"]
                                               + 32 * RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP["qmix"]))
    # MAPPO's tests cost its family's rates, as they are and through the shield
    mappo = random_tasks["astar-mappo"]
    assert one_shot_test_seconds(mappo, mappo.one_shot_tests[1:]) == pytest.approx(100 * 100 * (
        (16 + 32) * SHIELDED_TEST_SECONDS_PER_AGV_STEP["mappo"] + 32 * RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP["mappo"]))
    training = RANDOM_TASK_RUN_CPU_SECONDS[("congested", "qmix")] * learned.episodes / MEASURED_EPISODES
    assert run_cpu_seconds(learned) == pytest.approx(training + tests)
    double = replace(learned, env_kwargs={**learned.env_kwargs, "n_agents": 32}, test_fleets=(64,))
    assert run_cpu_seconds(double) == pytest.approx(2 * training + 2 * tests)
    # MAPPO's training grows with a quarter of its fleet alone (measured: 1.25x for twice the AGVs)
    mappo = random_tasks["mappo"]
    mappo_training = RANDOM_TASK_RUN_CPU_SECONDS[("congested", "mappo")] * mappo.episodes / MEASURED_EPISODES
    assert training_cpu_seconds(RANDOM_TASK_RUN_CPU_SECONDS, mappo) == pytest.approx(mappo_training)
    doubled = replace(mappo, env_kwargs={**mappo.env_kwargs, "n_agents": 32}, test_fleets=(64,))
    assert training_cpu_seconds(RANDOM_TASK_RUN_CPU_SECONDS, doubled) == pytest.approx(1.25 * mappo_training)
    # a re-test costs the tests its run lacks
    assert run_cpu_seconds(learned, retest_of=replace(learned, test_fleets=())) == pytest.approx(
        one_shot_test_seconds(learned, [("congested", 32, False), ("congested", 32, True)]))
    one = RUN_CPU_SECONDS[("simple", "qmix")]
    cpu, wall = estimate_sweep([qmix_simple] * 4, workers=2, cores=2)
    assert cpu == 4 * one and wall == 2 * one
    assert estimate_sweep([qmix_simple] * 4, workers=4, cores=2)[1] == 2 * one  # 4 workers share 2 cores
    cpu, wall = estimate_sweep(paper.runs(), workers=1, cores=1)
    assert wall == cpu > 10 * 3600
    with pytest.raises(ValueError, match="workers"):
        estimate_sweep([qmix_simple], workers=0)


def test_old_eval_files_read_in_the_paper_definitions():
    old = {"success_rate": 0.0, "arrival_rate": 0.75, "collision_rate": 0.25, "deadlock_rate": 0.125}
    upgraded = upgrade_evaluation(old)
    assert upgraded["legacy_metrics"] and upgraded["stuck_rate"] == 0.125  # what the old deadlock measured
    assert upgraded["deadlock_rate"] == 0.25 and upgraded["intervention_rate"] is None
    assert upgraded["collision_rate"] == 0.25  # already the paper's per-AGV rate
    new = {**old, "deadlock_rate": 0.25, "stuck_rate": 0.125, "intervention_rate": 0.01}
    assert upgrade_evaluation(new) == {**new, "legacy_metrics": False}


# ----------------------------------------------------------------------------- report on hand-made runs
@pytest.fixture
def hand_made_sweep(tmp_path):
    """simple: QMIX reaches 90% success at episodes 150/160/170, A*-QMIX at 110/115/120, with
    rewards 10 higher; CBS solves it; one interrupted A*-QMIX run."""
    root = tmp_path / "runs"
    n = 200
    for seed, (q_first, a_first) in enumerate([(150, 110), (160, 115), (170, 120)]):
        # Success from episode first - 89 on: the window reaches 90 successes at episode `first`.
        q_success = np.arange(1, n + 1) >= q_first - 89
        a_success = np.arange(1, n + 1) >= a_first - 89
        make_run(root, "simple", "qmix", seed, rewards=np.full(n, 50.0 + seed), success=q_success,
                 evaluation={"makespan": 24.0 + seed})
        make_run(root, "simple", "astar-qmix", seed, rewards=np.full(n, 60.0 + seed), success=a_success)
    make_run(root, "simple", "cbs", 0, evaluation={"makespan": 22.0})
    make_run(root, "simple", "astar-qmix", 9, rewards=np.zeros(5), success=np.zeros(5), complete=False)
    return root


def test_report_tables_on_hand_made_runs(hand_made_sweep):
    report = build_report(hand_made_sweep)
    assert len(report.records) == 7 and len(report.interrupted) == 1
    rows = {r["method"]: r for r in report.training}
    a, q = rows["astar-qmix"], rows["qmix"]
    assert q["episodes_to_90_mean"] == pytest.approx(160.0) and a["episodes_to_90_mean"] == pytest.approx(115.0)
    assert a["reached_90"] == 3 and a["seeds"] == 3
    assert a["global_average_reward_mean"] == pytest.approx(61.0) and a["global_average_reward_std"] == pytest.approx(1.0)
    expected = ttest_ind([60.0, 61.0, 62.0], [50.0, 51.0, 52.0], equal_var=False).pvalue
    assert a["p_global_average_reward"] == pytest.approx(expected)
    assert a["p_episodes_to_90"] == pytest.approx(ttest_ind([110, 115, 120], [150, 160, 170], equal_var=False).pvalue)
    assert q["p_global_average_reward"] is None
    table2 = {r["method"]: r for r in report.table2}
    assert table2["qmix"]["path_length_mean"] == pytest.approx(25.0) and table2["qmix"]["path_length_std"] == pytest.approx(1.0)
    assert table2["qmix"]["training_time_s"] == pytest.approx(100.0)
    assert "cbs" not in table2
    table3 = {r["method"]: r for r in report.table3}
    assert list(table3) == ["astar-qmix", "qmix", "cbs"]
    claims = {c.statement: c for c in report.claims}
    reward = next(c for s, c in claims.items() if s.startswith("A*-QMIX has a higher global average reward"))
    assert reward.verdict == "supported" and "+19.6%" in reward.evidence
    milestone = next(c for s, c in claims.items() if s.startswith("A*-QMIX (Full) reaches 90%"))
    assert milestone.verdict == "supported" and "45 episodes earlier" in milestone.evidence
    selection = next(c for s, c in claims.items() if s.startswith("A*-Guided Selection only reaches"))
    assert selection.verdict == "not tested"
    near_optimal = next(c for s, c in claims.items() if "as short as CBS" in s)
    assert near_optimal.verdict == "supported"
    safety = next(c for c in report.claims if c.layout == "all")
    assert safety.verdict == "supported"


def test_claims_say_not_supported_when_the_runs_disagree(tmp_path):
    root = tmp_path / "runs"
    for seed in range(3):
        make_run(root, "large", "qmix", seed, rewards=np.full(150, 80.0 + seed), success=np.ones(150))
        make_run(root, "large", "astar-qmix", seed, rewards=np.full(150, 40.0 + seed), success=np.zeros(150),
                 evaluation={"success_rate": 0.0, "arrival_rate": 0.5, "deadlock_rate": 0.5, "makespan": None})
    report = build_report(root)
    verdicts = {c.statement.split(" on ")[0]: c for c in report.claims}
    assert verdicts["A*-QMIX has a higher global average reward than QMIX"].verdict == "not supported"
    assert verdicts["A*-QMIX (Full) reaches 90% training success earlier than QMIX"].verdict == "not supported"
    assert next(r for r in report.table2 if r["method"] == "astar-qmix")["path_length_mean"] is None


def test_the_report_says_whether_learning_beats_the_no_learning_control(tmp_path):
    root = tmp_path / "runs"
    new_format = {"stuck_rate": 0.05, "intervention_rate": 0.01}
    for seed in range(2):
        make_run(root, "simple", "qmix", seed, rewards=np.full(150, 50.0), success=np.ones(150), evaluation={"makespan": 24.0})
        make_run(root, "simple", "astar-qmix", seed, rewards=np.full(150, 60.0), success=np.ones(150))
        make_run(root, "simple", "astar-greedy", seed, evaluation={"makespan": 22.0, **new_format})
        make_run(root, "large", "astar-qmix", seed, rewards=np.full(150, 60.0), success=np.ones(150),
                 evaluation={"makespan": 19.0})
        make_run(root, "large", "astar-greedy", seed, evaluation={
            "success_rate": 0.0, "arrival_rate": 0.9, "deadlock_rate": 0.1, "makespan": None, **new_format})
    report = build_report(root)
    beats = {(r["layout"], r["method"]): r["beats_control"] for r in report.control}
    # Equal success and arrival: only a shorter path beats the control (QMIX's is longer, A*-QMIX's equal).
    assert beats == {("simple", "qmix"): False, ("simple", "astar-qmix"): False, ("large", "astar-qmix"): True}
    claims = {c.layout: c for c in report.claims if "no-learning" in c.statement}
    assert claims["simple"].verdict == "not supported" and claims["large"].verdict == "supported"
    assert "learning beats the no-learning control on simple: QMIX no, A*-QMIX (Full) no" in claims["simple"].evidence
    control = next(r for r in report.table2 if r["method"] == "astar-greedy" and r["layout"] == "large")
    assert control["training_time_s"] is None and control["astar_calls"] is None  # not trained
    assert control["deadlock_rate"] == pytest.approx(0.1) and control["stuck_rate"] == pytest.approx(0.05)
    qmix = next(r for r in report.table2 if r["method"] == "qmix")
    assert qmix["intervention_rate"] is None and qmix["stuck_rate"] == 0.0  # an old eval.json: not measured
    out = tmp_path / "report"
    write_report_files = cli_main(["report", str(root), "--out", str(out), "--no-figures"])
    assert write_report_files == 0
    text = (out / "report.md").read_text()
    assert "## Learned methods against the no-learning control" in text
    assert "- learning beats the no-learning control on large: A*-QMIX (Full) yes" in text
    table2 = (out / "table2.md").read_text()
    assert "A*-greedy (no learning)" in table2 and "N/A" in table2 and "Deadlock: AGVs that did not arrive" in table2
    assert "A*-greedy (no learning)" in (out / "table3.md").read_text()
    assert (out / "control.csv").read_text().startswith("layout,method,label,beats_control")


def test_report_files_and_cli(hand_made_sweep, tmp_path):
    out = tmp_path / "report"
    assert cli_main(["report", str(hand_made_sweep), "--out", str(out)]) == 0
    for name in ("training_metrics", "table2", "table3"):
        assert (out / f"{name}.md").read_text().count("|") > 10
    with open(out / "table2.csv") as handle:
        header = next(csv.reader(handle))
    assert {"success_rate", "arrival_rate", "collision_rate", "deadlock_rate", "stuck_rate", "intervention_rate",
            "path_length_mean", "path_length_std", "training_time_s", "astar_calls"} <= set(header)
    with open(out / "training_metrics.csv") as handle:
        header = next(csv.reader(handle))
    assert {"global_average_reward_mean", "final_reward_mean", "episodes_to_90_mean", "p_global_average_reward",
            "p_episodes_to_90"} <= set(header)
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures == ["comparison_simple.png", "layouts.png", "routes_simple_astar-qmix.png", "routes_simple_cbs.png",
                       "routes_simple_qmix.png", "training_simple.png"]
    assert all((out / "figures" / name).stat().st_size > 10_000 for name in figures)
    text = (out / "report.md").read_text()
    assert "SUPPORTED" in text and "![training_simple](figures/training_simple.png)" in text


# ----------------------------------------------------------------------------- the smoke sweep, end to end
def _quiet_console():
    return Console(file=io.StringIO(), width=120)


def _without_wall_times(evaluation):
    """An eval.json without its wall times (the one thing that differs between equal runs)."""
    kept = {k: v for k, v in evaluation.items() if k != "wall_time"}
    kept["episodes"] = [{k: v for k, v in e.items() if k != "wall_time"} for e in evaluation["episodes"]]
    return kept


def _progress_without_wall_time(folder):
    progress = read_progress(folder / "progress.csv")
    return {name: values for name, values in progress.items() if name != "wall_time"}


#: Seed 0 of every method of the smoke plan (the second seed only doubles the time).
SMOKE_SEEDS = [0]
SMOKE_RUNS = 6 + 2 + 1  # learned methods, planners, the control


@pytest.fixture(scope="module")
def smoke_sweep(tmp_path_factory):
    """The smoke plan for seed 0, run once for the tests below (2 workers)."""
    root = tmp_path_factory.mktemp("smoke") / "runs"
    result = run_sweep("smoke", root, workers=2, seeds=SMOKE_SEEDS, console=_quiet_console())
    return root, result


def test_smoke_sweep_writes_every_run(smoke_sweep):
    root, result = smoke_sweep
    assert not result.failed, result.failed
    planned = plan_sweep("smoke", root, seeds=SMOKE_SEEDS)
    assert len(result.completed) == len(planned) == SMOKE_RUNS
    assert all(run.status == "complete" for run in planned)
    for run in planned:
        files = {p.name for p in run.folder.iterdir()}
        expected = {"config.json", "eval.json", "rollout.json", "complete.json"}
        if run.spec.is_trained:
            expected |= {"progress.csv", "model.zip"}
            progress = read_progress(run.folder / "progress.csv")
            assert len(progress["episode"]) == run.spec.episodes
            assert np.isfinite(progress["team_reward"]).all()
        assert expected <= files, (run.folder, files)
        evaluation = json.loads((run.folder / "eval.json").read_text())
        assert 0.0 <= evaluation["success_rate"] <= 1.0
        rollout = json.loads((run.folder / "rollout.json").read_text())
        assert len(rollout["paths"]) == 5 and rollout["paths"][0][0] == rollout["starts"][0]
    # The planners' replayed plans reach every goal.
    cbs = json.loads((root / "simple" / "cbs" / "seed_0" / "eval.json").read_text())
    assert cbs["success_rate"] == 1.0
    # The control is tested like a learned method but was never trained; its own lookups count.
    control = load_run(root / "simple" / "astar-greedy" / "seed_0")
    assert control.progress is None and not control.evaluation["legacy_metrics"] and control.evaluation["oracle_queries"] > 0
    assert json.loads((control.folder / "config.json").read_text())["env_kwargs"] == {"on_target": "stay", "max_steps": 100}


def test_interrupted_and_missing_runs_are_redone_with_the_same_result(smoke_sweep):
    root, _ = smoke_sweep
    interrupted = root / "simple" / "astar-qmix" / "seed_0"
    removed = root / "simple" / "lacam" / "seed_0"
    progress_before = _progress_without_wall_time(interrupted)
    eval_before = {f: _without_wall_times(json.loads((f / "eval.json").read_text())) for f in (interrupted, removed)}
    # A killed run: its marker was never written and its progress file stops early.
    (interrupted / "complete.json").unlink()
    (interrupted / "progress.csv").write_text((interrupted / "progress.csv").read_text().splitlines()[0] + "\n")
    shutil.rmtree(removed)
    assert run_status(interrupted) == "interrupted" and run_status(removed) == "missing"
    display = io.StringIO()
    terminal = Console(file=display, width=120, force_terminal=True)  # the live progress bar
    result = run_sweep("smoke", root, workers=2, seeds=SMOKE_SEEDS, console=terminal)
    assert "done, " in display.getvalue() and " left" in display.getvalue()
    assert sorted(result.completed) == sorted([interrupted, removed])
    assert len(result.skipped) == SMOKE_RUNS - 2
    progress_after = _progress_without_wall_time(interrupted)
    for name, values in progress_before.items():
        np.testing.assert_array_equal(progress_after[name], values, err_msg=name)
    for folder, evaluation in eval_before.items():
        assert _without_wall_times(json.loads((folder / "eval.json").read_text())) == evaluation


def test_report_of_the_smoke_sweep(smoke_sweep, tmp_path):
    root, _ = smoke_sweep
    out = tmp_path / "report"
    assert cli_main(["report", str(root), "--out", str(out)]) == 0
    with open(out / "table3.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert {row["method"] for row in rows} == {"qmix", "astar-reward", "astar-selection", "astar-qmix", "vdn", "mappo", "cbs",
                                               "lacam", "astar-greedy"}
    assert {"success_rate", "path_length_mean", "path_length_std"} <= set(rows[0])
    with open(out / "table2.csv") as handle:
        assert len(list(csv.DictReader(handle))) == 6 + 1
    with open(out / "control.csv") as handle:
        assert len(list(csv.DictReader(handle))) == 6
    figures = {p.name for p in (out / "figures").glob("*.png")}
    assert {"layouts.png", "training_simple.png", "comparison_simple.png", "routes_simple_cbs.png",
            "routes_simple_astar-qmix.png", "routes_simple_mappo.png"} <= figures
    claims = (out / "claims.md").read_text()
    assert "not tested" in claims.lower() or "supported" in claims.lower()


def test_sweep_dry_run_lists_the_plan(smoke_sweep, capsys):
    root, _ = smoke_sweep
    assert cli_main(["sweep", "--preset", "smoke", "--out", str(root), "--dry-run", "--methods", "cbs", "qmix"]) == 0
    out = " ".join(capsys.readouterr().out.split())  # rich wraps lines
    assert "complete" in out and "missing" in out  # qmix seed 1 was never run
    assert "estimate, all runs (3)" in out and "estimate, runs left (1)" in out and "CPU time" in out
    assert "RUN_CPU_SECONDS" in out


def test_sweep_env_options_reach_every_run_and_bad_ones_are_named(tmp_path, capsys):
    args = ["sweep", "--preset", "smoke", "--out", str(tmp_path), "--dry-run", "--methods", "astar-qmix"]
    assert cli_main([*args, "--env", "distance_map=parked", "max_steps=60"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "'distance_map': 'parked'" in out and "'max_steps': 60" in out and "'on_target': 'stay'" in out
    plan = get_plan("smoke").with_env_options({"distance_map": "parked", "max_steps": 60})
    assert all(run.env_kwargs["distance_map"] == "parked" and run.env_kwargs["max_steps"] == 60 for run in plan.runs())
    for bad, message in (("distance_map=parkd", "distance_map must be 'static' or 'parked'"),
                         ("distance_mapp=parked", "unknown env option"), ("parked", "KEY=VALUE"),
                         ("on_target=finish", "only on_target='stay' has")):
        extra = ["distance_map=parked"] if bad.startswith("on_target") else []
        assert cli_main([*args, "--env", bad, *extra]) == 2
        assert message in " ".join(capsys.readouterr().out.split())


def test_sweep_episodes_sets_the_budget_of_learned_runs_only(tmp_path, capsys):
    plan = get_plan("random-tasks").with_episodes(10000)
    by_method = {run.method: run.episodes for run in plan.runs(["large"], seeds=[0])}
    assert by_method == {"astar-qmix": 10000, "mappo": 10000, "astar-mappo": 10000, "cbs": 0, "lacam": 0, "pibt": 0,
                         "astar-greedy": 0}
    assert get_plan("random-tasks").runs(["large"], ["astar-qmix"], [0])[0].episodes == 4000  # the plan is unchanged
    args = ["sweep", "--preset", "random-tasks", "--out", str(tmp_path), "--dry-run", "--layouts", "large",
            "--methods", "astar-qmix", "cbs", "--seeds", "0"]
    assert cli_main([*args, "--episodes", "10000"]) == 0
    rows = [line.split("│")[1:5] for line in capsys.readouterr().out.splitlines() if "missing" in line]
    assert sorted((row[1].strip(), row[3].strip()) for row in rows) == [("astar-qmix", "10000"), ("cbs", "0")]
    assert cli_main([*args, "--episodes", "0"]) == 2
    assert "episodes must be >= 1, got 0" in capsys.readouterr().out


def test_sweep_set_overrides_the_settings_of_learned_runs_and_names_a_setting_a_method_lacks(tmp_path, capsys):
    plan = get_plan("paper").with_hyperparameters({"td_lambda": 0, "eta": 3})
    runs = {run.method: run.hyperparameters for run in plan.runs(["simple"], seeds=[0])}
    assert runs["astar-qmix"] == {"learning_rate": 1e-4, "td_lambda": 0, "eta": 3}
    assert runs["vdn"]["td_lambda"] == 0 and runs["cbs"] == {"time_limit": 60.0} and runs["astar-greedy"] == {}
    assert get_plan("paper").runs(["simple"], ["astar-qmix"], [0])[0].hyperparameters == {"learning_rate": 1e-4}
    args = ["sweep", "--preset", "paper", "--out", str(tmp_path), "--dry-run", "--layouts", "simple", "--seeds", "0"]
    assert cli_main([*args, "--methods", "qmix", "vdn", "cbs", "--set", "td_lambda=0"]) == 0
    capsys.readouterr()
    assert cli_main([*args, "--methods", "qmix", "mappo", "--set", "td_lambda=0"]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "mappo (MAPPO) takes no setting 'td_lambda'" in out and "gae_lambda" in out
    assert cli_main([*args, "--methods", "qmix", "--set", "td_lambd=0"]) == 2
    assert "qmix (QMIX) takes no setting 'td_lambd'" in " ".join(capsys.readouterr().out.split())
    assert cli_main([*args, "--methods", "qmix", "--set", "seed=3"]) == 2  # a run's seed is its own
    assert "takes no setting 'seed'" in " ".join(capsys.readouterr().out.split())
    assert cli_main([*args, "--methods", "qmix", "--set", "_init_setup_model=false"]) == 2  # SB3's own, not a setting
    out = " ".join(capsys.readouterr().out.split())
    assert "takes no setting '_init_setup_model'" in out and "_init_setup_model," not in out
    assert cli_main([*args, "--methods", "qmix", "--set", "td_lambda"]) == 2
    assert "--set takes KEY=VALUE pairs" in capsys.readouterr().out


@pytest.mark.slow
def test_the_whole_smoke_plan_with_the_command_line(tmp_path):
    root = tmp_path / "runs"
    assert cli_main(["sweep", "--preset", "smoke", "--out", str(root), "--workers", "2"]) == 0
    assert all(run.status == "complete" for run in plan_sweep("smoke", root))
    assert cli_main(["report", str(root)]) == 0
    with open(root / "report" / "training_metrics.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6 and all(row["seeds"] == "2" for row in rows)
    assert all(row["p_global_average_reward"] != "" for row in rows if row["method"] != "qmix")


def test_the_commands_refuse_mixed_settings_and_empty_folders(smoke_sweep, tmp_path, capsys):
    root, _ = smoke_sweep
    # The paper plan would redo the smoke runs with other budgets in the same folder.
    assert cli_main(["sweep", "--preset", "paper", "--out", str(root), "--layouts", "simple", "--methods", "cbs"]) == 2
    assert "another output folder" in " ".join(capsys.readouterr().out.split())  # rich wraps lines
    assert cli_main(["report", str(tmp_path)]) == 2
    assert "no complete run" in " ".join(capsys.readouterr().out.split())


def test_a_failing_run_is_reported_and_left_for_the_next_sweep(tmp_path):
    broken = SweepPlan(name="broken", description="a QMIX run that cannot start", layouts=("simple",), methods=("qmix",),
                    seeds=(0,), episodes=2, eval_episodes=1, hyperparameters=lambda layout, method: {"batch_size": 0})
    result = run_sweep(broken, tmp_path, console=_quiet_console())
    assert not result.completed and len(result.failed) == 1
    folder, error = result.failed[0]
    assert "batch_size" in error and "batch_size" in (folder / "error.log").read_text()
    assert run_status(folder) == "interrupted"


def test_the_default_worker_count_follows_the_cores(monkeypatch, tmp_path):
    from sb3_agv.experiments import sweep

    seen = []
    monkeypatch.setattr(sweep, "available_cores", lambda: 3)
    monkeypatch.setattr(sweep, "_drive", lambda runner, todo, workers, *rest: seen.append(workers))
    monkeypatch.setattr(sweep._LocalBackend, "close", lambda self: None)
    sweep.run_sweep("smoke", tmp_path, methods=["cbs"], console=_quiet_console())
    assert seen == [3]


def test_sweep_argument_errors(tmp_path):
    with pytest.raises(ValueError, match="workers"):
        run_sweep("smoke", tmp_path, workers=0)
    with pytest.raises(ValueError, match="backend"):
        run_sweep("smoke", tmp_path, backend="slurm")
    with pytest.raises(ValueError, match="ray_address needs"):
        run_sweep("smoke", tmp_path, ray_address="auto")


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="Ray is installed")
def test_ray_backend_without_ray_says_how_to_install_it(tmp_path, capsys):
    with pytest.raises(BackendUnavailable, match="pip install"):
        run_sweep("smoke", tmp_path, backend="ray", methods=["cbs"])
    assert cli_main(["sweep", "--preset", "smoke", "--out", str(tmp_path), "--backend", "ray", "--methods", "cbs"]) == 2
    assert "sb3-agv[distributed]" in " ".join(capsys.readouterr().out.split())


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install 'sb3-agv[distributed]')")
def test_ray_backend_gives_the_local_results(smoke_sweep, tmp_path):
    local_root, _ = smoke_sweep
    ray_root = tmp_path / "ray_runs"
    result = run_sweep("smoke", ray_root, workers=2, backend="ray", methods=["qmix", "astar-qmix", "cbs"], seeds=[0],
                       console=_quiet_console())
    assert not result.failed, result.failed
    assert len(result.completed) == 3
    for method in ("qmix", "astar-qmix"):
        local = _progress_without_wall_time(local_root / "simple" / method / "seed_0")
        remote = _progress_without_wall_time(ray_root / "simple" / method / "seed_0")
        for name in local:
            np.testing.assert_array_equal(remote[name], local[name], err_msg=f"{method} {name}")
    for method in ("qmix", "astar-qmix", "cbs"):
        local = json.loads((local_root / "simple" / method / "seed_0" / "eval.json").read_text())
        remote = json.loads((ray_root / "simple" / method / "seed_0" / "eval.json").read_text())
        assert _without_wall_times(local) == _without_wall_times(remote)


# ------------------------------------------------------------------ parked-distance sweeps
def test_parked_distance_plan_trains_and_tests_its_arms_around_parked_agvs(tmp_path):
    from sb3_agv.experiments.plans import PAPER_ENV, PARKED_DISTANCE_ENV, smoke_hyperparameters

    plan = get_plan("parked-distance")
    assert {r.method for r in plan.runs()} == {"astar-qmix", "astar-selection", "astar-reward", "astar-greedy"}
    assert all(r.env_kwargs == {**PAPER_ENV, "distance_map": "parked"} for r in plan.runs())
    assert {r.episodes for r in plan.runs() if r.is_trained} == {2000}
    small = SweepPlan(name="parked", description="", layouts=("congested",), methods=("astar-qmix", "astar-greedy"),
                      seeds=(0,), episodes=4, eval_episodes=1, hyperparameters=smoke_hyperparameters,
                      env_kwargs=PARKED_DISTANCE_ENV)
    assert not run_sweep(small, tmp_path, workers=1, console=_quiet_console()).failed
    run = tmp_path / "congested" / "astar-qmix" / "seed_0"
    assert json.loads((run / CONFIG_FILE).read_text())["env_kwargs"]["distance_map"] == "parked"
    assert load_run(run).evaluation is not None  # the greedy test drove the fleet with the env's state
    # Around parked AGVs the control solves congested (seed 0), which it fails on the static map.
    control = load_run(tmp_path / "congested" / "astar-greedy" / "seed_0").evaluation
    assert control["success_rate"] == 1.0


@pytest.mark.slow
def test_parked_distance_option_reproduces_the_probe_run_it_replaced(tmp_path):
    """The first 80 episodes (16 with gradient steps) of congested A*-QMIX seed 0 under the
    parked-distance plan, value for value as the probe that patched the library recorded them
    (docs/results/fidelity/parked_distance/both)."""
    import dataclasses

    from sb3_agv.experiments.worker import execute_run

    (spec,) = get_plan("parked-distance").runs(["congested"], ["astar-qmix"], [0])
    execute_run(dataclasses.replace(spec, episodes=80), tmp_path)
    probe = Path(__file__).parents[1] / "docs/results/fidelity/parked_distance/both/seed_0/progress.csv"
    with open(tmp_path / "progress.csv") as ours, open(probe) as recorded:
        ours, recorded = list(csv.DictReader(ours)), list(csv.DictReader(recorded))[:80]
    assert len(ours) == 80 and any(row["loss"] for row in ours)
    for row in (*ours, *recorded):
        del row["wall_time"]
    assert ours == recorded


# ------------------------------------------------------------------ random-task sweeps
def test_random_task_plan_tests_every_method_on_the_same_unseen_tasks(tmp_path, capsys):
    from sb3_agv.envs import make_env
    from sb3_agv.experiments.plans import RANDOM_TASK_ENV, RANDOM_TASK_EPISODES
    from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED
    from sb3_agv.experiments.unseen import build_unseen_report

    plan = get_plan("random-tasks")
    learned = [r for r in plan.runs() if r.is_trained]
    assert {r.method for r in learned} == {"astar-qmix", "mappo", "astar-mappo"}
    assert all(r.episodes == RANDOM_TASK_EPISODES for r in learned)
    assert all(r.env_kwargs == RANDOM_TASK_ENV and r.eval_episodes == 100 for r in plan.runs())
    assert [r.hyperparameters["time_limit"] for r in plan.runs() if r.is_planner][0] == 10.0
    small = SweepPlan(name="unseen", description="", layouts=("simple",), methods=("cbs", "lacam", "astar-greedy"),
                      seeds=(0, 1), episodes=0, eval_episodes=4, hyperparameters=lambda layout, method: {},
                      env_kwargs=RANDOM_TASK_ENV)
    root = tmp_path / "runs"
    assert not run_sweep(small, root, workers=1, console=_quiet_console()).failed
    # the last test task of every run is the one of reset seed UNSEEN_TASK_SEED + 3
    env = make_env("simple", **RANDOM_TASK_ENV)
    env.reset(seed=UNSEEN_TASK_SEED + 3)
    for folder in sorted(root.glob("simple/*/seed_*")):
        rollout = json.loads((folder / "rollout.json").read_text())
        assert rollout["starts"] == [list(c) for c in env.starts] and rollout["goals"] == [list(c) for c in env.goals]
    rows = {row["method"]: row for row in build_unseen_report(root).rows}
    assert rows["cbs"]["success"] == 1.0 and rows["cbs"]["soc_ratio"] == rows["cbs"]["makespan_ratio"] == 1.0
    assert rows["lacam"]["soc_ratio"] >= 1.0 and rows["lacam"]["tasks_vs_cbs"] == round(4 * rows["lacam"]["success"])
    control = rows["astar-greedy"]
    assert control["seeds"] == 2 and control["tasks_vs_cbs"] == round(8 * control["success"])
    assert control["soc_ratio"] is None or control["soc_ratio"] >= 1.0  # CBS is optimal in sum of costs
    assert cli_main(["report", str(root), "--out", str(tmp_path / "report")]) == 0
    text = (tmp_path / "report" / "unseen_tasks.md").read_text()
    assert "Fleets on tasks they never saw" in text and "| simple | CBS | 5 | 1 | 100.0% | 1.000 | 1.000 | 4 |" in text
    assert "Unseen tasks" in capsys.readouterr().out


def test_ratios_to_cbs_count_only_the_tasks_both_solved():
    from sb3_agv.experiments.unseen import ratios_to_reference

    def episode(success, makespan=None, soc=None):
        return {"success": success, "makespan": makespan, "sum_of_costs": soc}

    cbs = [episode(True, 10, 40), episode(True, 8, 30), episode(False)]
    seed_0 = [episode(True, 12, 44), episode(False), episode(True, 9, 50)]  # task 2: CBS failed, so it does not count
    seed_1 = [episode(True, 10, 40), episode(True, 10, 36), episode(False)]
    makespan, soc, pairs = ratios_to_reference([seed_0, seed_1], cbs)
    assert pairs == 3
    assert makespan == pytest.approx((12 + 10 + 10) / (10 + 10 + 8)) and soc == pytest.approx((44 + 40 + 36) / (40 + 40 + 30))
    assert ratios_to_reference([[episode(False)] * 3], cbs) == (None, None, 0)
    assert ratios_to_reference([seed_0], None) == (None, None, 0)


def _guided_random_task_plan() -> SweepPlan:
    """A*-QMIX and QMIX trained 4 episodes on random tasks of simple, tested on 3 unseen tasks, with CBS."""
    from sb3_agv.experiments.plans import RANDOM_TASK_ENV, smoke_hyperparameters

    return SweepPlan(name="guided", description="", layouts=("simple",), methods=("astar-qmix", "qmix", "cbs"),
                     seeds=(0,), episodes=4, eval_episodes=3, hyperparameters=smoke_hyperparameters,
                     env_kwargs=RANDOM_TASK_ENV)


@pytest.fixture(scope="module")
def guided_random_task_sweep(tmp_path_factory):
    """The runs of :func:`_guided_random_task_plan`."""
    root = tmp_path_factory.mktemp("guided") / "runs"
    assert not run_sweep(_guided_random_task_plan(), root, workers=1, console=_quiet_console()).failed
    return root


def test_eta_is_chosen_on_validation_tasks_after_the_test_and_the_run_is_tested_at_it(guided_random_task_sweep):
    from sb3_agv.experiments.eta_selection import select_eta, select_eta_below
    from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED

    root = guided_random_task_sweep
    run = root / "simple" / "astar-qmix" / "seed_0"
    without_wall_time = [{k: v for k, v in e.items() if k != "wall_time"} for e in load_run(run).evaluation["episodes"]]
    # at the trained eta alone the selection's test is the sweep's own test, task by task
    selection = select_eta(run, [0.1], validation_tasks=2)
    assert selection["eta"] == selection["training_eta"] == 0.1 and selection["first_validation_seed"] == UNSEEN_TASK_SEED + 3
    assert [{k: v for k, v in e.items() if k != "wall_time"} for e in selection["evaluation"]["episodes"]] == without_wall_time
    # G at eta 100 drives a barely trained network to the goals; without G it wanders
    [(folder, selection, made)] = select_eta_below(root, [100, 0], validation_tasks=4)
    assert folder == run and made and selection["etas"] == [0.0, 100.0]
    assert selection["validation_solved"][1] > selection["validation_solved"][0] and selection["eta"] == 100.0
    assert load_run(run).eta_selection == json.loads(json.dumps(selection))
    # the same settings keep the file; a tie goes to the smallest eta
    assert select_eta_below(root, [0, 100], validation_tasks=4)[0][2] is False
    tie = select_eta(run, [200, 100, 100.0], validation_tasks=4)
    assert tie["etas"] == [100.0, 200.0]  # the candidates, once each, in order
    assert tie["validation_solved"][0] < max(tie["validation_solved"]) or tie["eta"] == 100.0
    with pytest.raises(ValueError, match="qmix/seed_0 is not a complete random-task run of a guided method"):
        select_eta(root / "simple" / "qmix" / "seed_0", [0.1])
    with pytest.raises(ValueError, match="each >= 0"):
        select_eta(run, [-1.0])


def test_the_report_shows_the_test_at_the_validated_eta_as_a_second_row(guided_random_task_sweep, tmp_path, capsys,
                                                                         monkeypatch):
    from sb3_agv.experiments.eta_selection import select_eta, select_eta_below
    from sb3_agv.experiments.unseen import build_unseen_report

    root = tmp_path / "runs"
    shutil.copytree(guided_random_task_sweep, root)
    assert cli_main(["select-eta", str(root), "--etas", "0", "100", "--validation-tasks", "4"]) == 0
    assert "tasks solved: validation (4 per run)" in capsys.readouterr().out
    rows = build_unseen_report(root).rows
    [validated] = [row for row in rows if row["validated_eta"]]
    selection = load_run(root / "simple" / "astar-qmix" / "seed_0").eta_selection
    assert validated["method"] == "astar-qmix" and validated["label"] == f"A*-QMIX (Full), eta {selection['eta']:g} (validated)"
    assert validated["success"] == np.mean([e["success"] for e in selection["evaluation"]["episodes"]])
    assert [row["label"] for row in rows].count("QMIX") == 1  # an unguided method has no second row
    assert cli_main(["report", str(root), "--out", str(tmp_path / "report")]) == 0
    assert "(validated) | 5 | 1 |" in (tmp_path / "report" / "unseen_tasks.md").read_text()
    # a run whose model was not kept keeps its selection, and is listed without one for new settings
    run = root / "simple" / "astar-qmix" / "seed_0"
    (run / "model.zip").unlink()
    with pytest.raises(ValueError, match="seed_0 has no model.zip"):
        select_eta(run, [1])
    assert select_eta_below(root, [0, 100], validation_tasks=4)[0][1] == selection
    assert select_eta_below(root, [1], validation_tasks=4) == [(run, None, False)]
    capsys.readouterr()
    monkeypatch.setenv("COLUMNS", "200")  # a table row on one line
    assert cli_main(["select-eta", str(root), "--etas", "1", "--validation-tasks", "4"]) == 0
    assert "simple/astar-qmix/seed_0" in capsys.readouterr().out.split("no model.zip")[0].splitlines()[-1]
    # a broken selection file is named, never read as no selection
    (root / "simple" / "astar-qmix" / "seed_0" / "eta_selection.json").write_text("{")
    with pytest.raises(ValueError, match="eta_selection.json is not readable JSON"):
        load_run(root / "simple" / "astar-qmix" / "seed_0")
    assert cli_main(["select-eta", str(root / "simple" / "cbs"), "--etas", "1"]) == 2
    assert "no complete random-task run of a guided method" in capsys.readouterr().out


def test_a_sweep_with_select_eta_chooses_the_eta_of_its_guided_runs(tmp_path, capsys, monkeypatch):
    from sb3_agv.experiments import cli as experiments_cli

    monkeypatch.setattr(experiments_cli, "get_plan", lambda name: _guided_random_task_plan())
    root = tmp_path / "runs"
    # refused before any run: a selection without a guided run, a bad candidate
    assert cli_main(["sweep", "--out", str(root), "--methods", "qmix", "cbs", "--select-eta", "1"]) == 2
    assert "this selection has none" in capsys.readouterr().out and not root.exists()
    assert cli_main(["sweep", "--out", str(root), "--select-eta", "-1"]) == 2
    assert "each >= 0" in capsys.readouterr().out and not root.exists()
    assert cli_main(["sweep", "--out", str(root), "--validation-tasks", "4"]) == 2
    assert "--validation-tasks sets the validation of --select-eta" in capsys.readouterr().out and not root.exists()
    assert cli_main(["sweep", "--out", str(root), "--methods", "astar-qmix", "cbs", "--workers", "1",
                     "--select-eta", "100", "0", "--validation-tasks", "4"]) == 0
    assert "tasks solved: validation (4 per run)" in capsys.readouterr().out
    selection = load_run(root / "simple" / "astar-qmix" / "seed_0").eta_selection
    assert selection["etas"] == [0.0, 100.0] and selection["validation_tasks"] == 4
    assert selection["eta"] == [0.0, 100.0][selection["validation_solved"].index(max(selection["validation_solved"]))]
    assert load_run(root / "simple" / "cbs" / "seed_0").eta_selection is None
    # a second sweep skips the complete runs and keeps the selection made with the same settings
    monkeypatch.setenv("COLUMNS", "200")
    assert cli_main(["sweep", "--out", str(root), "--methods", "astar-qmix", "cbs", "--workers", "1",
                     "--select-eta", "0", "100", "--validation-tasks", "4"]) == 0
    assert "kept" in capsys.readouterr().out
