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

``--tail-exact K`` values the end of a rollout exactly once K or fewer cells are left (the
planner's ``tail_exact``, off by default: not yet measured over all styles).

    python benchmarks/agreement.py [--sizes 4x3,4x4] [--states task,all] [--exact-table-size N]
                                   [--tail-exact K]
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
from tcirl_drake.learning.receding_horizon import EXACT_TABLE_SIZE, RecedingHorizonPlanner
from tcirl_drake.task import AssemblyGrid
from tcirl_drake.task.style import all_styles

GAMMA = 0.9


def task_states(vf) -> dict[int, list[tuple[int, int]]]:
    by_level = defaultdict(list)
    for mask, last in vf.plan_states():
        by_level[mask.bit_count()].append((mask, last))
    return by_level


def all_states(mdp) -> dict[int, list[tuple[int, int]]]:
    out = {}
    for k in range(1, mdp.n):
        masks = mdp.masks_with(k)
        m, l = np.nonzero(occupancy(mdp.grid, masks))
        out[k] = list(zip(masks[m].tolist(), l.tolist()))
    return out


def compare(grid, vf, planner, by_level, geometry) -> tuple[int, int, float, float]:
    agree = total = 0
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
            loss += float((q(exact[differ]) - q(approx[differ])).sum())
    return agree, total, loss, scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4x3,4x4")
    parser.add_argument("--states", default="task,all")
    parser.add_argument("--exact-table-size", type=int, default=EXACT_TABLE_SIZE)
    parser.add_argument("--tail-exact", type=int, default=0,
                        help="value the rest of a rollout exactly once this few cells are left")
    args = parser.parse_args()
    demo = AssemblyGrid(2, 2)
    kinds = args.states.split(",")
    for size in args.sizes.split(","):
        grid = AssemblyGrid.parse(size)
        mdp, geometry = ConstraintGuidedMDP(grid), GridGeometry(grid)
        totals = {k: [0, 0, 0.0, 0.0] for k in kinds}
        print(f"\n{size}: agreement of the receding-horizon planner with exact value iteration"
              f" (exact table size {args.exact_table_size})")
        print(f"{'style':45s} " + " ".join(f"{k + ' states (loss)':>30s}" for k in kinds))
        t0 = time.perf_counter()
        for style in all_styles():
            weights = maxent_irl(demo, [style.placement_order(demo)] * 3).weights
            vf = value_iteration(mdp, weights, GAMMA, geometry)
            planner = RecedingHorizonPlanner(grid, weights, GAMMA,
                                             exact_table_size=args.exact_table_size,
                                             tail_exact=args.tail_exact)
            cells = []
            for kind in kinds:
                states = task_states(vf) if kind == "task" else all_states(mdp)
                result = compare(grid, vf, planner, states, geometry)
                totals[kind] = [x + y for x, y in zip(totals[kind], result)]
                cells.append(_cell(*result))
            print(f"{str(style):45s} " + " ".join(cells), flush=True)
        print(f"{'all styles':45s} " + " ".join(_cell(*t) for t in totals.values())
              + f"   ({time.perf_counter() - t0:.0f} s)")


def _cell(agree: int, total: int, loss: float, scale: float) -> str:
    return f"{agree:>8d}/{total:<7d} {100 * agree / total:5.1f}% ({100 * loss / scale:5.2f}%)"


if __name__ == "__main__":
    main()
