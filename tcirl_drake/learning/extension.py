"""Extension of the location constraints to a larger grid (Sec. IV-A, eqs. 20-21).

Each demonstrated location is the centre of a cluster; eq. 20 scales it into the extended
grid and eq. 21 gives every extended location the constraint of the nearest centre.

Plain eq. 20 scales the 1-based indices (x' = W_ex / W_d * x), which produces ties: from
2 x 2 to 4 x 3 the demonstrated rows 1 and 2 land on extended rows 2 and 4, so row 3 is
equally far from both. We scale *cell centres* instead, x - 1/2 -> (W_ex / W_d)(x - 1/2),
which is the same linear map applied to where the cells actually are. Then rows 1-2 of
the 4 x 3 grid take demonstrated row 1 (red) and rows 3-4 take row 2 (blue), as in
Table I. A tie can still happen where symmetry forces it (the middle column when 2
columns become 3); such a location keeps only the attribute values that all tied
clusters agree on, and is listed in ``ambiguous``.
"""

from __future__ import annotations

import numpy as np

from tcirl_drake.learning.constraints import LocationConstraints
from tcirl_drake.task.grid import AssemblyGrid

_TIE = 1e-9


def scaled_cluster_centres(demo: AssemblyGrid, extended: AssemblyGrid) -> np.ndarray:
    """Eq. 20 on cell centres: (x', y') of every demonstrated location, in extended cells."""
    centres = []
    for location in range(demo.n):
        col, row = demo.col_row(location)
        centres.append(((extended.cols / demo.cols) * (col - 0.5),
                        (extended.rows / demo.rows) * (row - 0.5)))
    return np.array(centres)


def extend_location_constraints(c_loc: LocationConstraints, extended: AssemblyGrid
                                ) -> LocationConstraints:
    """Eq. 21: the nearest-cluster (1-NN, Euclidean) constraint for each extended location."""
    centres = scaled_cluster_centres(c_loc.grid, extended)
    required, probability, ambiguous = [], [], []
    for location in range(extended.n):
        col, row = extended.col_row(location)
        distance = np.hypot(centres[:, 0] - (col - 0.5), centres[:, 1] - (row - 0.5))
        nearest = np.flatnonzero(distance <= distance.min() + _TIE)
        rules = [c_loc.required[int(k)] for k in nearest]
        common = {a: v for a, v in rules[0].items() if all(r.get(a) == v for r in rules[1:])}
        if any(r != rules[0] for r in rules[1:]):
            ambiguous.append(location)
        required.append(common)
        probability.append(c_loc.probability[int(nearest[0])] if c_loc.probability else {})
    return LocationConstraints(extended, required, probability, [], ambiguous)
