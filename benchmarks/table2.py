"""Table II side by side with the paper: model sizes and computation effort.

Computation effort, as the paper counts it, is the extended-MDP generation (reward map
and value function of the task size) plus the IRL training on the three 2 x 2
demonstrations; we report the median of several runs.

    python benchmarks/table2.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import statistics
import time

from tcirl_drake.learning.conventional import conventional_irl_sizes
from tcirl_drake.learning.maxent_irl import maxent_irl
from tcirl_drake.learning.mdp import ConstraintGuidedMDP
from tcirl_drake.learning.planning import value_iteration
from tcirl_drake.task import AssemblyGrid, WorkingStyle

# The paper's Table II: (|A| TC-IRL, |A| IRL, |S| TC, |S| IRL, map TC, map IRL, effort TC s)
PAPER = {
    "2x2": (4, 432, 28, 1.2754e7, 3136, 7.0277e16, 0.00076),
    "2x3": (6, 648, 186, 2.7894e11, 207576, 5.0420e25, 0.02174),
    "2x4": (8, 864, 1016, 1.1387e16, 8258048, 1.1204e35, 0.4286),
    "2x5": (10, 1080, 5110, 7.4713e20, 261121000, 6.0287e44, 11.10),
    "4x3": (12, 1296, 24564, 7.1895e25, 7240681152, 6.6989e54, 292.2),
}


def effort(size: str, repeats: int) -> tuple[float, float, float]:
    demo = AssemblyGrid(2, 2)
    demonstrations = [WorkingStyle().placement_order(demo)] * 3
    grid = AssemblyGrid.parse(size)
    irl_times, mdp_times = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        weights = maxent_irl(demo, demonstrations).weights
        t1 = time.perf_counter()
        value_iteration(ConstraintGuidedMDP(grid), weights, 0.9)
        t2 = time.perf_counter()
        irl_times.append(t1 - t0)
        mdp_times.append(t2 - t1)
    totals = [a + b for a, b in zip(irl_times, mdp_times)]
    return statistics.median(irl_times), statistics.median(mdp_times), statistics.median(totals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    header = (f"{'size':5s} | {'|A| TC':>6s} {'IRL':>5s} | {'|S| TC':>7s} {'IRL':>10s} | "
              f"{'map TC':>11s} {'IRL':>10s} | {'effort (ours)':>13s} {'IRL+MDP split':>17s} | "
              f"{'paper TC':>9s} {'speed-up':>9s}")
    print(header)
    print("-" * len(header))
    for size, paper in PAPER.items():
        grid = AssemblyGrid.parse(size)
        mdp, conv = ConstraintGuidedMDP(grid), conventional_irl_sizes(grid)
        ours = (mdp.n_actions, conv.actions, mdp.n_states, conv.states,
                mdp.transition_map_size, conv.transition_map)
        mismatch = [name for name, a, b in zip(("|A|", "|A| IRL", "|S|", "|S| IRL", "map",
                                                "map IRL"), ours, paper)
                    if abs(a - b) > 5e-5 * b]
        irl_s, mdp_s, total_s = effort(size, args.repeats)
        print(f"{size:5s} | {ours[0]:6d} {ours[1]:5d} | {ours[2]:7d} {ours[3]:10.4e} | "
              f"{ours[4]:11d} {ours[5]:10.4e} | {total_s * 1e3:10.2f} ms "
              f"{irl_s * 1e3:7.2f} + {mdp_s * 1e3:6.2f} ms | {paper[6]:8.5g}s "
              f"{paper[6] / total_s:8.3g}x" + (f"  SIZE MISMATCH {mismatch}" if mismatch else ""))
    print("\nSizes: ours computed, paper's figures checked to 4 significant digits (a mismatch "
          "would be flagged).\nEffort: median of %d runs of IRL training on three 2 x 2 "
          "demonstrations + extended MDP, reward map and value iteration." % args.repeats)


if __name__ == "__main__":
    main()
