"""Sweeps: every missing run of a sweep plan, on local processes or on Ray.

A sweep looks at each run folder below the output root: a complete run (its marker exists)
is skipped, an interrupted one is redone from scratch, a missing one is done, and a complete
lifelong run that the plan asks more tests of (more fleet sizes, the shield's progress
patience) is re-tested from its saved model, keeping what it recorded. So a killed sweep
resumes where it stopped, and a sweep can be spread over several sittings.

Backends:

* ``"local"``: one fresh Python process per run, at most ``workers`` at a time (default: one
  per core, :func:`~sb3_agv.experiments.plans.available_cores`, since more processes than
  cores slow every run), torch and its BLAS limited to one thread each so that parallel runs
  do not fight for cores.
* ``"ray"``: one Ray task per run (one CPU each, a fresh worker process per task), at most
  ``workers`` in flight. ``ray_address`` joins a running cluster; without it a local Ray
  starts with ``workers`` CPUs. A task runs in a scratch folder on its worker and returns the
  files, which the driver writes, so the workers need not share a file system with it.

Both backends call the same run function with the same spec, so the same seeds give the
same results (up to the recorded wall times).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Literal, Optional, Sequence, Union

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

import sb3_agv
from sb3_agv.experiments.formatting import format_duration
from sb3_agv.experiments.plans import SweepPlan, available_cores, get_plan
from sb3_agv.experiments.runs import COMPLETE_FILE, RunSpec, resumed_spec, run_status, write_run_files
from sb3_agv.experiments.worker import execute_run_to_files

BACKENDS = ("local", "ray")
#: Environment variables that cap the thread pools of torch's math libraries in a run process.
SINGLE_THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
_REFRESH_SECONDS = 0.5
#: File a failed run leaves in its folder: the run process's error output.
ERROR_FILE = "error.log"
#: Lines of a failed run's error output shown in the sweep's display and result.
ERROR_LINES = 12


class BackendUnavailable(RuntimeError):
    """The requested backend cannot run here (for example Ray is not installed)."""


@dataclass(frozen=True)
class PlannedRun:
    """A run of a sweep and where it stands.

    Attributes:
        spec: the run, with every test its complete folder recorded
            (:func:`~sb3_agv.experiments.runs.resumed_spec`).
        folder: its folder below the sweep root.
        status: ``"complete"``, ``"interrupted"``, ``"missing"`` or ``"retest"`` before the
            sweep (see :func:`~sb3_agv.experiments.runs.run_status`).
    """

    spec: RunSpec
    folder: Path
    status: str


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        completed: folders of the runs this sweep did (or re-tested).
        skipped: folders of runs that were already complete.
        failed: ``(folder, end of the error output)`` of runs that raised; the whole output
            is in ``folder/error.log``. They stay incomplete and the next sweep redoes them.
        seconds: wall time of the sweep.
    """

    completed: list[Path] = field(default_factory=list)
    skipped: list[Path] = field(default_factory=list)
    failed: list[tuple[Path, str]] = field(default_factory=list)
    seconds: float = 0.0


def plan_sweep(
    plan: Union[str, SweepPlan],
    out: Union[str, PathLike],
    layouts: Optional[Sequence[str]] = None,
    methods: Optional[Sequence[str]] = None,
    seeds: Optional[Sequence[int]] = None,
) -> list[PlannedRun]:
    """The runs of ``plan`` (restricted to ``layouts`` / ``methods`` / ``seeds``) with their
    folder below ``out`` and their current status. A complete run keeps every test it recorded:
    asked fewer it is complete, asked others it is re-tested with them added.

    Args:
        plan: a plan name (``"paper"``, ``"smoke"``) or a :class:`SweepPlan`.
        out: the sweep root.
        layouts, methods, seeds: restrict the plan's runs (see :meth:`SweepPlan.runs`).

    Raises:
        ValueError: an unknown plan, layout or method; RunConflictError when a complete run
            in ``out`` was made with other settings.
        TypeError: a learned run with a setting its method does not take (e.g. ``--set``).
    """
    plan = get_plan(plan) if isinstance(plan, str) else plan
    root = Path(out)
    specs = plan.runs(layouts, methods, seeds)
    learned = [spec for spec in specs if spec.is_trained]
    if learned:
        from sb3_agv.experiments.training import check_settings  # torch: learned runs only

        for spec in learned:
            check_settings(spec)
    planned = []
    for spec in specs:
        folder = root / spec.relative_path
        spec = resumed_spec(folder, spec)
        planned.append(PlannedRun(spec, folder, run_status(folder, spec)))
    return planned


def run_sweep(
    plan: Union[str, SweepPlan],
    out: Union[str, PathLike],
    *,
    workers: Optional[int] = None,
    backend: Literal["local", "ray"] = "local",
    ray_address: Optional[str] = None,
    layouts: Optional[Sequence[str]] = None,
    methods: Optional[Sequence[str]] = None,
    seeds: Optional[Sequence[int]] = None,
    console: Optional[Console] = None,
) -> SweepResult:
    """Do every run of the plan that is not complete yet.

    Args:
        plan: a plan name (``"paper"``, ``"smoke"``) or a :class:`SweepPlan`.
        out: the sweep root; run folders go to ``out/<layout>/<method>/seed_<seed>``.
        workers: runs at the same time (local processes, or Ray tasks in flight); default:
            one per available core.
        backend: ``"local"`` or ``"ray"``.
        ray_address: address of a running Ray cluster (``"auto"``, ``"ray://host:10001"``);
            only with ``backend="ray"``.
        layouts, methods, seeds: restrict the plan's runs.
        console: where the progress display goes (default: a rich console on stdout); a
            console that is not a terminal gets one line per finished run.

    Returns:
        A :class:`SweepResult`.

    Raises:
        ValueError: bad ``workers``, backend, plan or selection.
        BackendUnavailable: ``backend="ray"`` without Ray installed.
    """
    workers = available_cores() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if ray_address is not None and backend != "ray":
        raise ValueError("ray_address needs backend='ray'")
    planned = plan_sweep(plan, out, layouts, methods, seeds)
    result = SweepResult(skipped=[p.folder for p in planned if p.status == "complete"])
    todo = [p for p in planned if p.status != "complete"]
    console = console or Console()
    start = time.perf_counter()
    if todo:
        runner = _LocalBackend(workers) if backend == "local" else _RayBackend(workers, ray_address)
        try:
            _drive(runner, todo, workers, result, len(planned), console)
        finally:
            runner.close()
    result.seconds = time.perf_counter() - start
    return result


def _drive(runner, todo: list[PlannedRun], workers: int, result: SweepResult, total: int, console: Console) -> None:
    """Keep ``workers`` runs in flight until all are done, updating the display.

    ``runner`` is a backend (:class:`_LocalBackend`, :class:`_RayBackend`):
    ``submit(spec, folder) -> handle`` starts a run, ``wait(handles, timeout)`` returns
    ``(handle, error text or None)`` for the runs that ended within ``timeout`` seconds,
    ``close()`` stops what still runs.
    """
    queue = list(todo)
    in_flight: dict[Any, PlannedRun] = {}
    display = _SweepDisplay(console, total, len(result.skipped))
    with display:
        while queue or in_flight:
            # Submit: top the backend up to `workers` runs.
            while queue and len(in_flight) < workers:
                run = queue.pop(0)
                in_flight[runner.submit(run.spec, run.folder)] = run
                display.update(result, len(in_flight), len(queue))
            # Collect: a short wait, so the display's clock keeps moving while runs take minutes.
            for handle, error in runner.wait(list(in_flight), _REFRESH_SECONDS):
                run = in_flight.pop(handle)
                if error is None:
                    result.completed.append(run.folder)
                else:
                    run.folder.mkdir(parents=True, exist_ok=True)  # kept without a marker: redone next time
                    (run.folder / ERROR_FILE).write_text(error + "\n")
                    error = _last_lines(error)
                    result.failed.append((run.folder, error))
                display.finished(run, error)
            display.update(result, len(in_flight), len(queue))


class _SweepDisplay:
    """Rich progress bar: runs done / running / left, elapsed time and estimated time left.

    The estimate is the time left at this sweep's pace so far (runs finished per second,
    with all workers), which is rough while run lengths differ by layout.
    """

    def __init__(self, console: Console, total: int, already_done: int):
        self.console = console
        self.already_done = already_done
        self.start = time.perf_counter()
        self.progress = Progress(
            TextColumn("[bold]sweep"),
            BarColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[counts]}"),
            TimeElapsedColumn(),
            TextColumn("ETA {task.fields[eta]}"),
            console=console,
            disable=not console.is_terminal,
        )
        self.task = self.progress.add_task("runs", total=total, completed=already_done, counts="", eta="?")

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)

    def update(self, result: SweepResult, running: int, queued: int) -> None:
        """Redraw the bar and its counts from ``result`` and the runs in flight and queued."""
        finished = len(result.completed) + len(result.failed)
        done = self.already_done + len(result.completed)
        counts = f"{done} done, {running} running, {running + queued} left"
        if result.failed:
            counts += f", {len(result.failed)} failed"
        elapsed = time.perf_counter() - self.start
        eta = format_duration(elapsed / finished * (running + queued)) if finished else "?"
        self.progress.update(self.task, completed=done + len(result.failed), counts=counts, eta=eta)

    def finished(self, run: PlannedRun, error: Optional[str]) -> None:
        """Print one line for a run that ended (with the end of its error when it failed)."""
        name = f"{run.spec.layout}/{run.spec.method}/seed {run.spec.seed}"
        if error is None:
            self.console.print(f"done   {name}")
        else:
            self.console.print(f"[red]failed {name}[/red]: {escape(error)}")


class _LocalBackend:
    """One fresh interpreter per run (``python -m sb3_agv.experiments.worker``), ``workers`` at
    a time, with the thread caps of :data:`SINGLE_THREAD_ENV` set before it starts.

    A new interpreter rather than a ``multiprocessing`` child: it needs nothing from the
    caller's main module, so a sweep runs the same from a script without a ``__main__`` guard,
    a notebook or a test runner.
    """

    def __init__(self, workers: int):
        package_root = str(Path(sb3_agv.__file__).resolve().parents[1])
        path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p)
        self.env = {**os.environ, **SINGLE_THREAD_ENV, "PYTHONPATH": path}  # the caller's sb3_agv
        self.logs: dict[subprocess.Popen, Any] = {}

    def submit(self, spec: RunSpec, folder: Path) -> subprocess.Popen:
        """Start the run's worker process; its error output goes to a temporary file."""
        log = tempfile.TemporaryFile()
        command = [sys.executable, "-m", "sb3_agv.experiments.worker", json.dumps(spec.to_dict()), str(folder)]
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log, env=self.env)
        self.logs[process] = log
        return process

    def wait(self, handles: list, timeout: float) -> list[tuple[Any, Optional[str]]]:
        """The runs of ``handles`` that ended within ``timeout`` seconds, with their error or None."""
        deadline = time.perf_counter() + timeout
        while True:
            done = [process for process in handles if process.poll() is not None]
            if done or time.perf_counter() >= deadline:
                return [(process, self._error(process)) for process in done]
            time.sleep(0.05)

    def _error(self, process: subprocess.Popen) -> Optional[str]:
        log = self.logs.pop(process)
        log.seek(0)
        lines = log.read().decode(errors="replace").strip().splitlines()
        log.close()
        if process.returncode == 0:
            return None
        return f"run process exited with status {process.returncode}:\n" + ("\n".join(lines) or "(no output)")

    def close(self) -> None:
        """Stop the processes still running (an interrupted sweep) and close their logs."""
        for process in list(self.logs):  # still running: the sweep was interrupted
            process.terminate()
        for process in list(self.logs):
            process.wait()
            self.logs.pop(process).close()


class _RayBackend:
    """One Ray task per run; the driver writes the files each task returns."""

    def __init__(self, workers: int, address: Optional[str]):
        try:
            import ray
        except ImportError:
            raise BackendUnavailable(
                "the ray backend needs Ray, which is not installed; install it with "
                "`pip install 'sb3-agv[distributed]'` (or `pip install ray`), or use --backend local"
            ) from None
        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            options: dict[str, Any] = {"runtime_env": {"env_vars": dict(SINGLE_THREAD_ENV)}, "log_to_driver": False}
            if address is None:
                options["num_cpus"] = workers
            else:
                options["address"] = address
            ray.init(**options)
        # max_calls=1: a fresh worker process per run, as in the local backend.
        self.task = ray.remote(num_cpus=1, max_calls=1)(execute_run_to_files)
        self.folders: dict[Any, Path] = {}

    def submit(self, spec: RunSpec, folder: Path):
        """Start the run as a Ray task; a complete run (one to re-test) goes with its files."""
        recorded = None
        if (folder / COMPLETE_FILE).exists():
            recorded = {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()}
        handle = self.task.remote(spec, recorded)
        self.folders[handle] = folder
        return handle

    def wait(self, handles: list, timeout: float) -> list[tuple[Any, Optional[str]]]:
        """The tasks of ``handles`` that ended within ``timeout`` seconds (their files written), with their error or None."""
        ready, _ = self.ray.wait(handles, num_returns=1, timeout=timeout)
        finished = []
        for handle in ready:
            folder = self.folders.pop(handle)
            try:
                write_run_files(folder, self.ray.get(handle))
                finished.append((handle, None))
            except Exception as exc:  # a failed task raises here; report it, keep the sweep going
                finished.append((handle, f"{type(exc).__name__}: {exc}"))
        return finished

    def close(self) -> None:
        """Shut down the Ray this backend started (a joined cluster is left alone)."""
        if self.started_here:
            self.ray.shutdown()


def _last_lines(text: str) -> str:
    """The first line and the last :data:`ERROR_LINES` lines of an error (its traceback's end)."""
    lines = text.splitlines()
    if len(lines) <= ERROR_LINES + 1:
        return text
    return "\n".join([lines[0], "...", *lines[-ERROR_LINES:]])

