"""A receding-horizon planner for grids whose exact MDP cannot be built (eq. 23, approximately).

The exact planner (``planning.value_iteration``) tabulates V over all n 2^n states, which
stops at about 20 locations. This one decides the next location from the current state
alone, on the same learned reward R = W^T f (eq. 17):

    Q(s, a) = R(s, a) + sum_{t=1..H} gamma^t R(s_t, greedy(s_t)),   s_1 = s after a,

a one-step look-ahead over every free location followed by a rollout of the greedy policy
(the best immediate reward) for H steps, or until few cells are left: the rest of a rollout
that gets there is valued exactly (eq. 22 over the subsets of its last free cells), not
cut off or guessed greedily. "Few" is a second, smaller budget, 2^k x n <=
``TAIL_TABLE_SIZE`` per rollout: k <= 7 on 4 x 4 and 4 x 3, 5 on 6 x 6, 4 on 10 x 10, where
it acts only in the decisions near the end of the task. The ``refine`` best
candidates are then looked at one step deeper: Q(s, a) = R(s, a) + gamma max_a' Q(s_1, a')
with the same rollouts below, which settles most choices that a greedy tail gets wrong.
Rollout with a base policy is never worse than that policy and, because the reward of a
working style is mostly carried by the next few steps, it agrees with the exact plan
nearly everywhere (``benchmarks/agreement.py`` measures how nearly). Every rollout of a
decision runs at once: the features of all their steps are looked up from ``MaskTables``
built over just the occupancies visited, so nothing grows with 2^n.

When few locations are left, the part of the MDP reachable from the current state is small
(k free cells: k 2^k states), so the planner solves it exactly instead (eq. 22 over the
subsets of the free cells) and chooses what exact value iteration over the whole grid
would choose. "Few" is a budget, 2^k x n <= ``EXACT_TABLE_SIZE`` (the feature tables it
builds): k <= 8 on 10 x 10, 9 on 6 x 6, 11 on 4 x 4 and 4 x 3.

Ties go to the lowest location index, like the exact planner (rollout Q within
``TIE_TOLERANCE``; exact values by the same arithmetic as ``value_iteration``, so equal).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tcirl_drake.learning.features import MaskTables, feature_codes, reward_lookup
from tcirl_drake.learning.mdp import ConstraintGuidedMDP
from tcirl_drake.learning.planning import END
from tcirl_drake.task.grid import AssemblyGrid

DEFAULT_HORIZON = 8
DEFAULT_REFINE = 2
EXACT_TABLE_SIZE = 1 << 15    # solve exactly when 2^k occupancies x n locations fit this
TAIL_TABLE_SIZE = 1 << 11     # the same budget for the exact tail of each rollout
TIE_TOLERANCE = 1e-9
ROLLOUTS_PER_PASS = 1 << 15   # bounds the [rollouts, n] arrays of one vectorised pass


@dataclass
class RecedingHorizonPlanner:
    grid: AssemblyGrid
    weights: np.ndarray
    gamma: float
    horizon: int = DEFAULT_HORIZON
    refine: int = DEFAULT_REFINE
    exact_table_size: int = EXACT_TABLE_SIZE
    tail_table_size: int = TAIL_TABLE_SIZE
    _lookup: np.ndarray = field(init=False, repr=False)
    exact_free_cells: int = field(init=False)
    tail_free_cells: int = field(init=False)

    def __post_init__(self):
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"the discount gamma must be in [0, 1), not {self.gamma}")
        if self.horizon < 0:
            raise ValueError(f"the rollout horizon must be at least 0, not {self.horizon}")
        self._lookup = reward_lookup(self.weights)
        self.exact_free_cells = self._cells_within(self.exact_table_size)
        self.tail_free_cells = self._cells_within(self.tail_table_size)

    def _cells_within(self, table_size: int) -> int:
        """The most free cells k whose 2^k occupancies x n locations fit ``table_size``."""
        return max(0, int(np.log2(max(1, table_size // self.grid.n))))

    @property
    def description(self) -> str:
        return (f"receding-horizon (look-ahead with greedy rollouts of up to {self.horizon} "
                f"steps, valued exactly from where at most {self.tail_free_cells} locations "
                f"are left, best {self.refine} refined one step deeper; exact once at most "
                f"{self.exact_free_cells} locations are free)")

    def choose_after(self, placed: Sequence[int]) -> int:
        """The next location after ``placed`` (in that order), or END when the grid is full."""
        occupied, last = self._state_of(placed)
        return int(self.choose_many(occupied[None], np.array([last]))[0])

    def q_values(self, placed: Sequence[int]) -> dict[int, float]:
        """The estimated Q(s, a) (look-ahead with greedy rollouts, before refinement) of
        every free location a after ``placed``."""
        occupied, last = self._state_of(placed)
        n_free = self.grid.n - int(occupied.sum())
        if not n_free:
            return {}
        q, _, free = self._q_values(occupied[None], np.array([last]), n_free)
        return {int(a): float(v) for a, v in zip(free[0], q[0])}

    def rollout(self, placed: Sequence[int]) -> list[int]:
        """The locations the planner would fill, one after another, from ``placed``."""
        occupied, last = self._state_of(placed)
        plan = []
        while (a := int(self.choose_many(occupied[None], np.array([last]))[0])) != END:
            plan.append(a)
            occupied[a], last = True, a
        return plan

    def choose_many(self, occupied: np.ndarray, last: np.ndarray) -> np.ndarray:
        """The choice from each of a batch of states that all have the same number of
        locations filled: occupied [B, n] booleans, last [B]. END where the grid is full."""
        occupied = np.asarray(occupied, dtype=bool)
        last = np.asarray(last, dtype=np.int64)
        n_free = self.grid.n - int(occupied[0].sum())
        if n_free == 0:
            return np.full(len(occupied), END)
        if n_free <= self.exact_free_cells:
            per_pass = max(1, ROLLOUTS_PER_PASS // (n_free << n_free))
            choose = self._choose_exactly
        else:
            per_pass = max(1, ROLLOUTS_PER_PASS // n_free)
            choose = self._choose
        return np.concatenate([choose(occupied[k:k + per_pass], last[k:k + per_pass], n_free)
                               for k in range(0, len(occupied), per_pass)])

    def _choose_exactly(self, occupied: np.ndarray, last: np.ndarray, k: int) -> np.ndarray:
        free, q = self._exact_q(occupied, last, k)
        return free[np.arange(len(occupied)), np.argmax(q, axis=1)]

    def _exact_q(self, occupied: np.ndarray, last: np.ndarray, k: int):
        """Eq. 22-23 over what is reachable from each state: V(S, j) for every subset S of
        its k free cells filled since, j in S the last, nearly-full subsets first. Returns
        the free cells [B, k] and the exact Q of each from the state itself."""
        batch = len(occupied)
        free = np.nonzero(~occupied)[1].reshape(batch, k)                   # [B, k]
        subsets = np.arange(1 << k)
        in_subset = (subsets[:, None] >> np.arange(k) & 1).astype(bool)     # [2^k, k]
        rows = np.repeat(occupied, 1 << k, axis=0)                          # row b 2^k + S
        member, bit = np.nonzero(in_subset)
        rows[(np.arange(batch)[:, None] * (1 << k) + member).ravel(), free[:, bit].ravel()] = True
        tables = MaskTables(self.grid, rows)
        value = np.zeros((batch, 1 << k, k))
        sizes = in_subset.sum(axis=1)
        for m in range(k - 1, 0, -1):
            level = subsets[sizes == m]                                      # [M]
            j = np.nonzero(in_subset[level])[1].reshape(len(level), m)       # lasts, [M, m]
            a = np.nonzero(~in_subset[level])[1].reshape(len(level), k - m)  # actions, [M, k-m]
            shape = (batch, len(level), m, k - m)
            b = np.broadcast_to(np.arange(batch)[:, None, None, None], shape)
            S = np.broadcast_to(level[None, :, None, None], shape)
            jj = np.broadcast_to(j[None, :, :, None], shape)
            aa = np.broadcast_to(a[None, :, None, :], shape)
            codes = feature_codes(tables, (b * (1 << k) + S).ravel(), free[b, jj].ravel(),
                                  free[b, aa].ravel())
            q = self._lookup[codes].reshape(shape) + self.gamma * value[b, S | 1 << aa, aa]
            value[b[..., 0], S[..., 0], jj[..., 0]] = q.max(axis=3)
        # The root: nothing filled since, ``last`` as given.
        shape = (batch, k)
        b = np.broadcast_to(np.arange(batch)[:, None], shape)
        aa = np.broadcast_to(np.arange(k)[None, :], shape)
        codes = feature_codes(tables, (b * (1 << k)).ravel(), np.repeat(last, k), free.ravel())
        q = self._lookup[codes].reshape(shape) + self.gamma * value[b, 1 << aa, aa]
        return free, q

    def _choose(self, occupied: np.ndarray, last: np.ndarray, n_free: int) -> np.ndarray:
        batch = len(occupied)
        q, immediate, free = self._q_values(occupied, last, n_free)
        refine = min(self.refine, n_free) if n_free > 1 else 0
        if refine:
            # Look one step deeper from the most promising candidates only.
            top = np.sort(np.argsort(-q, axis=1, kind="stable")[:, :refine], axis=1)   # [B, k]
            rows = np.repeat(np.arange(batch), refine)
            candidates = free[rows, top.ravel()]
            after = occupied[rows].copy()
            after[np.arange(len(rows)), candidates] = True
            deeper, _, _ = self._q_values(after, candidates, n_free - 1)
            q_top = (immediate[rows, top.ravel()] + self.gamma * deeper.max(axis=1)
                     ).reshape(batch, refine)
            best = np.argmax(q_top >= q_top.max(axis=1, keepdims=True) - TIE_TOLERANCE, axis=1)
            return free[np.arange(batch), top[np.arange(batch), best]]
        best = np.argmax(q >= q.max(axis=1, keepdims=True) - TIE_TOLERANCE, axis=1)
        return free[np.arange(batch), best]

    def _q_values(self, occupied: np.ndarray, last: np.ndarray, n_free: int):
        """One-step look-ahead with greedy rollouts: Q, R and the free locations, all [B, r]."""
        batch = len(occupied)
        free = np.nonzero(~occupied)[1].reshape(batch, n_free)
        immediate = self._rewards(occupied, last, free)
        # One rollout per (state, candidate), starting in the state after the candidate.
        after = np.repeat(occupied, n_free, axis=0)
        after[np.arange(batch * n_free), free.ravel()] = True
        future = self._greedy_return(after, free.ravel().copy())
        return immediate + self.gamma * future.reshape(batch, n_free), immediate, free

    def _greedy_return(self, occupied: np.ndarray, last: np.ndarray) -> np.ndarray:
        """sum_{t<H} gamma^t R(s_t, greedy) from each state, and the exact value V(s_H) once
        at most ``tail_free_cells`` are left; ``occupied`` is advanced in place."""
        total = np.zeros(len(occupied))
        n_free = self.grid.n - int(occupied[0].sum())
        rows = np.arange(len(occupied))
        discount = 1.0
        for _ in range(min(self.horizon, n_free)):
            if n_free <= self.tail_free_cells:
                break
            free = np.nonzero(~occupied)[1].reshape(len(occupied), n_free)
            reward = self._rewards(occupied, last, free)
            best = np.argmax(reward, axis=1)
            total += discount * reward[rows, best]
            discount *= self.gamma
            last = free[rows, best]
            occupied[rows, last] = True
            n_free -= 1
        if 0 < n_free <= self.tail_free_cells:
            _, q = self._exact_q(occupied, last, n_free)
            total += discount * q.max(axis=1)
        return total

    def _rewards(self, occupied: np.ndarray, last: np.ndarray, free: np.ndarray) -> np.ndarray:
        """R(s, a) [B, r] for each state's free locations."""
        batch, n_free = free.shape
        tables = MaskTables(self.grid, occupied)
        rows = np.repeat(np.arange(batch), n_free)
        codes = feature_codes(tables, rows, np.repeat(last, n_free), free.ravel())
        return self._lookup[codes].reshape(batch, n_free)

    def _state_of(self, placed: Sequence[int]) -> tuple[np.ndarray, int]:
        """(occupied [n] booleans, last) after ``placed``; the MDP checks the placements
        (its mask is a Python int, so any grid size works)."""
        mask, last = ConstraintGuidedMDP(self.grid).state_of(placed)
        return (mask >> np.arange(self.grid.n, dtype=object) & 1).astype(bool), last
