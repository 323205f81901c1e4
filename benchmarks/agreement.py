"""How often the receding-horizon planner chooses what exact value iteration chooses.

For each of the 16 working styles taught on 2 x 2 (three demonstrations) and each grid
size, it compares the two planners' next location on

- task states: every state the exact plan passes through after any first two placements
  (what a person who works as taught, from any start, leads the robot through), and
- all states: every state of the MDP, including occupancies nobody would produce.

It also reports the loss: the exact value (eq. 22) the approximate choices give up,
Q*(s, exact) - Q*(s, approximate), summed over the states and as a share of sum |V*(s)|.

The planner solves a state exactly once few cells are free (its ``exact_table_size``
budget: at most 11 free on 4 x 3 and 4 x 4); ``--exact-table-size 0`` measures its
rollout decisions alone, which is what decides the early steps of a large grid.

Each rollout's last few cells are valued exactly (the planner's ``tail_table_size``
budget: at most 7 on 4 x 3 and 4 x 4); ``--tail-table-size 0`` cuts rollouts off after
their horizon instead, as the planner did before.

A disagreement where both choices have the same exact Q (to 1e-9) is a tie: both are
optimal, and the two planners break it differently. Ties are counted as disagreements and
shown in brackets.

    python benchmarks/agreement.py [--sizes 4x3,4x4] [--states task,all] [--exact-table-size N]
                                   [--tail-table-size N] [--every N] [--rollout-levels]

``--every N`` samples all states (every N-th of each level); ``--rollout-levels`` leaves out
the levels the planner solves exactly (on 4 x 4: 5 or more cells filled), where it is
identical to value iteration by construction (tests/test_scale.py).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np

from tcirl_drake.learning.features import GridGeometry, occupancy, step_rewards
from tcirl_drake.learning.maxent_irl import maxent_irl
from tcirl_drake.learning.mdp import ConstraintGuidedMDP
from tcirl_drake.learning.planning import value_iteration
from tcirl_drake.learning.receding_horizon import (EXACT_TABLE_SIZE, TAIL_TABLE_SIZE,
                                                   TIE_TOLERANCE, RecedingHorizonPlanner)
from tcirl_drake.task import AssemblyGrid
from tcirl_drake.task.style import all_styles

GAMMA = 0.9


def task_states(vf) -> dict[int, list[tuple[int, int]]]:
    by_level = defaultdict(list)
    for mask, last in vf.plan_states():
        by_level[mask.bit_count()].append((mask, last))
    return by_level


def all_states(mdp, every: int = 1, rollouts_of=None) -> dict[int, list[tuple[int, int]]]:
    """Every ``every``-th state of each level; with ``rollouts_of`` (a planner) only the
    levels where it rolls out (more free cells than it solves exactly)."""
    out = {}
    for k in range(1, mdp.n):
        if rollouts_of is not None and mdp.n - k <= rollouts_of.exact_free_cells:
            continue
        masks = mdp.masks_with(k)
        m, l = np.nonzero(occupancy(mdp.grid, masks))
        out[k] = list(zip(masks[m].tolist(), l.tolist()))[::every]
    return out


def compare(grid, vf, planner, by_level, geometry) -> tuple[int, int, int, float, float]:
    """(agreeing, total, ties among the disagreements, value lost, sum |V*|) over the states."""
    agree = total = ties = 0
    loss = scale = 0.0
    for level, states in by_level.items():
        masks = np.array([s[0] for s in states], dtype=np.int64)
        last = np.array([s[1] for s in states], dtype=np.int64)
        approx = planner.choose_many(occupancy(grid, masks), last)
        exact = vf.policy[masks, last]
        scale += float(np.abs(vf.value[masks, last]).sum())
        total += len(states)
        agree += int((approx == exact).sum())
        differ = approx != exact
        if differ.any():
            m, l = masks[differ], last[differ]

            def q(a):
                return (step_rewards(geometry.tables, m, l, a, planner.weights)
                        + GAMMA * vf.value[m | (np.int64(1) << a.astype(np.int64)), a])
            gap = q(exact[differ]) - q(approx[differ])
            loss += float(gap.sum())
            ties += int((gap <= TIE_TOLERANCE).sum())
    return agree, total, ties, loss, scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4x3,4x4")
    parser.add_argument("--states", default="task,all")
    parser.add_argument("--exact-table-size", type=int, default=EXACT_TABLE_SIZE)
    parser.add_argument("--tail-table-size", type=int, default=TAIL_TABLE_SIZE)
    parser.add_argument("--every", type=int, default=1,
                        help="all states: only every N-th state of each level (a sample)")
    parser.add_argument("--rollout-levels", action="store_true",
                        help="all states: only where the planner rolls out (it is exact, "
                             "bit for bit, where few cells are free)")
    args = parser.parse_args()
    demo = AssemblyGrid(2, 2)
    kinds = args.states.split(",")
    for size in args.sizes.split(","):
        grid = AssemblyGrid.parse(size)
        mdp, geometry = ConstraintGuidedMDP(grid), GridGeometry(grid)
        totals = {k: [0, 0, 0, 0.0, 0.0] for k in kinds}
        print(f"\n{size}: agreement of the receding-horizon planner with exact value iteration"
              f" (exact table size {args.exact_table_size}, tail table size "
              f"{args.tail_table_size})")
        print(f"{'style':45s} " + " ".join(f"{k + ' states [ties] (loss)':>42s}" for k in kinds))
        t0 = time.perf_counter()
        for style in all_styles():
            weights = maxent_irl(demo, [style.placement_order(demo)] * 3).weights
            vf = value_iteration(mdp, weights, GAMMA, geometry)
            planner = RecedingHorizonPlanner(grid, weights, GAMMA,
                                             exact_table_size=args.exact_table_size,
                                             tail_table_size=args.tail_table_size)
            cells = []
            for kind in kinds:
                states = task_states(vf) if kind == "task" else all_states(
                    mdp, args.every, planner if args.rollout_levels else None)
                result = compare(grid, vf, planner, states, geometry)
                totals[kind] = [x + y for x, y in zip(totals[kind], result)]
                cells.append(_cell(*result))
            print(f"{str(style):45s} " + " ".join(cells), flush=True)
        print(f"{'all styles':45s} " + " ".join(_cell(*t) for t in totals.values())
              + f"   ({time.perf_counter() - t0:.0f} s)")


def _cell(agree: int, total: int, ties: int, loss: float, scale: float) -> str:
    return (f"{agree:>8d}/{total:<7d} {100 * agree / total:5.1f}% [{ties:>4d} ties] "
            f"({100 * loss / scale:5.2f}%)")


if __name__ == "__main__":
    main()
