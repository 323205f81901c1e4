"""Attribute rules: which part attributes a person puts where (the ground truth that a
simulated or scripted person follows, and that C_loc should recover).

A rule applies to a set of rows and columns (empty = all) of a grid and requires
attribute values, e.g. ``AttributeRule(rows=(1,), attributes={"colour": "red"})``. Rows
may also be given as fractions of the grid (``upper_half`` / ``lower_half``), so one rule
set describes a person on any grid size, as the paper's task does ("the upper half of the
assembly locations are expected to be red parts").
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.task.objects import PartKind

REGIONS = ("all", "upper_half", "lower_half", "left_half", "right_half")


class RuleError(ValueError):
    """A rule with an unknown region or no attributes."""


@dataclass(frozen=True)
class AttributeRule:
    attributes: dict[str, str]
    region: str = "all"           # upper = far from the human (row 1); left = column 1
    rows: tuple[int, ...] = ()    # explicit rows (1-based); with region "all"
    cols: tuple[int, ...] = ()

    def __post_init__(self):
        if self.region not in REGIONS:
            raise RuleError(f"rule region must be one of {', '.join(REGIONS)}, not {self.region!r}")
        if not self.attributes:
            raise RuleError("a rule needs at least one attribute, e.g. colour: red")

    def applies(self, grid: AssemblyGrid, location: int) -> bool:
        col, row = grid.col_row(location)
        if self.rows and row not in self.rows or self.cols and col not in self.cols:
            return False
        return {
            "all": True,
            "upper_half": row <= grid.rows / 2,
            "lower_half": row > grid.rows / 2,
            "left_half": col <= grid.cols / 2,
            "right_half": col > grid.cols / 2,
        }[self.region]


@dataclass(frozen=True)
class AttributeRules:
    rules: tuple[AttributeRule, ...] = field(default_factory=tuple)

    def required(self, grid: AssemblyGrid, location: int) -> dict[str, str]:
        out: dict[str, str] = {}
        for rule in self.rules:
            if rule.applies(grid, location):
                for attribute, value in rule.attributes.items():
                    if out.get(attribute, value) != value:
                        raise RuleError(f"rules ask for both {attribute} {out[attribute]} and "
                                        f"{value} at location {grid.label(location)}")
                    out[attribute] = value
        return out

    def allows(self, grid: AssemblyGrid, location: int, kind: PartKind) -> bool:
        return all(kind.get(a) == v for a, v in self.required(grid, location).items())


def paper_rules() -> AttributeRules:
    """Sec. V-B: red parts in the upper half, blue in the lower half, any shape."""
    return AttributeRules((AttributeRule({"colour": "red"}, "upper_half"),
                           AttributeRule({"colour": "blue"}, "lower_half")))
