"""The assembly grid and the paper's location numbering.

A grid has H rows and W columns. Location ``index = (row - 1) * W + (col - 1)`` and is
written ``(col, row)`` as in Table I, both 1-based. Row H is the one nearest the human;
column W is on the human's right (Table I: the human works "right to left" placing 11 =
(3, 4) and then 10 = (2, 4)).
"""

from __future__ import annotations

from dataclasses import dataclass


class GridError(ValueError):
    """An impossible grid or location."""


@dataclass(frozen=True)
class AssemblyGrid:
    rows: int  # H
    cols: int  # W

    def __post_init__(self):
        for name, value in (("rows", self.rows), ("cols", self.cols)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise GridError(f"grid {name} must be a whole number of at least 1, not {value!r}")

    @staticmethod
    def parse(text: str) -> "AssemblyGrid":
        """``"4x3"`` -> 4 rows, 3 columns (H x W, as the paper writes task sizes)."""
        parts = str(text).lower().replace(" ", "").split("x")
        if len(parts) != 2 or not all(p.isdigit() for p in parts):
            raise GridError(f"a grid size is written HxW, e.g. 4x3, not {text!r}")
        return AssemblyGrid(int(parts[0]), int(parts[1]))

    @property
    def n(self) -> int:
        """Number of locations N_lc (eq. 6)."""
        return self.rows * self.cols

    def __str__(self) -> str:
        return f"{self.rows}x{self.cols}"

    def index(self, col: int, row: int) -> int:
        if not (1 <= col <= self.cols and 1 <= row <= self.rows):
            raise GridError(f"location (col {col}, row {row}) is outside the {self} grid")
        return (row - 1) * self.cols + (col - 1)

    def col_row(self, index: int) -> tuple[int, int]:
        if not (0 <= index < self.n):
            raise GridError(f"location {index} is outside the {self} grid (0..{self.n - 1})")
        return index % self.cols + 1, index // self.cols + 1

    def label(self, index: int) -> str:
        """``"9 (1, 4)"`` as in Table I's prediction column."""
        col, row = self.col_row(index)
        return f"{index} ({col}, {row})"

    def occupancy_string(self, occupied) -> str:
        """Table I's occupancy string: character i is 1 when location i is occupied."""
        occupied = set(occupied)
        return "".join("1" if i in occupied else "0" for i in range(self.n))
