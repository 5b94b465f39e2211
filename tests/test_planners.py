"""Plan validation, CBS optimality against exhaustive search, LaCAM validity and completeness."""

import heapq
import itertools

import numpy as np
import pytest

from sb3_agv.envs import GridMap, TaskError, load_layout, make_env, read_scen, sample_task
from sb3_agv.envs.actions import STOP
from sb3_agv.envs.distance import manhattan_lure, parking_traps
from sb3_agv.planners import CBS, LaCAM, PlanningFailed, validate_paths
from sb3_agv.planners.base import Deadline
from sb3_agv.planners.validation import (
    EarlyArrivalError,
    EndpointError,
    IllegalMoveError,
    InvalidPlanError,
    NodeConflictError,
    SwapConflictError,
)

OPEN_2x3 = GridMap.from_ascii("""
...
...
""")

# A dead-end corridor (row 0, the left end closed) with a branch down at column 3. AGV 0 sits
# deepest and must leave through the branch, so AGVs 1 and 2, whose goals are deeper still,
# have to back out past the branch first and come back.
DEAD_END = GridMap.from_ascii("""
......
@@@.@@
@@@.@@
""")
DEAD_END_TASK = ([(0, 0), (0, 1), (0, 2)], [(2, 3), (0, 0), (0, 1)])


def tiny_maps():
    """Small connected maps for exhaustive comparisons: open rooms, a ring, and one-cell
    corridors between junctions (where CBS's corridor reasoning applies)."""
    return [
        GridMap.from_ascii("...\n...\n..."),
        GridMap.from_ascii("...\n.@.\n..."),
        GridMap.from_ascii("....\n.@@.\n...."),
        GridMap.from_ascii("..@\n...\n@.."),
        GridMap.from_ascii("....\n@.@.\n...."),
        GridMap.from_ascii(".....\n.@.@.\n....."),
        GridMap.from_ascii("......\n@.@@.@\n......"),
    ]


def tiny_instances(n_agents, count, seed):
    """Random tasks on :func:`tiny_maps`; an AGV may start on its goal. Some have no plan
    (three AGVs on a ring cannot change their cyclic order)."""
    rng = np.random.default_rng(seed)
    maps = tiny_maps()
    for k in range(count):
        grid = maps[k % len(maps)]
        free = grid.free_cells()
        starts = [free[i] for i in rng.choice(len(free), n_agents, replace=False)]
        goals = [free[i] for i in rng.choice(len(free), n_agents, replace=False)]
        yield grid, starts, goals


def joint_moves(grid, config, frozen):
    """Every conflict-free joint move from ``config``; frozen AGVs stay."""
    options = [[cell] if frozen[i] else [cell] + grid.neighbors(cell) for i, cell in enumerate(config)]
    for nxt in itertools.product(*options):
        if len(set(nxt)) < len(nxt):
            continue
        if any(nxt[i] == config[j] and nxt[j] == config[i] and i != j
               for i in range(len(nxt)) for j in range(i + 1, len(nxt))):
            continue
        yield nxt


def brute_force_sum_of_costs(grid, starts, goals):
    """Optimal sum of costs (each AGV's cost = time it last arrives and stays) by Dijkstra over
    (configuration, finished flags); an AGV on its goal may finish for free, then it stays,
    and each step costs one per unfinished AGV."""
    start = (tuple(starts), (False,) * len(starts))
    best = {start: 0}
    heap = [(0, start)]
    while heap:
        cost, (config, finished) = heapq.heappop(heap)
        if cost > best[(config, finished)]:
            continue
        if all(finished):
            return cost
        successors = []
        for i, cell in enumerate(config):
            if not finished[i] and cell == goals[i]:
                successors.append((0, (config, finished[:i] + (True,) + finished[i + 1:])))
        step = sum(not f for f in finished)
        successors += [(step, (nxt, finished)) for nxt in joint_moves(grid, config, finished)]
        for extra, state in successors:
            if cost + extra < best.get(state, 1 << 30):
                best[state] = cost + extra
                heapq.heappush(heap, (cost + extra, state))
    return None


def brute_force_sum_of_loss(grid, starts, goals, stay=False):
    """Optimal sum of loss (one per AGV-step not resting on the goal) by Dijkstra over
    configurations: LaCAM*'s objective. With ``stay``, an AGV parks at its goal the first
    time it gets there (it never moves again and nobody may enter its cell); the sum of loss
    is then the sum of costs."""
    goals = tuple(goals)
    best = {tuple(starts): 0}
    heap = [(0, tuple(starts))]
    while heap:
        cost, config = heapq.heappop(heap)
        if cost > best[config]:
            continue
        if config == goals:
            return cost
        frozen = [stay and cell == goal for cell, goal in zip(config, goals)]
        for nxt in joint_moves(grid, config, frozen):
            extra = sum(not (a == b == g) for a, b, g in zip(config, nxt, goals))
            if cost + extra < best.get(nxt, 1 << 30):
                best[nxt] = cost + extra
                heapq.heappush(heap, (cost + extra, nxt))
    return None


def sum_of_loss(plan, goals):
    return sum(not (path[t] == path[t + 1] == goal) for path, goal in zip(plan, goals) for t in range(len(path) - 1))


# -------------------------------------------------------------------------- validation
def test_validate_returns_makespan_and_sum_of_costs():
    grid = GridMap.from_ascii("....")
    starts, goals = [(0, 0), (0, 3)], [(0, 1), (0, 3)]
    # AGV 0 passes its goal, goes on, comes back at time 3; AGV 1 starts on its goal and stays.
    plan = [[(0, 0), (0, 1), (0, 2), (0, 1)], [(0, 3)]]
    assert validate_paths(grid, starts, goals, plan) == (3, 3)


def test_validate_allows_following_and_rotations():
    grid = GridMap.from_ascii("...\n...")
    # Following along the top row.
    follow = [[(0, 0), (0, 1)], [(0, 1), (0, 2)]]
    assert validate_paths(grid, [(0, 0), (0, 1)], [(0, 1), (0, 2)], follow) == (1, 2)
    # Four AGVs rotating around the 2x2 block on the left.
    ring = [(0, 0), (0, 1), (1, 1), (1, 0)]
    rotation = [[ring[i], ring[(i + 1) % 4]] for i in range(4)]
    assert validate_paths(grid, ring, ring[1:] + ring[:1], rotation) == (1, 4)


@pytest.mark.parametrize(
    "starts, goals, plan, error, words",
    [
        ([(0, 0)], [(0, 2)], [[(0, 1), (0, 2)]], EndpointError, ["agent 0", "(0, 1)", "start (0, 0)"]),
        ([(0, 0)], [(0, 2)], [[(0, 0), (0, 1)]], EndpointError, ["agent 0", "goal (0, 2)"]),
        ([(0, 0)], [(0, 2)], [[(0, 0), (0, 2)]], IllegalMoveError, ["agent 0", "jumps", "(0, 0)", "(0, 2)"]),
        ([(0, 0)], [(0, 0)], [[(0, 0), (-1, 0), (0, 0)]], IllegalMoveError, ["(-1, 0)", "time 1", "outside"]),
        ([(0, 0), (0, 2)], [(0, 2), (0, 0)], [[(0, 0), (0, 1), (0, 2)], [(0, 2), (0, 1), (0, 0)]],
         NodeConflictError, ["agents 0 and 1", "(0, 1)", "time 1"]),
        ([(0, 0), (0, 1)], [(0, 1), (0, 0)], [[(0, 0), (0, 1)], [(0, 1), (0, 0)]],
         SwapConflictError, ["agents 0 and 1", "swap", "(0, 0)", "(0, 1)", "times 0 and 1"]),
        # AGV 1 runs into AGV 0, which rests on its goal after its path ended.
        ([(0, 0), (1, 1)], [(0, 1), (0, 2)], [[(0, 0), (0, 1)], [(1, 1), (1, 1), (0, 1), (0, 2)]],
         NodeConflictError, ["agents 0 and 1", "(0, 1)", "time 2"]),
    ],
)
def test_validate_names_the_offence(starts, goals, plan, error, words):
    with pytest.raises(error) as info:
        validate_paths(OPEN_2x3, starts, goals, plan)
    assert isinstance(info.value, ValueError)
    for word in words:
        assert word in str(info.value)


def test_validate_names_obstacles_and_reports_the_earliest_conflict():
    grid = GridMap.from_ascii(".@.\n...")
    with pytest.raises(IllegalMoveError, match=r"cell \(0, 1\) at time 1 is an obstacle"):
        validate_paths(grid, [(0, 0)], [(0, 2)], [[(0, 0), (0, 1), (0, 2)]])
    # A swap at time 1 comes before a node conflict at time 2.
    plan = [[(1, 0), (1, 1), (1, 2), (1, 2)], [(1, 1), (1, 0), (1, 0), (1, 0)], [(0, 2), (0, 2), (1, 2), (0, 2)]]
    with pytest.raises(SwapConflictError) as info:
        validate_paths(grid, [(1, 0), (1, 1), (0, 2)], [(1, 2), (1, 0), (0, 2)], plan)
    assert info.value.agents == (0, 1) and info.value.time == 1


def test_validate_rejects_malformed_plans():
    with pytest.raises(InvalidPlanError, match="2 starts and 2 goals but 1 paths"):
        validate_paths(OPEN_2x3, [(0, 0), (0, 1)], [(0, 1), (0, 0)], [[(0, 0)]])
    with pytest.raises(InvalidPlanError, match="agent 0: path is empty"):
        validate_paths(OPEN_2x3, [(0, 0)], [(0, 0)], [[]])


# ------------------------------------------------------------------------------- CBS
@pytest.mark.parametrize("heuristic", ["wdg", "cg", "none"])
def test_cbs_is_optimal_against_exhaustive_search(heuristic):
    cases = list(tiny_instances(2, 21, seed=1)) + list(tiny_instances(3, 63, seed=2))
    solved = 0
    for grid, starts, goals in cases:
        optimum = brute_force_sum_of_costs(grid, starts, goals)
        if optimum is None:
            continue  # CBS cannot prove that no plan exists; LaCAM can (tested below)
        planner = CBS(time_limit=30, heuristic=heuristic)
        plan = planner.solve(grid, starts, goals)
        cost = validate_paths(grid, starts, goals, plan)
        assert cost.sum_of_costs == optimum, (grid.to_ascii(), starts, goals)
        assert planner.last_info["root_bound"] <= planner.last_info["best_bound"] == optimum
        assert all(len(path) == cost.makespan + 1 for path in plan)
        solved += 1
    assert solved >= 50


def test_cbs_handles_goals_in_the_way():
    # AGV 0's goal (0, 1) lies on AGV 1's only way: AGV 0 must wait (or pass its goal and come
    # back) until AGV 1 is through, so resting early on the goal is not allowed.
    grid = GridMap.from_ascii("...\n@.@")
    starts, goals = [(0, 0), (1, 1)], [(0, 1), (0, 2)]
    plan = CBS().solve(grid, starts, goals)
    assert validate_paths(grid, starts, goals, plan).sum_of_costs == brute_force_sum_of_costs(grid, starts, goals)


def test_cbs_solves_the_dead_end_by_backing_out():
    starts, goals = DEAD_END_TASK
    plan = CBS(time_limit=30).solve(DEAD_END, starts, goals)
    cost = validate_paths(DEAD_END, starts, goals, plan)
    assert cost.sum_of_costs == brute_force_sum_of_costs(DEAD_END, starts, goals)
    for agent in (1, 2):  # both must move away from their goals first
        columns = [cell[1] for cell in plan[agent]]
        assert max(columns) > starts[agent][1]


def test_cbs_is_optimal_on_the_small_paper_layouts():
    for name, task, lower_bound in (("simple", "crossed", 119), ("complex", "crossed", 140),
                                    ("simple", "paper", 90), ("complex", "paper", 73)):
        layout = load_layout(name, task)
        plan = CBS(time_limit=30).solve(layout.grid, layout.task.starts, layout.task.goals)
        # The sum of the AGVs' distances is a lower bound; reaching it proves optimality.
        assert validate_paths(layout.grid, layout.task.starts, layout.task.goals, plan).sum_of_costs == lower_bound


def test_cbs_limits_raise_planning_failed():
    layout = load_layout("congested", "crossed")
    with pytest.raises(PlanningFailed, match="max_nodes=2") as info:
        CBS(max_nodes=2).solve(layout.grid, layout.task.starts, layout.task.goals)
    assert info.value.reason == "node_limit"
    planner = CBS(time_limit=0.05)
    with pytest.raises(PlanningFailed, match="ran out of time") as info:
        planner.solve(layout.grid, layout.task.starts, layout.task.goals)
    assert info.value.reason == "time_limit"
    assert planner.last_info["best_bound"] is None or f"bound {planner.last_info['best_bound']}" in str(info.value)


def test_planners_reject_bad_arguments():
    with pytest.raises(ValueError, match="time_limit"):
        CBS(time_limit=0)
    with pytest.raises(ValueError, match="max_nodes"):
        CBS(max_nodes=0)
    with pytest.raises(ValueError, match="heuristic"):
        CBS(heuristic="perfect")
    with pytest.raises(ValueError, match="needs starts and goals"):
        LaCAM().solve(OPEN_2x3)
    with pytest.raises(ValueError, match="GridMap or a WarehouseEnv"):
        LaCAM().solve("simple", [(0, 0)], [(0, 1)])
    with pytest.raises(TaskError, match="agent 0: start"):
        CBS().solve(GridMap.from_ascii(".@."), [(0, 1)], [(0, 0)])


# ----------------------------------------------------------------------------- LaCAM
def test_lacam_plans_are_valid_on_random_instances():
    grid = GridMap.from_movingai_text(
        "type octile\nheight 8\nwidth 8\nmap\n........\n.@@..@@.\n........\n..@..@..\n"
        "..@..@..\n........\n.@@..@@.\n........\n")
    rng = np.random.default_rng(0)
    for n_agents in (2, 8, 20, 40):
        task = sample_task(grid, n_agents, rng)
        plan = LaCAM(time_limit=30).solve(grid, task.starts, task.goals)
        cost = validate_paths(grid, task.starts, task.goals, plan)
        assert all(len(path) == cost.makespan + 1 for path in plan)


def test_lacam_solves_the_dead_end_and_anytime_improves_to_optimal():
    starts, goals = DEAD_END_TASK
    first = LaCAM(time_limit=30).solve(DEAD_END, starts, goals)
    validate_paths(DEAD_END, starts, goals, first)
    star = LaCAM(time_limit=30, anytime=True)
    best = star.solve(DEAD_END, starts, goals)
    validate_paths(DEAD_END, starts, goals, best)
    assert star.last_info["optimal"]
    assert sum_of_loss(best, goals) == brute_force_sum_of_loss(DEAD_END, starts, goals) <= sum_of_loss(first, goals)


def test_lacam_star_is_optimal_in_sum_of_loss_on_tiny_instances():
    outcomes = set()
    for grid, starts, goals in tiny_instances(3, 12, seed=2):
        optimum = brute_force_sum_of_loss(grid, starts, goals)
        planner = LaCAM(time_limit=30, anytime=True)
        if optimum is None:
            with pytest.raises(PlanningFailed) as info:
                planner.solve(grid, starts, goals)
            assert info.value.reason == "unsolvable"
        else:
            plan = planner.solve(grid, starts, goals)
            validate_paths(grid, starts, goals, plan)
            assert planner.last_info["optimal"]
            assert sum_of_loss(plan, goals) == optimum
        outcomes.add(optimum is None)
    assert outcomes == {True, False}  # both kinds of instance were checked


def test_lacam_reports_unsolvable_instances():
    # Two AGVs must swap in a corridor with no room to pass.
    with pytest.raises(PlanningFailed, match="no plan exists") as info:
        LaCAM().solve(GridMap.from_ascii("..."), [(0, 0), (0, 2)], [(0, 2), (0, 0)])
    assert info.value.reason == "unsolvable"


def test_lacam_on_movingai_warehouse(movingai):
    grid = GridMap.from_movingai(movingai / "warehouse-10-20-10-2-1.map")
    task = read_scen(movingai / "warehouse-10-20-10-2-1-random-1.scen", 50)
    plan = LaCAM(time_limit=60).solve(grid, task.starts, task.goals)
    validate_paths(grid, task.starts, task.goals, plan)


def test_solve_accepts_an_env_and_uses_its_task():
    env = make_env("complex")
    env.reset()
    for planner in (CBS(), LaCAM()):
        from_env = planner.solve(env)
        assert from_env == planner.solve(env.grid, env.starts, env.goals)
        validate_paths(env.grid, env.starts, env.goals, from_env)
    with pytest.raises(ValueError, match="not both"):
        CBS().solve(env, env.starts, env.goals)


@pytest.mark.slow
def test_cbs_solves_congested():
    layout = load_layout("congested", "crossed")
    plan = CBS(time_limit=120).solve(layout.grid, layout.task.starts, layout.task.goals)
    assert validate_paths(layout.grid, layout.task.starts, layout.task.goals, plan).sum_of_costs == 341


@pytest.mark.slow
def test_lacam_pushes_a_chain_longer_than_the_default_recursion_limit():
    n_agents = 1200  # AGV 0, at the back of a packed corridor, pushes every other AGV ahead
    grid = GridMap.from_ascii("." * (n_agents + 2))
    starts, goals = [(0, i) for i in range(n_agents)], [(0, i + 2) for i in range(n_agents)]
    plan = LaCAM(time_limit=120).solve(grid, starts, goals)
    assert validate_paths(grid, starts, goals, plan) == (2, 2 * n_agents)


def test_make_planner_builds_the_registry_planners():
    from sb3_agv.methods import PLANNER_METHODS, get_method
    from sb3_agv.planners import make_planner

    for name in PLANNER_METHODS:
        planner = make_planner(name, time_limit=5)
        assert type(planner).__name__ == get_method(name).algorithm and planner.time_limit == 5
    assert make_planner("lacam", anytime=True, seed=3).anytime
    with pytest.raises(ValueError, match="unknown planner 'qmix'; expected one of cbs, lacam"):
        make_planner("qmix")


# ------------------------------------------------------------------- paper tasks (Table 3)
#: Table 3 of the paper: optimal (CBS) makespan and LaCAM's makespan of each default task.
TABLE_3_CBS = {"simple": 22, "complex": 20, "large": 16, "congested": 13}
PAPER_TASK_LACAM = {"simple": 22, "complex": 20, "large": 18, "congested": 24}
#: (sum of A*-distances, sum of Manhattan distances) of each paper task.
PAPER_TASK_SUMS = {"simple": (90, 90), "complex": (73, 65), "large": (141, 141), "congested": (81, 81)}
#: The largest Manhattan lure of an AGV of each paper task: the paper's Manhattan-reward
#: learners solve simple and complex, so no AGV there is drawn into a pocket (tools/make_layouts.py).
PAPER_TASK_MAX_LURE = {"simple": 2, "complex": 2, "large": 6, "congested": 4}


@pytest.mark.parametrize("name", list(TABLE_3_CBS))
def test_paper_tasks_reproduce_table_3(name):
    layout = load_layout(name)
    starts, goals = layout.task.starts, layout.task.goals
    cbs = CBS(time_limit=20)
    plan = cbs.solve(layout.grid, starts, goals)
    assert validate_paths(layout.grid, starts, goals, plan).makespan == TABLE_3_CBS[name]
    assert cbs.last_info["nodes_generated"] < 200  # well under a second (bench_planners.py)
    lacam = LaCAM(time_limit=20)
    validate_paths(layout.grid, starts, goals, lacam.solve(layout.grid, starts, goals))
    assert lacam.last_info["makespan"] == PAPER_TASK_LACAM[name]
    env = make_env(name)
    env.reset()
    astar = sum(env.oracle.distance(s, g) for s, g in zip(starts, goals))
    manhattan = sum(abs(s[0] - g[0]) + abs(s[1] - g[1]) for s, g in zip(starts, goals))
    assert (astar, manhattan) == PAPER_TASK_SUMS[name]
    assert max(manhattan_lure(layout.grid, s, g) for s, g in zip(starts, goals)) == PAPER_TASK_MAX_LURE[name]
    # No AGV is sealed in by another parked on its goal (with on_target="stay").
    assert parking_traps(layout.grid, starts, goals) == []


# ------------------------------------------------------------------ on_target="stay"
def test_validate_stay_rejects_early_arrivals_and_entering_a_parked_agv():
    grid = GridMap.from_ascii("....")
    # AGV 0 passes its goal (0, 1) at time 1 and comes back at time 3.
    plan = [[(0, 0), (0, 1), (0, 2), (0, 1)], [(0, 3), (0, 3), (0, 3), (0, 2)]]
    assert validate_paths(grid, [(0, 0), (0, 3)], [(0, 1), (0, 2)], plan).makespan == 3
    with pytest.raises(EarlyArrivalError, match=r"agent 0: reaches its goal \(0, 1\) at time 1") as info:
        validate_paths(grid, [(0, 0), (0, 3)], [(0, 1), (0, 2)], plan, on_target="stay")
    assert (info.value.agents, info.value.time) == ((0,), 1)
    # AGV 0 parks at (0, 1) at time 1; AGV 1 drives through it at time 2.
    plan = [[(0, 0), (0, 1)], [(0, 3), (0, 2), (0, 1), (0, 0)]]
    with pytest.raises(NodeConflictError, match="agents 0 and 1 both occupy"):
        validate_paths(grid, [(0, 0), (0, 3)], [(0, 1), (0, 0)], plan, on_target="stay")
    # An AGV that starts on its goal is parked from time 0.
    with pytest.raises(EarlyArrivalError, match="at time 0"):
        validate_paths(grid, [(0, 0)], [(0, 0)], [[(0, 0), (0, 1), (0, 0)]], on_target="stay")
    assert validate_paths(grid, [(0, 0)], [(0, 0)], [[(0, 0), (0, 0)]], on_target="stay").makespan == 0
    with pytest.raises(ValueError, match="on_target must be 'nothing' or 'finish' or 'stay', got 'park'"):
        validate_paths(grid, [(0, 0)], [(0, 0)], [[(0, 0)]], on_target="park")
    for planner in (CBS, LaCAM):
        with pytest.raises(ValueError, match="on_target must be None or 'nothing'.*got 'park'"):
            planner(on_target="park")


def test_cbs_and_lacam_star_are_optimal_under_stay_against_exhaustive_search():
    cases = list(tiny_instances(2, 21, seed=1)) + list(tiny_instances(3, 42, seed=2))
    solved = unsolvable = 0
    for grid, starts, goals in cases:
        optimum = brute_force_sum_of_loss(grid, starts, goals, stay=True)
        if optimum is None:
            for distance_map in ("static", "parked"):  # dropping sealing configurations keeps it complete
                with pytest.raises(PlanningFailed) as info:
                    LaCAM(time_limit=30, on_target="stay", distance_map=distance_map).solve(grid, starts, goals)
                assert info.value.reason == "unsolvable"
            unsolvable += 1
            continue
        # This checks optimality, not speed: CBS runs on its node budget alone, not the clock. One
        # 3-AGV waiting puzzle takes it ~2,500 nodes, 5-20 s, under stay (its constraint tree must
        # prove every sum of costs up to 19 infeasible), and past 120 s on a loaded machine. LaCAM*
        # around parked AGVs prunes with distances round them: still a lower bound, so still optimal.
        for planner in (CBS(time_limit=None, on_target="stay"), LaCAM(time_limit=30, anytime=True, on_target="stay"),
                        LaCAM(time_limit=30, anytime=True, on_target="stay", distance_map="parked")):
            plan = planner.solve(grid, starts, goals)
            cost = validate_paths(grid, starts, goals, plan, on_target="stay")
            assert cost.sum_of_costs == optimum, (type(planner).__name__, grid.to_ascii(), starts, goals)
        for distance_map in ("static", "parked"):
            plan = LaCAM(time_limit=30, on_target="stay", distance_map=distance_map).solve(grid, starts, goals)
            validate_paths(grid, starts, goals, plan, on_target="stay")
        solved += 1
    assert solved >= 40 and unsolvable >= 1


def test_lacam_around_parked_agvs_plans_an_unseen_congested_task_within_its_episode():
    # On the static map an AGV parked in a one-cell aisle lengthens no distance, so PIBT keeps
    # leading AGVs into closed aisles: the first plan of LaCAM on this task (16 AGVs) is longer
    # than the 100-step episode. Around the parked AGVs it fits.
    # One search each (no restarts), so that the distances alone make the difference.
    makespans = {}
    for distance_map in ("static", "parked"):
        env = make_env("congested", task="random", on_target="stay", distance_map=distance_map, max_steps=100)
        env.reset(seed=1000000)
        planner = LaCAM(time_limit=None, restart_after=None)  # follows the env's distance map
        plan = planner.solve(env)
        makespans[distance_map] = validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay").makespan
        env.reset(seed=1000000)
        info = replay(env, plan)
        assert info["success"] == (makespans[distance_map] <= 100)
        if distance_map == "static":
            assert planner.last_info["sealing_configs"] == 0  # on the static map it cannot tell
    assert makespans["parked"] <= 100 < makespans["static"]
    # the planner's own distance map overrides the env's
    explicit = LaCAM(time_limit=None, distance_map="static", restart_after=None).solve(env)
    assert validate_paths(env.grid, env.starts, env.goals, explicit, on_target="stay").makespan == makespans["static"]


def congested_32_agvs(task_seed):
    """An unseen congested task with 32 AGVs, around parked AGVs, in a 100-step episode."""
    env = make_env("congested", n_agents=32, task="random", on_target="stay", distance_map="parked", max_steps=100)
    env.reset(seed=task_seed)
    return env


def test_lacam_around_parked_agvs_drops_configurations_that_seal_an_agv_in():
    # 32 AGVs on congested: PIBT's next configurations park AGVs in aisles that others still
    # need; the search drops them (a sealed AGV can never arrive), PIBT keeps those AGVs off
    # their goals from there on, and the plan replays unchanged. Dropping alone stalled on this
    # task: the constraint tree branches on the AGVs farthest from their goals first and did not
    # reach the parking ones within 10 s (one search: restarts could hide that).
    env = congested_32_agvs(1000028)
    planner = LaCAM(time_limit=30, restart_after=None)
    plan = planner.solve(env)
    cost = validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay")
    assert planner.last_info["sealing_configs"] > 0
    env.reset(seed=1000028)
    info = replay(env, plan)
    assert info["success"] and info["makespan"] == cost.makespan <= 100


def test_lacam_restarts_until_its_plan_fits_the_episode():
    # One search's first plan of this task takes 113 steps, past the env's 100-step episode;
    # restarted with new tie-breaks, LaCAM finds a plan that fits.
    env = congested_32_agvs(1000000)
    once = LaCAM(time_limit=30, restart_after=None)
    long_plan = once.solve(env)
    assert validate_paths(env.grid, env.starts, env.goals, long_plan, on_target="stay").makespan > 100
    assert once.last_info["attempts"] == 1
    restarted = LaCAM(time_limit=30)
    plan = restarted.solve(env)
    cost = validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay")
    assert restarted.last_info["attempts"] >= 2 and cost.makespan <= 100
    assert restarted.last_info["nodes_generated"] > len(plan[0])  # counted over every attempt
    env.reset(seed=1000000)
    info = replay(env, plan)
    assert info["success"] and info["makespan"] == cost.makespan
    # a bound of one's own: the first attempt's plan (the one search's) fits it
    relaxed = LaCAM(time_limit=30, max_makespan=200)
    assert relaxed.solve(env) == long_plan and relaxed.last_info["attempts"] == 1


def test_lacam_restarts_a_search_that_stalls():
    # On this task one search of 3 s finds no plan (nor of 10 s); attempts restarted after
    # 0.5 s, 1 s, ... find one within the episode.
    env = congested_32_agvs(1000076)
    once = LaCAM(time_limit=3, restart_after=None)
    with pytest.raises(PlanningFailed, match="no plan within 3 s") as failure:
        once.solve(env)
    assert failure.value.reason == "time_limit" and once.last_info["attempts"] == 1
    restarted = LaCAM(time_limit=10)
    plan = restarted.solve(env)
    assert restarted.last_info["attempts"] >= 2
    assert validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay").makespan <= 100
    assert restarted.last_info["first_solution_time"] <= restarted.last_info["time"] < 10


def test_lacam_restarts_for_a_shorter_plan_when_asked_one():
    # The paper's congested task: the first plan takes 29 steps; asked for CBS's optimal makespan
    # (13, also the longest distance of an AGV to its goal), the restarts find such a plan.
    env = make_env("congested", on_target="stay", max_steps=100)
    env.reset()
    first = LaCAM(restart_after=None).solve(env)
    assert validate_paths(env.grid, env.starts, env.goals, first, on_target="stay").makespan == 29
    planner = LaCAM(time_limit=30, max_makespan=13)
    plan = planner.solve(env)
    assert validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay").makespan == 13
    assert planner.last_info["attempts"] >= 2


def test_lacam_keeps_its_first_plan_when_no_plan_can_fit_the_episode():
    # simple's AGVs need up to 22 steps: a 5-step episode can hold no plan, so nothing restarts
    env = make_env("simple", on_target="stay", max_steps=5)
    env.reset()
    planner = LaCAM(time_limit=30)
    plan = planner.solve(env)
    assert validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay").makespan == 22
    assert planner.last_info["attempts"] == 1 and planner.last_info["time"] < 5


def test_lacam_rejects_restart_settings_it_cannot_use():
    for restart_after in (0, -1.0, "1"):
        with pytest.raises(ValueError, match="restart_after must be a positive number of seconds or None"):
            LaCAM(restart_after=restart_after)
    for max_makespan in (0, 1.5):
        with pytest.raises(ValueError, match="max_makespan must be a positive integer or None"):
            LaCAM(max_makespan=max_makespan)


def test_a_deadline_split_in_parts_ends_at_the_first_of_the_two_ends():
    whole = Deadline(100.0)
    part = whole.within(0.01)
    assert part.start == whole.start and part.end < whole.end
    assert whole.within(1000.0).end == whole.end
    assert Deadline(None).within(5.0).end is not None


def test_lacam_around_parked_agvs_proves_a_task_sealed_from_the_start_unsolvable():
    # AGV 0 starts parked on its goal in a one-cell corridor that AGV 1 must pass.
    grid = GridMap.from_ascii("....")
    planner = LaCAM(on_target="stay", distance_map="parked")
    with pytest.raises(PlanningFailed, match="no plan exists") as info:
        planner.solve(grid, [(0, 1), (0, 0)], [(0, 1), (0, 3)])
    assert info.value.reason == "unsolvable" and planner.last_info["nodes_generated"] == 1


def test_lacam_rejects_a_distance_map_it_cannot_read():
    with pytest.raises(ValueError, match="distance_map must be None or 'static' or 'parked', got 'round'"):
        LaCAM(distance_map="round")
    with pytest.raises(ValueError, match="needs on_target='stay'"):
        LaCAM(distance_map="parked").solve(OPEN_2x3, [(0, 0)], [(1, 2)])


def replay(env, plan):
    """Step ``env`` (reset) through ``plan``; returns the episode summary of the last info."""
    from sb3_agv.evaluation.harness import action_between

    info = {}
    for t in range(max(len(path) for path in plan) - 1):
        if not env.agents:
            break
        actions = [action_between(path[t], path[t + 1]) if t + 1 < len(path) else STOP for path in plan]
        _, _, _, _, info = env.step_arrays(np.array(actions))
        assert not info["intervened"].any(), f"the rule pool replaced a planned move at time {t}"
        assert env.positions == [path[min(t + 1, len(path) - 1)] for path in plan]
    return info


@pytest.mark.parametrize("name", ["simple", "complex", "large", "congested"])
def test_stay_plans_replay_unchanged_through_the_env(name):
    env = make_env(name, on_target="stay")
    env.reset()
    for planner in (CBS(time_limit=30), LaCAM(time_limit=30)):  # the planners follow the env's on_target
        plan = planner.solve(env)
        cost = validate_paths(env.grid, env.starts, env.goals, plan, on_target="stay")
        env.reset()
        info = replay(env, plan)
        assert env.agents == [] and info["success"]
        assert (info["makespan"], info["sum_of_costs"]) == (cost.makespan, cost.sum_of_costs)
        assert env.parked_mask.all()


def test_stay_plans_of_tiny_instances_replay_unchanged():
    for grid, starts, goals in tiny_instances(3, 42, seed=3):
        if brute_force_sum_of_loss(grid, starts, goals, stay=True) is None:
            continue
        env = make_env(grid, task=list(zip(starts, goals)), on_target="stay", max_steps=100)
        env.reset()
        plan = CBS(time_limit=30).solve(env)
        cost = validate_paths(grid, starts, goals, plan, on_target="stay")
        if not env.agents:  # every AGV starts parked
            continue
        info = replay(env, plan)
        assert info["success"] and (info["makespan"], info["sum_of_costs"]) == tuple(cost)
