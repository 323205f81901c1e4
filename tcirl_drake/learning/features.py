"""Feature functions f(s, a) of the assembly process (eq. 16).

A state s = (last location l, occupancy) and an action a = the next location. Every
feature is a 0/1 property of the step l -> a *relative to the grid and to what is already
filled*, never of absolute cell numbers, so the weights learned on a 2 x 2 demonstration
carry to any H x W grid (Sec. IV-A: "the feature functions remain the same"). Together
they describe a working style:

==========================  ==============================================================
continues_row / _col        a is next to l in l's row (column), moving away from the
                            filled side: carrying on along a line
leaves_open_row / _col      a leaves l's row (column) although that line still has a gap
touches_filled              a shares a side with a filled location: people grow the work
                            as one block, so the next line is the one beside the last
row_done_nearest_row        l's row is complete and a is in the open row nearest the human
row_done_farthest_row       ... in the open row farthest from the human
row_done_near_end           l's row is complete and a is the end of its row's gap nearer
                            to l's column (a snake turns here)
row_done_far_end            ... the end farther from l's column (a typewriter goes back)
col_done_rightmost_col      l's column is complete and a is in the right-most open column
col_done_leftmost_col       ... the left-most open column
col_done_near_end / far_end the column versions of the two ends
==========================  ==============================================================

The line-choice features only fire when l's line is complete, which is the moment a
person chooses a line. Without that condition a 2 x 2 demonstration cannot tell "carry on
along the row" from "go to the left-most open column" (the neighbour is always at the
edge), and weights learned from snake-wise demonstrations would not carry to 4 x 3.
In a 2 x 2 grid a "diagonal step" and "start the next row at its first cell" are the same
move; here they are different features (row_done_far_end fires for the first cell of the
next row wherever it is, a step does not), which is what makes the 4 x 3 plan of Table I
come out.

There are deliberately no absolute direction features ("step to the left"): a snake-wise
person moves both ways, and MaxEnt IRL credits the forced last step of a 2 x 2
demonstration, so a planner on a larger grid would detour to collect such a reward.
Direction is carried by continues_row/_col (away from the filled side) and by the
near/far end of the next line. Tests check all 16 styles of ``WorkingStyle`` taught on
2 x 2 and planned on grids up to 4 x 4.

Each feature is written once, in ``feature_columns``, as a boolean array over a flat
list of steps (mask, l, a). What a feature needs to know about a mask is precomputed for
all 2^n masks at once (``MaskTables``), so a step's features are a few look-ups and
comparisons, and any number of steps, across levels, is one vectorised call. The same
definition gives the feature tensor for IRL training and the weighted reward for planning.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np

from tcirl_drake.task.grid import AssemblyGrid

FEATURE_NAMES = (
    "continues_row", "continues_col",
    "leaves_open_row", "leaves_open_col",
    "touches_filled",
    "row_done_nearest_row", "row_done_farthest_row",
    "row_done_near_end", "row_done_far_end",
    "col_done_rightmost_col", "col_done_leftmost_col",
    "col_done_near_end", "col_done_far_end",
)
N_FEATURES = len(FEATURE_NAMES)

# Bits of MaskTables.about_a: facts about a free location a in a mask.
_TOUCHES, _NEAREST_ROW, _FARTHEST_ROW, _RIGHTMOST_COL, _LEFTMOST_COL, \
    _ROW_GAP_LOW_END, _ROW_GAP_HIGH_END, _COL_GAP_LOW_END, _COL_GAP_HIGH_END = (1 << k for k in range(9))


def _fold(ufunc, x: np.ndarray, axis: int) -> np.ndarray:
    """ufunc.reduce along a short axis, as an element-wise fold over its slices (numpy's
    reductions along an axis of 3 or 4 are several times slower)."""
    lead = (slice(None),) * axis
    out = x[lead + (0,)].copy()
    for k in range(1, x.shape[axis]):
        ufunc(out, x[lead + (k,)], out=out)
    return out


def occupancy(grid: AssemblyGrid, masks: np.ndarray) -> np.ndarray:
    """[m, i] True when location i is occupied in occupancy bitmask masks[m]."""
    return ((np.asarray(masks, dtype=np.int64)[:, None] >> np.arange(grid.n)) & 1).astype(bool)


class MaskTables:
    """For a set of occupancies and every location, what the features need, as [row,
    location] tables: whether the location's row/column still has a gap, which neighbour
    would continue a line from it, and (packed in bits) how a free location sits in it.

    By default the rows are all 2^n masks, so row = mask (exact planning, IRL); a planner
    on a grid too large for that passes just the occupancies it looks at, [m, n] booleans."""

    def __init__(self, grid: AssemblyGrid, occupied: np.ndarray | None = None):
        H, W, n = grid.rows, grid.cols, grid.n
        occ = occupancy(grid, np.arange(1 << n, dtype=np.int64)) if occupied is None \
            else np.asarray(occupied, dtype=bool).reshape(-1, n)
        m = len(occ)
        free = ~occ.reshape(-1, H, W)
        fixed = _grid_indices(grid)
        row, col = fixed.row, fixed.col
        self.row, self.col = fixed.row16, fixed.col16
        row_open = _fold(np.logical_or, free, 2)                             # [mask, row]
        col_open = _fold(np.logical_or, free, 1)                             # [mask, col]
        self.row_open = row_open[:, row - 1]                                 # [mask, l]
        self.col_open = col_open[:, col - 1]
        # The neighbour that continues a line from l: away from a filled (or outside) side.
        filled_or_out = np.concatenate([occ, np.ones((m, 1), bool)], axis=1)
        self.continue_targets = []
        for before, after, forward, backward, forward_ok, backward_ok in fixed.lines:
            below, above = filled_or_out[:, before], filled_or_out[:, after]
            self.continue_targets.append(np.where(below & forward_ok, forward, -1).astype(np.int16))
            self.continue_targets.append(np.where(above & backward_ok, backward, -1).astype(np.int16))
        # Facts about a free location a.
        about = np.zeros((m, n), dtype=np.uint16)
        empty_or_out = np.concatenate([occ, np.zeros((m, 1), bool)], axis=1)
        neighbours = fixed.neighbours
        about |= np.where(_fold(np.logical_or, empty_or_out[:, neighbours], 2), _TOUCHES, 0).astype(np.uint16)
        big = max(H, W) + 1
        for line_open, line_of, first_bit, last_bit in (
                (row_open, row, _NEAREST_ROW, _FARTHEST_ROW),
                (col_open, col, _RIGHTMOST_COL, _LEFTMOST_COL)):
            numbers = np.arange(1, line_open.shape[1] + 1)
            first = _fold(np.maximum, np.where(line_open, numbers, 0), 1)[:, None]
            last = _fold(np.minimum, np.where(line_open, numbers, big), 1)[:, None]
            about |= np.where(line_of == first, first_bit, 0).astype(np.uint16)
            about |= np.where(line_of == last, last_bit, 0).astype(np.uint16)
        self.gap_middle_twice = []
        for along, line_of, pos, lo_bit, hi_bit, length in (
                (free, row, col, _ROW_GAP_LOW_END, _ROW_GAP_HIGH_END, W),
                (free.transpose(0, 2, 1), col, row, _COL_GAP_LOW_END, _COL_GAP_HIGH_END, H)):
            positions = np.arange(1, length + 1)
            lo = _fold(np.minimum, np.where(along, positions, big), 2)[:, line_of - 1]   # [mask, a]
            hi = _fold(np.maximum, np.where(along, positions, 0), 2)[:, line_of - 1]
            about |= np.where(pos == lo, lo_bit, 0).astype(np.uint16)
            about |= np.where(pos == hi, hi_bit, 0).astype(np.uint16)
            self.gap_middle_twice.append((lo + hi).astype(np.int16))
        self.about_a = about
        self.n = n


@dataclass(frozen=True)
class _GridIndices:
    """What MaskTables needs about the grid alone, computed once per grid: a planner builds
    tables for small batches of occupancies many times per decision."""

    row: np.ndarray
    col: np.ndarray
    row16: np.ndarray
    col16: np.ndarray
    neighbours: np.ndarray
    # per line direction (along a row, along a column): the location before / after each
    # location (n when outside), the one a step forward / backward, and where those exist
    lines: tuple


@cache
def _grid_indices(grid: AssemblyGrid) -> _GridIndices:
    H, W, n = grid.rows, grid.cols, grid.n
    idx = np.arange(n)
    col, row = idx % W + 1, idx // W + 1
    lines = []
    for low_edge, high_edge, step in ((col == 1, col == W, 1), (row == 1, row == H, W)):
        lines.append((np.where(low_edge, n, idx - step), np.where(high_edge, n, idx + step),
                      idx + step, idx - step, ~high_edge, ~low_edge))
    return _GridIndices(row, col, row.astype(np.int16), col.astype(np.int16),
                        _side_neighbours(grid), tuple(lines))


def _side_neighbours(grid: AssemblyGrid) -> np.ndarray:
    """[a, 4]: the locations sharing a side with a (index n where there is none)."""
    n, cols, rows = grid.n, grid.cols, grid.rows
    table = np.full((n, 4), n, dtype=np.int64)
    for a in range(n):
        c, r = a % cols + 1, a // cols + 1
        for k, (dc, dr) in enumerate(((-1, 0), (1, 0), (0, -1), (0, 1))):
            if 1 <= c + dc <= cols and 1 <= r + dr <= rows:
                table[a, k] = a + dc + dr * cols
    return table


@dataclass(frozen=True)
class GridGeometry:
    """A grid with its mask tables, built once per grid and reused for every step."""

    grid: AssemblyGrid

    @cached_property
    def tables(self) -> MaskTables:
        return MaskTables(self.grid)


@dataclass
class StepBatch:
    """The steps (l -> a) out of a batch of masks that all have ``filled`` locations filled.

    ``last[m, i]`` is the i-th filled location of masks[m] (a possible l) and
    ``free[m, j]`` its j-th free location (a possible a), both ascending. Every array
    over steps is indexed [m, i, j], or flat in that order."""

    masks: np.ndarray
    last: np.ndarray
    free: np.ndarray

    @staticmethod
    def of(grid: AssemblyGrid, masks: np.ndarray, filled: int) -> "StepBatch":
        masks = np.asarray(masks, dtype=np.int64)
        occupied = occupancy(grid, masks)
        # int16 keeps the step arrays small; grids stay far below 2^15 cells.
        last = np.nonzero(occupied)[1].reshape(len(masks), filled).astype(np.int16)
        free = np.nonzero(~occupied)[1].reshape(len(masks), grid.n - filled).astype(np.int16)
        return StepBatch(masks, last, free)

    @property
    def shape(self) -> tuple[int, int, int]:
        return len(self.masks), self.last.shape[1], self.free.shape[1]

    @property
    def n_steps(self) -> int:
        m, i, j = self.shape
        return m * i * j

    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mask, l, a) of every step, flat in [m, i, j] order."""
        shape = self.shape
        return (np.broadcast_to(self.masks[:, None, None], shape).ravel(),
                np.broadcast_to(self.last[:, :, None], shape).ravel(),
                np.broadcast_to(self.free[:, None, :], shape).ravel())

    @property
    def successor_masks(self) -> np.ndarray:
        """[m, j]: the mask after filling free[m, j]."""
        return self.masks[:, None] | (np.int64(1) << self.free.astype(np.int64))


def feature_columns(t: MaskTables, row: np.ndarray, last: np.ndarray, action: np.ndarray):
    """Yield each feature over the flat steps (occupancy row of ``t``, last, action), in
    FEATURE_NAMES order."""
    row = np.asarray(row, dtype=np.int64)
    at_l = row * t.n + last                  # flat positions in the [row, location] tables
    at_a = row * t.n + action
    for k in (0, 2):                                                 # continues_row/_col
        yield (action == t.continue_targets[k].ravel()[at_l]) | \
            (action == t.continue_targets[k + 1].ravel()[at_l])
    row_open, col_open = t.row_open.ravel()[at_l], t.col_open.ravel()[at_l]
    row_l, col_l, row_a, col_a = t.row[last], t.col[last], t.row[action], t.col[action]
    yield (row_l != row_a) & row_open                                # leaves_open_row
    yield (col_l != col_a) & col_open                                # leaves_open_col
    about = t.about_a.ravel()[at_a]
    yield (about & _TOUCHES) != 0                                    # touches_filled
    for done, first, final, lo_bit, hi_bit, twice_l, middle in (
            (~row_open, _NEAREST_ROW, _FARTHEST_ROW, _ROW_GAP_LOW_END, _ROW_GAP_HIGH_END,
             2 * col_l, t.gap_middle_twice[0].ravel()[at_a]),
            (~col_open, _RIGHTMOST_COL, _LEFTMOST_COL, _COL_GAP_LOW_END, _COL_GAP_HIGH_END,
             2 * row_l, t.gap_middle_twice[1].ravel()[at_a])):
        yield done & ((about & first) != 0)                          # *_done_nearest/rightmost
        yield done & ((about & final) != 0)                          # *_done_farthest/leftmost
        # a is an end of its line's gap; it is the end nearer to l when l lies on a's
        # side of the gap's middle (both ends, when the gap is one cell).
        is_lo, is_hi = (about & lo_bit) != 0, (about & hi_bit) != 0
        l_low, l_high = twice_l <= middle, twice_l >= middle
        yield done & ((is_lo & l_low) | (is_hi & l_high))            # *_done_near_end
        yield done & ((is_lo & l_high) | (is_hi & l_low))            # *_done_far_end


def _flat_steps(batches: list[StepBatch]):
    flats = [b.flat() for b in batches]
    bounds = np.cumsum([0] + [b.n_steps for b in batches])
    return [np.concatenate([f[k] for f in flats]) for k in range(3)], bounds


def feature_tensors(g: GridGeometry, batches: list[StepBatch]) -> list[np.ndarray]:
    """f(s, a) of every step of every batch: boolean arrays [m, i, j, K], one pass."""
    steps, bounds = _flat_steps(batches)
    table = np.stack(list(feature_columns(g.tables, *steps)), axis=-1)
    return [table[bounds[k]:bounds[k + 1]].reshape(b.shape + (N_FEATURES,))
            for k, b in enumerate(batches)]


def feature_tensor(g: GridGeometry, batch: StepBatch) -> np.ndarray:
    """f(s, a) of every step of one batch: a boolean array [m, i, j, K]."""
    return feature_tensors(g, [batch])[0]


def rewards(g: GridGeometry, batches: list[StepBatch], weights: np.ndarray) -> list[np.ndarray]:
    """R(s, a) = W^T f(s, a) (eq. 17) of every step of every batch, each [m, i, j], in one
    vectorised pass and without building the [..., K] tensor."""
    steps, bounds = _flat_steps(batches)
    out = step_rewards(g.tables, *steps, weights=weights)
    return [out[bounds[k]:bounds[k + 1]].reshape(b.shape) for k, b in enumerate(batches)]


def step_rewards(t: MaskTables, row: np.ndarray, last: np.ndarray, action: np.ndarray,
                 weights: np.ndarray) -> np.ndarray:
    """R = W^T f of flat steps (occupancy row of ``t``, last, action)."""
    return reward_lookup(weights)[feature_codes(t, row, last, action)]


def feature_codes(t: MaskTables, row: np.ndarray, last: np.ndarray, action: np.ndarray
                  ) -> np.ndarray:
    """Each step's features packed into one integer (bit k = feature k): looking a reward up
    by code is cheaper than adding K weighted columns of floats."""
    code = np.zeros(len(row), dtype=np.uint16)
    for k, column in enumerate(feature_columns(t, row, last, action)):
        code |= column.astype(np.uint16) << k
    return code


def reward_lookup(weights: np.ndarray) -> np.ndarray:
    """W^T f for every feature code (2^K entries)."""
    weights = np.asarray(weights, dtype=float)
    if weights.shape != (N_FEATURES,):
        raise ValueError(f"expected {N_FEATURES} reward weights, got shape {weights.shape}")
    bits = (np.arange(1 << N_FEATURES)[:, None] >> np.arange(N_FEATURES)) & 1
    return bits @ weights
