"""``sb3-agv solve`` and ``sb3-agv evaluate`` (saved models, the no-learning control, planners),
called through ``sb3_agv.cli.main``."""

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_agv.cli import main
from sb3_agv.envs import make_env
from sb3_agv.evaluation import load_model
from sb3_agv.planners import CBS, validate_paths


def test_solve_prints_makespan_sum_of_costs_and_time(capsys):
    env = make_env("simple")
    env.reset()
    cost = validate_paths(env.grid, env.starts, env.goals, CBS().solve(env))
    assert main(["solve", "--layout", "simple", "--planner", "cbs"]) == 0
    out = capsys.readouterr().out
    assert "CBS on simple (5 AGVs)" in out
    assert str(cost.makespan) in out and str(cost.sum_of_costs) in out and "Sum of costs" in out and "Time (s)" in out


def test_solve_with_lacam_star_writes_the_routes_picture(tmp_path, capsys):
    picture = tmp_path / "routes.png"
    argv = ["solve", "--layout", "complex", "--planner", "lacam", "--anytime", "--time-limit", "0.5", "--plot",
            str(picture)]
    assert main(argv) == 0
    assert "LaCAM* on complex" in capsys.readouterr().out
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_solve_with_lacam_restarts_for_a_makespan_or_searches_once(capsys):
    def makespan(argv):
        assert main(["solve", "--layout", "congested", "--planner", "lacam", *argv]) == 0
        row = next(line for line in capsys.readouterr().out.splitlines() if "│ LaCAM" in line)
        return int(row.split("│")[4])

    assert makespan([]) == 24  # within the env's 39 steps: the first plan
    assert makespan(["--max-makespan", "13"]) == 13  # restarted until it fits
    assert makespan(["--max-makespan", "13", "--no-restarts"]) == 24
    assert main(["solve", "--layout", "congested", "--planner", "lacam", "--max-makespan", "0"]) == 2
    assert "max_makespan must be a positive integer" in capsys.readouterr().out


def test_solve_a_subset_of_the_agvs(capsys):
    assert main(["solve", "--layout", "large", "--agents", "3", "--planner", "cbs"]) == 0
    assert "(3 AGVs)" in capsys.readouterr().out


def test_solve_reports_failure_and_bad_input(capsys):
    # the crossed congested task takes CBS seconds (the paper task 0.01 s)
    assert main(["solve", "--layout", "congested", "--task", "crossed", "--planner", "cbs", "--time-limit", "0.05"]) == 1
    assert "CBS failed (time_limit)" in capsys.readouterr().out
    assert main(["solve", "--layout", "nowhere"]) == 2
    assert "neither a layout" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["solve", "--planner", "astar"])


def test_evaluate_a_saved_qmix_model(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from sb3_agv import QMIX, make_env

    QMIX("QMixPolicy", make_env("simple"), seed=0).save(tmp_path / "qmix_simple")
    assert main(["evaluate", str(tmp_path / "qmix_simple.zip"), "--layout", "simple", "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "qmix_simple.zip on simple (2 episodes)" in out and "QMIX" in out


def test_evaluate_rejects_files_that_are_not_fleet_models(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "missing.zip"), "--layout", "simple"]) == 2
    assert "does not exist" in capsys.readouterr().out
    not_zip = tmp_path / "notes.zip"
    not_zip.write_text("hello")
    assert main(["evaluate", str(not_zip), "--layout", "simple"]) == 2
    assert "not a Stable-Baselines3 model file" in capsys.readouterr().out
    other = tmp_path / "dqn.zip"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {"__module__": "stable_baselines3.dqn.policies"}}))
    with pytest.raises(ValueError, match="not one of sb3-agv's QMIX, VDN or MAPPO"):
        load_model(other)


def test_evaluate_the_no_learning_control_by_name(capsys):
    argv = ["evaluate", "astar-greedy", "--layout", "complex", "--episodes", "2", "--seed", "3", "--on-target", "finish"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "astar-greedy on complex (2 episodes)" in out and "A*-greedy (no learning)" in out
    assert "Stuck" in out and "Interv./step" in out
    assert main(["evaluate", "lacam", "--layout", "simple"]) == 0  # a planner by name, too
    assert "LaCAM" in capsys.readouterr().out


def test_evaluate_builds_the_planner_from_the_planner_options(capsys):
    def path_length(argv):
        assert main(["evaluate", "lacam", "--layout", "congested", *argv]) == 0
        return next(line for line in capsys.readouterr().out.splitlines() if "Path length" in line)

    # as sb3-agv solve: 24 steps within the env's 39, 13 when asked for, 24 again with one search
    assert "24.0 ± 0.0" in path_length([])
    assert "13.0 ± 0.0" in path_length(["--max-makespan", "13", "--time-limit", "30"])
    assert "24.0 ± 0.0" in path_length(["--max-makespan", "13", "--no-restarts"])
    assert main(["evaluate", "astar-greedy", "--layout", "simple", "--time-limit", "5"]) == 2
    assert "astar-greedy is not one" in capsys.readouterr().out


def test_evaluate_on_the_parked_distance_map(capsys):
    # The control fails large with seed 2 on the static map (an AGV waits behind a parked one).
    argv = ["evaluate", "astar-greedy", "--layout", "large", "--on-target", "stay", "--seed", "2"]
    lengths = []
    for extra in ([], ["--distance-map", "parked"]):
        assert main([*argv, *extra]) == 0
        lengths.append(next(line for line in capsys.readouterr().out.splitlines() if "Path length" in line))
    assert "N/A" in lengths[0] and "16.0" in lengths[1]
    assert main(["evaluate", "astar-greedy", "--layout", "large", "--distance-map", "parked"]) == 2
    assert "only on_target='stay' has" in capsys.readouterr().out


def test_evaluate_on_random_tasks_draws_the_random_task_sweeps_unseen_tasks(capsys):
    from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED

    # Episode k's task comes from reset seed --seed + k: from UNSEEN_TASK_SEED they are the sweep's
    # unseen tasks, which CBS solved there at these makespans and sums of costs.
    recorded = Path(__file__).parents[1] / "docs/results/random_tasks/runs/simple/cbs/seed_0/eval.json"
    episodes = json.loads(recorded.read_text())["episodes"][:3]
    argv = ["evaluate", "cbs", "--layout", "simple", "--task", "random", "--on-target", "stay", "--max-steps", "100",
            "--episodes", "3", "--seed", str(UNSEEN_TASK_SEED)]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    makespans = [episode["makespan"] for episode in episodes]
    assert len(set(makespans)) > 1  # three different tasks
    assert f"{np.mean(makespans):.1f} ± {np.std(makespans):.1f}" in next(line for line in lines if "Path length" in line)
    assert f"{np.mean([e['sum_of_costs'] for e in episodes]):.1f}" in next(line for line in lines if "SoC" in line)
    assert main([*argv[:-4], "--max-steps", "0"]) == 2
    assert "max_steps" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # a fixed task per episode is all a planner's solve has
        main(["solve", "--layout", "simple", "--task", "random"])


def test_evaluate_reweighs_the_guidance_of_a_guided_model(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from sb3_agv import QMIX, make_env

    # An untrained guided network fails simple; with G weighted 1000 times it drives like the control.
    QMIX("QMixPolicy", make_env("simple", on_target="stay"), guided_exploration=True, seed=0).save(tmp_path / "guided")
    argv = ["evaluate", str(tmp_path / "guided.zip"), "--layout", "simple", "--on-target", "stay"]
    lengths = []
    for extra in ([], ["--eta", "1000"]):
        assert main([*argv, *extra]) == 0
        lengths.append(next(line for line in capsys.readouterr().out.splitlines() if "Path length" in line))
    assert "N/A" in lengths[0] and "22.0" in lengths[1]
    assert main([*argv, "--eta", "-1"]) == 2
    assert "--eta must be a finite number >= 0" in capsys.readouterr().out
    QMIX("QMixPolicy", make_env("simple"), guided_exploration=False, seed=0).save(tmp_path / "plain")
    assert main(["evaluate", str(tmp_path / "plain.zip"), "--layout", "simple", "--eta", "3"]) == 2
    assert "plain.zip is not guided" in capsys.readouterr().out
    assert main(["evaluate", "astar-greedy", "--layout", "simple", "--eta", "3"]) == 2
    assert "astar-greedy has none" in capsys.readouterr().out


def test_evaluate_names_what_a_learned_method_needs(capsys):
    assert main(["evaluate", "astar-qmix", "--layout", "simple"]) == 2
    assert "is a learned method: give the .zip file" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["evaluate", "astar-greedy", "--on-target", "teleport"])


def test_solve_picks_the_task_and_the_arrival_semantics(capsys):
    # crossed simple: CBS makespan 27 classically; under stay an AGV may not cross its own goal early
    for task, on_target in (("crossed", "nothing"), ("paper", "stay")):
        env = make_env("simple", task=task, on_target=on_target)
        env.reset()
        cost = validate_paths(env.grid, env.starts, env.goals, CBS().solve(env), on_target=on_target)
        assert main(["solve", "--layout", "simple", "--task", task, "--on-target", on_target]) == 0
        row = next(line for line in capsys.readouterr().out.splitlines() if "simple" in line and "│" in line)
        assert f" {cost.makespan} " in row and f" {cost.sum_of_costs} " in row
    assert main(["solve", "--layout", "simple", "--task", "crossed"]) == 0
    assert " 27 " in capsys.readouterr().out


def _congested_control_success(capsys, episodes: int, first_task: int, extras: list[list[str]]) -> list[str]:
    """The Success line of ``sb3-agv evaluate astar-greedy`` on congested's unseen tasks from
    ``first_task`` (around parked AGVs), once per list of extra arguments, and the last output."""
    from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED

    argv = ["evaluate", "astar-greedy", "--layout", "congested", "--task", "random", "--on-target", "stay",
            "--distance-map", "parked", "--max-steps", "100", "--episodes", str(episodes),
            "--seed", str(UNSEEN_TASK_SEED + first_task)]
    lines = []
    for extra in extras:
        assert main([*argv, *extra]) == 0
        out = capsys.readouterr().out
        lines.append(next(line for line in out.splitlines() if "Success" in line))
    return [*lines, out]


def test_evaluate_epsilon_greedily_breaks_some_standoffs(capsys):
    # On congested's one-cell aisles the greedy control leaves 2 of these 10 unseen tasks in
    # standoffs; 5% random moves break one of them.
    greedy, noisy, out = _congested_control_success(capsys, 10, 0, [[], ["--epsilon", "0.05"]])
    assert "80.0%" in greedy and "90.0%" in noisy and "epsilon 0.05" in out
    assert main(["evaluate", "astar-greedy", "--epsilon", "1.5"]) == 2
    assert "epsilon must be in [0, 1]" in capsys.readouterr().out
    assert main(["evaluate", "cbs", "--layout", "simple", "--epsilon", "0.1"]) == 2
    assert "a planner's plan is replayed" in capsys.readouterr().out


def test_evaluate_with_a_standoff_breaker(capsys):
    # unseen tasks 7-11 (the control's tie-break seeded with --seed): the greedy control leaves
    # AGVs stuck in three of them; moving every AGV that stood still for 6 steps off its goal
    # frees two
    greedy, freed, out = _congested_control_success(capsys, 5, 7, [[], ["--standoff-patience", "6"]])
    assert "40.0%" in greedy and "80.0%" in freed and "standoff patience 6" in out
    assert main(["evaluate", "astar-greedy", "--standoff-patience", "0"]) == 2
    assert "patience must be an integer >= 1" in capsys.readouterr().out
    assert main(["evaluate", "cbs", "--layout", "simple", "--standoff-patience", "3"]) == 2
    assert "a planner's plan is replayed" in capsys.readouterr().out
