import numpy as np
import pytest

from sb3_agv.envs import GridMap, Scenario, TaskError, read_scen, sample_task, write_scen


def test_read_scen_converts_x_to_column(movingai):
    task = read_scen(movingai / "empty-8-8-random-1.scen", n_agents=2)
    # First row: start x=1 y=4, goal x=4 y=7.
    assert task.pairs == [((4, 1), (7, 4)), ((0, 1), (2, 3))]
    assert read_scen(movingai / "warehouse-10-20-10-2-1-random-1.scen").n_agents == 1000


def test_read_scen_errors(tmp_path, movingai):
    with pytest.raises(TaskError, match="has 32"):
        read_scen(movingai / "empty-8-8-random-1.scen", n_agents=33)
    bad = tmp_path / "bad.scen"
    bad.write_text("version 1\n0\tm.map\t8\t8\t1\tx\t3\t3\t1.0\n")
    with pytest.raises(TaskError, match="line 2: start/goal coordinates are not integers"):
        read_scen(bad)
    bad.write_text("0\tm.map\t8\t8\t1\t1\t3\t3\t1.0\n")
    with pytest.raises(TaskError, match="version"):
        read_scen(bad)
    bad.write_text("version 1\n0\tm.map\t8\t8\n")
    with pytest.raises(TaskError, match="line 2 has 4 fields"):
        read_scen(bad)


def test_write_scen_round_trip(tmp_path):
    grid = GridMap.from_ascii("....\n.@..\n....")
    task = Scenario(((0, 0), (2, 3)), ((2, 0), (0, 3)))
    path = tmp_path / "t.scen"
    path.write_text(write_scen(task, grid, "t.map"))
    assert read_scen(path) == task
    assert path.read_text().splitlines()[1].endswith("\t2")


def test_scenario_shape_errors():
    with pytest.raises(TaskError, match="2 starts but 1 goals"):
        Scenario(((0, 0), (0, 1)), ((1, 1),))
    with pytest.raises(TaskError, match="no agents"):
        Scenario((), ())
    with pytest.raises(TaskError, match="asked for 3 agents"):
        Scenario(((0, 0),), ((0, 1),)).head(3)


def test_sample_task_properties(movingai):
    grid = GridMap.from_movingai(movingai / "random-32-32-10.map")
    labels = grid.components()
    for seed in range(5):
        task = sample_task(grid, 50, seed)
        task.validate(grid)
        assert all(s != g for s, g in task.pairs)
        assert all(labels[s] == labels[g] for s, g in task.pairs)
    assert sample_task(grid, 10, 4) == sample_task(grid, 10, np.random.default_rng(4))


def test_sample_task_fills_a_tight_region():
    grid = GridMap.from_ascii("...@.")  # largest region: 3 cells
    task = sample_task(grid, 3, 0)
    assert set(task.starts) == set(task.goals) == {(0, 0), (0, 1), (0, 2)}
    with pytest.raises(TaskError, match="largest free region"):
        sample_task(grid, 4, 0)
