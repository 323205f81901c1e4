"""The Table III suite: every process and hand preference, scripted (the simulated suite
takes about half an hour on two cores and is measured, not tested; see the README)."""

import json
from pathlib import Path

from tcirl_drake.cli import main
from tcirl_drake.runs.table3 import suite_counts

SUITE = Path(__file__).resolve().parents[1] / "scenarios" / "table3"


def test_the_scripted_suite_gets_every_action_of_every_row_right(tmp_path, capsys):
    assert main(["table3", str(SUITE), "--scripted", "--sizes", "2x5", "--out", str(tmp_path),
                 "--workers", "2", "--json", str(tmp_path / "rows.json")]) == 0
    assert "All 8 rows: 320/320 correct actions (100.0%)" in capsys.readouterr().out
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert [(r["process"], r["hand"]) for r in rows] == [(p, h) for p in "1234" for h in "LR"]
    for row in rows:
        assert row["counts"]["2x5"] == {"prediction": [8, 8], "pick": [16, 16], "handover": [16, 16]}
        assert row["stopped"]["2x5"] is None
    (run,) = (tmp_path / "runs").glob("process3_R_2x5-*")      # each run's own report
    report = json.loads((run / "report.json").read_text())
    assert report["collaboration"]["counts"] == {"prediction": [8, 8], "pick": [16, 16],
                                                 "handover": [16, 16]}
    assert len(report["collaboration"]["table1"]) == 8          # one row per prediction
    assert "Table III counts: predictions 8/8" in (run / "report.txt").read_text()


def test_a_run_that_broke_off_counts_the_steps_it_never_reached_as_not_correct():
    done = {"prediction": (3, 3), "pick": (6, 6), "handover": (5, 6)}
    assert suite_counts(done, None, 8) == done
    assert suite_counts(done, "the simulation failed at t = 113.35 s", 8) == {
        "prediction": (3, 8), "pick": (6, 16), "handover": (5, 16)}
