"""The task constraint-guided MDP M_t = (S_t, A_t, T_t, gamma, R_t) (eq. 7).

Once C_obj, C_loc and C_hand fix *which* part, fastener and hands go with a location,
what is left to learn is the order. So:

- an action is the next location to fill: |A_t| = n = H * W;
- a state is (last location l, occupancy), with l occupied and the grid not yet full;
  written as an n-bit mask with bit i set when location i is filled. Each of the n
  locations can be last with any of the 2^(n-1) fillings of the other n-1 locations but
  the one that completes the grid: |S_t| = n (2^(n-1) - 1), exactly Table II;
- T_t is deterministic: (mask, l) --a--> (mask | 2^a, a), and the MDP is acyclic by the
  number of filled locations. The full-grid states are terminal (Table I's "-1 (end)").

The transition map has |S_t| |A_t| |S_t| entries as the paper counts it, but is never
allocated: the successor is one bit operation. Values and policies are dense tables
indexed [mask, l] (2^n x n), filled level by level (by the number of filled locations).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from math import comb
from typing import Iterator, Sequence

import numpy as np

from tcirl_drake.task.grid import AssemblyGrid

# Largest exact MDP we build: dense value and policy tables plus one chunk of rewards.
DEFAULT_MEMORY_LIMIT_BYTES = 8 * 1024**3
STEPS_PER_PASS = 1 << 22  # (mask, l, a) steps per vectorised pass


class MdpTooLarge(MemoryError):
    """The exact MDP would not fit in the memory limit; the message says how much it needs."""


@dataclass(frozen=True)
class ConstraintGuidedMDP:
    grid: AssemblyGrid

    @property
    def n(self) -> int:
        return self.grid.n

    @property
    def n_actions(self) -> int:
        return self.n

    @property
    def n_states(self) -> int:
        return self.n * (2 ** (self.n - 1) - 1)

    @property
    def transition_map_size(self) -> int:
        """|S_t| |A_t| |S_t| as Table II counts it (reported, never allocated)."""
        return self.n_states * self.n_actions * self.n_states

    @property
    def n_transitions(self) -> int:
        """The (state, action) pairs that really exist: one successor each."""
        n = self.n
        return sum(comb(n, k) * k * (n - k) for k in range(1, n))

    @property
    def full_mask(self) -> int:
        return (1 << self.n) - 1

    def table_bytes(self) -> int:
        """Memory of the dense [mask, l] tables: value (float64), policy (int8) and the
        features' mask tables (16 bytes)."""
        return (1 << self.n) * self.n * (8 + 1 + 16)

    def check_memory(self, limit_bytes: int = DEFAULT_MEMORY_LIMIT_BYTES) -> None:
        need = self.table_bytes() + STEPS_PER_PASS * 8 * 3
        if need > limit_bytes:
            raise MdpTooLarge(
                f"the exact MDP of a {self.grid} grid ({self.n_states:,} states) needs about "
                f"{need / 1024**3:.1f} GiB, more than the {limit_bytes / 1024**3:.1f} GiB limit")

    @cached_property
    def popcount(self) -> np.ndarray:
        return np.bitwise_count(np.arange(1 << self.n, dtype=np.int64)).astype(np.int64)

    @cached_property
    def _masks_by_level(self) -> list[np.ndarray]:
        order = np.argsort(self.popcount, kind="stable")
        bounds = np.searchsorted(self.popcount[order], np.arange(self.n + 2))
        return [order[bounds[k]:bounds[k + 1]] for k in range(self.n + 1)]

    def masks_with(self, filled: int) -> np.ndarray:
        """All occupancy masks with ``filled`` locations filled, ascending."""
        return self._masks_by_level[filled]

    def chunks(self, filled: int) -> Iterator[np.ndarray]:
        """The masks of one level in chunks small enough to vectorise over (mask, l, a)."""
        masks = self.masks_with(filled)
        size = max(1, STEPS_PER_PASS // max(filled * (self.n - filled), 1))
        for start in range(0, len(masks), size):
            yield masks[start:start + size]

    def state_of(self, placed: Sequence[int]) -> tuple[int, int]:
        """(mask, last location) after placing ``placed`` in that order."""
        if not placed:
            raise ValueError("a state needs at least one placed location")
        mask = 0
        for location in placed:
            if not 0 <= location < self.n:
                raise ValueError(f"location {location} is outside the {self.grid} grid")
            if mask >> location & 1:
                raise ValueError(f"location {location} is placed twice")
            mask |= 1 << location
        return mask, int(placed[-1])

    def successor(self, mask: int, last: int, action: int) -> tuple[int, int]:
        if not mask >> last & 1:
            raise ValueError(f"last location {last} is not filled in the state")
        if mask >> action & 1:
            raise ValueError(f"location {action} is already filled")
        return mask | 1 << action, action
