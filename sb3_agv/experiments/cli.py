"""``sb3-agv sweep``, ``sb3-agv select-eta`` and ``sb3-agv report``.

Examples::

    sb3-agv sweep --preset smoke --out runs/ --workers 2
    sb3-agv sweep --preset paper --out runs/ --dry-run --workers 16
    sb3-agv sweep --preset paper --out runs/ --workers 8 --layouts simple complex
    sb3-agv sweep --preset paper --out runs/ --backend ray --ray-address auto
    sb3-agv sweep --preset random-tasks --out runs/ --env distance_map=parked --layouts congested
    sb3-agv sweep --preset random-tasks --out runs/ --episodes 10000 --layouts large --methods astar-qmix
    sb3-agv sweep --preset paper --out runs/ --set td_lambda=0 --layouts simple --methods qmix astar-qmix
    sb3-agv sweep --preset random-tasks --out runs/ --env observation=guided --layouts simple --select-eta 0.1 1 10
    sb3-agv sweep --preset lifelong --out runs/ --layouts congested --seeds 0 1 2
    sb3-agv select-eta runs/ --etas 0.1 1 10 --validation-tasks 200
    sb3-agv report runs/ --out docs/results
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Optional

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from sb3_agv.envs.layouts import LAYOUTS
from sb3_agv.experiments.eta_selection import VALIDATION_TASKS
from sb3_agv.experiments.formatting import format_duration
from sb3_agv.experiments.plans import SWEEP_PLANS, available_cores, estimate_sweep, get_plan, run_cpu_seconds
from sb3_agv.experiments.runs import TEST_MAPS, RunSpec, read_spec
from sb3_agv.methods import METHOD_NAMES


def register(subparsers) -> None:
    """Add the ``sweep``, ``select-eta`` and ``report`` subcommands to ``sb3-agv``."""
    sweep = subparsers.add_parser(
        "sweep",
        help="run every missing run of a sweep plan (resumable)",
        description="Run every run of a sweep plan that is not complete in --out: complete runs are skipped, "
        "interrupted ones redone, so a killed sweep resumes.",
    )
    sweep.add_argument("--preset", dest="plan", choices=sorted(SWEEP_PLANS), default="smoke", metavar="PLAN",
                       help=f"the sweep plan: {', '.join(sorted(SWEEP_PLANS))} (default: smoke)")
    sweep.add_argument("--out", type=Path, required=True, help="sweep root; runs go to OUT/<layout>/<method>/seed_<seed>")
    sweep.add_argument("--workers", type=int, default=None,
                       help=f"runs at the same time, one core each (default: the cores, here {available_cores()})")
    sweep.add_argument("--backend", choices=("local", "ray"), default="local", help="local processes (default) or Ray tasks")
    sweep.add_argument("--ray-address", default=None, help="join this Ray cluster (e.g. auto); default: start a local Ray")
    sweep.add_argument("--layouts", nargs="+", choices=LAYOUTS, metavar="LAYOUT", help=f"only these layouts ({', '.join(LAYOUTS)})")
    sweep.add_argument("--methods", nargs="+", choices=METHOD_NAMES, metavar="METHOD", help=f"only these methods ({', '.join(METHOD_NAMES)})")
    sweep.add_argument("--seeds", nargs="+", type=int, metavar="SEED",
                       help="these seeds for the learned methods, the control and PIBT instead of the plan's")
    sweep.add_argument("--env", nargs="+", default=[], metavar="KEY=VALUE",
                       help="env options added to the plan's for every run, e.g. distance_map=parked "
                            "(values are read as JSON where they parse, else as text)")
    sweep.add_argument("--set", dest="settings", nargs="+", default=[], metavar="KEY=VALUE",
                       help="settings added to the plan's for every learned run, e.g. td_lambda=0 or eta=3 "
                            "(values are read as JSON where they parse, else as text)")
    sweep.add_argument("--episodes", type=int, default=None, metavar="N",
                       help="training episodes per learned run instead of the plan's (planners and the control train none)")
    sweep.add_argument("--fleet-factors", type=int, nargs="+", default=None, metavar="F",
                       help="test fleet sizes as multiples of the training fleet instead of the plan's (lifelong "
                            "plans, and random-task plans, whose factor 1 is the training fleet's own test), e.g. 1 "
                            "for the training fleet alone")
    sweep.add_argument("--test-maps", nargs="+", default=None, metavar="MAP:AGVS",
                       help="test the random-task runs on other maps too, each with that many AGVs on as many "
                            "unseen tasks (lifelong runs: task streams, with their shield settings) (maps: "
                            f"{', '.join(TEST_MAPS)}), e.g. warehouse-10-20-10-2-1:32 warehouse-10-20-10-2-1:64")
    sweep.add_argument("--select-eta", dest="select_etas", type=float, nargs="+", default=None, metavar="ETA",
                       help="after the runs, choose each guided random-task run's test-time eta among these on "
                            "validation tasks and test it there, as sb3-agv select-eta does (random-task plans only)")
    sweep.add_argument("--validation-tasks", type=int, default=None, metavar="N",
                       help=f"validation tasks per run of --select-eta (default {VALIDATION_TASKS})")
    sweep.add_argument("--dry-run", action="store_true",
                       help="list the runs and their status and estimate the CPU and wall time, run nothing")
    sweep.set_defaults(func=sweep_command)

    select = subparsers.add_parser(
        "select-eta",
        help="choose each guided random-task run's test-time eta on validation tasks, and test it there",
        description="For every complete random-task run of a guided method (astar-qmix, astar-selection) below "
        "RUNS: test the model at each candidate eta on validation tasks disjoint from its test tasks, choose the "
        "eta that solves the most (a tie: the smallest), test the run at it on its own test tasks and write "
        "eta_selection.json to the run folder (a run whose model.zip was not kept is listed and left); "
        "sb3-agv report then shows these tests as a second row.",
    )
    select.add_argument("runs", type=Path, help="the sweep root (the --out of sb3-agv sweep --preset random-tasks)")
    select.add_argument("--etas", type=float, nargs="+", required=True, metavar="ETA", help="the candidate etas (>= 0)")
    select.add_argument("--validation-tasks", type=int, default=VALIDATION_TASKS, metavar="N",
                        help=f"validation tasks per run, after the test tasks' seeds (default {VALIDATION_TASKS})")
    select.add_argument("--layouts", nargs="+", choices=LAYOUTS, metavar="LAYOUT", help="only the runs on these layouts")
    select.add_argument("--redo", action="store_true", help="choose again where a selection with these settings exists")
    select.set_defaults(func=select_eta_command)

    report = subparsers.add_parser(
        "report",
        help="tables, figures and the paper-claims check of a sweep",
        description="Training metrics with Welch p-values against QMIX, Tables 2 and 3 (Markdown, CSV, "
        "printed), figures (PNG) and which of the paper's claims the runs support; for a random-task sweep the "
        "unseen-task table, for a lifelong sweep the throughput table against PIBT.",
    )
    report.add_argument("runs", type=Path, help="the sweep root (the --out of sb3-agv sweep)")
    report.add_argument("--out", type=Path, default=None, help="output folder (default: RUNS/report)")
    report.add_argument("--no-figures", action="store_true", help="skip the figures")
    report.add_argument("--command", default=None, help="the command that made the runs, quoted in report.md")
    report.set_defaults(func=report_command)


def sweep_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv sweep``; exit status 1 when a run failed, 2 for a bad selection, runs in
    ``--out`` made with other settings, ``--select-eta`` on a selection without a guided
    random-task run, or an unavailable backend."""
    from sb3_agv.experiments.sweep import BackendUnavailable, plan_sweep, run_sweep

    console = Console()
    try:
        plan = get_plan(args.plan).with_env_options(_key_values(args.env, "--env"))
        plan = plan.with_hyperparameters(_key_values(args.settings, "--set"))
        if args.episodes is not None:
            plan = plan.with_episodes(args.episodes)
        if args.fleet_factors is not None:
            plan = plan.with_fleet_factors(args.fleet_factors)
        if args.test_maps is not None:
            plan = plan.with_test_maps(_map_fleets(args.test_maps))
        planned = plan_sweep(plan, args.out, args.layouts, args.methods, args.seeds)
        if args.select_etas is None and args.validation_tasks is not None:
            raise ValueError("--validation-tasks sets the validation of --select-eta, which is not given")
        validation_tasks = VALIDATION_TASKS if args.validation_tasks is None else args.validation_tasks
        if args.select_etas is not None:
            _check_eta_selection(planned, args.select_etas, validation_tasks)
    except (TypeError, ValueError) as exc:  # a bad env option, setting or selection, or complete runs made with other settings
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    workers = available_cores() if args.workers is None else args.workers
    if args.dry_run:
        table = Table(title=f"plan {plan.name}: {len(planned)} runs in {args.out}")
        for column in ("layout", "method", "seed", "episodes", "status", "tests (AGVs)"):
            table.add_column(column)
        for run in planned:
            table.add_row(run.spec.layout, run.spec.method, str(run.spec.seed), str(run.spec.episodes), run.status,
                          _tests_cell(run.spec))
        console.print(table)
        if plan.env_kwargs:
            console.print(f"env options of every run: {plan.env_kwargs}")
        _print_estimate(console, planned, workers)
        return 0
    console.print(f"[bold]plan {plan.name}[/bold]: {plan.description}")
    if args.episodes is not None:
        console.print(f"--episodes: {plan.episodes} training episodes per learned run instead of the plan's")
    try:
        result = run_sweep(
            plan,
            args.out,
            workers=workers,
            backend=args.backend,
            ray_address=args.ray_address,
            layouts=args.layouts,
            methods=args.methods,
            seeds=args.seeds,
            console=console,
        )
    except BackendUnavailable as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    console.print(
        f"{len(result.completed)} runs done, {len(result.skipped)} already complete, "
        f"{len(result.failed)} failed, in {result.seconds:.1f} s"
    )
    for folder, error in result.failed:
        console.print(f"[red]failed[/red] {folder}: {escape(error)}")
    if args.select_etas is not None:
        from sb3_agv.experiments.eta_selection import select_eta_below

        # every complete guided run of the selection's layouts below --out, those of earlier sweeps too
        # (a kept selection with the same settings is not made again)
        try:
            results = select_eta_below(args.out, args.select_etas, validation_tasks, args.layouts)
        except ValueError as exc:  # every guided run of the selection failed
            console.print(f"[red]no eta selection:[/red] {escape(str(exc))}")
            return 1
        _print_eta_selections(console, args.out, results, args.select_etas, validation_tasks)
    return 1 if result.failed else 0


def _check_eta_selection(planned, etas: list[float], validation_tasks: int) -> None:
    """Refuse ``--select-eta`` before any run when its settings are bad or the selection has no
    guided random-task run (there would be no eta to choose).

    Raises:
        ValueError: naming the problem.
    """
    from sb3_agv.experiments.eta_selection import candidate_etas, has_test_time_eta

    candidate_etas(etas, validation_tasks)
    if not any(has_test_time_eta(run.spec) for run in planned):
        raise ValueError("--select-eta chooses the test-time eta of guided random-task runs (astar-qmix, "
                         "astar-selection on a random-task plan), and this selection has none")


def select_eta_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv select-eta``; exit status 2 when ``runs`` holds no guided random-task run,
    a bad run file or a bad argument."""
    from sb3_agv.experiments.eta_selection import select_eta_below

    console = Console()
    try:
        results = select_eta_below(args.runs, args.etas, args.validation_tasks, args.layouts, args.redo)
    except ValueError as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    _print_eta_selections(console, args.runs, results, args.etas, args.validation_tasks)
    return 0


def _print_eta_selections(console: Console, root: Path, results, etas: list[float], validation_tasks: int) -> None:
    """The table of :func:`~sb3_agv.experiments.eta_selection.select_eta_below`'s ``results``
    for the runs below ``root``."""
    from sb3_agv.experiments.eta_selection import candidate_etas
    from sb3_agv.experiments.runs import load_run

    etas = candidate_etas(etas, validation_tasks)  # the columns, in the order of validation_solved
    table = Table(title=f"tasks solved: validation ({validation_tasks} per run) at each eta, then the run's "
                        "test at the trained and at the chosen eta, and through the PIBT shield at the chosen eta")
    for column in ("run", "trained eta", *(f"validation, eta {eta:g}" for eta in etas), "chosen eta",
                   "test, trained eta", "test, chosen eta", "shielded, chosen eta", "made"):
        table.add_column(column, overflow="fold")

    def solved(evaluation: Optional[dict]) -> str:  # "-": no such test
        if evaluation is None:
            return "-"
        return f"{sum(e['success'] for e in evaluation['episodes'])} of {len(evaluation['episodes'])}"

    for folder, selection, made in results:
        name = escape(str(folder.relative_to(root)))
        if selection is None:
            table.add_row(name, *["-"] * (len(etas) + 5), "no model.zip")
            continue
        table.add_row(name, f"{selection['training_eta']:g}",
                      *(str(n) for n in selection["validation_solved"]), f"{selection['eta']:g}",
                      solved(load_run(folder).evaluation), solved(selection["evaluation"]),
                      solved(selection.get("pibt_shield_evaluation")), "now" if made else "kept")
    console.print(table)


def _key_values(pairs: list[str], flag: str) -> dict:
    """``--env`` or ``--set`` arguments ``KEY=VALUE`` as a dict; a value is JSON where it parses
    (``100``, ``null``), else the text itself (``parked``).

    Raises:
        ValueError: an argument without ``=``.
    """
    options = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} takes KEY=VALUE pairs, got {pair!r}")
        try:
            options[key] = json.loads(text)
        except json.JSONDecodeError:
            options[key] = text
    return options


def _tests_cell(spec: RunSpec) -> str:
    """The dry run's summary of a run's tests: the AGVs of each (``MAP:AGVS`` on another map than
    the run's layout), and whether the fleet is tested through the PIBT shield too."""
    fleets = [str(n) if name == spec.layout else f"{name}:{n}" for name, n, *_ in spec.tests]
    shielded = any(test[2] for test in spec.tests)  # a test is (map, AGVs, shield, ...), one-shot or lifelong
    return ", ".join(dict.fromkeys(fleets)) + (", shielded too" if shielded else "")


def _map_fleets(pairs: list[str]) -> list[tuple[str, int]]:
    """``--test-maps`` arguments ``MAP:AGVS`` as ``(map, AGVs)`` pairs.

    Raises:
        ValueError: an argument that is not a map, a colon and a whole number.
    """
    tests = []
    for pair in pairs:
        name, sep, agvs = pair.rpartition(":")
        if not (sep and name and agvs.isdigit()):
            raise ValueError(f"--test-maps takes MAP:AGVS pairs, e.g. warehouse-10-20-10-2-1:32, got {pair!r}")
        tests.append((name, int(agvs)))
    return tests


def _print_estimate(console: Console, planned, workers: int) -> None:
    """The dry run's estimate of CPU and wall time, for the whole selection and for what is left."""
    todo = [run_cpu_seconds(run.spec, read_spec(run.folder)) if run.status == "retest" else run.spec
            for run in planned if run.status != "complete"]
    for what, specs in (("all runs", [run.spec for run in planned]), ("runs left", todo)):
        cpu, wall = estimate_sweep(specs, workers)
        console.print(f"estimate, {what} ({len(specs)}): {format_duration(cpu)} CPU time, "
                      f"{format_duration(wall)} wall time with {workers} workers on {available_cores()} cores")
    console.print("(H:MM:SS, from the per-run costs in sb3_agv.experiments.plans.RUN_CPU_SECONDS (trained on random "
                  "tasks RANDOM_TASK_RUN_CPU_SECONDS; both scaled to the fleet), for untrained random-task runs "
                  "RANDOM_TASK_TEST_SECONDS_PER_AGV_STEP (LaCAM LACAM_STATIC_TEST_SECONDS_PER_AGV_STEP, around parked "
                  "AGVs LACAM_AROUND_PARKED_TEST_SECONDS_PER_AGV_STEP), for shielded tests SHIELDED_TEST_SECONDS_PER_AGV_STEP, "
                  "and for lifelong runs LIFELONG_RUN_CPU_SECONDS and LIFELONG_TEST_SECONDS_PER_STEP, measured)")


def report_command(args: argparse.Namespace) -> int:
    """Run ``sb3-agv report``; exit status 2 when ``runs`` holds no complete run or a bad file."""
    from sb3_agv.experiments.report import build_report, print_report, write_report
    from sb3_agv.experiments.throughput import build_throughput_report, throughput_table, write_throughput_report
    from sb3_agv.experiments.unseen import build_unseen_report, unseen_task_table, write_unseen_report

    # the sweeps whose report is one table (their RunSpec property, build, write, table), checked in this order
    table_reports = (("lifelong", build_throughput_report, write_throughput_report, throughput_table),
                     ("random_tasks", build_unseen_report, write_unseen_report, unseen_task_table))
    console = Console()
    try:
        specs = _complete_run_specs(args.runs)
        for kind, build, write, table in table_reports:
            if specs and all(getattr(spec, kind) for spec in specs):
                report = build(args.runs)
                written = write(report, args.out, command=args.command, figures=not args.no_figures)
                console.print(table(report.rows).rich())
                console.print(f"wrote {len(written)} files to {written[0].parent}")
                return 0
            if kind == "lifelong" and any(spec.lifelong for spec in specs):
                raise ValueError(f"{args.runs} mixes lifelong runs with one-shot ones: report each kind from its own root")
        report = build_report(args.runs)
    except ValueError as exc:  # no runs there, or an unreadable run file
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    written = write_report(report, args.out, figures=not args.no_figures, command=args.command)
    print_report(report, console)
    if report.interrupted:
        console.print(f"[yellow]{len(report.interrupted)} interrupted runs left out[/yellow] (rerun the sweep to redo them)")
    console.print(f"wrote {len(written)} files to {written[0].parent}")
    return 0


def _complete_run_specs(root: Path) -> list:
    """The :class:`~sb3_agv.experiments.runs.RunSpec` of every complete run below ``root``, by
    which ``sb3-agv report`` picks the report: all lifelong (``--preset lifelong``): the
    throughput table; all on random tasks (``--preset random-tasks``): the unseen-task table;
    else the paper's.

    Raises:
        ValueError: ``root`` is not a folder, or a run config is unreadable.
    """
    from sb3_agv.experiments.runs import find_runs, read_spec

    complete, _ = find_runs(root)
    return [read_spec(folder) for folder in complete]
