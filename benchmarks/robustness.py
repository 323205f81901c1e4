"""The tables of docs/robustness.md: the paper's case (Sec. V-B) under bad input, over
many seeds of scripted runs (no physics), judged against what the person meant.

    python benchmarks/robustness.py [--seeds 50]

1. Tracker faults: share of dropped frames and of frames with a wrong object in a hand.
2. Mistaken demonstrations: the teacher's per-step error rate (half wrong-coloured parts,
   half swapped hands), with eq. 13's p_he = 0.2 (the paper's) and 0.4.
3. A person who deviates: per-step chance, during the collaboration, of working at
   another free location than their style says (with their own part and fastener).

Each row: share of seeds whose learned C_obj, C_loc, C_hand and order are exactly right,
share of seeds where the run reported a constraint as uncertain or unknown (instead of
guessing), share where learning refused the logs with an error (no pair evident at all),
and the Table III accuracy (correct predictions + picks + handovers / total) of the runs
that learned.
"""

from __future__ import annotations

import argparse
import time

from tcirl_drake.learning.constraints import ConstraintError
from tcirl_drake.runs.robustness import judge, paper_run


def _verdicts(seeds, **faults):
    """The verdict of each seed's run; None where learning refused the logs outright."""
    out = []
    for seed in seeds:
        try:
            out.append(judge(paper_run(seed, **faults)))
        except ConstraintError:
            out.append(None)
    return out


def _row(label: str, verdicts) -> str:
    n = len(verdicts)
    refused = sum(v is None for v in verdicts)
    verdicts = [v for v in verdicts if v is not None]

    def share(pred):
        return f"{100 * sum(map(pred, verdicts)) / n:5.0f}%"
    accuracy = sum(v.correct for v in verdicts) / max(sum(v.total for v in verdicts), 1)
    return (f"| {label} | {share(lambda v: v.c_obj)} | {share(lambda v: v.c_loc)} | "
            f"{share(lambda v: v.c_hand)} | {share(lambda v: v.order)} | "
            f"{share(lambda v: v.uncertain > 0)} | {100 * refused / n:5.0f}% | {100 * accuracy:5.1f}% |")


HEAD = ("| {} | C_obj right | C_loc right | C_hand right | order right | reported uncertain "
        "| refused to learn | Table III accuracy |\n|---|---|---|---|---|---|---|---|")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args()
    seeds = range(args.seeds)
    started = time.perf_counter()
    print(f"Seeds per row: {args.seeds}\n\n1. Tracker faults\n")
    print(HEAD.format("dropout / misidentified frames"))
    for dropout, wrong in ((0.0, 0.0), (0.1, 0.02), (0.2, 0.05), (0.3, 0.1), (0.5, 0.2),
                           (0.8, 0.4), (0.9, 0.6)):
        print(_row(f"{100 * dropout:.0f}% / {100 * wrong:.0f}%",
                   _verdicts(seeds, dropout=dropout, misidentification=wrong)), flush=True)
    print("\n2. Mistaken demonstrations (error rate per step of the three 2 x 2 "
          "demonstrations)\n")
    print(HEAD.format("error rate, p_he"))
    for p_he in (0.2, 0.4):
        for rate in (0.0, 0.05, 0.1, 0.2, 0.3, 0.5):
            print(_row(f"{100 * rate:.0f}%, {p_he}", _verdicts(seeds, error_rate=rate, p_he=p_he)),
                  flush=True)
    print("\n3. A person who deviates from the demonstrated order during the collaboration\n")
    print(HEAD.format("deviation rate per step"))
    for rate in (0.0, 0.1, 0.2, 0.3, 0.5, 1.0):
        print(_row(f"{100 * rate:.0f}%", _verdicts(seeds, deviation_rate=rate)), flush=True)
    print(f"\n({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
