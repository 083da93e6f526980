"""Grid worlds for the navigate task (thesis 5.2; docs/tasks.md, navigate).

A map is ASCII text, one line per row: ``.`` free, ``#`` wall, ``B`` the arm's base,
``S`` the end effector's start, ``T`` the target. Row 0 is the +y edge, column 0 the
-x edge; cells are squares of side ``cell_size`` (the link length) and the base cell is
centred on the origin. Distances are counted in 4-connected moves (breadth-first search).
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math

import numpy as np

FREE, WALL, BASE, START, TARGET = ".", "#", "B", "S", "T"
_ALLOWED = FREE + WALL + BASE + START + TARGET

# The thesis's map (docs/tasks.md, navigate): a box of walls open to the +x side around the target.
DEFAULT_MAP = """\
.....................
.....................
.....................
.......#######.......
.......#.............
.......#.............
.......#...T.........
.......#.............
.......#######.......
.....................
..........B.........S
.....................
.....................
.....................
.....................
.....................
.....................
.....................
.....................
.....................
.....................
"""


def _maze_map() -> str:
    """The harder map: a wall column through the base's column, rows 2-19 (base excepted)."""
    rows = [list(line) for line in DEFAULT_MAP.replace(WALL, FREE).replace(TARGET, FREE).splitlines()]
    for r in range(2, 20):
        if rows[r][10] != BASE:
            rows[r][10] = WALL
    rows[10][4] = TARGET
    return "\n".join("".join(row) for row in rows) + "\n"


MAZE_MAP = _maze_map()

Cell = tuple[int, int]  # (row, column)


@dataclasses.dataclass(frozen=True, eq=False)  # eq=False: an array field has no truth value
class Grid:
    """A parsed map. ``walls`` is a boolean (rows, cols) array; cells are (row, col)."""

    walls: np.ndarray
    base: Cell
    target: Cell
    start: Cell | None
    cell_size: float = 1.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape

    @property
    def n_cells(self) -> int:
        return self.walls.size

    def cell_center(self, cell: Cell) -> np.ndarray:
        """The (x, y) centre of a cell, in the same units as the link length."""
        row, col = cell
        return np.array([(col - self.base[1]) * self.cell_size, (self.base[0] - row) * self.cell_size])

    @functools.cached_property
    def _bounds(self) -> tuple[float, float, float, float]:
        rows, cols = self.shape
        x_min = -(self.base[1] + 0.5) * self.cell_size
        y_max = (self.base[0] + 0.5) * self.cell_size
        return x_min, x_min + cols * self.cell_size, y_max - rows * self.cell_size, y_max

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the whole map."""
        return self._bounds

    def _row_col(self, point) -> tuple[int, int]:
        x_min, _, _, y_max = self._bounds
        return math.floor((y_max - point[1]) / self.cell_size), math.floor((point[0] - x_min) / self.cell_size)

    def cell_of(self, point) -> Cell | None:
        """The cell holding an (x, y) point, or None outside the map."""
        row, col = self._row_col(point)
        rows, cols = self.shape
        if 0 <= row < rows and 0 <= col < cols:
            return row, col
        return None

    def nearest_cell(self, point) -> Cell:
        """The cell holding the point, or the map's cell nearest to it when outside."""
        row, col = self._row_col(point)
        rows, cols = self.shape
        return min(max(row, 0), rows - 1), min(max(col, 0), cols - 1)

    def index(self, cell: Cell) -> int:
        """The state index of a cell (row-major), as used by the navigate task."""
        return cell[0] * self.shape[1] + cell[1]

    def distances(self) -> np.ndarray:
        """BFS distance of every cell to the target; -1 for walls and unreachable cells."""
        return distance_map(self.walls, self.target)

    def wall_boxes(self) -> list[tuple[Cell, Cell]]:
        """Wall cells merged into rectangles, each as (top-left cell, bottom-right cell)."""
        return merge_cells(self.walls)

    def wall_rects(self) -> list[tuple[Cell, np.ndarray, np.ndarray]]:
        """The merged walls in world units: (top-left cell, (x_min, y_min), (x_max, y_max))."""
        half = self.cell_size / 2
        rects = []
        for first, last in self.wall_boxes():
            a, b = self.cell_center(first), self.cell_center(last)
            rects.append((first, np.minimum(a, b) - half, np.maximum(a, b) + half))
        return rects


def parse(text: str, cell_size: float = 1.0) -> Grid:
    """Parses a map; raises ValueError naming what is wrong with it."""
    if not isinstance(text, str):
        raise ValueError(f"grid: must be a string (an ASCII map), got {type(text).__name__}")
    if cell_size <= 0:
        raise ValueError(f"grid: cell_size must be > 0, got {cell_size}")
    lines = [line.rstrip("\r") for line in text.strip("\n").split("\n")]
    if not lines or not lines[0]:
        raise ValueError("grid: the map is empty")
    widths = {len(line) for line in lines}
    if len(widths) > 1:
        bad = next(r for r, line in enumerate(lines) if len(line) != len(lines[0]))
        raise ValueError(f"grid: ragged map: row 0 has {len(lines[0])} cells but row {bad} has "
                         f"{len(lines[bad])}; every row must have the same length")
    for r, line in enumerate(lines):
        for c, ch in enumerate(line):
            if ch not in _ALLOWED:
                raise ValueError(f"grid: unknown character {ch!r} at row {r}, column {c} of the grid map; "
                                 f"allowed: {' '.join(repr(a) for a in _ALLOWED)}")
    chars = np.array([list(line) for line in lines])

    def find(ch: str) -> list[Cell]:
        return [(int(r), int(c)) for r, c in zip(*np.nonzero(chars == ch))]

    targets, bases, starts = find(TARGET), find(BASE), find(START)
    if not targets:
        raise ValueError(f"grid: the map has no target cell {TARGET!r}")
    if len(targets) > 1:
        raise ValueError(f"grid: the map has {len(targets)} target cells {TARGET!r} at {targets}; "
                         "exactly one is allowed")
    if len(bases) > 1 or len(starts) > 1:
        raise ValueError(f"grid: the map may have at most one {BASE!r} and one {START!r} cell")
    rows, cols = chars.shape
    base = bases[0] if bases else (rows // 2, cols // 2)
    walls = chars == WALL
    if walls[base]:
        raise ValueError(f"grid: the base cell {base} (the map's centre when there is no {BASE!r}) is inside a wall")
    return Grid(walls=walls, base=base, target=targets[0], start=starts[0] if starts else None,
                cell_size=float(cell_size))


def check_start(grid: Grid, start_point) -> Cell:
    """Checks that the end effector's start point is a free cell that can reach the target."""
    start = grid.cell_of(start_point)
    if start is None:
        x, y = (float(v) for v in start_point[:2])
        raise ValueError(f"grid: the end effector starts at ({x:.3g}, {y:.3g}), outside the grid map")
    if grid.start is not None and grid.start != start:
        raise ValueError(f"grid: the map marks {START!r} at {grid.start} but the arm's home pose puts the "
                         f"end effector in cell {start}")
    if grid.walls[start]:
        raise ValueError(f"grid: the start cell {start} of the end effector is inside a wall")
    if start == grid.target:
        raise ValueError(f"grid: the end effector starts on the target {grid.target}; put the target elsewhere")
    if grid.distances()[start] < 0:
        raise ValueError(f"grid: the target {grid.target} cannot be reached from the start cell {start}")
    return start


def distance_map(walls: np.ndarray, target: Cell) -> np.ndarray:
    """Fewest 4-connected moves from each cell to ``target`` avoiding walls (-1: never)."""
    dist = np.full(walls.shape, -1, dtype=int)
    dist[target] = 0
    queue = collections.deque([target])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nr < walls.shape[0] and 0 <= nc < walls.shape[1] and not walls[nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def merge_cells(mask: np.ndarray) -> list[tuple[Cell, Cell]]:
    """Covers the True cells with few rectangles: grow each right, then down (greedy)."""
    todo = mask.copy()
    boxes = []
    for r, c in zip(*np.nonzero(mask)):
        if not todo[r, c]:
            continue
        c_end = c
        while c_end + 1 < mask.shape[1] and todo[r, c_end + 1]:
            c_end += 1
        r_end = r
        while r_end + 1 < mask.shape[0] and todo[r_end + 1, c:c_end + 1].all():
            r_end += 1
        todo[r:r_end + 1, c:c_end + 1] = False
        boxes.append(((int(r), int(c)), (int(r_end), int(c_end))))
    return boxes
