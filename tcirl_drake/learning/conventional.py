"""Sizes of a conventional IRL model of the same task (Table II, "IRL" columns).

Assumption (the paper's Sec. V-C: the robot "can use either left or right arm to pick up
a part or a tool then deliver to either left or right human hand"), which reproduces
every IRL figure of Table II exactly:

- an action picks a location, a part kind (9), a tool kind (3), the arm (2) and which
  hand gets the part (2): |A| = n * 9 * 3 * 2 * 2 = 108 n;
- a state is the whole ordered history of a finished assembly: which (part, tool) pair
  went to which location in which order: |S| = n! * 27^n;
- the transition map is |S| |A| |S|.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

from tcirl_drake.task.grid import AssemblyGrid


@dataclass(frozen=True)
class ConventionalSizes:
    actions: int
    states: int

    @property
    def transition_map(self) -> int:
        return self.states * self.actions * self.states


def conventional_irl_sizes(grid: AssemblyGrid, part_kinds: int = 9, tool_kinds: int = 3,
                           arms: int = 2, hand_assignments: int = 2) -> ConventionalSizes:
    n = grid.n
    pairs = part_kinds * tool_kinds
    return ConventionalSizes(actions=n * pairs * arms * hand_assignments,
                             states=factorial(n) * pairs ** n)
