import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_agv.envs import DistanceOracle, GridMap, TaskError, UnreachableGoalError, distance, manhattan, read_scen
from sb3_agv.envs.actions import STOP
from sb3_agv.envs.distance import UNREACHABLE, ParkingTrap, manhattan_lure, move_graph, parking_traps, walled_graph


@st.composite
def random_maps(draw, max_side=9):
    height = draw(st.integers(1, max_side))
    width = draw(st.integers(1, max_side))
    density = draw(st.floats(0.0, 0.5))
    seed = draw(st.integers(0, 2**31 - 1))
    obstacles = np.random.default_rng(seed).random((height, width)) < density
    if obstacles.all():
        obstacles[0, 0] = False
    return GridMap(obstacles)


@settings(max_examples=60, deadline=None)
@given(random_maps(), st.integers(0, 2**31 - 1))
def test_field_and_astar_agree_on_every_query(grid, seed):
    rng = np.random.default_rng(seed)
    free = grid.free_cells()
    goal = free[rng.integers(len(free))]
    field_oracle, astar_oracle = DistanceOracle(grid), DistanceOracle(grid, mode="astar")
    field = field_oracle.field(goal)
    labels = grid.components()
    for cell in free:
        if labels[cell] == labels[goal]:
            assert field_oracle.distance(cell, goal) == astar_oracle.distance(cell, goal)
            assert field_oracle.distance(cell, goal) >= manhattan(cell, goal)
        else:
            assert field[grid.index(cell)] == UNREACHABLE
            with pytest.raises(UnreachableGoalError):
                astar_oracle.distance(cell, goal)
    assert astar_oracle.astar_calls == astar_oracle.queries > 0


def test_field_matches_astar_on_movingai_maps(movingai):
    for name in ("random-32-32-10", "warehouse-10-20-10-2-1"):
        grid = GridMap.from_movingai(movingai / f"{name}.map")
        task = read_scen(movingai / f"{name}-random-1.scen", n_agents=25)
        field_oracle, astar_oracle = DistanceOracle(grid), DistanceOracle(grid, mode="astar")
        for start, goal in task.pairs:
            assert field_oracle.distance(start, goal) == astar_oracle.distance(start, goal)
        assert field_oracle.fields_built == 25


def test_known_detour_distance():
    grid = GridMap.from_ascii(
        """
        .....
        .@@@.
        ..@..
        """.replace(" ", "")
    )
    oracle = DistanceOracle(grid)
    assert manhattan((2, 1), (2, 3)) == 2
    assert oracle.distance((2, 1), (2, 3)) == 10
    assert oracle.distance((2, 3), (2, 3)) == 0


def test_fields_are_cached_and_counted():
    grid = GridMap(np.zeros((6, 6), dtype=bool))
    oracle = DistanceOracle(grid)
    for _ in range(3):
        oracle.distance((0, 0), (5, 5))
    assert oracle.fields_built == 1 and oracle.queries == 3 and oracle.astar_calls == 0
    oracle.reset_counters()
    assert (oracle.fields_built, oracle.queries) == (0, 0)


@settings(max_examples=30, deadline=None)
@given(random_maps(), st.integers(0, 2**31 - 1))
def test_batch_lookups_stay_exact_while_new_goals_keep_arriving(grid, seed):
    # Lifelong episodes ask for a new set of goals nearly every step: the fields of the new goals
    # join the oracle's field matrix as it grows, and every lookup must still be each goal's own field.
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(~grid.obstacles.ravel())
    oracle = DistanceOracle(grid)
    first = oracle.field(grid.cell(int(free[0])))
    asked = {int(free[0])}
    for _ in range(8):
        goals = rng.choice(free, size=min(3, free.size))
        positions = rng.choice(free, size=goals.size)
        fields = [distance.distance_field(grid, grid.cell(int(goal))) for goal in goals]
        if any(field[p] == UNREACHABLE for field, p in zip(fields, positions)):
            continue  # the oracle names such an agent (tested below)
        asked.update(goals.tolist())
        assert oracle.distances(positions, goals).tolist() == [field[p] for field, p in zip(fields, positions)]
        dest = np.where(grid.move_table[positions] >= 0, grid.move_table[positions], positions[:, None])
        assert oracle.action_distances(positions, goals).tolist() == [f[d].tolist() for f, d in zip(fields, dest)]
    assert first.tolist() == distance.distance_field(grid, grid.cell(int(free[0]))).tolist()  # an early field stays valid
    assert not first.flags.writeable and oracle.fields_built == len(asked)


def test_action_distances_in_both_modes():
    grid = GridMap.from_ascii("...\n.@.\n...")
    positions = np.array([grid.index((0, 0)), grid.index((2, 1))])
    goals = np.array([grid.index((2, 2)), grid.index((0, 1))])
    expected = np.array(
        [
            # up (blocked: stays), down, left (blocked), right, stop
            [4, 3, 4, 3, 4],
            [4, 4, 3, 3, 4],
        ]
    )
    for mode in ("field", "astar"):
        oracle = DistanceOracle(grid, mode=mode)
        result = oracle.action_distances(positions, goals)
        np.testing.assert_array_equal(result, expected)
        assert oracle.queries == 10
        np.testing.assert_array_equal(oracle.distances(positions, goals), [4, 4])


def test_unreachable_batch_names_the_agent():
    grid = GridMap.from_ascii("..@..")
    oracle = DistanceOracle(grid)
    with pytest.raises(UnreachableGoalError, match=r"agent 1: goal \(0, 4\) is unreachable from cell \(0, 1\)"):
        oracle.distances(np.array([0, 1]), np.array([1, 4]))


def test_bad_cells_are_named():
    grid = GridMap.from_ascii("..@")
    oracle = DistanceOracle(grid)
    with pytest.raises(TaskError, match=r"goal \(0, 2\) is on an obstacle"):
        oracle.distance((0, 0), (0, 2))
    with pytest.raises(TaskError, match=r"cell \(5, 0\) is outside the 1x3 map"):
        oracle.distance((5, 0), (0, 0))
    with pytest.raises(ValueError, match="unknown oracle mode"):
        DistanceOracle(grid, mode="dijkstra")


# ------------------------------------------------------------------ Manhattan lure
def test_manhattan_lure_scores_the_pocket_a_descending_walk_enters():
    # Walking down or right from (0, 0) towards (3, 3) can enter the pocket (1, 0)-(1, 1):
    # from (1, 1) the goal is 6 away, where a shortest path would have 4 left.
    pocket = GridMap.from_ascii("....\n..@.\n@@@.\n....")
    assert manhattan_lure(pocket, (0, 0), (3, 3)) == 2
    filled = GridMap.from_ascii("....\n@@@.\n@@@.\n....")
    assert manhattan_lure(filled, (0, 0), (3, 3)) == 0
    # A route that must start by moving away is the A*-minus-Manhattan gap, not a lure.
    wall = GridMap.from_ascii("...\n@@.\n...")
    assert DistanceOracle(wall).distance((0, 0), (2, 0)) == 6 and manhattan_lure(wall, (0, 0), (2, 0)) == 0


def test_manhattan_lure_names_bad_cells():
    grid = GridMap.from_ascii("..@..")
    with pytest.raises(UnreachableGoalError, match=r"goal \(0, 4\) cannot be reached from \(0, 0\)"):
        manhattan_lure(grid, (0, 0), (0, 4))
    with pytest.raises(TaskError, match=r"start \(0, 2\) is on an obstacle"):
        manhattan_lure(grid, (0, 2), (0, 0))


@settings(max_examples=60, deadline=None)
@given(random_maps(), st.integers(0, 2**31 - 1))
def test_manhattan_lure_is_even_and_zero_without_obstacles(grid, seed):
    rng = np.random.default_rng(seed)
    labels = grid.components()
    free = grid.free_cells()
    start = free[rng.integers(len(free))]
    same = [c for c in free if labels[c] == labels[start]]
    goal = same[rng.integers(len(same))]
    lure = manhattan_lure(grid, start, goal)
    # A*- and Manhattan distances of two cells have the same parity on a 4-connected grid.
    assert lure >= 0 and lure % 2 == 0
    assert manhattan_lure(GridMap(np.zeros_like(grid.obstacles)), start, goal) == 0


# ------------------------------------------------------------------ parking traps
def test_parking_trap_needs_a_sealed_route_and_a_blocker_that_parks_first():
    # AGV 0 runs along the top aisle (5 steps); AGV 1 parks on (0, 2) after 1 step, before AGV 0
    # passes, and the way round the shelf row takes 4 more steps.
    loop = GridMap.from_ascii("......\n.@@@@.\n......")
    assert parking_traps(loop, [(0, 0), (0, 3)], [(0, 5), (0, 2)]) == [ParkingTrap(0, 1, 4)]
    # From (2, 1) AGV 1 needs 4 steps to (0, 2): AGV 0 is past it after 2, so no trap.
    assert parking_traps(loop, [(0, 0), (2, 1)], [(0, 5), (0, 2)]) == []
    # An AGV that starts on the other's goal leaves it before that one can park there.
    assert parking_traps(loop, [(0, 2), (0, 3)], [(0, 5), (0, 2)]) == []
    # In a single aisle there is no way round: the route is sealed.
    aisle = GridMap.from_ascii(".....")
    assert parking_traps(aisle, [(0, 0), (0, 3)], [(0, 4), (0, 2)]) == [ParkingTrap(0, 1, None)]


def test_parking_traps_name_bad_tasks():
    grid = GridMap.from_ascii("..@..")
    with pytest.raises(TaskError, match="2 starts but 1 goals"):
        parking_traps(grid, [(0, 0), (0, 1)], [(0, 1)])
    with pytest.raises(TaskError, match=r"start \(0, 2\) is on an obstacle"):
        parking_traps(grid, [(0, 2)], [(0, 0)])
    with pytest.raises(UnreachableGoalError, match=r"goal \(0, 4\) cannot be reached from \(0, 0\)"):
        parking_traps(grid, [(0, 0)], [(0, 4)])


@settings(max_examples=60, deadline=None)
@given(random_maps(max_side=7), st.integers(0, 2**31 - 1), st.integers(2, 4))
def test_parking_traps_match_walling_every_goal_in_turn(grid, seed, n_agents):
    rng = np.random.default_rng(seed)
    labels = grid.components()
    free = grid.free_cells()
    start = free[rng.integers(len(free))]
    same = [c for c in free if labels[c] == labels[start]]
    if len(same) < 2 * n_agents:
        return
    cells = [same[k] for k in rng.choice(len(same), size=2 * n_agents, replace=False)]
    starts, goals = cells[:n_agents], cells[n_agents:]
    oracle = DistanceOracle(grid)
    expected = []
    for i in range(n_agents):
        for j in range(n_agents):
            # by definition: j reaches its goal no later than i reaches that cell, and walling it
            # off lengthens (or cuts) i's route
            if j == i or oracle.distance(starts[j], goals[j]) > oracle.distance(starts[i], goals[j]):
                continue
            walled = grid.obstacles.copy()
            walled[goals[j]] = True
            around = DistanceOracle(GridMap(walled)).field(goals[i])[grid.index(starts[i])]
            base = oracle.distance(starts[i], goals[i])
            if around != base:
                expected.append(ParkingTrap(i, j, None if around == UNREACHABLE else int(around - base)))
    assert parking_traps(grid, starts, goals) == expected


# ------------------------------------------------------------------ distances around parked AGVs
LOOP = GridMap.from_ascii("......\n.@@@@.\n......")


def test_distances_around_parked_agvs_take_the_detour():
    oracle = DistanceOracle(LOOP)
    index = LOOP.index
    parked = np.array([index((0, 2))])
    # AGV 0 at (0, 0) -> (0, 5) must go round the shelf row (9 steps instead of 5); AGV 1 at
    # (0, 1) -> (0, 5) too, and its move right, into the parked AGV, leaves it where it is.
    positions, goals = np.array([index((0, 0)), index((0, 1))]), np.array([index((0, 5))] * 2)
    assert oracle.distances(positions, goals).tolist() == [5, 4]
    assert oracle.distances(positions, goals, parked=parked).tolist() == [9, 10]
    #                                        up  down left right stop
    assert oracle.action_distances(positions, goals, parked=parked).tolist() == [[9, 8, 9, 10, 9],
                                                                                 [10, 10, 9, 10, 10]]
    assert oracle.action_distances(positions, goals).tolist() == [[5, 6, 5, 4, 5], [4, 4, 5, 3, 4]]


def test_distances_stay_static_for_a_sealed_goal_and_for_the_parked_agvs_themselves():
    aisle = GridMap.from_ascii(".....")
    oracle = DistanceOracle(aisle)
    positions, goals = np.array([0, 2]), np.array([4, 2])  # AGV 1 is parked on (0, 2), sealing (0, 4) off
    static = oracle.action_distances(positions, goals)
    np.testing.assert_array_equal(oracle.action_distances(positions, goals, parked=np.array([2])), static)
    assert oracle.distances(positions, goals, parked=np.array([2])).tolist() == [4, 0]
    assert oracle.around([2]) is oracle.around(np.array([2, 2]))  # cached per cell set
    assert oracle.around([2]).grid.obstacles.tolist() == [[False, False, True, False, False]]


def test_oracles_round_parked_agvs_are_bounded_by_bytes_the_oldest_evicted_first(monkeypatch):
    grid = GridMap.from_ascii("\n".join(["." * 12] * 12))  # 144 cells: a field is 1,152 bytes
    oracle = DistanceOracle(grid)
    field_bytes = oracle.field((0, 0)).nbytes
    assert oracle.nbytes == field_bytes  # the oracle counts what it caches
    monkeypatch.setattr(distance, "AROUND_CACHE_BYTES", 10 * 2 * field_bytes)
    positions, goals = np.array([0, 1]), np.array([143, 142])
    expected = {}
    for cell in range(20, 60):  # 40 parked sets, 2 fields and their stack each
        expected[cell] = oracle.distances(positions, goals, parked=np.array([cell]))
    cached = list(oracle._around.values())
    assert sum(o.nbytes for o in cached) <= distance.AROUND_CACHE_BYTES + cached[-1].nbytes
    assert len(cached) < 40 and oracle.around([59]) is cached[-1]  # the newest stays
    assert cached[0].grid.obstacles.ravel()[59 - len(cached) + 1]  # the oldest went first
    for cell, distances in expected.items():  # an evicted set is measured again, the same
        np.testing.assert_array_equal(oracle.distances(positions, goals, parked=np.array([cell])), distances)


@settings(max_examples=60, deadline=None)
@given(random_maps(max_side=7), st.integers(0, 2**31 - 1), st.integers(1, 3), st.integers(1, 4))
def test_distances_around_parked_agvs_match_the_walled_map(grid, seed, n_parked, n_driving):
    rng = np.random.default_rng(seed)
    free = [grid.index(c) for c in grid.free_cells()]
    if len(free) < n_parked + 2 * n_driving:
        return
    cells = rng.choice(free, size=n_parked + 2 * n_driving, replace=False)
    parked, positions, goals = cells[:n_parked], cells[n_parked : n_parked + n_driving], cells[n_parked + n_driving :]
    oracle = DistanceOracle(grid)
    labels = grid.components().ravel()
    reachable = labels[positions] == labels[goals]
    positions, goals = positions[reachable], goals[reachable]
    if not positions.size:
        return
    walled = grid.obstacles.copy()
    walled.ravel()[parked] = True
    # the around oracle's graph, cut from the map's, is the walled map's own
    assert (walled_graph(move_graph(grid), parked) != move_graph(GridMap(walled))).nnz == 0
    around = DistanceOracle(GridMap(walled))
    static = oracle.action_distances(positions, goals)
    result = oracle.action_distances(positions, goals, parked=parked)
    for i, (cell, goal) in enumerate(zip(positions.tolist(), goals.tolist())):
        field = around.field(grid.cell(goal))
        if field[cell] == UNREACHABLE:
            assert result[i].tolist() == static[i].tolist()
        else:
            dest = [cell if d < 0 or d in parked else d for d in grid.move_table[cell].tolist()]
            assert result[i].tolist() == field[dest].tolist()
            assert result[i, STOP] >= static[i, STOP]  # parked AGVs only ever lengthen a route
    np.testing.assert_array_equal(oracle.distances(positions, goals, parked=parked), result[:, STOP])
