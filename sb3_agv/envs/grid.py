"""GridMap: the static obstacle map of a warehouse.

Cells are ``(row, col)`` tuples; row 0 is the top row. Internally a cell is also addressed by
its flat index ``row * width + col``, which is what the env's hot path uses.
"""

from __future__ import annotations

from collections import deque
from os import PathLike
from pathlib import Path
from typing import Iterable, Optional, Union

import numpy as np

from sb3_agv.envs.actions import MOVES, N_ACTIONS
from sb3_agv.envs.errors import MapFormatError

Cell = tuple[int, int]

#: Map characters understood by every reader: the issue's ASCII set plus the MovingAI set.
FREE_CHARS = frozenset(".GS")
OBSTACLE_CHARS = frozenset("@TO#W")


class GridMap:
    """A rectangular 4-connected grid with static obstacles.

    Args:
        obstacles: boolean array of shape ``(height, width)``; ``True`` marks an obstacle.
            The array is copied and frozen.

    Raises:
        MapFormatError: if ``obstacles`` is not a non-empty 2-D boolean array.
    """

    def __init__(self, obstacles: np.ndarray):
        array = np.asarray(obstacles)
        if array.ndim != 2 or array.size == 0:
            raise MapFormatError(f"obstacle array must be 2-D and non-empty, got shape {array.shape}")
        if array.dtype != np.bool_:
            raise MapFormatError(f"obstacle array must have dtype bool, got {array.dtype}")
        self._obstacles = array.copy()
        self._obstacles.setflags(write=False)
        self.height, self.width = self._obstacles.shape
        self.move_table = self._build_move_table()
        self._components: Optional[np.ndarray] = None
        self._largest_component: Optional[np.ndarray] = None

    # ----------------------------------------------------------------------------- loaders
    @classmethod
    def from_ascii(cls, text: str) -> "GridMap":
        """Parse an ASCII block: one line per row, ``.`` free, ``@`` ``T`` ``O`` ``#`` obstacle.

        Leading and trailing blank lines are ignored; every other line is a row.

        Raises:
            MapFormatError: on an unknown character (named with its row and column) or rows
                of different lengths.
        """
        rows = text.strip("\n").split("\n")
        rows = [row.rstrip("\r") for row in rows]
        if not rows or rows == [""]:
            raise MapFormatError("map text has no rows")
        return cls(_parse_rows(rows, source="ASCII map"))

    @classmethod
    def from_movingai(cls, path: Union[str, PathLike]) -> "GridMap":
        """Read a MovingAI ``.map`` file (``type``, ``height``, ``width``, ``map`` header).

        Raises:
            MapFormatError: on a missing or inconsistent header, an unknown character, or a
                row count / row length that disagrees with the header.
        """
        path = Path(path)
        return cls.from_movingai_text(path.read_text(), source=str(path))

    @classmethod
    def from_movingai_text(cls, text: str, source: str = "MovingAI map") -> "GridMap":
        """Parse the text of a MovingAI ``.map`` file; see :meth:`from_movingai`."""
        lines = text.splitlines()
        header: dict[str, str] = {}
        index = 0
        while index < len(lines) and lines[index].strip().lower() != "map":
            parts = lines[index].split()
            if len(parts) != 2:
                raise MapFormatError(f"{source}: line {index + 1} is not a 'key value' header line: {lines[index]!r}")
            header[parts[0].lower()] = parts[1]
            index += 1
        if index == len(lines):
            raise MapFormatError(f"{source}: no 'map' line ends the header")
        for key in ("height", "width"):
            if key not in header:
                raise MapFormatError(f"{source}: header has no '{key}' line")
        try:
            height, width = int(header["height"]), int(header["width"])
        except ValueError as exc:
            raise MapFormatError(f"{source}: height/width are not integers: {header}") from exc
        rows = [line.rstrip("\r") for line in lines[index + 1 :]]
        while rows and rows[-1] == "":
            rows.pop()
        if len(rows) != height:
            raise MapFormatError(f"{source}: header says height {height} but the map has {len(rows)} rows")
        obstacles = _parse_rows(rows, source=source)
        if obstacles.shape[1] != width:
            raise MapFormatError(f"{source}: header says width {width} but rows have {obstacles.shape[1]} characters")
        return cls(obstacles)

    @classmethod
    def load(cls, path: Union[str, PathLike]) -> "GridMap":
        """Read a ``.map`` file (MovingAI) or any other text file as an ASCII block."""
        path = Path(path)
        if path.suffix == ".map":
            return cls.from_movingai(path)
        return cls.from_ascii(path.read_text())

    # ------------------------------------------------------------------------------ writers
    def to_movingai(self) -> str:
        """The map as MovingAI ``.map`` text ('.' free, '@' obstacle); round-trips through
        :meth:`from_movingai_text`."""
        return f"type octile\nheight {self.height}\nwidth {self.width}\nmap\n{self.to_ascii()}\n"

    def to_ascii(self) -> str:
        """The map as an ASCII block, '.' free and '@' obstacle, rows joined by newlines."""
        return "\n".join("".join("@" if blocked else "." for blocked in row) for row in self._obstacles)

    # ------------------------------------------------------------------------------ queries
    @property
    def obstacles(self) -> np.ndarray:
        """Read-only boolean array ``(height, width)``; ``True`` marks an obstacle."""
        return self._obstacles

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``."""
        return self.height, self.width

    @property
    def n_free(self) -> int:
        """Number of obstacle-free cells."""
        return int(self._obstacles.size - self._obstacles.sum())

    def in_bounds(self, cell: Cell) -> bool:
        """Whether ``cell`` lies inside the map."""
        return 0 <= cell[0] < self.height and 0 <= cell[1] < self.width

    def is_free(self, cell: Cell) -> bool:
        """Whether ``cell`` is inside the map and not an obstacle."""
        return self.in_bounds(cell) and not self._obstacles[cell[0], cell[1]]

    def neighbors(self, cell: Cell) -> list[Cell]:
        """Free 4-adjacent cells of ``cell``, in action order (up, down, left, right)."""
        row, col = cell
        result = []
        for d_row, d_col in MOVES[:4].tolist():
            nxt = (row + d_row, col + d_col)
            if self.is_free(nxt):
                result.append(nxt)
        return result

    def free_cells(self) -> list[Cell]:
        """All free cells in row-major order."""
        rows, cols = np.nonzero(~self._obstacles)
        return list(zip(rows.tolist(), cols.tolist()))

    def index(self, cell: Cell) -> int:
        """Flat index ``row * width + col`` of ``cell``."""
        return cell[0] * self.width + cell[1]

    def cell(self, index: int) -> Cell:
        """The ``(row, col)`` of flat index ``index``."""
        return divmod(int(index), self.width)

    def components(self) -> np.ndarray:
        """Label of each cell's 4-connected free component, shape ``(height, width)``;
        -1 on obstacles, labels 0, 1, ... in row-major order of first appearance.

        Read-only and computed once per map (a random task is drawn from it at every reset)."""
        if self._components is None:
            self._components = self._label_components()
            self._components.setflags(write=False)
        return self._components

    def largest_component(self) -> np.ndarray:
        """Flat indices of the cells of the largest 4-connected free component, ascending
        (the first in label order among equally large ones); empty for a map with no free
        cell. Read-only and computed once per map."""
        if self._largest_component is None:
            labels = self.components().ravel()
            if self.n_free == 0:
                self._largest_component = np.zeros(0, dtype=np.int64)
            else:
                self._largest_component = np.flatnonzero(labels == np.bincount(labels[labels >= 0]).argmax())
            self._largest_component.setflags(write=False)
        return self._largest_component

    def _label_components(self) -> np.ndarray:
        labels = np.full(self.height * self.width, -1, dtype=np.int64)
        free = np.flatnonzero(~self._obstacles.ravel())
        label = 0
        for start in free.tolist():
            if labels[start] >= 0:
                continue
            labels[start] = label
            queue = deque([start])
            while queue:
                current = queue.popleft()
                for nxt in self.move_table[current, :4].tolist():
                    if nxt >= 0 and labels[nxt] < 0:
                        labels[nxt] = label
                        queue.append(nxt)
            label += 1
        return labels.reshape(self.height, self.width)

    def is_connected(self) -> bool:
        """Whether all free cells form one 4-connected region."""
        return self.n_free > 0 and int(self.components().max()) == 0

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GridMap) and np.array_equal(self._obstacles, other._obstacles)

    def __hash__(self) -> int:
        return hash((self.height, self.width, self._obstacles.tobytes()))

    def __repr__(self) -> str:
        return f"GridMap(height={self.height}, width={self.width}, obstacles={int(self._obstacles.sum())})"

    # ----------------------------------------------------------------------------- internal
    def _build_move_table(self) -> np.ndarray:
        """``table[index, action]``: the flat index reached from ``index`` by ``action``, or -1
        when the move leaves the map or enters an obstacle (and for obstacle cells)."""
        rows, cols = np.divmod(np.arange(self.height * self.width), self.width)
        table = np.full((self.height * self.width, N_ACTIONS), -1, dtype=np.int64)
        for action, (d_row, d_col) in enumerate(MOVES.tolist()):
            nr, nc = rows + d_row, cols + d_col
            inside = (nr >= 0) & (nr < self.height) & (nc >= 0) & (nc < self.width)
            target = np.where(inside, nr * self.width + nc, 0)
            ok = inside & ~self._obstacles.ravel()[target] & ~self._obstacles.ravel()
            table[ok, action] = target[ok]
        table.setflags(write=False)
        return table


def _parse_rows(rows: Iterable[str], source: str) -> np.ndarray:
    rows = list(rows)
    width = len(rows[0])
    if width == 0:
        raise MapFormatError(f"{source}: row 0 is empty")
    obstacles = np.zeros((len(rows), width), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != width:
            raise MapFormatError(f"{source}: ragged rows: row 0 has {width} characters but row {r} has {len(row)}")
        for c, char in enumerate(row):
            if char in OBSTACLE_CHARS:
                obstacles[r, c] = True
            elif char not in FREE_CHARS:
                raise MapFormatError(
                    f"{source}: unknown map character {char!r} at row {r}, col {c} "
                    f"(free: {''.join(sorted(FREE_CHARS))}; obstacle: {''.join(sorted(OBSTACLE_CHARS))})"
                )
    return obstacles
