"""The tables of docs/robustness.md: the paper's case (Sec. V-B) under bad input, over
many seeds of scripted runs (no physics), judged against what the person meant.

    python benchmarks/robustness.py [--seeds 50] [--scheduler ADDRESS] [--out DIR]

Each table is a sweep shipped in scenarios/sweeps/ (run on a local Dask cluster, or the
one at ``--scheduler``), so ``tcirl-drake sweep scenarios/sweeps/robustness_tracker.yaml``
gives the same runs with the sweep's own summary:

1. Tracker faults (robustness_tracker.yaml): share of dropped frames and of frames with a
   wrong object in a hand.
2. Mistaken demonstrations (robustness_mistakes.yaml): the teacher's per-step error rate
   (half wrong-coloured parts, half swapped hands), with eq. 13's p_he = 0.2 (the
   paper's) and 0.4.
3. A person who deviates (robustness_deviation.yaml): per-step chance, during the
   collaboration, of working at another free location than their style says (with their
   own part and fastener).

Each row: share of seeds whose learned C_obj, C_loc, C_hand and order are exactly right,
share of seeds where the run reported a constraint as uncertain or unknown (instead of
guessing), share where learning refused the logs with an error (no pair evident at all),
and the Table III accuracy (correct predictions + picks + handovers / total) of the runs
that learned.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tcirl_drake.runs.sweep import dask_client, load_sweep, run_sweep

SWEEPS = Path(__file__).resolve().parents[1] / "scenarios" / "sweeps"
HEAD = ("| {} | C_obj right | C_loc right | C_hand right | order right | reported uncertain "
        "| refused to learn | Table III accuracy |\n|---|---|---|---|---|---|---|---|")
TABLES = (
    ("1. Tracker faults", "robustness_tracker.yaml", "dropout / misidentified frames",
     lambda f: f"{100 * f['sensor.dropout_rate']:.0f}% / {100 * f['sensor.misidentification_rate']:.0f}%"),
    ("2. Mistaken demonstrations (error rate per step of the three 2 x 2 demonstrations)",
     "robustness_mistakes.yaml", "error rate, p_he",
     lambda f: f"{100 * f['teaching.human.error_rate']:.0f}%, {f['learning.p_he']}"),
    ("3. A person who deviates from the demonstrated order during the collaboration",
     "robustness_deviation.yaml", "deviation rate per step",
     lambda f: f"{100 * f['collaboration.human.deviation_rate']:.0f}%"),
)


def _row(label: str, runs: list[dict]) -> str:
    n = len(runs)
    refused = sum(r["status"] == "refused" for r in runs)
    learned = [r for r in runs if r["status"] != "refused"]

    def share(column, test=lambda v: v is True):
        return f"{100 * sum(test(r[column]) for r in learned) / n:5.0f}%"
    correct = sum(r["reached_correct"] for r in learned)      # of the steps each run reached
    total = sum(r["reached_total"] for r in learned)
    return (f"| {label} | {share('c_obj_right')} | {share('c_loc_right')} | "
            f"{share('c_hand_right')} | {share('order_right')} | "
            f"{share('uncertain', lambda v: v > 0)} | {100 * refused / n:5.0f}% | "
            f"{100 * correct / max(total, 1):5.1f}% |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--scheduler", help="an existing Dask scheduler (default: a local cluster)")
    parser.add_argument("--out", default="out/robustness", help="where the runs are written")
    args = parser.parse_args()
    started = time.perf_counter()
    print(f"Seeds per row: {args.seeds}")
    with dask_client(args.scheduler) as client:
        for title, file, head, label in TABLES:
            sweep = load_sweep(SWEEPS / file, {"random_seed": list(range(args.seeds))})
            result = run_sweep(sweep, Path(args.out) / Path(file).stem, client)
            groups: dict[str, list[dict]] = {}
            for variant, row in zip(sweep.variants, result.rows):
                groups.setdefault(label(variant.fields), []).append(row)
            print(f"\n{title}\n\n{HEAD.format(head)}")
            for name, runs in groups.items():
                print(_row(name, runs), flush=True)
    print(f"\n({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
