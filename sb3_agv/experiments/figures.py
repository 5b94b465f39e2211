"""The report's figures (matplotlib with the Agg backend: no display needed), as PNG files.

* ``training_<layout>.png`` (the paper's Figures 8, 13, 18, 23): four panels (team reward,
  loss, success rate, exploration rate) of the ablation configurations, the mean over seeds
  with a band of +- 1 standard deviation.
* ``comparison_<layout>.png`` (Figures 28-31): reward and success rate of A*-QMIX, QMIX, VDN
  and MAPPO.
* ``routes_<layout>_<method>.png`` (Figures 9-12 and the like): the greedy test episode of a
  representative run as a 2D route map and as a 3D space-time trajectory.
* ``layouts.png``: the four layouts with their default tasks.
* ``unseen_tasks.png`` (random-task sweeps, :mod:`sb3_agv.experiments.unseen`): the share of
  unseen tasks each method solves, per layout and fleet size, with the spread over seeds.
* ``lifelong.png`` (lifelong sweeps, :mod:`sb3_agv.experiments.throughput`): goals
  reached per 100 steps against the fleet size, per layout, with the spread over seeds.

Curves: the reward and loss panels show a trailing mean over :data:`SMOOTHING` episodes, the
success panel the window-100 success rate used by "episodes to 90%".
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Iterable, Optional, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from sb3_agv.envs.layouts import LAYOUTS, load_layout
from sb3_agv.envs.render import agent_colors
from sb3_agv.evaluation.plots import DPI, draw_map, draw_task, plot_routes  # sets the Agg backend
from sb3_agv.experiments.formatting import layout_cell
from sb3_agv.experiments.metrics import WINDOW, rolling_rate
from sb3_agv.experiments.runs import RunRecord, group_runs
from sb3_agv.methods import ABLATION_METHODS, COMPARISON_METHODS, METHOD_NAMES, get_method

#: Episodes in the trailing mean of the reward and loss curves.
SMOOTHING = 20
#: One colour per method, the same in every figure: tab10's ten, then black and Dark2's for the
#: methods after them.
METHOD_COLORS = dict(
    zip(METHOD_NAMES, (*plt.get_cmap("tab10").colors, (0.0, 0.0, 0.0), *plt.get_cmap("Dark2").colors), strict=False)
)
#: The panels of a training figure: (progress column, y label, trailing window).
PANELS = (
    ("team_reward", f"team reward ({SMOOTHING}-episode mean)", SMOOTHING),
    ("loss", f"TD loss ({SMOOTHING}-episode mean)", SMOOTHING),
    ("success", f"success rate ({WINDOW}-episode window)", WINDOW),
    ("epsilon", "exploration rate ε", 1),
)


def save_figure(fig: plt.Figure, path: Path, rect: tuple[float, float, float, float] = (0, 0, 1, 1)) -> Path:
    """Lay ``fig`` out within ``rect`` (figure fractions: left, bottom, right, top; room left
    outside it for a figure legend), write it to ``path`` as PNG, close it and return ``path``."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def seed_band(curves: Sequence[np.ndarray], window: int) -> Optional[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Mean and standard deviation across seeds of trailing-mean curves.

    Args:
        curves: one float array per seed (NaN where a value is missing, such as the loss
            before learning starts); they are cut to the shortest.
        window: trailing-mean window in episodes (1: raw values).

    Returns:
        ``(episodes 1..T, mean (T,), std (T,))``, NaN where no seed has a value; None when no
        curve holds any value.
    """
    curves = [np.asarray(c, dtype=np.float64) for c in curves]
    if not curves or all(np.isnan(c).all() for c in curves):
        return None
    length = min(len(c) for c in curves)
    smoothed = np.stack([_trailing_nanmean(c[:length], window) for c in curves])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns are expected (loss before training)
        mean = np.nanmean(smoothed, axis=0)
        std = np.nanstd(smoothed, axis=0)
    return np.arange(1, length + 1), mean, std


def _trailing_nanmean(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean that skips NaN (NaN where the whole window is NaN)."""
    present = ~np.isnan(values)
    sums = rolling_rate(np.where(present, values, 0.0), window)
    counts = rolling_rate(present.astype(np.float64), window)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def plot_training_panels(
    runs_by_method: dict[str, list[RunRecord]],
    title: str,
    path: Path,
    panels: Sequence[tuple[str, str, int]] = PANELS,
) -> Path:
    """A row or grid of training-curve panels, one line and band per method.

    Args:
        runs_by_method: the runs of one layout, by method; their ``progress`` is plotted.
        title: the figure title.
        path: the PNG file to write.
        panels: ``(column, y label, window)`` per panel, see :data:`PANELS`.

    Returns:
        ``path``.
    """
    n_cols = 2
    n_rows = (len(panels) + 1) // 2
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(11, 3.6 * n_rows), squeeze=False)
    for ax, (column, label, window) in zip(axes.flat, panels):
        for method, runs in runs_by_method.items():
            band = seed_band([r.progress[column] for r in runs], window)
            if band is None:
                continue
            episodes, mean, std = band
            color = METHOD_COLORS[method]
            ax.plot(episodes, mean, color=color, lw=1.4, label=f"{get_method(method).label} ({len(runs)} seed{'' if len(runs) == 1 else 's'})")
            ax.fill_between(episodes, mean - std, mean + std, color=color, alpha=0.2, lw=0)
        ax.set_xlabel("training episode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if column in ("success", "epsilon"):
            ax.set_ylim(-0.03, 1.03)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="gray")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(title + " (mean ± 1 std over seeds)")
    return save_figure(fig, path)


def plot_layouts(path: Path, layouts: Sequence[str] = LAYOUTS) -> Path:
    """The layouts side by side with their default tasks (○ start, ★ goal of each AGV).

    Returns:
        ``path``.
    """
    fig, axes = plt.subplots(1, len(layouts), figsize=(4.2 * len(layouts), 4.6), squeeze=False)
    for ax, name in zip(axes.flat, layouts):
        layout = load_layout(name)
        draw_map(ax, layout.grid)
        draw_task(ax, layout.task.starts, layout.task.goals, agent_colors(layout.n_agents) / 255.0)
        density = layout.grid.obstacles.mean()
        ax.set_title(f"{name}: {layout.grid.height}x{layout.grid.width}, {layout.n_agents} AGVs, {density:.0%} obstacles", fontsize=9)
    return save_figure(fig, path)


def representative_run(runs: Sequence[RunRecord]) -> Optional[RunRecord]:
    """The run whose rollout a route figure shows: among runs whose greedy test succeeded,
    the one with the median makespan (lowest seed on ties); otherwise the run with the most
    arrivals; None when no run has a rollout."""
    with_rollout = [r for r in runs if r.rollout is not None]
    if not with_rollout:
        return None
    solved = sorted(
        (r for r in with_rollout if r.evaluation.get("success_rate", 0) > 0),
        key=lambda r: (r.evaluation["makespan"], r.spec.seed),
    )
    if solved:
        return solved[(len(solved) - 1) // 2]
    return max(with_rollout, key=lambda r: (r.evaluation.get("arrival_rate", 0.0), -r.spec.seed))


def write_figures(records: Iterable[RunRecord], folder: Path) -> list[Path]:
    """Draw every figure of a sweep's complete runs into ``folder`` (created).

    Args:
        records: the complete runs (a :class:`~sb3_agv.experiments.report.Report`'s ``records``).
        folder: where the PNG files go.

    Returns:
        the PNG paths, in drawing order.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    groups = group_runs(records)
    written = [plot_layouts(folder / "layouts.png")]
    for layout in LAYOUTS:
        learned = {m: groups[(layout, m)] for m in METHOD_NAMES if (layout, m) in groups and groups[(layout, m)][0].progress is not None}
        size = f"{load_layout(layout).grid.height}x{load_layout(layout).grid.width}"
        ablation = {m: runs for m, runs in learned.items() if m in ABLATION_METHODS}
        if ablation:
            title = f"Training on {layout} ({size}), ablation"
            written.append(plot_training_panels(ablation, title, folder / f"training_{layout}.png"))
        comparison = {m: learned[m] for m in COMPARISON_METHODS if m in learned}
        if comparison:
            title = f"Training on {layout} ({size}), comparison"
            written.append(plot_training_panels(comparison, title, folder / f"comparison_{layout}.png", PANELS[::2]))
        grid = load_layout(layout).grid
        for method in METHOD_NAMES:
            run = representative_run(groups.get((layout, method), []))
            if run is None:
                continue
            outcome = "success" if run.evaluation.get("success_rate", 0) > 0 else "failed"
            episode = "replayed plan" if run.spec.is_planner else f"seed {run.spec.seed}, greedy test"
            title = f"{get_method(method).label} on {layout}, {episode} ({outcome})"
            written.append(plot_routes(grid, run.rollout, title, folder / f"routes_{layout}_{method}.png"))
    return written


def plot_unseen_success(rows: Sequence[dict], path: Path) -> Path:
    """Grouped bars of :func:`sb3_agv.experiments.unseen.unseen_task_rows`: per layout, test map
    and fleet size, the success rate on unseen tasks of each method (error bars: standard deviation over
    seeds); a method's tests at its validated test-time eta are a bar of its colour hatched ``//``
    beside its own, its tests through the PIBT shield one hatched ``xx`` (both: ``//xx``)."""
    # a test on another map names both maps: one per line, so that the long names do not overlap
    groups = list(dict.fromkeys((layout_cell(row, " ->\n"), row["n_agents"]) for row in rows))
    series = list(dict.fromkeys((row["method"], row["validated_eta"], row["pibt_shield"]) for row in rows))
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(4.6 + 1.6 * len(groups), 3.6))
    for k, (method, validated, shielded) in enumerate(series):
        cells = {(layout_cell(row, " ->\n"), row["n_agents"]): row for row in rows
                 if (row["method"], row["validated_eta"], row["pibt_shield"]) == (method, validated, shielded)}
        x = np.array([i for i, group in enumerate(groups) if group in cells]) + (k - (len(series) - 1) / 2) * width
        values = [100 * cells[group]["success"] for group in groups if group in cells]
        spread = [100 * (cells[group]["success_std"] or 0.0) for group in groups if group in cells]
        label = get_method(method).label + (", validated eta" if validated else "") + (", PIBT shield" if shielded else "")
        hatch = ("//" if validated else "") + ("xx" if shielded else "") or None
        ax.bar(x, values, width, yerr=spread, capsize=2, color=METHOD_COLORS[method], label=label,
               hatch=hatch, edgecolor="white" if hatch else None)
    ax.set_xticks(range(len(groups)), [f"{layout}\n({n_agents} AGVs)" for layout, n_agents in groups], fontsize=8)
    ax.set_ylabel("unseen tasks solved (%)")
    ax.set_ylim(0, 105)
    fig.legend(fontsize=7, loc="center right")  # beside the bars: below them it would hide the short ones
    ax.set_title("Trained on random tasks, tested on tasks never seen")
    return save_figure(fig, path, rect=(0, 0, 1 - 2.4 / fig.get_figwidth(), 1))


def plot_lifelong_throughput(rows: Sequence[dict], path: Path) -> Path:
    """One column per layout (and per test map, ``layout -> map``) of
    :func:`sb3_agv.experiments.throughput.throughput_rows`: above, each method's throughput
    against the fleet size (error bars: standard deviation over seeds); below, the same over
    PIBT's (``vs_reference``), where the shield settings' few percent show. A fleet through the
    PIBT shield is dashed in its method's colour, with its progress patience dotted."""
    layouts = list(dict.fromkeys(layout_cell(row) for row in rows))
    fig, axes = plt.subplots(2, len(layouts), figsize=(4.6 * len(layouts), 6.4), squeeze=False, sharex="col",
                             gridspec_kw={"height_ratios": (3, 2)})
    for column, layout in enumerate(layouts):
        above, below = axes[0][column], axes[1][column]
        mine = [row for row in rows if layout_cell(row) == layout]
        lines: dict[tuple, list[dict]] = {}  # one line per method and shield setting, in fleet-size order
        for row in sorted(mine, key=lambda row: row["n_agents"]):
            lines.setdefault((row["method"], row["pibt_shield"], row["progress_patience"]), []).append(row)
        for (method, shield, progress), series in lines.items():
            suffix = "" if not shield else ", PIBT shield" + ("" if progress is None else f", progress {progress}")
            style = {"color": METHOD_COLORS[method], "marker": "o", "markersize": 3,
                     "linestyle": "-" if not shield else "--" if progress is None else ":"}
            agvs = [row["n_agents"] for row in series]
            above.errorbar(agvs, [row["throughput"] for row in series], yerr=[row["throughput_std"] or 0.0 for row in series],
                           capsize=2, label=get_method(method).label + suffix if column == 0 else None, **style)
            if shield:  # unshielded fleets are far below PIBT; their ratio would flatten the shielded ones'
                below.plot(agvs, [row["vs_reference"] for row in series], **style)
        below.axhline(1.0, color=METHOD_COLORS["pibt"], linewidth=1)
        above.set_ylabel("goals reached per 100 steps")
        above.set_title(layout)
        below.set_xticks(sorted({row["n_agents"] for row in mine}))
        below.set_xlabel("AGVs")
        below.set_ylabel("shielded fleets over PIBT")
    fig.suptitle("Lifelong operation: a new goal at every arrival")
    fig.legend(loc="lower center", ncol=3, fontsize=7, frameon=False)
    return save_figure(fig, path, rect=(0, 0.09, 1, 1))
