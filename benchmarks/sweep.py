"""Sweeps on Dask: how long many runs take on the local cluster.

    python benchmarks/sweep.py                 # 1,024 scripted variants (target: under 2 minutes)
    python benchmarks/sweep.py --simulated     # the simulated Table III suite, one worker vs one per core
    python benchmarks/sweep.py --simulated --sizes 2x5 --processes 1,2

The scripted sweep varies every working style (16), both tool hands, two collaboration
grids and 16 seeds of the paper's case. ``--simulated`` runs the Table III suite (or the
``--processes`` rows of it) twice in fresh output folders: on a local cluster of one
worker, which runs them one after the other, and on one worker per core; it prints both
wall times and their ratio (target: at most 0.55 on the 2-core machine).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from tcirl_drake.runs.sweep import dask_client, run_sweep, sweep_from_data
from tcirl_drake.runs.table3 import suite_rows, suite_sweep, table3_text
from tcirl_drake.task.grid import AssemblyGrid

ROOT = Path(__file__).resolve().parents[1]


def scripted(out: Path) -> None:
    raw = {"base": "paper_4x3.yaml", "mode": "scripted", "axes": {
        "teaching.human.order": ["rows", "columns"],
        "teaching.human.line_order": ["near_to_far", "far_to_near"],
        "teaching.human.direction": ["right_to_left", "left_to_right"],
        "teaching.human.snake": [False, True], "teaching.human.tool_hand": ["left", "right"],
        "collaboration.grid": [{"rows": 4, "cols": 3}, {"rows": 2, "cols": 5}],
        "random_seed": list(range(16))}}
    started = time.perf_counter()
    sweep = sweep_from_data(raw, ROOT / "scenarios" / "benchmark_sweep")
    checked = time.perf_counter() - started
    with dask_client() as client:
        result = run_sweep(sweep, out, client)
    wall = time.perf_counter() - started
    ok = sum(row["status"] == "ok" for row in result.rows)
    correct = sum(int(r[f"{k}s_correct"]) for r in result.rows for k in ("prediction", "pick", "handover"))
    total = sum(int(r[f"{k}s_total"]) for r in result.rows for k in ("prediction", "pick", "handover"))
    print(f"{len(sweep.variants)} scripted variants on {os.cpu_count()} workers: {wall:.1f} s wall "
          f"(checking every variant {checked:.1f} s, running {result.wall_s:.1f} s; target: "
          f"under 120 s); {ok} ok, {correct}/{total} correct actions")


def simulated(out: Path, sizes: list[AssemblyGrid], processes: list[str] | None) -> None:
    sweep = suite_sweep(ROOT / "scenarios" / "table3", sizes, scripted=False)
    if processes:
        keep = [v for v in sweep.variants
                if any(Path(v.fields["scenario"]).stem.startswith(f"process{p}_") for p in processes)]
        sweep.variants[:] = keep
    walls = {}
    for workers in (1, os.cpu_count() or 1):
        started = time.perf_counter()
        with dask_client(workers=workers) as client:
            result = run_sweep(sweep, out / f"workers_{workers}", client)
        walls[workers] = time.perf_counter() - started
        print(f"{len(sweep.variants)} simulated runs on {workers} worker(s): {walls[workers]:.0f} s wall")
        print(table3_text(suite_rows(result), sizes))
    one, many = walls[1], walls[max(walls)]
    print(f"ratio: {many / one:.2f} of the runs one after another (target: at most 0.55)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulated", action="store_true")
    parser.add_argument("--sizes", default="2x5,4x3")
    parser.add_argument("--processes", help="only these processes (e.g. 1,2) of the suite")
    parser.add_argument("--out", help="output folder (default: a new temporary folder)")
    args = parser.parse_args()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tcirl-sweep-bench-"))
    if args.simulated:
        simulated(out, [AssemblyGrid.parse(s) for s in args.sizes.split(",")],
                  args.processes.split(",") if args.processes else None)
    else:
        scripted(out)


if __name__ == "__main__":
    main()
