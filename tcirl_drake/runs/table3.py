"""The Table III suite: every assembly process x hand preference, taught on 2 x 2 and
evaluated on each collaboration size, with the paper's counts and an accuracy column.

    tcirl-drake table3 [scenarios/table3] [--sizes 2x5,4x3] [--scripted]

Each scenario file of the folder is one row pair of the paper's table (its name ends in
the hand preference, ``_L`` or ``_R``); its collaboration grid is replaced by each size.
The suite is a sweep (``scenarios/sweeps/table3.yaml`` is the same one as a file), so its
runs go to Dask workers, and each writes its logs and its own report (``report.txt``,
``report.json``: Table I, what went wrong, what the arms could not do) into
``OUT/runs/<scenario>_<size>-<hash>/``; a suite started again skips the runs it has.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from tcirl_drake.runs.sweep import Sweep, SweepResult, sweep_from_data
from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.workcell.scenario import ScenarioError

COUNTS = ("prediction", "pick", "handover")


@dataclass
class SuiteRow:
    scenario: str
    process: str
    hand: str
    counts: dict[str, dict[str, tuple[int, int]]]   # size -> {prediction|pick|handover: (c, t)}
    stopped: dict[str, str | None]
    wall_s: float

    @property
    def accuracy(self) -> float:
        correct = sum(c for per in self.counts.values() for c, _ in per.values())
        total = sum(t for per in self.counts.values() for _, t in per.values())
        return correct / total if total else float("nan")


def scenario_files(folder: Path) -> list[Path]:
    files = sorted(folder.glob("*.yaml"))
    if not files:
        raise ScenarioError(f"{folder}: no scenario files (*.yaml) in this folder")
    return files


def suite_sweep(folder: Path, sizes: list[AssemblyGrid], scripted: bool) -> Sweep:
    """The suite as a sweep: every scenario file of ``folder`` on every size (what
    scenarios/sweeps/table3.yaml says for the shipped folder and sizes)."""
    raw = {"mode": "scripted" if scripted else "simulated", "report": "table3",
           "axes": {"scenario": [p.name for p in scenario_files(folder)],
                    "collaboration.grid": [{"rows": g.rows, "cols": g.cols} for g in sizes]}}
    return sweep_from_data(raw, folder / "table3")


def suite_rows(result: SweepResult) -> list[SuiteRow]:
    """One row per scenario file (process x hand) of a sweep that varies ``scenario``
    and ``collaboration.grid``, with each size's counts."""
    rows: dict[str, SuiteRow] = {}
    for variant, run in zip(result.sweep.variants, result.rows):
        name = Path(variant.fields.get("scenario", "base.yaml")).name
        match = re.search(r"(\d+)_([LR])$", Path(name).stem)
        process, hand = (match.group(1), match.group(2)) if match else (Path(name).stem, "?")
        row = rows.setdefault(name, SuiteRow(name, process, hand, {}, {}, 0.0))
        grid = variant.fields.get("collaboration.grid") or variant.data["collaboration"]["grid"]
        size = str(AssemblyGrid(grid["rows"], grid["cols"]))
        if run["predictions_total"] != "":
            row.counts[size] = {k: (int(run[f"{k}s_correct"]), int(run[f"{k}s_total"]))
                                for k in COUNTS}
        row.stopped[size] = run["reason"] or None
        row.wall_s += float(run["wall_s"] or 0.0)
    return list(rows.values())


def suite_counts(counts: dict[str, tuple[int, int]], stopped: str | None, steps: int
                 ) -> dict[str, tuple[int, int]]:
    """A run of the suite that broke off counts the steps it never reached as not correct:
    Table III's totals are the task's, ``steps`` predictions and twice that picks and
    handovers, so a run that stopped after 3 of 8 steps reads 3/8, not 3/3."""
    if not stopped:
        return counts
    c = {k: v[0] for k, v in counts.items()}
    return {"prediction": (c["prediction"], steps), "pick": (c["pick"], 2 * steps),
            "handover": (c["handover"], 2 * steps)}


def table3_text(rows: list[SuiteRow], sizes: list[AssemblyGrid]) -> str:
    heads = [f"{k.capitalize()}s ({g})" for g in sizes for k in COUNTS]
    head = f"{'Process':8s} {'Hand':5s} " + " ".join(f"{h:>18s}" for h in heads) + f" {'Accuracy':>9s}"
    lines = [head, "-" * len(head)]
    for row in rows:
        cells = []
        for g in sizes:
            per = row.counts.get(str(g), {})
            cells += [f"{per[k][0]}/{per[k][1]}" if k in per else "-" for k in COUNTS]
        lines.append(f"{row.process:8s} {row.hand:5s} " + " ".join(f"{c:>18s}" for c in cells)
                     + f" {100 * row.accuracy:8.0f}%")
    total_c = sum(c for r in rows for per in r.counts.values() for c, _ in per.values())
    total_t = sum(t for r in rows for per in r.counts.values() for _, t in per.values())
    lines.append(f"All {len(rows)} rows: {total_c}/{total_t} correct actions "
                 f"({100 * total_c / max(total_t, 1):.1f}%)")
    for r in rows:
        for size, reason in r.stopped.items():
            if reason:
                lines.append(f"  {r.scenario} on {size} stopped early: {reason}")
    return "\n".join(lines)
