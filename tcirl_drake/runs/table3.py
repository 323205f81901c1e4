"""The Table III suite: every assembly process x hand preference, taught on 2 x 2 and
evaluated on each collaboration size, with the paper's counts and an accuracy column.

    tcirl-drake table3 [scenarios/table3] [--sizes 2x5,4x3] [--scripted]

Each scenario file of the folder is one row pair of the paper's table (its name ends in
the hand preference, ``_L`` or ``_R``); its collaboration grid is replaced by each size.
Each run writes its logs and its own report (``report.txt``, ``report.json``: Table I,
what went wrong, what the arms could not do) into ``OUT/<scenario>_<size>/``.
"""

from __future__ import annotations

import copy
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tcirl_drake.runs.main_job import run_scenario
from tcirl_drake.runs.report import run_report_json, run_report_text
from tcirl_drake.workcell.scenario import ScenarioError, check_scenario, load_scenario
from tcirl_drake.task.grid import AssemblyGrid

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


def run_suite(folder: Path, sizes: list[AssemblyGrid], scripted: bool, out_root: Path,
              say: Callable[[str], None]) -> list[SuiteRow]:
    rows = []
    for path in scenario_files(folder):
        base = load_scenario(path)
        match = re.search(r"(\d+)_([LR])$", path.stem)
        process, hand = (match.group(1), match.group(2)) if match else (path.stem, "?")
        counts, stopped, started = {}, {}, time.perf_counter()
        for grid in sizes:
            scenario = copy.deepcopy(base)
            scenario.collaboration.grid.rows, scenario.collaboration.grid.cols = grid.rows, grid.cols
            check_scenario(scenario)      # the new size must fit the zone and the stock
            say(f"{path.name} on {grid}:")
            out, run_started = out_root / f"{path.stem}_{grid}", time.perf_counter()
            result = run_scenario(scenario, out, scripted=scripted, meshcat=False)
            _write_report(out, f"{path} on {grid}", "scripted" if scripted else "simulated",
                          result, time.perf_counter() - run_started)
            counts[str(grid)] = suite_counts(result.record.counts(), result.record.stopped_reason,
                                             grid.n - scenario.collaboration.human_first_placements)
            stopped[str(grid)] = result.record.stopped_reason
            say("  " + ", ".join(f"{k}s {c}/{t}" for k, (c, t) in counts[str(grid)].items())
                + (f"; stopped: {stopped[str(grid)]}" if stopped[str(grid)] else ""))
        rows.append(SuiteRow(path.name, process, hand, counts, stopped,
                             time.perf_counter() - started))
    return rows


def _write_report(out: Path, source: str, mode: str, result, elapsed_s: float) -> None:
    """Each run's own report beside its logs, so a lost pick can be looked into later."""
    (out / "report.txt").write_text(f"{source}\n\n{run_report_text(result, elapsed_s)}\n")
    (out / "report.json").write_text(
        json.dumps(run_report_json(source, mode, result, elapsed_s), indent=2) + "\n")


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
