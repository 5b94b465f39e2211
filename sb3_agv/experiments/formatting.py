"""How the experiments show numbers: ``mean ± std``, durations, percentages, p-values, and
tables that render as Markdown or with rich. The sweep's progress display and the report
share these, so both print a number the same way.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from rich.table import Table as RichTable


def format_pm(mean: Optional[float], std: Optional[float], digits: int = 2) -> str:
    """``"mean ± std"`` with ``digits`` decimals, or ``"N/A"`` when ``mean`` is None."""
    if mean is None:
        return "N/A"
    return f"{mean:.{digits}f} ± {(std or 0.0):.{digits}f}"


def format_duration(seconds: float) -> str:
    """Seconds as ``"H:MM:SS"``."""
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


def format_percent(rate: Optional[float]) -> str:
    """``0.975 -> "97.5%"``; None -> ``"N/A"``."""
    return "N/A" if rate is None else f"{100 * rate:.1f}%"


def format_p(p: Optional[float]) -> str:
    """A p-value in two significant digits (``"3.2e-05"``, ``"0.41"``); None -> ``"n/a"``; one too
    small for a float (0.0) -> ``"< 1e-300"``."""
    if p is None:
        return "n/a"
    if p == 0.0:
        return "< 1e-300"
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def layout_cell(row: dict, arrow: str = " -> ") -> str:
    """A report row's layout for its table and figure: the layout, or ``layout -> map`` for a test on
    another map than the one the fleet trained on (``arrow`` between them; a figure's tick label
    breaks the line there)."""
    return row["layout"] if row["map"] == row["layout"] else f"{row['layout']}{arrow}{row['map']}"


def csv_text(rows: list[dict]) -> str:
    """Rows of dicts (the keys of the first are the columns) as CSV text; None and NaN as empty cells."""
    if not rows:
        return ""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if v is None or (isinstance(v, float) and math.isnan(v)) else v for k, v in row.items()})
    return buffer.getvalue()


@dataclass(frozen=True)
class TextTable:
    """A table of display strings, written as Markdown or shown with rich.

    Attributes:
        title: the caption.
        headers: column names.
        rows: one tuple of strings per row.
        note: what the columns mean, shown under the table (empty: none).
    """

    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        """A GitHub-flavoured Markdown table with its title as a bold caption and its note below."""
        lines = [f"**{self.title}**", "", "| " + " | ".join(self.headers) + " |"]
        lines.append("|" + "|".join("---" for _ in self.headers) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def rich(self) -> RichTable:
        """The table as a :class:`rich.table.Table`, its note as the caption."""
        table = RichTable(title=self.title, caption=self.note or None)
        for header in self.headers:
            table.add_column(header)
        for row in self.rows:
            table.add_row(*row)
        return table


def write_table_report(report, out: Optional[Path], stem: str, heading: str, table: TextTable,
                       plot: Optional[Callable[[list, Path], Path]] = None, command: Optional[str] = None) -> list[Path]:
    """Write a one-table report of a sweep and return the paths written.

    Args:
        report: the :class:`~sb3_agv.experiments.runs.TableReport`.
        out: the output folder (None: ``<root>/report``), created.
        stem: the files' name: ``<stem>.md`` (``heading``, the runs read, the command that made
            them, ``table`` and the figure) and ``<stem>.csv`` (the report's rows).
        heading: the Markdown file's title.
        table: the rows as a table.
        plot: ``plot(rows, path) -> path`` draws the figure ``figures/<stem>.png``; None: no figure.
        command: the command that made the runs, quoted in the Markdown file.
    """
    out = Path(out) if out is not None else report.root / "report"
    out.mkdir(parents=True, exist_ok=True)
    images = []
    if plot is not None:
        (out / "figures").mkdir(exist_ok=True)
        images = [plot(report.rows, out / "figures" / f"{stem}.png")]
    runs = f"Runs: {len(report.records)} complete below `{report.root}`"
    lines = [f"# {heading}", "", runs + (f", {len(report.interrupted)} interrupted (left out)." if report.interrupted else "."), ""]
    if command:
        lines += [f"Made with: `{command}`", ""]
    markdown, data = out / f"{stem}.md", out / f"{stem}.csv"
    pictures = [f"![{path.stem.replace('_', ' ')}]({path.relative_to(out).as_posix()})" for path in images]
    markdown.write_text("\n".join([*lines, table.markdown(), *pictures, ""]))
    data.write_text(csv_text(report.rows))
    return [markdown, data, *images]
