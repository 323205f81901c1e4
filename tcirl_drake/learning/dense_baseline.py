"""The conventional way to run the same MaxEnt IRL and value iteration: on a dense transition
tensor T[s, a, s'], the yardstick ``benchmarks/scale.py`` measures our bitmask version against.

Same MDP (states (mask, l), actions = locations, one absorbing end state), same features
and the same objective (eq. 19 with the same L2 term), so it must find the same weights;
what differs is that every backup multiplies through |S| x |A| x |S| entries, as a generic
MaxEnt IRL implementation does, instead of following one successor per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp

from tcirl_drake.learning.features import N_FEATURES, MaskTables, feature_columns
from tcirl_drake.learning.maxent_irl import IrlSettings, check_trajectories
from tcirl_drake.learning.mdp import ConstraintGuidedMDP
from tcirl_drake.task.grid import AssemblyGrid


@dataclass
class DenseMdp:
    grid: AssemblyGrid
    states: np.ndarray        # [S, 2] (mask, last); index S is the absorbing end
    transitions: np.ndarray   # T[s, a, s'] (float64), S + 1 rows and columns
    features: np.ndarray      # f[s, a, K] (float64), 0 where a is not allowed
    allowed: np.ndarray       # [S + 1, A] bool
    lookup: dict[tuple[int, int], int] = field(repr=False, default_factory=dict)  # state -> row

    @property
    def n_bytes(self) -> int:
        return self.transitions.nbytes + self.features.nbytes

    def index(self, mask: int, last: int) -> int:
        return self.lookup[(mask, last)]


def dense_bytes(grid: AssemblyGrid) -> int:
    """Memory the dense tensors of a grid would take."""
    s, a = ConstraintGuidedMDP(grid).n_states + 1, grid.n
    return s * a * s * 8 + s * a * N_FEATURES * 8


def build_dense_mdp(grid: AssemblyGrid) -> DenseMdp:
    n = grid.n
    full = (1 << n) - 1
    states = np.array([(m, l) for m in range(1, full) for l in range(n) if m >> l & 1],
                      dtype=np.int64)
    S = len(states)
    index = {(int(m), int(l)): k for k, (m, l) in enumerate(states)}
    T = np.zeros((S + 1, n, S + 1))
    allowed = np.zeros((S + 1, n), dtype=bool)
    features = np.zeros((S + 1, n, N_FEATURES))
    rows, lasts, actions = [], [], []
    for k, (m, l) in enumerate(states):
        for a in range(n):
            if not m >> a & 1:
                nxt = m | 1 << a
                T[k, a, S if nxt == full else index[(nxt, a)]] = 1.0
                allowed[k, a] = True
                rows.append(m), lasts.append(l), actions.append(a)
    columns = np.stack(list(feature_columns(MaskTables(grid), np.array(rows), np.array(lasts),
                                            np.array(actions))), axis=-1)
    ks, as_ = np.nonzero(allowed)
    features[ks, as_] = columns
    return DenseMdp(grid, states, T, features, allowed, index)


def dense_maxent_irl(dense: DenseMdp, trajectories: Sequence[Sequence[int]],
                     settings: IrlSettings | None = None) -> np.ndarray:
    """Eq. 19 by soft value iteration and forward visitation on the dense tensor."""
    settings = settings or IrlSettings()
    trajectories = check_trajectories(dense.grid, trajectories)
    S1, n = dense.allowed.shape
    horizon = n                      # every path ends within n - 1 steps
    start = np.zeros(S1)
    empirical = np.zeros(N_FEATURES)
    for t in trajectories:
        mask, last = 1 << t[0], t[0]
        start[dense.index(mask, last)] += 1
        for a in t[1:]:
            empirical += dense.features[dense.index(mask, last), a]
            mask, last = mask | 1 << a, a
    l2 = settings.l2 * len(trajectories)
    T, f = dense.transitions, dense.features

    def objective(w):
        reward = np.where(dense.allowed, f @ w, -np.inf)
        log_z = np.zeros(S1)
        for _ in range(horizon):
            top = log_z.max()
            successors = np.einsum("sat,t->sa", T, np.exp(log_z - top))   # the dense backup
            with np.errstate(divide="ignore"):
                q = np.where(dense.allowed, reward + np.log(successors) + top, -np.inf)
            log_z = np.where(dense.allowed.any(axis=1), logsumexp(q, axis=1), 0.0)
        policy = np.where(dense.allowed, np.exp(q - log_z[:, None]), 0.0)
        visits, expected = start.copy(), np.zeros(N_FEATURES)
        for _ in range(horizon):
            flow = visits[:, None] * policy
            expected += np.einsum("sa,sak->k", flow, f)
            visits = np.einsum("sa,sat->t", flow, T)
        log_likelihood = empirical @ w - start @ log_z
        return (-log_likelihood + 0.5 * l2 * w @ w,
                -(empirical - expected) + l2 * w)

    result = minimize(objective, np.zeros(N_FEATURES), jac=True, method="L-BFGS-B",
                      options={"maxiter": settings.max_iterations, "gtol": settings.tolerance,
                               "ftol": 1e-12})
    return result.x


def dense_value_iteration(dense: DenseMdp, weights: np.ndarray, gamma: float) -> np.ndarray:
    """Eq. 22 by repeated dense backups; returns the greedy action of every state."""
    reward = np.where(dense.allowed, dense.features @ weights, -np.inf)
    value = np.zeros(dense.allowed.shape[0])
    for _ in range(dense.grid.n):
        q = reward + gamma * np.einsum("sat,t->sa", dense.transitions, value)
        value = np.where(dense.allowed.any(axis=1), q.max(axis=1), 0.0)
    return np.argmax(q, axis=1)
