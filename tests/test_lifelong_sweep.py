"""The lifelong sweep plan: lifelong runs (``on_target="restart"``) trained and tested for
throughput by ``sb3-agv sweep``, and their report against step-by-step PIBT."""

import json
import re
import shutil
from dataclasses import replace

import numpy as np
import pytest

from sb3_agv.cli import main as cli_main
from sb3_agv.envs import make_env
from sb3_agv.evaluation.lifelong import evaluate_lifelong
from sb3_agv.experiments.eta_selection import has_test_time_eta
from sb3_agv.experiments.plans import (
    LIFELONG_ENV,
    LIFELONG_PROGRESS_PATIENCE,
    LIFELONG_RUN_CPU_SECONDS,
    LIFELONG_TEST_SECONDS_PER_STEP,
    estimate_sweep,
    get_plan,
    run_cpu_seconds,
)
from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED, lifelong_test_key
from sb3_agv.experiments.runs import (
    COMPLETE_FILE,
    CONFIG_FILE,
    EVAL_FILE,
    ROLLOUT_FILE,
    RunConflictError,
    RunSpec,
    load_run,
    read_spec,
    run_status,
)
from sb3_agv.experiments.sweep import plan_sweep, run_sweep
from sb3_agv.experiments.throughput import build_throughput_report, stream_throughputs, throughput_rows
from sb3_agv.experiments.worker import execute_run_to_files
from sb3_agv.planners import LifelongPIBT, make_step_planner

#: The lifelong plan at smoke budgets: 4 training episodes, 2 test streams of 20 steps.
SMOKE_SETTINGS = {"batch_size": 2, "buffer_size": 16, "target_update_interval": 2}
#: The plan's methods that the smoke sweep runs: the settings above are QMIX's, which MAPPO does not take.
SMOKE_METHODS = ["astar-qmix", "astar-greedy", "pibt"]


def measured(tests):
    """Lifelong tests without their wall times (which no two runs share)."""
    return [{key: value for key, value in test.items() if key not in ("decision_ms", "wall_time")} for test in tests]


def smoke_lifelong_plan():
    plan = get_plan("lifelong").with_episodes(4).with_hyperparameters(SMOKE_SETTINGS)
    return replace(plan, eval_episodes=2, test_steps=20)


@pytest.fixture(scope="module")
def lifelong_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("lifelong_sweep")
    result = run_sweep(smoke_lifelong_plan(), root, workers=2, layouts=["simple"], methods=SMOKE_METHODS, seeds=[0, 1])
    assert not result.failed and len(result.completed) == 6
    return root


def test_the_lifelong_plan_tests_one_two_and_four_times_the_training_fleet():
    runs = get_plan("lifelong").runs(["congested"], seeds=[0])
    assert [run.method for run in runs] == ["astar-qmix", "mappo", "astar-greedy", "pibt"]
    assert [run.episodes for run in runs] == [3000, 3000, 0, 0]
    for run in runs:
        assert run.lifelong and run.test_steps == 500 and run.test_fleets == (16, 32, 64) and run.eval_episodes == 100
        assert dict(run.env_kwargs) == dict(LIFELONG_ENV)
        assert RunSpec.from_dict(json.loads(json.dumps(run.to_dict()))) == run  # config.json reads back equal
    # the shielded fleets' third test: the shield with the plan's progress patience; PIBT is never shielded
    assert [run.test_progress_patience for run in runs] == [LIFELONG_PROGRESS_PATIENCE] * 3 + [None]
    assert runs[0].lifelong_tests[:3] == (("congested", 16, False, None), ("congested", 16, True, None),
                                          ("congested", 16, True, LIFELONG_PROGRESS_PATIENCE))
    assert runs[3].lifelong_tests == (("congested", 16, False, None), ("congested", 32, False, None),
                                      ("congested", 64, False, None))
    assert get_plan("lifelong").runs(["simple"], ["pibt"], [0])[0].test_fleets == (5, 10, 20)


def test_lifelong_runs_refuse_what_cannot_run_there():
    lifelong = {"task": "random", "on_target": "restart", "max_steps": 50}
    with pytest.raises(ValueError, match="a planner solves one-shot tasks"):
        RunSpec("simple", "cbs", 0, 0, env_kwargs=lifelong)
    with pytest.raises(ValueError, match="a step planner drives fleets that stay on the map .* not on_target='finish'"):
        RunSpec("simple", "pibt", 0, 0, env_kwargs={"on_target": "finish"})
    with pytest.raises(ValueError, match="test_steps and test_progress_patience are for lifelong runs"):
        RunSpec("simple", "astar-greedy", 0, 0, test_steps=50)
    with pytest.raises(ValueError, match="a step planner is not shielded"):
        RunSpec("simple", "pibt", 0, 0, env_kwargs=lifelong, test_progress_patience=8)
    with pytest.raises(ValueError, match="must be >= 1"):
        RunSpec("simple", "astar-greedy", 0, 0, env_kwargs=lifelong, test_progress_patience=0)
    assert get_plan("lifelong").runs(["simple"], ["mappo"], [0])[0].lifelong_fleets == (5, 10, 20)  # any fleet
    with pytest.raises(ValueError, match="must be >= 1"):
        RunSpec("simple", "pibt", 0, 0, env_kwargs=lifelong, test_steps=0)
    with pytest.raises(ValueError, match="a step planner drives fleets that stay on the map"):
        get_plan("paper").with_env_options({"on_target": "finish"}).runs(["simple"], ["pibt"], [0])
    with pytest.raises(ValueError, match="unknown step planner 'lacam'"):
        make_step_planner("lacam", make_env("simple"))
    assert make_step_planner("pibt", make_env("simple", on_target="stay")).stay
    with pytest.raises(ValueError, match="this env's AGVs leave it at their goals"):
        make_step_planner("pibt", make_env("simple", on_target="finish"))
    # a lifelong run has no tasks to choose a test-time eta on
    assert not has_test_time_eta(RunSpec("simple", "astar-qmix", 0, 4, env_kwargs=lifelong))


def test_any_plan_runs_lifelong_with_on_target_restart(tmp_path, capsys):
    plan = get_plan("random-tasks").with_env_options({"on_target": "restart"})
    run = plan.runs(["large"], ["astar-qmix"], [0])[0]
    assert run.lifelong and run.test_fleets == (16, 32) and run.test_steps is None  # the plan's fleets, 100 steps
    args = ["sweep", "--preset", "random-tasks", "--env", "on_target=restart", "--out", str(tmp_path), "--dry-run"]
    assert cli_main([*args, "--methods", "astar-qmix", "astar-greedy"]) == 0
    assert cli_main([*args, "--methods", "cbs"]) == 2
    assert "a planner solves one-shot tasks" in " ".join(capsys.readouterr().out.split())


def test_a_lifelong_run_costs_its_training_and_its_test_steps():
    plan = get_plan("lifelong")
    learned, mappo, control, pibt = plan.runs(["congested"], seeds=[0])
    assert run_cpu_seconds(learned) > run_cpu_seconds(control) > 1.0 and run_cpu_seconds(pibt) > 1.0
    longer = replace(control, eval_episodes=200)
    assert run_cpu_seconds(longer) == pytest.approx(2 * run_cpu_seconds(control))
    # each family's training (3,000 episodes: 1.5 times the measured 2,000) and the same tests at its own rates
    assert mappo.tests == learned.tests
    for spec, family in ((learned, "qmix"), (mappo, "mappo")):
        per_step, per_agent_step = LIFELONG_TEST_SECONDS_PER_STEP[family]
        tests = 100 * 500 * sum(per_step + test[1] * per_agent_step for test in spec.tests)
        assert run_cpu_seconds(spec) == pytest.approx(1.5 * LIFELONG_RUN_CPU_SECONDS["congested", family] + tests)
    cpu, wall = estimate_sweep(plan.runs(["congested"]), workers=2, cores=2)
    assert cpu == pytest.approx(sum(run_cpu_seconds(run) for run in plan.runs(["congested"]))) and wall < cpu


def test_every_lifelong_run_is_tested_at_each_fleet_size_without_and_with_the_shield(lifelong_sweep):
    shielded = [(False, None), (True, None), (True, LIFELONG_PROGRESS_PATIENCE)]
    for method, shields in (("astar-qmix", shielded), ("astar-greedy", shielded), ("pibt", [(False, None)])):
        for seed in (0, 1):
            folder = lifelong_sweep / "simple" / method / f"seed_{seed}"
            assert run_status(folder, RunSpec.from_dict(json.loads((folder / CONFIG_FILE).read_text()))) == "complete"
            assert not (folder / ROLLOUT_FILE).exists()  # no one-shot episode to draw
            tests = json.loads((folder / EVAL_FILE).read_text())["lifelong"]
            assert [lifelong_test_key(t) for t in tests] == [("simple", n, *s) for n in (5, 10, 20) for s in shields]
            for test in tests:
                assert test["steps"] == 20 and test["n_episodes"] == 2 and len(test["deliveries"]) == 2
                assert test["executed_collisions"] == 0
                if test["pibt_shield"] or method == "pibt":
                    assert test["intervention_rate"] == 0.0  # conflict-free by construction
    learned = load_run(lifelong_sweep / "simple" / "astar-qmix" / "seed_0")
    assert (learned.folder / "model.zip").exists()
    # training records each episode's deliveries (the lifelong measure; success never comes)
    assert len(learned.progress["deliveries"]) == 4 and not np.isnan(learned.progress["deliveries"]).any()
    assert (learned.progress["success"] == 0).all()


def test_a_sweep_runs_pibt_as_sb3_agv_lifelong_does(lifelong_sweep):
    # One evaluation path: the sweep's PIBT test is the lifelong evaluation of the same streams.
    env = make_env("simple", **{**LIFELONG_ENV, "max_steps": 20}, n_agents=10, seed=1)
    direct = evaluate_lifelong(LifelongPIBT(env, seed=1), env, n_episodes=2, seed=UNSEEN_TASK_SEED)
    recorded = load_run(lifelong_sweep / "simple" / "pibt" / "seed_1").evaluation["lifelong"]
    assert next(t for t in recorded if t["n_agents"] == 10)["deliveries"] == direct.deliveries


def test_sb3_agv_lifelong_repeats_a_sweep_runs_tests_with_its_seeds(lifelong_sweep, tmp_path):
    # The run's streams (--seed) and its seed for the control's tie-breaks and the shield (--method-seed): each
    # test has a fresh fleet, so the shell repeats the tests after the run's first one too.
    recorded = {lifelong_test_key(test): test
                for test in load_run(lifelong_sweep / "simple" / "astar-greedy" / "seed_1").evaluation["lifelong"]}
    argv = ["lifelong", "astar-greedy", "--layout", "simple", "--agents", "10", "--steps", "20", "--episodes", "2",
            "--observation", "guided", "--seed", str(UNSEEN_TASK_SEED), "--json", str(tmp_path / "lifelong.json")]
    shields = {(True, None): ["--pibt-shield"], (True, LIFELONG_PROGRESS_PATIENCE): [
        "--pibt-shield", "--progress-patience", str(LIFELONG_PROGRESS_PATIENCE)]}
    for (shield, progress), options in shields.items():
        assert cli_main(argv + options + ["--method-seed", "1"]) == 0
        [result] = json.loads((tmp_path / "lifelong.json").read_text())
        assert result["deliveries"] == recorded["simple", 10, shield, progress]["deliveries"]
    assert cli_main(argv + ["--pibt-shield"]) == 0  # the tie-breaks seeded with --seed: other deliveries
    assert json.loads((tmp_path / "lifelong.json").read_text())[0]["deliveries"] != recorded["simple", 10, True, None][
        "deliveries"]


def test_a_resumed_lifelong_sweep_skips_its_complete_runs(lifelong_sweep):
    result = run_sweep(smoke_lifelong_plan(), lifelong_sweep, workers=1, layouts=["simple"], methods=SMOKE_METHODS,
                       seeds=[0, 1])
    assert len(result.skipped) == 6 and not result.completed and not result.failed


def test_a_lifelong_run_asked_more_tests_is_retested_from_its_model_as_if_made_with_them(lifelong_sweep, tmp_path):
    # Runs made with fewer tests (the training fleet alone, no progress patience), then the full plan.
    fewer = replace(smoke_lifelong_plan(), fleet_factors=(1,), progress_patience=None)
    root, methods = tmp_path / "root", ["astar-qmix", "astar-greedy"]
    assert len(run_sweep(fewer, root, workers=1, layouts=["simple"], methods=methods, seeds=[0]).completed) == 2
    before = {m: (root / "simple" / m / "seed_0" / EVAL_FILE).read_text() for m in methods}
    planned = plan_sweep(smoke_lifelong_plan(), root, ["simple"], methods, [0])
    assert [run.status for run in planned] == ["retest", "retest"]
    # the dry run's estimate: a re-test costs its missing tests alone (no training)
    spec, stored = planned[0].spec, read_spec(planned[0].folder)
    per_step, per_agent_step = LIFELONG_TEST_SECONDS_PER_STEP["qmix"]
    missing = [5, 10, 10, 20, 20, 20]  # the fleets of the missing tests
    assert run_cpu_seconds(spec, retest_of=stored) == pytest.approx(
        max(1.0, 2 * 20 * (len(missing) * per_step + sum(missing) * per_agent_step)))
    result = run_sweep(smoke_lifelong_plan(), root, workers=1, layouts=["simple"], methods=methods, seeds=[0])
    assert len(result.completed) == 2 and not result.failed
    for method in methods:
        folder = root / "simple" / method / "seed_0"
        tests = json.loads((folder / EVAL_FILE).read_text())["lifelong"]
        # every test equals the one of the run made with all tests from the start ...
        made = json.loads((lifelong_sweep / "simple" / method / "seed_0" / EVAL_FILE).read_text())["lifelong"]
        assert measured(tests) == measured(made)
        # ... and what it recorded before is kept as it was
        assert tests[0] == json.loads(before[method])["lifelong"][0]
        spec = next(run.spec for run in planned if run.spec.method == method)
        assert read_spec(folder) == spec and run_status(folder, spec) == "complete"
        marker = json.loads((folder / COMPLETE_FILE).read_text())
        assert marker["retest_seconds"] > 0 and "retested" in marker and "seconds" in marker
    assert not run_sweep(smoke_lifelong_plan(), root, workers=1, layouts=["simple"], methods=methods, seeds=[0]).completed
    # resumed with the tests it began with, the run keeps every test it has
    resumed = plan_sweep(fewer, root, ["simple"], methods, [0])
    assert [(run.status, run.spec) for run in resumed] == [("complete", run.spec) for run in planned]


def test_a_retest_on_a_worker_without_the_run_folder_gets_its_files(lifelong_sweep, tmp_path):
    # What the Ray backend does: the run's files travel with the task, the task's files come back.
    fewer = replace(smoke_lifelong_plan(), fleet_factors=(1,), progress_patience=None)
    root = tmp_path / "root"
    run_sweep(fewer, root, workers=1, layouts=["simple"], methods=["astar-greedy"], seeds=[0])
    folder = root / "simple" / "astar-greedy" / "seed_0"
    spec = smoke_lifelong_plan().runs(["simple"], ["astar-greedy"], [0])[0]
    files = execute_run_to_files(spec, {path.name: path.read_bytes() for path in folder.iterdir()})
    full = json.loads((lifelong_sweep / "simple" / "astar-greedy" / "seed_0" / EVAL_FILE).read_text())
    assert measured(json.loads(files[EVAL_FILE])["lifelong"]) == measured(full["lifelong"])
    assert RunSpec.from_dict(json.loads(files[CONFIG_FILE])) == spec


def test_a_lifelong_sweep_tests_its_runs_on_another_map_as_on_their_layout(lifelong_sweep, tmp_path, capsys):
    # seed 0's runs of the smoke sweep, asked for 4 AGVs on the open 8x8 map too
    root, methods = tmp_path / "root", ["astar-qmix", "astar-greedy", "pibt"]
    for method in methods:
        shutil.copytree(lifelong_sweep / "simple" / method / "seed_0", root / "simple" / method / "seed_0")
    plan = smoke_lifelong_plan().with_test_maps([("empty-8-8", 4), ("simple", 10)])
    planned = {run.spec.method: run for run in plan_sweep(plan, root, ["simple"], methods, [0])}
    assert {run.status for run in planned.values()} == {"retest"}
    spec = planned["astar-qmix"].spec
    assert spec.test_maps == (("empty-8-8", 4),)  # the run's own layout is its test fleets' business
    assert spec.lifelong_tests[-3:] == (("empty-8-8", 4, False, None), ("empty-8-8", 4, True, None),
                                        ("empty-8-8", 4, True, LIFELONG_PROGRESS_PATIENCE))
    assert planned["pibt"].spec.lifelong_tests[-1:] == (("empty-8-8", 4, False, None),)
    # a re-test costs the new map's tests alone: three tests of 4 AGVs on 1,000 streams of 20 steps
    stored = read_spec(planned["astar-qmix"].folder)
    per_step, per_agent_step = LIFELONG_TEST_SECONDS_PER_STEP["qmix"]
    assert run_cpu_seconds(replace(spec, eval_episodes=1000), retest_of=replace(stored, eval_episodes=1000)) == (
        pytest.approx(1000 * 20 * 3 * (per_step + 4 * per_agent_step)))
    before = {m: json.loads((root / "simple" / m / "seed_0" / EVAL_FILE).read_text())["lifelong"] for m in methods}
    assert len(run_sweep(plan, root, workers=1, layouts=["simple"], methods=methods, seeds=[0]).completed) == 3
    for method in methods:
        tests = load_run(root / "simple" / method / "seed_0").evaluation["lifelong"]
        assert tests[:len(before[method])] == before[method]  # the layout's tests kept as they were
        added = tests[len(before[method]):]
        assert [lifelong_test_key(t)[:2] for t in added] == [("empty-8-8", 4)] * (1 if method == "pibt" else 3)
        for test in added:  # the run's streams: as many, as long
            assert test["n_episodes"] == 2 and test["steps"] == 20 and test["executed_collisions"] == 0
    # one evaluation path: PIBT's test there is the lifelong evaluation of that map's streams
    env = make_env("empty-8-8", **{**LIFELONG_ENV, "max_steps": 20}, n_agents=4, seed=0)
    direct = evaluate_lifelong(LifelongPIBT(env, seed=0), env, n_episodes=2, seed=UNSEEN_TASK_SEED)
    assert load_run(root / "simple" / "pibt" / "seed_0").evaluation["lifelong"][-1]["deliveries"] == direct.deliveries
    # the report: the map's rows after the layout's, each compared with PIBT on that map
    report = build_throughput_report(root)
    assert [row["map"] for row in report.rows] == ["simple"] * 21 + ["empty-8-8"] * 7
    rows = {(row["map"], row["method"], row["pibt_shield"], row["progress_patience"]): row for row in report.rows}
    tests = {m: load_run(root / "simple" / m / "seed_0").evaluation["lifelong"] for m in methods}
    learned = next(t for t in tests["astar-qmix"] if lifelong_test_key(t) == ("empty-8-8", 4, True, None))
    assert rows["empty-8-8", "astar-qmix", True, None]["vs_reference"] == pytest.approx(
        np.mean(stream_throughputs(learned)) / np.mean(stream_throughputs(tests["pibt"][-1])))
    assert cli_main(["report", str(root), "--out", str(tmp_path / "report")]) == 0
    assert "| simple -> empty-8-8 | 4 | PIBT | - | 1 |" in (tmp_path / "report" / "lifelong.md").read_text()
    # a fixed task has no other map; the dry run names the map's test
    with pytest.raises(ValueError, match="test_maps are for runs on random tasks"):
        RunSpec("simple", "pibt", 0, 0, env_kwargs={"on_target": "restart", "max_steps": 50}, test_maps=(("empty-8-8", 4),))
    capsys.readouterr()
    assert cli_main(["sweep", "--preset", "lifelong", "--layouts", "large", "--methods", "pibt", "--seeds", "0",
                     "--test-maps", "empty-8-8:4", "--out", str(tmp_path / "planned"), "--dry-run"]) == 0
    assert "pibt │ 0 │ 0 │ missing │ 16, 32, 64, empty-8-8:4" in " ".join(capsys.readouterr().out.split())


def test_a_lifelong_run_with_other_streams_is_not_retested_but_refused(lifelong_sweep):
    planned = replace(smoke_lifelong_plan(), test_steps=40).runs(["simple"], ["astar-greedy"], [0])[0]
    with pytest.raises(RunConflictError, match="test_steps"):
        run_status(lifelong_sweep / "simple" / "astar-greedy" / "seed_0", planned)
    # fewer tests than recorded: complete as it is, unless the streams differ too
    fewer = replace(smoke_lifelong_plan(), fleet_factors=(1,))
    folder = lifelong_sweep / "simple" / "astar-greedy" / "seed_0"
    assert run_status(folder, fewer.runs(["simple"], ["astar-greedy"], [0])[0]) == "complete"
    with pytest.raises(RunConflictError, match="test_steps"):
        plan_sweep(replace(fewer, test_steps=40), lifelong_sweep, ["simple"], ["astar-greedy"], [0])
    # another progress patience: no run holds both
    other_patience = replace(smoke_lifelong_plan(), progress_patience=LIFELONG_PROGRESS_PATIENCE + 1)
    with pytest.raises(RunConflictError, match="test_progress_patience"):
        plan_sweep(other_patience, lifelong_sweep, ["simple"], ["astar-greedy"], [0])


def test_the_throughput_report_compares_every_fleet_with_pibt(lifelong_sweep):
    report = build_throughput_report(lifelong_sweep)
    rows = {(row["method"], row["pibt_shield"], row["progress_patience"], row["n_agents"]): row for row in report.rows}
    assert len(rows) == 3 * 7 and all(row["seeds"] == 2 for row in rows.values())
    tests = {(m, s): load_run(lifelong_sweep / "simple" / m / f"seed_{s}").evaluation["lifelong"]
             for m in ("astar-qmix", "astar-greedy", "pibt") for s in (0, 1)}

    def streams(method, shield, progress, n):
        return [v for s in (0, 1) for t in tests[(method, s)] if lifelong_test_key(t) == ("simple", n, shield, progress)
                for v in stream_throughputs(t)]

    progress = LIFELONG_PROGRESS_PATIENCE
    for n in (5, 10, 20):
        control, pibt = rows[("astar-greedy", True, None, n)], rows[("pibt", False, None, n)]
        assert control["throughput"] == pytest.approx(np.mean(streams("astar-greedy", True, None, n)))
        assert control["vs_reference"] == pytest.approx(np.mean(streams("astar-greedy", True, None, n))
                                                        / np.mean(streams("pibt", False, None, n)))
        assert rows[("astar-qmix", True, progress, n)]["vs_reference"] == pytest.approx(
            np.mean(streams("astar-qmix", True, progress, n)) / np.mean(streams("pibt", False, None, n)))
        assert pibt["vs_reference"] is None and pibt["p_vs_reference"] is None
        for shield in ((False, None), (True, None), (True, progress)):  # what learning adds: against the control
            # with the same shield setting
            learned = rows[("astar-qmix", *shield, n)]
            assert learned["vs_control"] == pytest.approx(np.mean(streams("astar-qmix", *shield, n))
                                                          / np.mean(streams("astar-greedy", *shield, n)))
        assert control["vs_control"] is None and pibt["vs_control"] is None
    # the same streams for every method, or no comparison
    broken = load_run(lifelong_sweep / "simple" / "pibt" / "seed_0")
    broken.evaluation["lifelong"][0]["steps"] = 40
    with pytest.raises(ValueError, match="tested on different streams"):
        throughput_rows([*report.records, broken])


def test_sb3_agv_report_writes_the_lifelong_table_and_figure(lifelong_sweep, tmp_path, capsys):
    assert cli_main(["report", str(lifelong_sweep), "--out", str(tmp_path)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "Lifelong operation" in out and "vs PIBT" in out
    markdown = (tmp_path / "lifelong.md").read_text()
    assert "| simple | 20 | PIBT | - | 2 |" in markdown
    assert f"| simple | 20 | A*-QMIX (Full) | yes, progress {LIFELONG_PROGRESS_PATIENCE} | 2 |" in markdown
    assert (tmp_path / "lifelong.csv").read_text().startswith("layout,map,method,label,pibt_shield,progress_patience,n_agents")
    assert (tmp_path / "figures" / "lifelong.png").stat().st_size > 10_000


def test_sb3_agv_report_refuses_a_root_that_mixes_lifelong_and_one_shot_runs(lifelong_sweep, tmp_path, capsys):
    root = tmp_path / "mixed"
    result = run_sweep(get_plan("smoke"), root, workers=1, methods=["astar-greedy"], seeds=[0])
    assert not result.failed
    (root / "simple" / "pibt").mkdir(parents=True)
    shutil.copytree(lifelong_sweep / "simple" / "pibt" / "seed_0", root / "simple" / "pibt" / "seed_0")
    assert cli_main(["report", str(root), "--out", str(tmp_path / "report")]) == 2
    assert "mixes lifelong runs with one-shot ones" in " ".join(capsys.readouterr().out.split())


def test_sb3_agv_evaluate_runs_pibt_on_one_shot_tasks(capsys):
    assert cli_main(["evaluate", "pibt", "--layout", "simple"]) == 0
    assert "PIBT" in capsys.readouterr().out
    assert cli_main(["evaluate", "pibt", "--layout", "simple", "--on-target", "stay"]) == 0  # the AGVs park
    assert re.search(r"Success\s*│\s*100\.0%", capsys.readouterr().out)
    assert cli_main(["evaluate", "pibt", "--layout", "simple", "--on-target", "finish"]) == 2
    assert "pibt drives fleets that stay on the map or park" in " ".join(capsys.readouterr().out.split())
