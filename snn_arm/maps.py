"""Generated maps for the navigate task: walls drawn from a map seed (docs/tasks.md, generated maps).

A generated map has the size and base of ``grid.DEFAULT_MAP`` (21 x 21 cells, the base in the
centre, the 10-link arm's end effector starting at the +x edge) and a mix of features drawn from
the seed: around the target a cup (three walls, open in a random direction) or a room (four walls,
one door), or nothing; elsewhere rooms with doors, corridors and wall segments. Every map is
solvable by the end effector: a 4-connected path of free cells within the arm's reach leads from
the start to the target (``arm_path_moves``). A draw that is not solvable, or whose target is
fewer than ``MIN_MOVES`` moves from the start, is redrawn from the same stream, so the same seed
gives the same map on any machine (numpy's PCG64 through ``Generator.integers``, integer
arithmetic only).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

from snn_arm import checks
from snn_arm import grid as grid_lib

N_LINKS = 10                        # the arm the maps are made for: its reach is N_LINKS cells
SIZE = 2 * N_LINKS + 1              # 21 x 21, as DEFAULT_MAP
BASE = (N_LINKS, N_LINKS)
START = (N_LINKS, 2 * N_LINKS)      # the end effector at home: the arm straight along +x
MIN_MOVES = 8                       # the target at least this many moves from the start
MAX_DRAWS = 1000                    # a seed needs a few draws; the tests check 200 seeds
ENCLOSURES = ("cup", "cup", "room", "none")  # around the target: a cup in half of the maps
FEATURES = ("room", "corridor", "segment")   # elsewhere, one to three of these
# Where a cup or a room door opens: (row, column) steps; row 0 is the +y edge.
OPENINGS = {"+x": (0, 1), "-x": (0, -1), "+y": (-1, 0), "-y": (1, 0)}

Cell = grid_lib.Cell


@dataclasses.dataclass(frozen=True)
class Feature:
    """One feature of a generated map: its kind, its wall cells (those inside the map) and, for a
    cup, the direction its open side faces."""

    kind: str
    walls: frozenset
    opening: str | None = None


@dataclasses.dataclass(frozen=True)
class Layout:
    """A generated map: its text (``grid.parse``'s format), the features drawn, the seed's draws used."""

    text: str
    features: tuple[Feature, ...]
    draws: int


def arm_cells(grid: grid_lib.Grid, reach: float) -> np.ndarray:
    """The cells the end effector can be in: centre within ``reach`` of the base's, base cell excluded."""
    rows, cols = np.indices(grid.shape)
    dy, dx = (rows - grid.base[0]) * grid.cell_size, (cols - grid.base[1]) * grid.cell_size
    cells = dx * dx + dy * dy <= reach * reach
    cells[grid.base] = False
    return cells


def arm_path_moves(grid: grid_lib.Grid, start: Cell, reach: float) -> int:
    """Fewest 4-connected moves from ``start`` to the target through free cells within the arm's
    reach (``arm_cells``), or -1 when there is no such path."""
    open_cells = arm_cells(grid, reach) & ~grid.walls
    if not (open_cells[start] and open_cells[grid.target]):
        return -1
    rows, cols = grid.shape
    moves = {start: 0}
    queue = collections.deque([start])
    while queue:
        cell = queue.popleft()
        if cell == grid.target:
            return moves[cell]
        r, c = cell
        for nxt in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nxt[0] < rows and 0 <= nxt[1] < cols and open_cells[nxt] and nxt not in moves:
                moves[nxt] = moves[cell] + 1
                queue.append(nxt)
    return -1


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _box(corner: Cell, height: int, width: int) -> set:
    """The ring of cells around the inside rectangle whose top-left cell is ``corner``."""
    (r0, c0), (r1, c1) = (corner[0] - 1, corner[1] - 1), (corner[0] + height, corner[1] + width)
    return ({(r, c) for r in (r0, r1) for c in range(c0, c1 + 1)}
            | {(r, c) for r in range(r0, r1 + 1) for c in (c0, c1)})


def _door(rng, corner: Cell, height: int, width: int) -> Cell:
    """A wall cell of the ring around the rectangle, not a corner, on a random side."""
    side = _pick(rng, tuple(OPENINGS))
    if side in ("+x", "-x"):
        return corner[0] + int(rng.integers(height)), corner[1] + (width if side == "+x" else -1)
    return corner[0] + (-1 if side == "+y" else height), corner[1] + int(rng.integers(width))


def _cup(rng, target: Cell) -> Feature:
    """Three walls around a rectangle of 1-3 x 1-3 cells with the target at its back; the fourth
    side faces ``opening`` (as DEFAULT_MAP's box, open to +x)."""
    opening = _pick(rng, tuple(OPENINGS))
    out = OPENINGS[opening]
    across = (out[1], out[0])  # perpendicular to the opening
    depth, width = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    offset = int(rng.integers(width))  # where along the back the target sits

    def cell(u, v):  # u cells towards the opening from the target, v across
        return target[0] + u * out[0] + v * across[0], target[1] + u * out[1] + v * across[1]

    walls = ({cell(-1, v) for v in range(-offset - 1, width - offset + 1)}
             | {cell(u, v) for u in range(0, depth) for v in (-offset - 1, width - offset)})
    return Feature("cup", frozenset(walls), opening)


def _room(rng, inside: Cell) -> Feature:
    """Four walls around 2-5 x 2-5 cells holding ``inside``, with one or two doors."""
    height, width = int(rng.integers(2, 6)), int(rng.integers(2, 6))
    corner = inside[0] - int(rng.integers(height)), inside[1] - int(rng.integers(width))
    walls = _box(corner, height, width)
    for _ in range(int(rng.integers(1, 3))):
        walls.discard(_door(rng, corner, height, width))
    return Feature("room", frozenset(walls))


def _segment(at: Cell, length: int, step: Cell) -> set:
    return {(at[0] + k * step[0], at[1] + k * step[1]) for k in range(length)}


def _corridor(rng, at: Cell) -> Feature:
    """Two parallel walls of 4-8 cells, 1 or 2 free cells apart."""
    step = _pick(rng, ((0, 1), (1, 0)))
    length, gap = int(rng.integers(4, 9)), int(rng.integers(1, 3))
    other = at[0] + (gap + 1) * step[1], at[1] + (gap + 1) * step[0]
    return Feature("corridor", frozenset(_segment(at, length, step) | _segment(other, length, step)))


def _wall(rng, at: Cell) -> Feature:
    """A straight wall of 3-8 cells."""
    step = _pick(rng, ((0, 1), (1, 0)))
    return Feature("segment", frozenset(_segment(at, int(rng.integers(3, 9)), step)))


def _text(walls: np.ndarray, target: Cell) -> str:
    rows = [[grid_lib.WALL if w else grid_lib.FREE for w in row] for row in walls]
    for (r, c), mark in ((BASE, grid_lib.BASE), (START, grid_lib.START), (target, grid_lib.TARGET)):
        rows[r][c] = mark
    return "\n".join("".join(row) for row in rows) + "\n"


def _draw(rng, candidates: list) -> tuple[str, tuple[Feature, ...], int]:
    """One draw: target, features, the map's text and the target's moves from the start (-1: none)."""
    target = _pick(rng, candidates)
    features = []
    enclosure = _pick(rng, ENCLOSURES)
    if enclosure == "cup":
        features.append(_cup(rng, target))
    elif enclosure == "room":
        features.append(_room(rng, target))
    for _ in range(int(rng.integers(1, 4))):
        kind, at = _pick(rng, FEATURES), _pick(rng, candidates)
        features.append({"room": _room, "corridor": _corridor, "segment": _wall}[kind](rng, at))
    walls = np.zeros((SIZE, SIZE), bool)
    kept = []
    for feature in features:
        cells = frozenset(c for c in feature.walls if 0 <= c[0] < SIZE and 0 <= c[1] < SIZE)
        if not cells or cells & {BASE, START, target}:
            continue  # a feature over the base, the start or the target is left out, not cut open
        walls[tuple(np.array(sorted(cells)).T)] = True
        kept.append(dataclasses.replace(feature, walls=cells))
    text = _text(walls, target)
    return text, tuple(kept), arm_path_moves(grid_lib.parse(text), START, N_LINKS)


def generate(seed) -> Layout:
    """The map of ``seed`` (an integer >= 0) with the features drawn; see the module's docstring."""
    checks.number(seed, "map_seed", low=0, integer=True)
    rng = np.random.default_rng(int(seed))
    free = arm_cells(grid_lib.Grid(np.zeros((SIZE, SIZE), bool), BASE, target=START, start=START), N_LINKS)
    free[START] = False
    candidates = [(int(r), int(c)) for r, c in zip(*np.nonzero(free))]  # the target's and the features' cells
    for draw in range(1, MAX_DRAWS + 1):
        text, features, moves = _draw(rng, candidates)
        if moves >= MIN_MOVES and features:
            return Layout(text, features, draw)
    raise RuntimeError(f"map_seed {seed}: no solvable map in {MAX_DRAWS} draws")  # the tests check 200 seeds


def moves(seed) -> int:
    """Fewest moves of the end effector from the start to the target on the map of ``seed``
    (``arm_path_moves``): how far a first hit is for an exploration that knows nothing yet."""
    return arm_path_moves(grid_lib.parse(generate_map(seed)), START, N_LINKS)


def generate_map(seed) -> str:
    """The text of the map of ``seed`` (``grid.parse``'s format), the same on any machine."""
    return generate(seed).text
