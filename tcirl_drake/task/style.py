"""A person's working style: the order in which they fill an assembly grid.

The style is data, so a scenario can describe any person:

- ``order``: ``rows`` (finish a row before the next) or ``columns``.
- ``line_order``: the depth sweep, ``near_to_far`` (start at row H, nearest the human)
  or ``far_to_near``.
- ``direction``: the lateral sweep from the human's view, ``right_to_left`` (start at
  column W) or ``left_to_right``.
- ``snake``: when true, the inner sweep changes direction on each new line (boustrophedon).

With ``order: rows`` the depth sweep orders the rows and the lateral sweep runs within a
row; with ``order: columns`` the lateral sweep orders the columns and the depth sweep
runs within a column.
"""

from __future__ import annotations

from dataclasses import dataclass

from tcirl_drake.task.grid import AssemblyGrid

ORDERS = ("rows", "columns")
LINE_ORDERS = ("near_to_far", "far_to_near")
DIRECTIONS = ("right_to_left", "left_to_right")


class StyleError(ValueError):
    """A working style with an unknown value."""


@dataclass(frozen=True)
class WorkingStyle:
    order: str = "rows"
    line_order: str = "near_to_far"
    direction: str = "right_to_left"
    snake: bool = False

    def __post_init__(self):
        for name, allowed in (("order", ORDERS), ("line_order", LINE_ORDERS),
                              ("direction", DIRECTIONS)):
            value = getattr(self, name)
            if value not in allowed:
                raise StyleError(f"style {name} must be one of {', '.join(allowed)}, not {value!r}")
        if not isinstance(self.snake, bool):
            raise StyleError(f"style snake must be true or false, not {self.snake!r}")

    def __str__(self) -> str:
        return (f"{self.order}, {self.line_order}, {self.direction}"
                + (", snake" if self.snake else ""))

    def placement_order(self, grid: AssemblyGrid) -> list[int]:
        """Every location of ``grid`` in the order this person fills it."""
        rows = list(range(grid.rows, 0, -1)) if self.line_order == "near_to_far" \
            else list(range(1, grid.rows + 1))
        cols = list(range(grid.cols, 0, -1)) if self.direction == "right_to_left" \
            else list(range(1, grid.cols + 1))
        outer, inner = (rows, cols) if self.order == "rows" else (cols, rows)
        sequence = []
        for line_number, line in enumerate(outer):
            cells = inner if not (self.snake and line_number % 2) else inner[::-1]
            for cell in cells:
                col, row = (cell, line) if self.order == "rows" else (line, cell)
                sequence.append(grid.index(col, row))
        return sequence

    def next_location(self, grid: AssemblyGrid, occupied) -> int | None:
        """The first free location in this person's order (None when the grid is full).

        A person who finds their next cell already taken simply moves on to the next free
        one in their own order."""
        occupied = set(occupied)
        for location in self.placement_order(grid):
            if location not in occupied:
                return location
        return None


def all_styles() -> list[WorkingStyle]:
    """The 16 styles the fields above can describe."""
    return [WorkingStyle(o, lo, d, s) for o in ORDERS for lo in LINE_ORDERS
            for d in DIRECTIONS for s in (False, True)]
