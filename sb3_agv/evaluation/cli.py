"""``sb3-agv solve`` and ``sb3-agv evaluate``.

Examples::

    sb3-agv solve --layout congested --planner cbs
    sb3-agv solve --layout large --planner lacam --anytime --time-limit 5 --plot routes.png
    sb3-agv solve --layout congested --planner lacam --max-makespan 13
    sb3-agv evaluate astar_qmix_large.zip --layout large --episodes 5
    sb3-agv evaluate astar-greedy --layout simple --episodes 5 --on-target finish
    sb3-agv evaluate astar_qmix_congested.zip --layout congested --on-target stay --distance-map parked --eta 10
    sb3-agv evaluate astar_qmix_random.zip --layout large --task random --on-target stay --max-steps 100 --episodes 100 --seed 1000000
    sb3-agv evaluate astar_qmix_random.zip --layout congested --task random --on-target stay --distance-map parked --eta 10 --epsilon 0.05
    sb3-agv evaluate astar-greedy --layout congested --task random --on-target stay --distance-map parked --max-steps 100 --standoff-patience 6
    sb3-agv evaluate astar-greedy --layout congested --task random --on-target stay --distance-map parked --max-steps 100 --pibt-shield
    sb3-agv evaluate lacam --layout congested --agents 32 --task random --on-target stay --distance-map parked --max-steps 100 --episodes 100 --seed 1000000 --time-limit 10
    sb3-agv evaluate pibt --layout warehouse-10-20-10-2-1 --agents 64 --task random --on-target stay --distance-map parked --max-steps 500
    sb3-agv lifelong pibt astar-greedy --layout warehouse-10-20-10-2-1 --agents 16 32 64 --steps 500
    sb3-agv lifelong pibt astar-greedy --layout large --agents 32 --steps 300 --standoff-patience 6
    sb3-agv lifelong pibt astar_qmix_lifelong.zip --layout congested --agents 32 --observation guided --pibt-shield
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Optional

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from sb3_agv.data import MOVINGAI_NAMES
from sb3_agv.envs.config import DISTANCE_MAPS, OBSERVATIONS, ON_TARGET, PIBT_ON_TARGET
from sb3_agv.envs.layouts import LAYOUTS, TASKS
from sb3_agv.methods import CONTROL_METHODS, LEARNED_METHODS, METHODS, PLANNER_METHODS, STEP_PLANNER_METHODS, get_method


def register(subparsers) -> None:
    """Add the ``solve`` and ``evaluate`` subcommands to ``sb3-agv``."""
    solve = subparsers.add_parser(
        "solve",
        help=f"plan a layout's task with a search-based planner ({', '.join(PLANNER_METHODS)})",
        description="Plan collision-free paths for a layout's default task and print their makespan, sum of costs "
        "and planning time.",
    )
    _add_layout_arguments(solve)
    solve.add_argument("--planner", choices=PLANNER_METHODS, default="cbs", help="CBS (optimal) or LaCAM (default: cbs)")
    _add_planner_arguments(solve)
    solve.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the routes as a picture")
    solve.set_defaults(func=solve_command)

    evaluate = subparsers.add_parser(
        "evaluate",
        help="the Table 2 metrics of a saved QMIX/VDN/MAPPO model, the no-learning control or a planner",
        description="Run a saved model greedily (or the no-learning control, or a planner) on a layout and print "
        "the paper's Table 2 metrics.",
    )
    evaluate.add_argument(
        "model",
        metavar="MODEL_OR_METHOD",
        help="a saved model's .zip file (from model.save), or the name of a method that needs no training: "
        f"the control {', '.join(CONTROL_METHODS)} (seeded with --method-seed), a planner "
        f"({', '.join(PLANNER_METHODS)}) or the step planner {', '.join(STEP_PLANNER_METHODS)} (not with --on-target "
        "finish)",
    )
    _add_layout_arguments(evaluate, random_tasks=True)
    evaluate.add_argument("--episodes", type=int, default=1, help="evaluation episodes (default 1)")
    evaluate.add_argument("--seed", type=int, default=0,
                          help="seed of the first episode's task (default 0), and of the methods' own randomness "
                               "unless --method-seed is given")
    _add_method_seed_argument(evaluate, "--seed 1000000 --method-seed S with the run's env options and --episodes "
                                        "repeats a random-task sweep run's test (seed S)")
    _add_eta_argument(evaluate)
    evaluate.add_argument("--epsilon", type=float, default=0.0,
                          help="a fleet's share of random moves per AGV and step, in [0, 1] (default 0: the greedy "
                               "test; seeded with --method-seed); not for planners")
    evaluate.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                          help="move every AGV that has stood still off its goal for K steps: it ranks stop last "
                               "(sb3_agv.evaluation.StandoffBreaker; with --pibt-shield: the shield's patience, "
                               "default 1); not for planners")
    evaluate.add_argument("--pibt-shield", action="store_true",
                          help="make a fleet's steps conflict-free with PIBT, each AGV trying its fleet's move first "
                               "unless it has stood still off its goal for K steps (sb3_agv.evaluation.PIBTShield, "
                               "seeded with --method-seed; with --on-target stay the parked AGVs keep their cells); "
                               "not for planners")
    evaluate.add_argument("--progress-patience", type=int, default=None, metavar="K",
                          help="with --pibt-shield: also hand to PIBT's order every AGV that has gone K steps without "
                               "getting closer to its goal than before; default: no such limit")
    evaluate.add_argument("--seal-guard", action="store_true",
                          help="with --pibt-shield and --on-target stay: keep an AGV off its goal while parking there "
                               "would close the last way of another AGV to its goal (default: off)")
    _add_planner_arguments(evaluate, "for a planner: ")
    evaluate.add_argument("--json", type=Path, default=None,
                          help="also write the results, every episode's included, to this JSON file")
    evaluate.set_defaults(func=evaluate_command)

    lifelong = subparsers.add_parser(
        "lifelong",
        help="throughput of lifelong operation (a new goal at every arrival): PIBT, the control or a saved model",
        description="Run fleets lifelong (on_target='restart': every AGV that reaches its goal gets a new one from "
        "a seeded task stream) on random starts and print goals reached per 100 steps.",
    )
    lifelong.add_argument("methods", nargs="+", metavar="MODEL_OR_METHOD",
                          help=f"{', '.join(STEP_PLANNER_METHODS)} (step-by-step PIBT), the control {', '.join(CONTROL_METHODS)}, "
                               "or a saved model's .zip file")
    lifelong.add_argument("--layout", default="large",
                          help=f"a paper layout ({', '.join(LAYOUTS)}), a bundled MovingAI map "
                               f"({', '.join(MOVINGAI_NAMES)}) or a .map file (default: large)")
    lifelong.add_argument("--agents", type=int, nargs="+", default=None,
                          help="fleet sizes to run (default: the layout's task size)")
    lifelong.add_argument("--steps", type=int, default=500, help="steps per episode (default 500)")
    lifelong.add_argument("--episodes", type=int, default=1, help="episodes per fleet size (default 1)")
    lifelong.add_argument("--seed", type=int, default=0,
                          help="seed of the first episode's task stream (default 0), and of the methods' own "
                               "randomness unless --method-seed is given")
    _add_method_seed_argument(lifelong, "--seed 1000000 --method-seed S with the run's --steps, --episodes and "
                                        "--observation repeats a lifelong sweep run's test (seed S)")
    lifelong.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    _add_observation_argument(lifelong)
    _add_eta_argument(lifelong)
    lifelong.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                          help="move every AGV of the control and the models that has stood still off its goal for K "
                               "steps (sb3_agv.evaluation.StandoffBreaker; with --pibt-shield: the shield's "
                               "patience, default 1); PIBT's steps are unchanged")
    lifelong.add_argument("--pibt-shield", action="store_true",
                          help="make the control's and the models' steps conflict-free with PIBT, each AGV trying "
                               "its fleet's move first unless it has stood still off its goal for K steps "
                               "(sb3_agv.evaluation.PIBTShield, seeded with --method-seed)")
    lifelong.add_argument("--progress-patience", type=int, default=None, metavar="K",
                          help="with --pibt-shield: also hand to PIBT's order every AGV that has gone K steps without "
                               "getting closer to its goal than before (AGVs that shuttle back and forth); default: "
                               "no such limit")
    lifelong.set_defaults(func=lifelong_command)


def _add_planner_arguments(parser: argparse.ArgumentParser, scope: str = "") -> None:
    """The planners' options: ``--time-limit`` (CBS and LaCAM) and LaCAM's ``--anytime``,
    ``--max-makespan`` and ``--no-restarts``; ``scope`` starts each help text."""
    parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                        help=f"{scope}seconds the planner may search per task (default: the planner's, 60; the "
                             "random-task sweep gives 10)")
    parser.add_argument("--anytime", action="store_true", help=f"{scope}LaCAM*: improve the plan until the time limit")
    parser.add_argument("--max-makespan", type=int, default=None, metavar="STEPS",
                        help=f"{scope}LaCAM: restart until a plan takes at most this many steps (default: the env's "
                             "max steps)")
    parser.add_argument("--no-restarts", action="store_true",
                        help=f"{scope}LaCAM: one search until the time limit, whose first plan is kept")


def _planner_options(args: argparse.Namespace, planner: str) -> dict:
    """The constructor arguments of ``planner`` that the planner options give (the planner's own
    defaults for the rest); CBS has no anytime mode nor restarts and ignores LaCAM's options."""
    options = {} if args.time_limit is None else {"time_limit": args.time_limit}
    if planner == "lacam":
        options.update(anytime=args.anytime, max_makespan=args.max_makespan,
                       **({"restart_after": None} if args.no_restarts else {}))
    return options


def _planner_options_given(args: argparse.Namespace) -> bool:
    """Whether any planner option was given on the command line."""
    return args.time_limit is not None or args.anytime or args.max_makespan is not None or args.no_restarts


def _add_method_seed_argument(parser: argparse.ArgumentParser, sweep_note: str) -> None:
    """``--method-seed``: the seed of the methods' own randomness, apart from the tasks' seed."""
    parser.add_argument("--method-seed", type=int, default=None, metavar="S",
                        help="seed of the methods' own randomness: the control's and PIBT's tie-breaks, the PIBT "
                             f"shield's and --epsilon's moves (default: --seed); {sweep_note}")


def _method_seed(args: argparse.Namespace) -> int:
    """The seed of the methods' own randomness: ``--method-seed``, or ``--seed``."""
    return args.seed if args.method_seed is None else args.method_seed


def _add_layout_arguments(parser: argparse.ArgumentParser, random_tasks: bool = False) -> None:
    """The options that describe the env; ``random_tasks`` adds ``--task random`` and ``--max-steps``
    (an evaluation over many episodes, where each episode draws its own task)."""
    parser.add_argument("--layout", default="simple",
                        help=f"a paper layout ({', '.join(LAYOUTS)}), a bundled MovingAI map ({', '.join(MOVINGAI_NAMES)}; "
                             "its scenario is the default task) or a MovingAI .map file with a .scen beside it "
                             "(default: simple)")
    parser.add_argument("--agents", type=int, default=None, help="use the first N AGVs of the task")
    tasks, task_help = TASKS, "a paper layout's task: 'paper' (Table 3's, the default) or 'crossed' (the older, longer one)"
    if random_tasks:
        tasks = (*TASKS, "random")
        task_help += (", or 'random': a new task every episode, drawn from the episode's seed (--seed S, S + 1, ...; "
                      "the random-task sweep tests on seeds from 1000000), with as many AGVs as the layout's task "
                      "unless --agents says otherwise")
    parser.add_argument("--task", choices=tasks, default=None, help=task_help)
    if random_tasks:
        parser.add_argument("--max-steps", type=int, default=None,
                            help="the episode limit in steps (default: three times the task's longest "
                                 "start-to-goal A*-distance; the random-task sweep uses 100)")
    parser.add_argument("--on-target", choices=ON_TARGET, default=None,
                        help="what happens to an AGV that arrives (default: the env's default, 'nothing')")
    parser.add_argument("--distance-map", choices=DISTANCE_MAPS, default=None,
                        help="the map the A*-distances are measured on: 'static' (the default, the paper's) or "
                             "'parked' (round the parked AGVs, for LaCAM's search too; needs --on-target stay)")
    _add_observation_argument(parser)


def _add_observation_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--observation", choices=OBSERVATIONS, default=None,
                        help="what each AGV observes: 'paper' (the default) or 'guided' (and the A*-distance change "
                             "of each action); a model file needs the observation it trained with")


def _add_eta_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--eta", type=float, default=None,
                        help="weight of the A*-distance guidance G in a guided QMIX model's greedy scores Q + eta G "
                             "(default: the model's own, the eta it trained with)")


def _env_from_arguments(args: argparse.Namespace):
    """The env that ``--layout``, ``--agents``, ``--task``, ``--on-target``, ``--distance-map``,
    ``--observation`` and (where the command has it) ``--max-steps`` describe."""
    from sb3_agv.envs.warehouse import make_env

    given = (("task", args.task), ("on_target", args.on_target), ("distance_map", args.distance_map),
             ("observation", args.observation), ("max_steps", getattr(args, "max_steps", None)))
    options = {name: value for name, value in given if value is not None}
    return make_env(args.layout, n_agents=args.agents, **options)


def solve_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv solve``; exit status 1 when the planner fails, 2 on bad input."""
    from sb3_agv.planners import PlanningFailed, make_planner, validate_paths

    console = Console()
    anytime = args.anytime and args.planner == "lacam"
    try:
        env = _env_from_arguments(args)
        planner = make_planner(args.planner, **_planner_options(args, args.planner))
    except ValueError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return 2
    label = get_method(args.planner).label
    env.reset()
    try:
        plan = planner.solve(env)
    except PlanningFailed as failure:
        console.print(f"[red]{label} failed ({failure.reason}):[/red] {escape(str(failure))}", soft_wrap=True)
        return 1
    cost = validate_paths(env.grid, env.starts, env.goals, plan, on_target=env.on_target)
    name = f"{label}*" if anytime else label
    table = Table(title=f"{name} on {env.name} ({env.n_agents} AGVs)")
    for column in ("Planner", "Layout", "AGVs", "Makespan", "Sum of costs", "Time (s)"):
        table.add_column(column, justify="left" if column in ("Planner", "Layout") else "right")
    table.add_row(name, env.name, str(env.n_agents), str(cost.makespan), str(cost.sum_of_costs),
                  f"{planner.last_info['time']:.2f}")
    console.print(table)
    if args.plot is not None:
        from sb3_agv.evaluation.plots import plot_routes

        rollout = {"starts": env.starts, "goals": env.goals, "paths": plan}
        plot_routes(env.grid, rollout, f"{name} on {env.name}: makespan {cost.makespan}, "
                                       f"sum of costs {cost.sum_of_costs}", args.plot)
        console.print(f"routes written to {escape(str(args.plot))}")
    return 0


def evaluate_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv evaluate``; exit status 2 on bad input (file, method, layout, agent count)."""
    from sb3_agv.evaluation.harness import evaluate, results_table
    from sb3_agv.evaluation.noise import EpsilonGreedyFleet

    console = Console()
    try:
        env = _env_from_arguments(args)
        loaded = None if _names_a_built_in(args.model) else _load_model_file(args.model)
        _note_training_shield(console, args.model, loaded, args.pibt_shield)
        method_seed = _method_seed(args)
        if _planner_options_given(args) and args.model not in PLANNER_METHODS:
            raise ValueError(f"--time-limit, --anytime, --max-makespan and --no-restarts set a planner "
                             f"({', '.join(PLANNER_METHODS)}); {args.model} is not one")
        method, name, title = _method_to_evaluate(args.model, env, method_seed, args.eta, loaded,
                                                  _planner_options(args, args.model))
        method, suffix = _with_stuck_agv_help(method, env, method_seed, args.standoff_patience, args.pibt_shield,
                                              args.progress_patience, args.seal_guard)
        title += suffix
        if args.epsilon:
            method = _acting_fleet(method, "--epsilon mixes random moves into a fleet's actions")
            method, title = EpsilonGreedyFleet(method, env.grid, args.epsilon, seed=method_seed), f"{title}, epsilon {args.epsilon:g}"
        result = evaluate(method, env, n_episodes=args.episodes, seed=args.seed, name=name)
    except ValueError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return 2
    console.print(f"[bold]{escape(title)} on {env.name} ({args.episodes} episodes)[/bold]", soft_wrap=True)
    console.print(results_table([result], title="", vertical=True))
    if args.json is not None:
        args.json.write_text(json.dumps({"fleet": title, **result.to_dict()}, indent=2) + "\n")
        console.print(f"results written to {escape(str(args.json))}")
    return 0


def _note_training_shield(console: Console, model: str, saved, pibt_shield: bool) -> None:
    """Say so when the model ``saved`` (None for a built-in method) from the file ``model``
    trained through the PIBT shield and is tested without it."""
    if getattr(saved, "pibt_shield", False) and not pibt_shield:
        console.print(f"[yellow]note:[/yellow] {escape(model)} trained through the PIBT shield; it is "
                      "tested without it here (add --pibt-shield)", soft_wrap=True)


def _acting_fleet(method, what: str):
    """``method``, checked to be a fleet policy that a test-time wrapper can act through.

    Raises:
        ValueError: ``method`` is a planner (its plan is replayed, it takes no actions); the
            message starts with ``what`` the wrapper does.
    """
    if not callable(getattr(method, "act", None)):
        raise ValueError(f"{what}; a planner's plan is replayed as planned")
    return method


def _with_stuck_agv_help(method, env, seed: int, standoff_patience: Optional[int], pibt_shield: bool = False,
                         progress_patience: Optional[int] = None, seal_guard: bool = False):
    """``(method, name suffix)`` with the help of ``--standoff-patience`` / ``--pibt-shield`` on
    ``env``'s map (:func:`~sb3_agv.evaluation.pibt_shield.with_stuck_agv_help`); ``method``
    itself and ``""`` when neither is asked for.

    Raises:
        ValueError: ``method`` is a planner, a patience that is not an integer >= 1, or the shield
            on an env whose AGVs leave the map (``on_target="finish"``).
    """
    from sb3_agv.evaluation.pibt_shield import with_stuck_agv_help

    if not pibt_shield and standoff_patience is None and progress_patience is None and not seal_guard:
        return method, ""
    if pibt_shield and env.on_target not in PIBT_ON_TARGET:
        raise ValueError("--pibt-shield drives AGVs that stay on the map or park at their goals; with --on-target "
                         "finish they leave it")
    what = "--pibt-shield makes a fleet's steps conflict-free" if pibt_shield else "--standoff-patience moves stuck AGVs"
    return with_stuck_agv_help(_acting_fleet(method, what), env.grid, seed, standoff_patience, pibt_shield,
                               progress_patience, stay=env.on_target == "stay", seal_guard=seal_guard)


def lifelong_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv lifelong``; exit status 2 on bad input (map, method, fleet size, step count)."""
    from sb3_agv.envs.warehouse import make_env
    from sb3_agv.evaluation.lifelong import evaluate_lifelong, lifelong_table
    from sb3_agv.planners import make_step_planner

    console = Console(width=160)  # the table is wide; do not let a narrow or piped terminal truncate it
    results = []
    method_seed = _method_seed(args)
    model_files = [model for model in args.methods if model not in STEP_PLANNER_METHODS and not _names_a_built_in(model)]
    try:
        loaded = {model: _load_model_file(model) for model in model_files}  # once, for every fleet size
        for model, saved in loaded.items():
            _note_training_shield(console, model, saved, args.pibt_shield)
        for n_agents in args.agents or [None]:
            env = make_env(args.layout, task="random", n_agents=n_agents, on_target="restart", max_steps=args.steps,
                           observation=args.observation or "paper")
            for model in args.methods:
                if model in STEP_PLANNER_METHODS:
                    method, name = make_step_planner(model, env, seed=method_seed), METHODS[model].label
                else:
                    method, name, _ = _method_to_evaluate(model, env, method_seed, args.eta, loaded.get(model))
                    if model in model_files and len(model_files) > 1:  # two QMIX rows: say which file is which
                        name = f"{name} ({model})"
                    method, suffix = _with_stuck_agv_help(method, env, method_seed, args.standoff_patience,
                                                          args.pibt_shield, args.progress_patience)
                    name += suffix
                results.append(evaluate_lifelong(method, env, n_episodes=args.episodes, seed=args.seed, name=name))
    except ValueError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True)
        return 2
    console.print(lifelong_table(results))
    if args.json is not None:
        args.json.write_text(json.dumps([result.to_dict() for result in results], indent=2) + "\n")
        console.print(f"results written to {escape(str(args.json))}")
    return 0


def _names_a_built_in(model: str) -> bool:
    """Whether ``sb3-agv evaluate MODEL_OR_METHOD`` reads ``model`` as a registered control,
    planner or step planner; anything else is read as a saved model file."""
    return model in CONTROL_METHODS or model in PLANNER_METHODS or model in STEP_PLANNER_METHODS


def _load_model_file(model: str):
    """The fleet model saved in the file ``model``.

    Raises:
        ValueError: a learned method's name (it needs its trained model file), or a file that is
            not a fleet model.
    """
    from sb3_agv.evaluation.loading import load_model

    if model in LEARNED_METHODS and not Path(model).exists():
        raise ValueError(f"{model} is a learned method: give the .zip file of a trained {get_method(model).label} model")
    return load_model(model)


def _method_to_evaluate(model: str, env, seed: int, eta: Optional[float] = None, loaded=None,
                        planner_options: Optional[dict] = None):
    """``(method, name in the table, title)`` for ``sb3-agv evaluate MODEL_OR_METHOD``: a
    registered control or planner by name (the planner built with ``planner_options``, default
    its own defaults), otherwise a saved model file (a QMIX / VDN model acts through
    :meth:`~sb3_agv.QMIX.policy_for` on ``env``'s map and fleet; ``eta``, when given, replaces a
    guided model's weight of G). ``loaded``: the file's model, when the caller has loaded it
    already (:func:`_load_model_file`).

    Raises:
        ValueError: a learned method's name (it needs its trained model file), a file that is
            not a fleet model, a model that cannot drive ``env``'s fleet, or ``eta`` for anything
            but a guided QMIX model or a negative or non-finite ``eta``.
    """
    if _names_a_built_in(model):
        from sb3_agv.evaluation.controls import make_control
        from sb3_agv.planners import make_planner, make_step_planner

        if eta is not None:
            raise ValueError(f"--eta weighs a guided QMIX model's guidance; {model} has none")
        if model in CONTROL_METHODS:
            method = make_control(model, env, seed=seed)
        elif model in STEP_PLANNER_METHODS:
            method = make_step_planner(model, env, seed=seed)
        else:
            method = make_planner(model, **(planner_options or {}))
        return method, METHODS[model].label, model
    loaded = _load_model_file(model) if loaded is None else loaded
    if eta is not None:
        if not getattr(loaded, "guided_exploration", False):
            raise ValueError(f"--eta weighs a guided QMIX model's guidance; {Path(model).name} is not guided "
                             "(it trained without G: QMIX, VDN, A*-Distance Reward only or MAPPO)")
        if not math.isfinite(eta) or eta < 0:
            raise ValueError(f"--eta must be a finite number >= 0, got {eta}")
        loaded.eta = eta
    # QMIX / VDN drive the given env's fleet on its own map (any size without agent ids)
    method = loaded.policy_for(env) if hasattr(loaded, "policy_for") else loaded
    return method, type(loaded).__name__, Path(model).name
