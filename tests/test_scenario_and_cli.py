import json
import subprocess
import sys
from pathlib import Path

import pytest

from tcirl_drake.cli import main
from tcirl_drake.workcell.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_4x3.yaml"


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "scenarios").glob("*.yaml")))
def test_shipped_scenarios_load(name):
    load_scenario(ROOT / "scenarios" / name)


def _scenario(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, message", [
    ("teaching:\n  human:\n    ordr: rows\n",
     r"s.yaml: field teaching.human.ordr: unknown field \(did you mean 'order'\?\)"),
    ("random_seed: 1.5\n", r"field random_seed: must be a whole number, not 1.5"),
    ("collaboration:\n  grid: {rows: four, cols: 3}\n",
     r"field collaboration.grid.rows: must be a whole number, not 'four'"),
    ("collaboration:\n  grid: {rows: 9, cols: 3}\n",
     r"field collaboration.grid: a 9x3 grid of 7 cm cells needs 0.63 m x 0.21 m, larger than"),
    ("collaboration:\n  grid: {rows: 0, cols: 3}\n", r"field collaboration.grid: grid rows must"),
    ("teaching:\n  human:\n    order: diagonal\n", r"field teaching.human: style order must be"),
    ("teaching:\n  human:\n    rules: [{attributes: {colour: green}}]\n",
     r"field teaching.human.rules: the stock cannot fill the 2x2 task: location 0 \(1, 1\) "
     r"needs a part with colour green and the stock has no such part"),
    ("collaboration:\n  grid: {rows: 4, cols: 4}\nworkcell: {assembly_zone_size: [0.3, 0.3]}\n"
     "teaching:\n  human:\n    rules: [{attributes: {colour: red}}]\n",
     r"field teaching.human.rules: the stock cannot fill the 4x4 task: location 6 \(3, 2\) "
     r"needs a part with colour red and none is left"),
    ("sensor: {dropout_rate: 1.5}\n", r"field sensor.dropout_rate: must be at least 0 and below 1"),
    ("learning: {p_he: 0.7}\n", r"field learning.p_he"),
    ("learning: {planner: fastest}\n",
     r"field learning.planner: must be one of auto, exact, approximate, not 'fastest'"),
    ("teaching: [1, 2]\n", r"field teaching: must be a mapping"),
    ("key: [unclosed\n", r"s.yaml: line 2: "),
    ("", r"the file is empty"),
    ("workcell: {robot_model: models/none.urdf}\n",
     r"field workcell.robot_model: no model file at models/none.urdf"),
    ("workcell: {robot_model: 'package://drake_models/iiwa.urdf'}\n",
     r"field workcell.robot_model: package://drake_models/iiwa.urdf names a package other"),
])
def test_scenario_errors_name_file_and_field(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(_scenario(tmp_path, text))


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "none.yaml")


def test_run_prints_table_1_and_writes_json(tmp_path, capsys):
    report = tmp_path / "report.json"
    assert main(["run", str(PAPER), "--scripted", "--out", str(tmp_path / "out"),
                 "--json", str(report)]) == 0
    text = capsys.readouterr().out
    assert "[10, \"000000000011\"]     9 (1, 4)" in text
    assert "predictions 10/10  picks 20/20  handovers 20/20" in text
    data = json.loads(report.read_text())
    assert [row["prediction"] for row in data["collaboration"]["table1"]] == list(range(9, -1, -1))
    assert len(list((tmp_path / "out").glob("demonstration_*.jsonl"))) == 3


def test_learn_from_logs_written_by_a_run(tmp_path, capsys):
    main(["run", str(PAPER), "--scripted", "--out", str(tmp_path)])
    capsys.readouterr()
    logs = sorted(str(p) for p in tmp_path.glob("demonstration_*.jsonl"))
    assert main(["learn", *logs, "--extend", "4x3", "--after", "11,10"]) == 0
    text = capsys.readouterr().out
    assert "Plan after 11, 10: 9 (1, 4), 8 (3, 3), 7 (2, 3), 6 (1, 3), 5 (3, 2)" in text
    assert "red/hex            -> white/hex" in text


def test_user_errors_are_one_line_and_exit_2(tmp_path):
    bad = _scenario(tmp_path, "teaching:\n  human:\n    ordr: rows\n")
    result = subprocess.run([sys.executable, "-m", "tcirl_drake.cli", "run", str(bad)],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "Traceback" not in result.stderr
    assert "field teaching.human.ordr" in result.stderr
    result = subprocess.run([sys.executable, "-m", "tcirl_drake.cli", "learn",
                             str(tmp_path / "nothing.jsonl")], capture_output=True, text=True)
    assert result.returncode == 2 and "no such file" in result.stderr
