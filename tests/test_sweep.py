"""Sweeps on Dask: the same table as the runs one by one, nothing lost when interrupted
or when a worker dies, a malformed variant refused before anything runs."""

import os
import signal
from pathlib import Path

import pytest

from tcirl_drake.cli import main
from tcirl_drake.workcell.scenario import ScenarioError
from tcirl_drake.runs.sweep import (dask_client, load_sweep, run_sweep, run_variant,
                                    write_results)

ROOT = Path(__file__).resolve().parents[1]

SMALL_SWEEP = f"""
base: {ROOT / "scenarios" / "paper_4x3.yaml"}
mode: scripted
axes:
  random_seed: [0, 1, 2]
  teaching.human.order: [rows, columns]
variants:
  - {{sensor.dropout_rate: 0.0}}
  - {{sensor.dropout_rate: 0.5, sensor.misidentification_rate: 0.2}}
"""
# the fields that say what a run did (not how long it took or where it was written)
OUTCOME = ("status", "reason", "predictions_correct", "predictions_total", "picks_correct",
           "picks_total", "handovers_correct", "handovers_total", "c_obj_right", "c_loc_right",
           "c_hand_right", "order_right", "uncertain", "reached_correct", "reached_total")


def _write(tmp_path, text, name="sweep.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as client:
        yield client


def _outcomes(rows):
    return [{k: row[k] for k in OUTCOME} for row in rows]


def test_a_sweep_is_the_cross_product_of_axes_with_each_listed_variant(tmp_path):
    sweep = load_sweep(_write(tmp_path, SMALL_SWEEP))
    assert len(sweep.variants) == 3 * 2 * 2
    assert sweep.varied == ["random_seed", "teaching.human.order", "sensor.dropout_rate",
                            "sensor.misidentification_rate"]
    last = sweep.variants[-1]
    assert last.fields == {"random_seed": 2, "teaching.human.order": "columns",
                           "sensor.dropout_rate": 0.5, "sensor.misidentification_rate": 0.2}
    assert last.data["teaching"]["human"]["order"] == "columns" and last.data["random_seed"] == 2
    assert len({v.key for v in sweep.variants}) == 12          # each run its own folder


def test_a_small_sweep_on_two_workers_gives_the_same_table_as_the_runs_one_by_one(tmp_path, client):
    sweep = load_sweep(_write(tmp_path, SMALL_SWEEP))
    result = run_sweep(sweep, tmp_path / "dask", client)
    alone = []
    for variant in sweep.variants:
        folder = tmp_path / "alone" / variant.folder_name
        summary = run_variant(variant.data, variant.source, variant.relative_to, variant.mode,
                              str(folder))
        alone.append(summary)
    from tcirl_drake.runs.sweep import _row
    expected = [_row(v, tmp_path, s) for v, s in zip(sweep.variants, alone)]
    assert _outcomes(result.rows) == _outcomes(expected)
    assert all(row["status"] == "ok" for row in result.rows)
    # the columns style: the rows-taught model is judged against the person who taught it
    assert all(row["order_right"] is True for row in result.rows
               if row["sensor.dropout_rate"] == 0.0)
    files = write_results(result, tmp_path / "dask")
    assert [f.name for f in files] == ["results.csv", "summary.txt", "accuracy.png"]
    lines = (tmp_path / "dask" / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 12 and lines[0].startswith("run,random_seed,teaching.human.order,")
    for row in result.rows:    # each run's report was written as it finished
        assert (Path(row["folder"]) / "report.json").stat().st_size > 1000


def test_a_sweep_started_again_runs_only_what_is_missing(tmp_path, client):
    sweep = load_sweep(_write(tmp_path, SMALL_SWEEP))
    first = run_sweep(sweep, tmp_path, client)
    for row in first.rows[3:6]:                    # as if stopped before these finished
        (Path(row["folder"]) / "summary.json").unlink()
    ran = []
    again = run_sweep(sweep, tmp_path, client, lambda done, total, row: ran.append(row["run"]))
    assert sorted(ran) == sorted(row["run"] for row in first.rows[3:6])
    assert again.skipped == 9 and _outcomes(again.rows) == _outcomes(first.rows)


def test_a_worker_killed_mid_sweep_loses_no_run(tmp_path):
    text = SMALL_SWEEP.replace("random_seed: [0, 1, 2]", "random_seed: {range: [0, 8]}")
    sweep = load_sweep(_write(tmp_path, text))
    with dask_client(workers=2) as client:
        pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one(done, total, row):
            if not killed:
                os.kill(pids[0], signal.SIGKILL)      # its nanny starts a new one
                killed.append(pids[0])
        result = run_sweep(sweep, tmp_path, client, kill_one)
    assert killed and len(result.rows) == len(sweep.variants) == 32
    assert all(row["status"] == "ok" for row in result.rows), \
        [row for row in result.rows if row["status"] != "ok"][:1]
    assert all((Path(row["folder"]) / "summary.json").exists() for row in result.rows)


@pytest.mark.parametrize("text, message", [
    ("axes: {teaching.human.order: [rows, diagonal]}\n",
     r"variant 2 \(teaching.human.order=diagonal\): field teaching.human: style order must be"),
    ("axes: {collaboration.grid: [{rows: 4, cols: 3}, {rows: 40, cols: 3}]}\n",
     r"variant 2 \(collaboration.grid=40x3\): field collaboration.grid: a 40x3 grid"),
    ("axes: {sensor.dropout_rate: [0.1, 1.5]}\n", r"variant 2 .*field sensor.dropout_rate"),
    ("axes: {random_seed: [0, 1], bogus.field: [1]}\n", r"variant 1 .*field bogus: unknown field"),
    ("axes: {random_seed.x: [1]}\n", r"field random_seed is 7, not a mapping, so random_seed.x"),
    ("mode: physics\n", r"mode must be scripted or simulated, not 'physics'"),
    ("axes: {random_seed: []}\n", r"has no runs"),
    ("axes: {random_seed: {range: [0, x]}}\n", r"axis random_seed: range takes"),
    ("axis: {random_seed: [1]}\n", r"unknown field 'axis'"),
    ("axes: {random_seed: [1, 2, 1]}\n", r"variant 3 \(random_seed=1\): is the same run as variant 1"),
])
def test_a_malformed_variant_is_refused_before_anything_runs(tmp_path, capsys, text, message):
    path = _write(tmp_path, f"base: {ROOT / 'scenarios' / 'paper_4x3.yaml'}\n" + text)
    with pytest.raises(ScenarioError, match=message):
        load_sweep(path)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tcirl-drake: error: ") and err.count("\n") == 1 and str(path) in err
    assert not out.exists()                         # refused before anything ran


def test_a_base_scenario_that_is_missing_is_named(tmp_path):
    path = _write(tmp_path, "base: nowhere.yaml\n")
    with pytest.raises(ScenarioError, match=r"scenario .*nowhere.yaml: no such file"):
        load_sweep(path)


def test_the_sweep_command_writes_the_table_and_the_table3_sweep_prints_table_iii(tmp_path, capsys):
    assert main(["sweep", str(ROOT / "scenarios" / "sweeps" / "table3.yaml"), "--set",
                 "mode=scripted", "--set", "collaboration.grid=[{rows: 2, cols: 3}]",
                 "--out", str(tmp_path), "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "Predictions (2x3)" in text and "All 8 rows: 160/160 correct actions (100.0%)" in text
    assert (tmp_path / "results.csv").read_text().count("\n") == 1 + 8
    assert "By scenario:" in (tmp_path / "summary.txt").read_text()


def test_a_simulated_runs_safety_record_reaches_its_row(tmp_path):
    """What the safety monitor measured (a simulated run's ``safety``) is in the summary
    and the CSV row; a scripted run has none."""
    from tcirl_drake.runs.main_job import run_scenario
    from tcirl_drake.runs.sweep import _outcome, _row
    from tcirl_drake.systems.safety_monitor import Violation
    from tcirl_drake.workcell.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "paper_4x3.yaml")
    result = run_scenario(scenario, tmp_path, scripted=True, plots=False)
    assert _outcome(scenario, result)["safety"] is None
    result.safety = [Violation("clearance", "gripper_r_finger_l and the person's left hand", 1.0, 1.1, 0.0019, 0.005),
                     Violation("speed", "the left TCP near the person's left hand", 2.0, 2.5, 0.64, 0.25),
                     Violation("clearance", "gripper_l_base and fastener_square_2", 3.0, 3.1, -0.0013, 0.005)]
    summary = {"status": "ok", **_outcome(scenario, result)}
    sweep = load_sweep(_write(tmp_path, SMALL_SWEEP))
    row = _row(sweep.variants[0], tmp_path, summary)
    assert (row["clearance_violations"], row["speed_violations"]) == (2, 1)
    assert row["closest_m"] == -0.0013 and row["fastest_m_s"] == 0.64
