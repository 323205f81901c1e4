"""Scale and speed per grid size: exact planning, receding-horizon planning, and the same
MaxEnt IRL and value iteration on a dense |S| x |A| x |S| tensor, side by side.

    python benchmarks/scale.py [--sizes 2x2,2x3,...] [--dense-max-mb 500]

Columns: states and real transitions of the constraint-guided MDP; the planner "auto"
picks for the size; peak memory of building it (tracemalloc); time to build the feature
tables; time for the reward map and value function; decisions per second from a task
state; IRL training time on that grid (three demonstrations of one style, ours and dense)
and the dense value iteration, with our speed-up over each (blank where the dense tensor
would exceed --dense-max-mb or the grid is larger than a teaching task).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from tcirl_drake.learning.dense_baseline import (build_dense_mdp, dense_bytes, dense_maxent_irl,
                                                 dense_value_iteration)
from tcirl_drake.learning.features import GridGeometry
from tcirl_drake.learning.maxent_irl import MAX_TRAINING_LOCATIONS, maxent_irl
from tcirl_drake.learning.mdp import ConstraintGuidedMDP
from tcirl_drake.learning.model import AUTO_EXACT_MAX_LOCATIONS
from tcirl_drake.learning.planning import value_iteration
from tcirl_drake.learning.receding_horizon import RecedingHorizonPlanner
from tcirl_drake.task import AssemblyGrid, WorkingStyle

SIZES = "2x2,2x3,2x4,3x3,2x5,4x3,4x4,4x5,6x6,8x8,10x10"
EXACT_MAX_LOCATIONS = 20   # this benchmark also builds 4 x 5 exactly, as a user may ask


def measure(size: str, weights: np.ndarray, dense_max_bytes: int) -> dict:
    grid = AssemblyGrid.parse(size)
    mdp = ConstraintGuidedMDP(grid)
    style = WorkingStyle()
    order = style.placement_order(grid)
    row = {"size": size, "states": mdp.n_states, "transitions": mdp.n_transitions,
           "auto": "exact" if grid.n <= AUTO_EXACT_MAX_LOCATIONS else "approximate"}
    if grid.n <= EXACT_MAX_LOCATIONS:
        tracemalloc.start()
        t0 = time.perf_counter()
        geometry = GridGeometry(grid)
        geometry.tables
        t1 = time.perf_counter()
        planner = value_iteration(mdp, weights, 0.9, geometry)
        t2 = time.perf_counter()
        row["memory_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
        row["build_s"], row["plan_s"] = t1 - t0, t2 - t1
        row["mode"] = "exact"
    else:
        planner = RecedingHorizonPlanner(grid, weights, 0.9)
        row["mode"] = "approximate"
        row["build_s"] = row["plan_s"] = 0.0
        tracemalloc.start()
        planner.choose_after(order[:2])
        row["memory_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
    # Decisions from the states of the task as the style fills it (first to last).
    states = [order[:k] for k in range(2, grid.n)]
    t0 = time.perf_counter()
    for placed in states:
        planner.choose_after(placed)
    per_decision = (time.perf_counter() - t0) / len(states)
    firsts = []
    for _ in range(5):
        t0 = time.perf_counter()
        planner.choose_after(order[:2])
        firsts.append(time.perf_counter() - t0)
    row["first_decision_ms"] = float(np.median(firsts)) * 1e3
    row["decisions_per_s"] = 1.0 / per_decision
    if grid.n <= MAX_TRAINING_LOCATIONS:
        demos = [order] * 3
        t0 = time.perf_counter()
        maxent_irl(grid, demos)
        row["irl_s"] = time.perf_counter() - t0
        if dense_bytes(grid) <= dense_max_bytes:
            dense = build_dense_mdp(grid)
            t0 = time.perf_counter()
            dense_maxent_irl(dense, demos)
            row["dense_irl_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            dense_value_iteration(dense, weights, 0.9)
            row["dense_plan_s"] = time.perf_counter() - t0
            del dense
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=SIZES)
    parser.add_argument("--dense-max-mb", type=float, default=500.0)
    args = parser.parse_args()
    demo = AssemblyGrid(2, 2)
    weights = maxent_irl(demo, [WorkingStyle().placement_order(demo)] * 3).weights
    header = (f"{'size':>5s} {'states':>14s} {'transitions':>14s} {'planner':>11s} "
              f"{'memory':>9s} {'tables':>8s} {'R+V':>8s} {'1st dec.':>9s} {'dec/s':>9s} | "
              f"{'IRL ours':>9s} {'dense':>8s} {'ratio':>7s} | {'VI dense':>9s} {'ratio':>7s}")
    print(header)
    print("-" * len(header))
    for size in args.sizes.split(","):
        r = measure(size, weights, int(args.dense_max_mb * 1e6))
        irl = f"{r['irl_s'] * 1e3:7.1f}ms" if "irl_s" in r else " " * 9
        dense = (f"{r['dense_irl_s']:7.3f}s {r['dense_irl_s'] / r['irl_s']:6.3g}x"
                 if "dense_irl_s" in r else " " * 16)
        dense_vi = (f"{r['dense_plan_s']:8.3f}s {r['dense_plan_s'] / r['plan_s']:6.3g}x"
                    if "dense_plan_s" in r else "")
        mode = r["mode"] + ("" if r["mode"] == r["auto"] else "*")
        print(f"{size:>5s} {r['states']:14.4g} {r['transitions']:14.4g} {mode:>11s} "
              f"{r['memory_mb']:7.1f}MB {r['build_s']:7.3f}s {r['plan_s']:7.3f}s "
              f"{r['first_decision_ms']:7.2f}ms {r['decisions_per_s']:9.0f} | {irl} {dense} | "
              f"{dense_vi}", flush=True)
    print("\n* built exactly here although 'auto' would plan approximately (above "
          f"{AUTO_EXACT_MAX_LOCATIONS} locations).\nIRL: three demonstrations of one style "
          "on that grid; VI dense vs our reward map + value function (R+V). The dense "
          "baseline finds the same weights and policy (tests/test_scale.py).")


if __name__ == "__main__":
    main()
