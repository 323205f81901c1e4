"""Value iteration (eq. 22) and action choice (eq. 23) on a constraint-guided MDP.

Because the MDP is deterministic and acyclic by the number of filled locations, one sweep
from the nearly-full states back to the emptiest ones reaches the fixed point of eq. 22
exactly: every V(s') a state needs is final before the state is visited. Ties between
equally good locations go to the lowest location index, so plans are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tcirl_drake.learning.features import (GridGeometry, MaskTables, StepBatch, occupancy, rewards,
                                          step_rewards)
from tcirl_drake.learning.mdp import STEPS_PER_PASS, ConstraintGuidedMDP

END = -1  # the action "stop": the grid is full (Table I's "-1 (end)")


@dataclass
class ValueFunction:
    mdp: ConstraintGuidedMDP
    gamma: float
    value: np.ndarray    # V[mask, l]; terminal and invalid entries are 0
    policy: np.ndarray   # a*[mask, l] (eq. 23); END for full grids and invalid entries
    weights: np.ndarray  # W of R = W^T f (eq. 17)

    @property
    def description(self) -> str:
        return f"exact value iteration over {self.mdp.n_states:,} states"

    def choose(self, mask: int, last: int) -> int:
        """Eq. 23: the next location from state (last, mask), or END."""
        if not mask >> last & 1:
            raise ValueError(f"last location {last} is not filled in occupancy {mask:b}")
        return int(self.policy[mask, last])

    def choose_after(self, placed: Sequence[int]) -> int:
        return self.choose(*self.mdp.state_of(placed))

    def q_values(self, placed: Sequence[int]) -> dict[int, float]:
        """Q(s, a) = R(s, a) + gamma V(s') of every free location a after ``placed``."""
        mask, last = self.mdp.state_of(placed)
        free = np.array([a for a in range(self.mdp.n) if not mask >> a & 1], dtype=np.int64)
        if not len(free):
            return {}
        tables = MaskTables(self.mdp.grid, occupancy(self.mdp.grid, np.array([mask])))
        r = step_rewards(tables, np.zeros(len(free), np.int64), np.full(len(free), last), free,
                         self.weights)
        q = r + self.gamma * self.value[mask | (np.int64(1) << free), free]
        return {int(a): float(v) for a, v in zip(free, q)}

    def rollout(self, placed: Sequence[int]) -> list[int]:
        """The locations the policy would fill, one after another, from ``placed``."""
        mask, last = self.mdp.state_of(placed)
        plan = []
        while (a := self.choose(mask, last)) != END:
            plan.append(a)
            mask, last = mask | 1 << a, a
        return plan

    def plan_states(self) -> list[tuple[int, int]]:
        """Every state (mask, last) the plan passes through after any first two placements:
        the states a person who works as the plan says leads the robot through."""
        n = self.mdp.n
        seen: dict[tuple[int, int], None] = {}
        for a in range(n):
            for b in range(n):
                if a == b:
                    continue
                mask, last = 1 << a | 1 << b, b
                while mask != self.mdp.full_mask and (mask, last) not in seen:
                    seen[(mask, last)] = None
                    nxt = self.choose(mask, last)
                    mask, last = mask | 1 << nxt, nxt
        return list(seen)


def value_iteration(mdp: ConstraintGuidedMDP, weights: np.ndarray, gamma: float,
                    geometry: GridGeometry | None = None) -> ValueFunction:
    """Eq. 22, V(s) = max_a [R(s, a) + gamma V(s')], and the arg-max policy of eq. 23.
    ``geometry`` reuses mask tables already built for the grid."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"the discount gamma must be in [0, 1), not {gamma}")
    mdp.check_memory()
    n = mdp.n
    geometry = geometry or GridGeometry(mdp.grid)
    value = np.zeros((1 << n, n))
    policy = np.full((1 << n, n), END, dtype=np.int8 if n < 127 else np.int16)
    # Rewards do not depend on V, so the levels' steps are gathered into passes of up to
    # STEPS_PER_PASS steps; the backups then run level by level, nearly-full first.
    pending: list[StepBatch] = []

    def back_up():
        for batch, q in zip(pending, rewards(geometry, pending, weights)):
            q += gamma * value[batch.successor_masks, batch.free][:, None, :]
            best = np.argmax(q, axis=2)                                   # [m, i]
            rows = batch.masks[:, None]
            value[rows, batch.last] = np.take_along_axis(q, best[:, :, None], axis=2)[:, :, 0]
            policy[rows, batch.last] = np.take_along_axis(batch.free, best, axis=1)
        pending.clear()

    for filled in range(n - 1, 0, -1):
        for masks in mdp.chunks(filled):
            pending.append(StepBatch.of(mdp.grid, masks, filled))
            if sum(b.n_steps for b in pending) >= STEPS_PER_PASS:
                back_up()
    back_up()
    return ValueFunction(mdp, gamma, value, policy, np.asarray(weights, dtype=float))
