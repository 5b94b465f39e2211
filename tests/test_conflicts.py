"""The rule pool: each conflict type resolved, and the safety invariant on random inputs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_agv.envs import GridMap, fallback_scores, resolve_conflicts
from sb3_agv.envs.actions import DOWN, LEFT, RIGHT, STOP, UP
from sb3_agv.envs.conflicts import FALLBACK_ORDER, HEAD_ON, NODE, OBSTACLE, OCCUPANCY, resolve_in_order


def resolve(grid, cells, scores):
    positions = np.array([grid.index(c) for c in cells])
    result = resolve_conflicts(grid.move_table, positions, np.asarray(scores, dtype=float))
    ends = [grid.cell(grid.move_table[p, a]) for p, a in zip(positions.tolist(), result.actions.tolist())]
    return result, ends


def prefer(*order):
    """Scores ranking the given actions first to last, the rest below."""
    scores = np.zeros(5)
    for rank, action in enumerate(order):
        scores[action] = 10 - rank
    return scores


def test_obstacle_move_takes_best_valid_alternative():
    grid = GridMap.from_ascii("..@\n...")
    result, ends = resolve(grid, [(0, 1)], [prefer(RIGHT, UP, DOWN)])
    assert result.events[0] == OBSTACLE
    assert result.actions[0] == DOWN and ends == [(1, 1)]


def test_head_on_lower_priority_steps_aside_instead_of_stopping():
    grid = GridMap.from_ascii("...\n...")
    result, ends = resolve(grid, [(0, 0), (0, 1)], [prefer(RIGHT), prefer(LEFT, DOWN, STOP)])
    assert result.actions.tolist() == [RIGHT, DOWN]
    assert result.events.tolist() == [0, HEAD_ON]
    assert ends == [(0, 1), (1, 1)]


def test_node_conflict_higher_priority_wins():
    grid = GridMap.from_ascii("...")
    result, ends = resolve(grid, [(0, 0), (0, 2)], [prefer(RIGHT), prefer(LEFT, RIGHT, STOP)])
    assert result.actions.tolist() == [RIGHT, STOP]
    assert result.events.tolist() == [0, NODE]


def test_a_given_priority_order_decides_who_wins():
    grid = GridMap.from_ascii("...")
    positions = np.array([0, 2])
    scores = np.array([prefer(RIGHT), prefer(LEFT, RIGHT, STOP)])
    result = resolve_conflicts(grid.move_table, positions, scores, priority=[1, 0])
    assert result.actions.tolist() == [STOP, LEFT]
    assert result.events.tolist() == [NODE, 0]


@pytest.mark.parametrize(("positions", "priority", "message"), [
    ([0, 0], None, "two AGVs share a cell"),
    ([0, 2], [0, 0], "priority must order each of the 2 AGVs once"),
    ([0, 2], [1], "priority must order each of the 2 AGVs once"),
])
def test_bad_joint_inputs_are_named(positions, priority, message):
    grid = GridMap.from_ascii("...")
    with pytest.raises(ValueError, match=message):
        resolve_conflicts(grid.move_table, np.array(positions), fallback_scores(np.array([STOP, STOP])), priority=priority)


def test_occupancy_move_into_boxed_in_agent_is_withdrawn():
    # Agent 1 sits at a dead end and can only stay; agent 0 wants its cell.
    grid = GridMap.from_ascii("@@.@\n....")
    result, ends = resolve(grid, [(1, 2), (0, 2)], [prefer(UP), prefer(STOP)])
    assert result.actions.tolist() == [STOP, STOP]
    assert result.events[0] == OCCUPANCY
    assert ends == [(1, 2), (0, 2)]


def test_higher_priority_mover_pushes_lower_priority_agent_out_of_the_way():
    grid = GridMap.from_ascii("....")
    result, ends = resolve(grid, [(0, 0), (0, 1)], [prefer(RIGHT), prefer(STOP, LEFT, RIGHT)])
    assert result.actions.tolist() == [RIGHT, RIGHT]
    assert ends == [(0, 1), (0, 2)]
    assert result.events[1] == NODE


def test_following_and_rotation_are_allowed():
    grid = GridMap.from_ascii("....")
    result, _ = resolve(grid, [(0, 0), (0, 1), (0, 2)], [prefer(RIGHT)] * 3)
    assert result.actions.tolist() == [RIGHT] * 3 and not result.events.any()
    square = GridMap.from_ascii("..\n..")
    # A clockwise rotation of four AGVs around a 2x2 block.
    result, ends = resolve(
        square, [(0, 0), (0, 1), (1, 1), (1, 0)], [prefer(RIGHT), prefer(DOWN), prefer(LEFT), prefer(UP)]
    )
    assert result.actions.tolist() == [RIGHT, DOWN, LEFT, UP]
    assert ends == [(0, 1), (1, 1), (1, 0), (0, 0)]


def test_withdrawal_cascades_along_a_chain_of_followers():
    # 2 at a dead end facing the wall, 1 follows into 2's cell, 0 follows into 1's cell.
    grid = GridMap.from_ascii("....@")
    result, ends = resolve(grid, [(0, 1), (0, 2), (0, 3)], [prefer(RIGHT)] * 3)
    assert result.actions.tolist() == [STOP, STOP, STOP]
    assert ends == [(0, 1), (0, 2), (0, 3)]


def test_fallback_scores_order():
    scores = fallback_scores(np.array([RIGHT, STOP]))
    assert np.argsort(-scores[0], kind="stable").tolist() == [RIGHT, STOP, UP, DOWN, LEFT]
    assert np.argsort(-scores[1], kind="stable").tolist() == [STOP, UP, DOWN, LEFT, RIGHT]
    assert FALLBACK_ORDER[RIGHT] == (RIGHT, STOP, UP, DOWN, LEFT)


@st.composite
def joint_inputs(draw):
    height, width = draw(st.integers(1, 6)), draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    obstacles = rng.random((height, width)) < draw(st.floats(0.0, 0.4))
    free = np.flatnonzero(~obstacles.ravel())
    if free.size == 0:
        obstacles[0, 0] = False
        free = np.array([0])
    n = draw(st.integers(1, free.size))
    positions = rng.choice(free, size=n, replace=False)
    if draw(st.booleans()):
        scores = rng.normal(size=(n, 5))
    else:  # plain actions, many ties
        scores = fallback_scores(rng.integers(0, 5, n))
    return GridMap(obstacles), positions, scores


@settings(max_examples=400, deadline=None)
@given(joint_inputs())
def test_every_joint_move_is_collision_free(inputs):
    grid, positions, scores = inputs
    result = resolve_conflicts(grid.move_table, positions, scores)
    ends = grid.move_table[positions, result.actions]
    assert (ends >= 0).all(), "an executed move left the map or entered an obstacle"
    assert len(set(ends.tolist())) == len(ends), "two AGVs share a cell"
    start_of = {p: i for i, p in enumerate(positions.tolist())}
    for i, (p, e) in enumerate(zip(positions.tolist(), ends.tolist())):
        j = start_of.get(e)
        assert j is None or j == i or ends[j] != p, f"AGVs {i} and {j} swapped"
    # The rule pool only intervenes when the intended action ran into something.
    assert ((result.events != 0) == result.intervened).all()
    np.testing.assert_array_equal(result.intended, np.argmax(scores, axis=1))
    # The highest-priority AGV loses a valid intended move only to an AGV that cannot leave.
    target = grid.move_table[positions[0], result.intended[0]]
    if target >= 0 and result.intervened[0]:
        holder = start_of[target]
        assert ends[holder] == target
    # Deterministic.
    again = resolve_conflicts(grid.move_table, positions, scores)
    np.testing.assert_array_equal(again.actions, result.actions)


def test_blocked_cells_are_obstacles():
    # A parked AGV at (0, 1) (on_target="stay"): nobody may enter its cell.
    grid = GridMap.from_ascii("...\n...")
    positions = np.array([grid.index((0, 0)), grid.index((0, 2))])
    result = resolve_conflicts(grid.move_table, positions, np.array([prefer(RIGHT, DOWN), prefer(LEFT, STOP)]),
                               blocked=[grid.index((0, 1))])
    assert result.actions.tolist() == [DOWN, STOP]
    assert result.events.tolist() == [OBSTACLE, OBSTACLE]


@settings(max_examples=300, deadline=None)
@given(joint_inputs(), st.integers(0, 2**31 - 1))
def test_no_agv_enters_a_blocked_cell(inputs, seed):
    """The invariant with parked AGVs: blocked cells are never entered, no cell is shared, no swap."""
    grid, positions, scores = inputs
    free = np.setdiff1d(np.flatnonzero(~grid.obstacles.ravel()), positions)
    rng = np.random.default_rng(seed)
    blocked = rng.choice(free, size=rng.integers(0, free.size + 1), replace=False)
    result = resolve_conflicts(grid.move_table, positions, scores, blocked=blocked)
    ends = grid.move_table[positions, result.actions]
    assert (ends >= 0).all() and not np.isin(ends, blocked).any()
    assert len(set(ends.tolist())) == len(ends)
    start_of = {p: i for i, p in enumerate(positions.tolist())}
    for i, (p, e) in enumerate(zip(positions.tolist(), ends.tolist())):
        j = start_of.get(e)
        assert j is None or j == i or ends[j] != p
    assert ((result.events != 0) == result.intervened).all()
    if blocked.size == 0:
        np.testing.assert_array_equal(result.actions, resolve_conflicts(grid.move_table, positions, scores).actions)


@settings(max_examples=200, deadline=None)
@given(joint_inputs(), st.integers(0, 2**31 - 1))
def test_fallback_order_rows_resolve_as_the_fallback_scores(inputs, seed):
    """The env's hot path hands the rule pool rows of FALLBACK_ORDER (lists, no scores): the
    same joint move, intentions and events as the scores of fallback_scores."""
    grid, positions, _ = inputs
    actions = np.random.default_rng(seed).integers(0, 5, positions.size)
    blocked = np.setdiff1d(np.flatnonzero(~grid.obstacles.ravel()), positions)[:2]
    by_scores = resolve_conflicts(grid.move_table, positions, fallback_scores(actions), blocked=blocked)
    by_rows = resolve_in_order(grid.move_table, positions, [FALLBACK_ORDER[a] for a in actions.tolist()], blocked=blocked)
    for got, want in zip(by_rows, by_scores):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
