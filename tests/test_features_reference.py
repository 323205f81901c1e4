"""Eq. 16's 13 features, written again loop by loop from their definitions in
``tcirl_drake/learning/features.py``'s docstring, and compared with the vectorised
``feature_columns`` on every state and action of small grids. Nothing here uses the
mask tables, so a mistake in them (or in ``feature_columns``) shows up as a mismatch."""

import numpy as np
import pytest

from tcirl_drake.learning.features import FEATURE_NAMES, MaskTables, feature_columns
from tcirl_drake.task import AssemblyGrid


def reference_features(grid: AssemblyGrid, filled: set[int], last: int, a: int) -> dict[str, bool]:
    """f(s, a) for s = (last, filled) and a free location a; row H is nearest the human,
    column W on the human's right."""
    H, W = grid.rows, grid.cols

    def col(i):
        return i % W + 1

    def row(i):
        return i // W + 1

    def at(c, r):
        return (r - 1) * W + (c - 1)

    def is_filled(c, r):        # outside the grid counts as filled
        return not (1 <= c <= W and 1 <= r <= H) or at(c, r) in filled

    cl, rl, ca, ra = col(last), row(last), col(a), row(a)
    row_open = any(at(c, rl) not in filled for c in range(1, W + 1))
    col_open = any(at(cl, r) not in filled for r in range(1, H + 1))
    f = {}
    # carry on along l's row / column, away from a filled (or outside) side
    f["continues_row"] = ra == rl and ((ca == cl + 1 and is_filled(cl - 1, rl)) or
                                       (ca == cl - 1 and is_filled(cl + 1, rl)))
    f["continues_col"] = ca == cl and ((ra == rl + 1 and is_filled(cl, rl - 1)) or
                                       (ra == rl - 1 and is_filled(cl, rl + 1)))
    f["leaves_open_row"] = ra != rl and row_open
    f["leaves_open_col"] = ca != cl and col_open
    f["touches_filled"] = any(
        1 <= ca + dc <= W and 1 <= ra + dr <= H and at(ca + dc, ra + dr) in filled
        for dc, dr in ((-1, 0), (1, 0), (0, -1), (0, 1)))
    open_rows = [r for r in range(1, H + 1) if any(at(c, r) not in filled for c in range(1, W + 1))]
    open_cols = [c for c in range(1, W + 1) if any(at(c, r) not in filled for r in range(1, H + 1))]
    row_gap = [c for c in range(1, W + 1) if at(c, ra) not in filled]     # a's row's free cells
    col_gap = [r for r in range(1, H + 1) if at(ca, r) not in filled]
    row_done, col_done = not row_open, not col_open
    f["row_done_nearest_row"] = row_done and ra == max(open_rows)
    f["row_done_farthest_row"] = row_done and ra == min(open_rows)
    lo, hi = min(row_gap), max(row_gap)
    nearer_lo, nearer_hi = abs(cl - lo) <= abs(cl - hi), abs(cl - hi) <= abs(cl - lo)
    f["row_done_near_end"] = row_done and ((ca == lo and nearer_lo) or (ca == hi and nearer_hi))
    f["row_done_far_end"] = row_done and ((ca == lo and nearer_hi) or (ca == hi and nearer_lo))
    f["col_done_rightmost_col"] = col_done and ca == max(open_cols)
    f["col_done_leftmost_col"] = col_done and ca == min(open_cols)
    lo, hi = min(col_gap), max(col_gap)
    nearer_lo, nearer_hi = abs(rl - lo) <= abs(rl - hi), abs(rl - hi) <= abs(rl - lo)
    f["col_done_near_end"] = col_done and ((ra == lo and nearer_lo) or (ra == hi and nearer_hi))
    f["col_done_far_end"] = col_done and ((ra == lo and nearer_hi) or (ra == hi and nearer_lo))
    assert tuple(f) == FEATURE_NAMES
    return f


def _every_step(grid: AssemblyGrid):
    """(mask, last, action) of every state (last in the mask, the grid not full) and
    every free action."""
    for mask in range(1, (1 << grid.n) - 1):
        filled = [i for i in range(grid.n) if mask >> i & 1]
        for last in filled:
            for a in range(grid.n):
                if not mask >> a & 1:
                    yield mask, last, a


@pytest.mark.parametrize("rows, cols", [(2, 3), (3, 3), (3, 2)])
def test_feature_columns_match_the_loop_by_loop_reference_on_every_step(rows, cols):
    grid = AssemblyGrid(rows, cols)
    steps = np.array(list(_every_step(grid)))
    columns = np.stack(list(feature_columns(MaskTables(grid), *steps.T)), axis=1)
    fired = np.zeros(len(FEATURE_NAMES), int)
    for k, (mask, last, a) in enumerate(steps):
        filled = {i for i in range(grid.n) if mask >> i & 1}
        expected = reference_features(grid, filled, int(last), int(a))
        got = dict(zip(FEATURE_NAMES, columns[k].tolist()))
        assert got == expected, f"{grid}, filled {sorted(filled)}, l = {last}, a = {a}"
        fired += columns[k]
    assert (fired > 0).all(), dict(zip(FEATURE_NAMES, fired))   # every feature is exercised


def test_reference_by_hand_on_a_3_x_3_state():
    # 3 x 3, row 3 (nearest) filled right to left, then 5 = (3, 2): l = 5
    grid = AssemblyGrid(3, 3)
    f = reference_features(grid, {8, 7, 6, 5}, 5, 4)       # to (2, 2): along row 2, leftwards
    assert f["continues_row"] and f["touches_filled"] and not f["leaves_open_row"]
    f = reference_features(grid, {8, 7, 6, 5, 4, 3}, 3, 2)  # row 2 done; to (3, 1)
    assert f["row_done_farthest_row"] and f["row_done_nearest_row"]   # the only open row
    assert f["row_done_far_end"] and not f["row_done_near_end"]      # l is at column 1
    f = reference_features(grid, {8, 5, 2}, 2, 1)          # column 3 done; to (2, 1)
    assert f["col_done_rightmost_col"] and not f["col_done_leftmost_col"]
    assert f["col_done_near_end"] and not f["col_done_far_end"] and not f["continues_col"]
