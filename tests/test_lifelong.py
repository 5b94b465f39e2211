"""Lifelong operation (``on_target="restart"``): step-by-step PIBT, the PIBT shield, the lifelong
evaluation and ``sb3-agv lifelong``."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_worlds import random_grid

from sb3_agv import QMIX
from sb3_agv.cli import main
from sb3_agv.envs import GridMap, make_env
from sb3_agv.envs.actions import LEFT, RIGHT, STOP, UP
from sb3_agv.evaluation import AStarGreedyPolicy, PIBTShield, RandomPolicy, evaluate
from sb3_agv.evaluation.lifelong import evaluate_lifelong, lifelong_table
from sb3_agv.planners import LaCAM, LifelongPIBT
from sb3_agv.planners.shield import ProgressSteps

# Two AGVs that must pass each other in a one-cell corridor with a single passing bay.
BAY = GridMap.from_ascii(
    """
@@.@@
.....
""")


def shielded_random_fleet(env, seed):
    """A fleet of random moves, made conflict-free by the PIBT shield."""
    return PIBTShield(RandomPolicy(seed), env.grid, seed=seed)


@pytest.mark.parametrize("make_fleet", [LifelongPIBT, shielded_random_fleet])
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 10))
def test_pibt_steps_never_need_the_rule_pool(make_fleet, seed, n_agents):
    """Every step of PIBT, and of any fleet through the PIBT shield, is conflict-free under the
    env's model: no intervention, no executed collision, on random maps with random task
    streams."""
    grid = random_grid(seed, n_agents)
    if grid is None:
        return
    env = make_env(grid, task="random", n_agents=n_agents, on_target="restart", max_steps=40)
    result = evaluate_lifelong(make_fleet(env, seed=seed), env, seed=seed)
    assert result.intervention_rate == 0.0 and result.executed_collisions == 0
    assert len(result.deliveries) == 1 and result.steps == 40


def test_pibt_passes_in_a_corridor_where_greedy_agvs_block_each_other():
    # AGV 0 goes right along the bottom row, AGV 1 left: one of them must step into the bay.
    env = make_env(BAY, task=[((1, 0), (1, 4)), ((1, 4), (1, 0))], on_target="restart", max_steps=30, seed=0)
    pibt = evaluate_lifelong(LifelongPIBT(env, seed=0), env, seed=0)
    greedy = evaluate_lifelong(AStarGreedyPolicy(env, seed=0), env, seed=0)
    assert pibt.deliveries[0] >= 2 and pibt.executed_collisions == 0
    assert greedy.deliveries[0] < pibt.deliveries[0]


def test_pibt_policy_solves_a_one_shot_task_step_by_step():
    # Run on a one-shot task, step-by-step PIBT reaches every goal, near the optimum (CBS: 22).
    env = make_env("simple", on_target="nothing")
    result = evaluate(LifelongPIBT(env, seed=0), env)
    assert result.success_rate == 1.0 and result.intervention_rate == 0.0
    assert result.makespan <= 2 * 22


class ConstantFleet:
    """A fleet policy whose every AGV always intends ``action``."""

    def __init__(self, action: int):
        self.action = action

    def act(self, observations, env_state=None, hidden=None, episode_start=False):
        return np.full(len(observations), self.action, dtype=np.int64), None, None


def shielded_cells(shield: PIBTShield, env, steps: int) -> list[tuple[int, int]]:
    """The cells AGV 0 of ``env`` passes through in ``steps`` shielded steps."""
    observations = np.stack(list(env.reset(seed=0)[0].values()))
    hidden, cells = None, []
    for step in range(steps):
        actions, scores, hidden = shield.act(observations, None, hidden, step == 0)
        assert scores is None
        observations = env.step_arrays(actions)[0]
        cells.append(env.positions[0])
    return cells


def test_the_shield_makes_the_fleets_move_and_takes_over_where_it_cannot_be_made():
    # a lone AGV in the bottom row whose fleet always says up: PIBT's order (towards the goal on
    # the right) moves it wherever up leaves the map or enters a shelf, the fleet's up wherever
    # it can be made, into the bay and back
    env = make_env(BAY, task=[((1, 0), (1, 4))], on_target="nothing", max_steps=6, seed=0)
    shield = PIBTShield(ConstantFleet(UP), BAY, seed=0)
    assert shielded_cells(shield, env, 6) == [(1, 1), (1, 2), (0, 2), (1, 2), (0, 2), (1, 2)]


@pytest.mark.parametrize("patience, expected", [
    (None, [(1, 0)] * 6),  # the fleet's wait always comes first
    (1, [(1, 0), (1, 1), (1, 1), (1, 2), (1, 2), (1, 3)]),  # after one still step, PIBT moves it
    (2, [(1, 0), (1, 0), (1, 1), (1, 1), (1, 1), (1, 2)]),
])
def test_the_shield_moves_an_agv_its_fleet_holds_still_after_patience_steps(patience, expected):
    env = make_env(BAY, task=[((1, 0), (1, 4))], on_target="nothing", max_steps=6, seed=0)
    assert shielded_cells(PIBTShield(ConstantFleet(STOP), BAY, seed=0, patience=patience), env, 6) == expected
    with pytest.raises(ValueError, match="patience must be an integer >= 1"):
        PIBTShield(ConstantFleet(STOP), BAY, patience=0)
    with pytest.raises(ValueError, match=r"first_actions must be 1 actions in 0..4.*got \[5\]"):
        PIBTShield(ConstantFleet(5), BAY).act(np.stack(list(env.reset(seed=0)[0].values())), None, None, True)


class ShuttlingFleet:
    """A fleet whose every AGV goes left and right in turn, for ever: it never stands still."""

    def act(self, observations, env_state=None, hidden=None, episode_start=False):
        step = 0 if episode_start or hidden is None else hidden
        return np.full(len(observations), LEFT if step % 2 else RIGHT, dtype=np.int64), None, step + 1


@pytest.mark.parametrize("progress_patience, expected", [
    (None, [(1, 1), (1, 0)] * 4),  # it shuttles, so the still-step patience never acts
    # two steps without a new low hand it to PIBT's order (steps 4 and 8), a new low back to its fleet
    (2, [(1, 1), (1, 0), (1, 1), (1, 2), (1, 3), (1, 2), (1, 3), (1, 4)]),
])
def test_the_shield_hands_an_agv_that_shuttles_to_pibt_after_progress_patience_steps(progress_patience, expected):
    env = make_env(BAY, task=[((1, 0), (1, 4))], on_target="nothing", max_steps=8, seed=0)
    shield = PIBTShield(ShuttlingFleet(), BAY, seed=0, progress_patience=progress_patience)
    assert shielded_cells(shield, env, 8) == expected
    with pytest.raises(ValueError, match="patience must be an integer >= 1"):
        PIBTShield(ShuttlingFleet(), BAY, progress_patience=0)


def test_progress_steps_count_from_the_last_new_low_and_restart_with_a_new_goal():
    progress = ProgressSteps()
    goals = np.array([7, 9])
    stalled = [progress.stalled(goals, np.array(d), 2, start).tolist()
               for d, start in (([5, 3], True), ([4, 4], False), ([5, 4], False), ([4, 4], False), ([3, 0], False))]
    assert stalled == [[False, False], [False, False], [False, True], [True, True], [False, False]]  # at its goal: never
    assert progress.stalled(np.array([8, 9]), np.array([6, 1]), 2, False).tolist() == [False, False]  # a new goal


def test_the_shield_lets_greedy_agvs_pass_in_a_corridor():
    # the corridor of the PIBT test: the greedy control alone blocks itself; shielded it passes
    env = make_env(BAY, task=[((1, 0), (1, 4)), ((1, 4), (1, 0))], on_target="restart", max_steps=30, seed=0)
    greedy = evaluate_lifelong(AStarGreedyPolicy(env, seed=0), env, seed=0)
    shielded = evaluate_lifelong(PIBTShield(AStarGreedyPolicy(env, seed=0), BAY, seed=0), env, seed=0)
    assert greedy.deliveries[0] < 2 <= shielded.deliveries[0]
    assert shielded.intervention_rate == 0.0 and shielded.executed_collisions == 0


def test_lifelong_evaluation_is_seeded_and_counts_deliveries():
    env = make_env("large", task="random", on_target="restart", max_steps=60)
    first = evaluate_lifelong(AStarGreedyPolicy(env, seed=1), env, n_episodes=2, seed=7, name="greedy")
    again = evaluate_lifelong(AStarGreedyPolicy(env, seed=1), env, n_episodes=2, seed=7, name="greedy")
    assert first.deliveries == again.deliveries and len(first.deliveries) == 2
    assert first.throughput == pytest.approx(np.mean([100 * d / 60 for d in first.deliveries]))
    assert min(first.deliveries) > 0 and first.executed_collisions == 0 and first.decision_ms > 0
    row = dict(zip([c.header for c in lifelong_table([first]).columns], first.row()))
    assert row["Method"] == "greedy" and row["AGVs"] == "16" and row["Steps"] == "60"
    assert json.loads(json.dumps(first.to_dict()))["deliveries"] == first.deliveries


def test_lifelong_evaluation_rejects_one_shot_envs_planners_and_parked_fleets():
    one_shot = make_env("simple", on_target="stay")
    with pytest.raises(ValueError, match="on_target='restart'"):
        evaluate_lifelong(AStarGreedyPolicy(one_shot), one_shot)
    lifelong = make_env("simple", task="random", on_target="restart", max_steps=10)
    with pytest.raises(ValueError, match="fleet policy.*LifelongPIBT"):
        evaluate_lifelong(LaCAM(), lifelong)
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate_lifelong(LifelongPIBT(lifelong), lifelong, n_episodes=0)
    with pytest.raises(ValueError, match="one-shot tasks.*evaluate_lifelong"):
        evaluate(LifelongPIBT(lifelong), lifelong)
    observations = np.zeros((5, lifelong.obs_dim), dtype=np.float32)
    with pytest.raises(ValueError, match=r"every AGV on the map.*rows \[0, 1, 2, 3, 4\]"):
        LifelongPIBT(lifelong).act(observations)
    with pytest.raises(ValueError, match=r"every AGV on the map.*rows \[0, 1, 2, 3, 4\]"):
        PIBTShield(AStarGreedyPolicy(lifelong), lifelong.grid).act(observations)


def test_lifelong_command_prints_and_writes_throughput(tmp_path, capsys):
    out = tmp_path / "lifelong.json"
    argv = ["lifelong", "pibt", "astar-greedy", "--layout", "empty-8-8", "--agents", "4", "8", "--steps", "50",
            "--json", str(out)]
    assert main(argv) == 0
    assert "Lifelong operation" in capsys.readouterr().out
    results = json.loads(out.read_text())
    assert [(r["method"], r["n_agents"]) for r in results] == [
        ("PIBT", 4), ("A*-greedy (no learning)", 4), ("PIBT", 8), ("A*-greedy (no learning)", 8)]
    assert all(r["steps"] == 50 and r["executed_collisions"] == 0 and sum(r["deliveries"]) > 0 for r in results)
    assert main(["lifelong", "pibt", "--layout", "nowhere"]) == 2
    assert main(["lifelong", "pibt", "--layout", "simple", "--steps", "0"]) == 2


def test_lifelong_command_names_each_of_several_models_by_its_file(tmp_path):
    first, second, out = tmp_path / "first.zip", tmp_path / "second.zip", tmp_path / "lifelong.json"
    for path, seed in ((first, 0), (second, 1)):
        QMIX("QMixPolicy", make_env("simple"), seed=seed).save(path)
    argv = ["lifelong", str(first), str(second), "astar-greedy", "--layout", "simple", "--steps", "20", "--json", str(out)]
    assert main(argv) == 0
    assert [r["method"] for r in json.loads(out.read_text())] == [
        f"QMIX ({first})", f"QMIX ({second})", "A*-greedy (no learning)"]


def test_lifelong_command_with_a_standoff_breaker(tmp_path, capsys):
    # 32 AGVs on large for 300 steps: the greedy control's AGVs hold each other up in the aisles
    # (317 deliveries); moving those that stood still for 6 steps lifts it (356); PIBT's rows are
    # PIBT's either way
    runs = {}
    for name, extra in (("greedy", []), ("breaker", ["--standoff-patience", "6"])):
        out = tmp_path / f"{name}.json"
        argv = ["lifelong", "pibt", "astar-greedy", "--layout", "large", "--agents", "32", "--steps", "300",
                "--json", str(out), *extra]
        assert main(argv) == 0
        runs[name] = json.loads(out.read_text())
    (pibt, greedy), (pibt_again, freed) = runs["greedy"], runs["breaker"]
    assert pibt == {**pibt_again, "wall_time": pibt["wall_time"], "decision_ms": pibt["decision_ms"]}
    assert freed["method"] == "A*-greedy (no learning), standoff patience 6"
    assert sum(freed["deliveries"]) > sum(greedy["deliveries"]) + 20
    assert freed["executed_collisions"] == 0
    capsys.readouterr()
    assert main(["lifelong", "astar-greedy", "--layout", "simple", "--steps", "20", "--standoff-patience", "0"]) == 2
    assert "patience must be an integer >= 1" in capsys.readouterr().out


@pytest.mark.parametrize("helper, named", [
    (["--standoff-patience", "2"], "standoff patience 2"),
    (["--pibt-shield"], "PIBT shield, patience 1"),
    (["--train-through-shield", "--standoff-patience", "2"], "PIBT shield, patience 2"),
])
def test_the_lifelong_training_example_trains_saves_and_compares(tmp_path, helper, named):
    """examples/train_lifelong.py end to end on the simple layout: a model trained lifelong,
    its training deliveries logged, and a table of the model, the control and PIBT on unseen
    task streams with the standoff breaker or the PIBT shield (the model trained through it
    with ``--train-through-shield``)."""
    example = Path(__file__).parents[1] / "examples" / "train_lifelong.py"
    completed = subprocess.run(
        [sys.executable, str(example), "--layout", "simple", "--episodes", "12", "--test-episodes", "2",
         "--test-steps", "40", *helper, "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )
    assert completed.returncode == 0, completed.stderr
    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert [int(row["time/episodes"]) for row in rows] == [10]
    assert float(rows[0]["rollout/deliveries"]) >= 0
    results = json.loads((tmp_path / "lifelong.json").read_text())
    assert [result["method"] for result in results] == [
        f"A*-QMIX, lifelong, {named}", f"A*-greedy (no learning), {named}", "PIBT"]
    assert all(result["n_episodes"] == 2 and result["steps"] == 40 for result in results)
    assert all(result["executed_collisions"] == 0 for result in results)
    if "shield" in named:  # PIBT's steps, shielded or not, never need the rule pool
        assert all(result["intervention_rate"] == 0.0 for result in results)
    model = QMIX.load(tmp_path / "model.zip")
    assert model.n_agents == 5
    trained_through = "--train-through-shield" in helper
    assert (model.pibt_shield, model.shield_patience) == (trained_through, 2 if trained_through else 1)


def test_lifelong_command_with_the_pibt_shield(tmp_path, capsys):
    # the control and an (untrained) QMIX model, shielded: conflict-free, named so, PIBT unchanged
    model, runs = tmp_path / "model.zip", {}
    QMIX("QMixPolicy", make_env("simple"), seed=0).save(model)
    for name, extra in (("plain", []), ("shielded", ["--pibt-shield"])):
        out = tmp_path / f"{name}.json"
        argv = ["lifelong", "pibt", "astar-greedy", str(model), "--layout", "simple", "--steps", "40",
                "--episodes", "2", "--json", str(out), *extra]
        assert main(argv) == 0
        runs[name] = json.loads(out.read_text())
    plain, shielded = runs["plain"], runs["shielded"]
    assert [r["method"] for r in shielded] == [
        "PIBT", "A*-greedy (no learning), PIBT shield, patience 1", "QMIX, PIBT shield, patience 1"]
    assert shielded[0]["deliveries"] == plain[0]["deliveries"]
    assert all(r["intervention_rate"] == 0.0 and r["executed_collisions"] == 0 for r in shielded)
    argv = ["lifelong", "astar-greedy", "--layout", "simple", "--steps", "20", "--pibt-shield", "--json", str(out)]
    assert main([*argv, "--standoff-patience", "3"]) == 0
    assert json.loads(out.read_text())[0]["method"] == "A*-greedy (no learning), PIBT shield, patience 3"
    capsys.readouterr()
    assert main([*argv, "--standoff-patience", "0"]) == 2
    assert "patience must be an integer >= 1" in capsys.readouterr().out
    assert main(["lifelong", "lacam", "--layout", "simple", "--steps", "20", "--pibt-shield"]) == 2
    assert "--pibt-shield makes a fleet's steps conflict-free; a planner's plan" in capsys.readouterr().out
    assert main([*argv, "--progress-patience", "8"]) == 0
    assert json.loads(out.read_text())[0]["method"] == "A*-greedy (no learning), PIBT shield, patience 1, progress patience 8"
    capsys.readouterr()
    assert main([*argv[:-3], "--json", str(out), "--progress-patience", "8"]) == 2  # without --pibt-shield
    assert "a progress patience is the PIBT shield's" in capsys.readouterr().out


def test_the_commands_note_a_model_trained_through_the_shield_tested_without_it(tmp_path, capsys):
    env = make_env("simple", task="random", on_target="restart", max_steps=20)
    model = tmp_path / "shielded.zip"
    QMIX("QMixPolicy", env, seed=0, pibt_shield=True).save(model)
    argv = ["lifelong", str(model), "--layout", "simple", "--steps", "10"]
    assert main(argv) == 0
    assert "trained through the PIBT shield; it is tested without it here (add --pibt-shield)" in capsys.readouterr().out
    assert main([*argv, "--pibt-shield"]) == 0
    assert "trained through the PIBT shield" not in capsys.readouterr().out
    # sb3-agv evaluate says the same of a one-shot model
    one_shot = tmp_path / "one_shot.zip"
    QMIX("QMixPolicy", make_env("simple", task="random", on_target="stay", max_steps=20), seed=0,
         pibt_shield=True).save(one_shot)
    argv = ["evaluate", str(one_shot), "--layout", "simple", "--task", "random", "--on-target", "stay", "--max-steps", "10"]
    assert main(argv) == 0
    assert "trained through the PIBT shield; it is tested without it here (add --pibt-shield)" in capsys.readouterr().out
    assert main([*argv, "--pibt-shield"]) == 0
    assert "trained through the PIBT shield" not in capsys.readouterr().out
    # a learned method's name is no file to load: the command says what to give instead
    assert main(["lifelong", "astar-qmix", "--layout", "simple", "--steps", "10"]) == 2
    assert "astar-qmix is a learned method: give the .zip file" in capsys.readouterr().out
