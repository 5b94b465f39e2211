"""The bundled MovingAI data: names, paths, loading, and the error for an unknown name."""

import pytest

from sb3_agv.data import MOVINGAI_NAMES, available_movingai, load_movingai, movingai_path
from sb3_agv.envs import GridMap, TaskError, make_env, read_scen


def test_every_bundled_name_has_its_files():
    assert available_movingai() == MOVINGAI_NAMES
    for name in MOVINGAI_NAMES:
        for kind in ("map", "scen"):
            assert movingai_path(name, kind).is_file()
    assert (movingai_path("empty-8-8").parent / "README.md").is_file()


def test_load_round_trip():
    grid, task = load_movingai("warehouse-10-20-10-2-1", n_agents=25)
    assert grid == GridMap.from_movingai(movingai_path("warehouse-10-20-10-2-1"))
    assert task == read_scen(movingai_path("warehouse-10-20-10-2-1", "scen"), 25)
    assert (grid.height, grid.width, task.n_agents) == (63, 161, 25)
    assert load_movingai("empty-8-8").task.n_agents == 32
    env = make_env(movingai_path("empty-8-8"), task=movingai_path("empty-8-8", "scen"), n_agents=4)
    env.reset()
    assert env.grid == load_movingai("empty-8-8").grid
    assert env.task == load_movingai("empty-8-8", n_agents=4).task


def test_make_env_takes_a_bundled_name():
    env = make_env("empty-8-8", n_agents=4)
    env.reset()
    assert env.grid == load_movingai("empty-8-8").grid
    assert env.task == load_movingai("empty-8-8", n_agents=4).task  # the bundled scenario is the default task
    assert env.config.name == "empty-8-8"
    random_env = make_env("warehouse-10-20-10-2-1", task="random", n_agents=8, on_target="stay")
    random_env.reset(seed=3)
    assert random_env.grid.shape == (63, 161) and random_env.task.n_agents == 8
    with pytest.raises(ValueError, match="names a layout task"):
        make_env("empty-8-8", task="paper")
    with pytest.raises(ValueError, match="neither a layout .* a bundled MovingAI map .*empty-8-8"):
        make_env("empty-8-9")


def test_bundled_names_reach_the_cli(capsys):
    from sb3_agv.cli import main

    assert main(["solve", "--layout", "empty-8-8", "--agents", "4", "--planner", "cbs"]) == 0
    assert "makespan" in capsys.readouterr().out.lower()


def test_unknown_name_lists_the_bundled_ones():
    for call in (lambda: load_movingai("warehouse"), lambda: movingai_path("warehouse", "scen")):
        with pytest.raises(ValueError, match="unknown MovingAI map 'warehouse'") as error:
            call()
        for name in MOVINGAI_NAMES:
            assert name in str(error.value)
    with pytest.raises(ValueError, match="kind"):
        movingai_path("empty-8-8", "scenario")
    with pytest.raises(TaskError):
        load_movingai("empty-8-8", n_agents=33)


def test_data_module_does_not_import_torch():
    import subprocess
    import sys

    code = "import sys, sb3_agv.data; sb3_agv.data.load_movingai('empty-8-8'); assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
