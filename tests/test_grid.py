import numpy as np
import pytest

from sb3_agv.envs import GridMap, MapFormatError
from sb3_agv.envs.actions import MOVES, action_between

CORRIDOR = """
.....
.@@@.
.....
"""


def test_ascii_parsing_marks_every_obstacle_character():
    grid = GridMap.from_ascii(".@T\nO#.\n")
    assert grid.shape == (2, 3)
    assert grid.obstacles.tolist() == [[False, True, True], [True, True, False]]
    assert grid.n_free == 2
    assert grid.free_cells() == [(0, 0), (1, 2)]


def test_neighbors_follow_action_order_and_skip_obstacles():
    grid = GridMap.from_ascii(CORRIDOR)
    assert grid.neighbors((0, 0)) == [(1, 0), (0, 1)]
    assert grid.neighbors((0, 2)) == [(0, 1), (0, 3)]
    assert not grid.is_free((1, 1)) and not grid.is_free((-1, 0)) and grid.is_free((2, 4))


def test_move_table_matches_moves_and_blocks_invalid_targets():
    grid = GridMap.from_ascii(CORRIDOR)
    for cell in grid.free_cells():
        for action, (dr, dc) in enumerate(MOVES.tolist()):
            target = (cell[0] + dr, cell[1] + dc)
            expected = grid.index(target) if grid.is_free(target) else -1
            assert grid.move_table[grid.index(cell), action] == expected
    assert (grid.move_table[grid.index((1, 1))] == -1).all()


def test_movingai_round_trip(movingai):
    for name in ("empty-8-8", "random-32-32-10", "warehouse-10-20-10-2-1"):
        grid = GridMap.from_movingai(movingai / f"{name}.map")
        assert GridMap.from_movingai_text(grid.to_movingai()) == grid
    warehouse = GridMap.from_movingai(movingai / "warehouse-10-20-10-2-1.map")
    assert warehouse.shape == (63, 161)
    assert GridMap.from_movingai(movingai / "random-32-32-10.map").obstacles.sum() == 102


def test_numpy_loader_copies_and_freezes():
    array = np.zeros((3, 3), dtype=bool)
    grid = GridMap(array)
    array[0, 0] = True
    assert not grid.obstacles[0, 0]
    with pytest.raises(ValueError):
        grid.obstacles[0, 0] = True


def test_components_and_connectivity():
    split = GridMap.from_ascii("..@..\n..@..")
    assert not split.is_connected()
    assert split.components()[0, 0] != split.components()[0, 4]
    assert GridMap.from_ascii(CORRIDOR).is_connected()
    # random tasks are drawn from the largest component: here the six cells right of the wall
    lopsided = GridMap.from_ascii(".@...\n.@...")
    assert lopsided.largest_component().tolist() == [2, 3, 4, 7, 8, 9]
    assert not lopsided.largest_component().flags.writeable
    assert GridMap.from_ascii("@@").largest_component().size == 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("..x\n...", r"unknown map character 'x' at row 0, col 2"),
        ("...\n..", r"ragged rows: row 0 has 3 characters but row 1 has 2"),
        ("", "no rows"),
    ],
)
def test_bad_ascii_maps_are_named(text, message):
    with pytest.raises(MapFormatError, match=message):
        GridMap.from_ascii(text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("type octile\nheight 2\nwidth 2\nmap\n..\n", "height 2 but the map has 1 rows"),
        ("type octile\nheight 1\nwidth 3\nmap\n..\n", "width 3 but rows have 2"),
        ("type octile\nwidth 2\nmap\n..\n", "no 'height' line"),
        ("type octile\nheight 1\nwidth 2\n..\n", "not a 'key value' header line"),
        ("type octile\nheight 1\nwidth 2\nmap\n.?\n", "unknown map character '\\?'"),
    ],
)
def test_bad_movingai_files_are_named(text, message):
    with pytest.raises(MapFormatError, match=message):
        GridMap.from_movingai_text(text)


def test_non_boolean_array_is_rejected():
    with pytest.raises(MapFormatError, match="dtype bool"):
        GridMap(np.zeros((2, 2)))


def test_action_between():
    assert action_between((3, 3), (2, 3)) == 0
    assert action_between((3, 3), (3, 4)) == 3
    assert action_between((3, 3), (3, 3)) == 4
    with pytest.raises(ValueError, match="not adjacent"):
        action_between((3, 3), (4, 4))
