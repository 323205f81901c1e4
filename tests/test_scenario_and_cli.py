import json
import subprocess
import sys
from pathlib import Path

import pytest

from tcirl_drake.cli import main, run_workers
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


@pytest.mark.parametrize("text, message", [
    ("[" * 3000 + "]" * 3000 + "\n", r"s.yaml: is nested too deeply to be read as YAML"),
    ("name: a\nname: b\n", r"s.yaml: line 2: the key 'name' is given twice"),
    ("teaching: &t {human: *t}\n", r"s.yaml: field teaching.human.human: unknown field"),
    ("name: ../../../tmp/x\n", r"field name: must be a plain name .* not '../../../tmp/x'"),
    ("name: ..\n", r"field name: must be a plain name"),
    ("random_seed: -1\n", r"field random_seed: must be a whole number from 0 to 2\^32 - 1, not -1"),
    ("workcell: {robot_model: 'file:///etc/passwd'}\n",
     r"field workcell.robot_model: file:///etc/passwd: not a model Drake can load"),
    ("workcell: {robot_model: '%s'}\n" % (ROOT / "models" / "workspace" / "desk.sdf"),
     r"field workcell.robot_model: .*desk.sdf: not a YuMi model: it has no joint yumi_joint_1_l"),
    ("collaboration:\n  grid: {rows: 4, cols: 4}\nworkcell: {parts_per_kind: 7, fasteners_per_type: 17}\n",
     r"field workcell.parts_per_kind: 7 parts per kind and 17 fasteners per type need 114 stack "
     r"slots, but only the first 33 of the slot pattern \(rows of 11\) lie in the stack zone"),
    ("workcell: {stack_zone: [0.0, 0.3, -0.3, 0.3]}\n",
     r"field workcell.stack_zone: .* overlaps the assembly zone \(x 0.15 to 0.45 m"),
    ("workcell: {stack_zone: [-0.1, 0.12, -0.7, 0.3]}\n", r"field workcell.stack_zone: .* beyond the desk"),
    ("workcell: {person_position: [0.95, 0.0]}\n",
     r"field workcell.person_position: the stack's part_red_square_1 is 1.0\d m from the nearer "
     r"shoulder of the person standing at \[0.95, 0.0\], more than the 0.97 m a hand reaches"),
    ("workcell: {person_position: [0.5, 0.0]}\n",
     r"field workcell.person_position: \[0.5, 0.0\] is not beside the desk's far edge"),
    ("workcell: {person_position: [0.8]}\n", r"field workcell.person_position: must be \[x, y\]"),
])
def test_hostile_scenarios_end_in_one_sentence(tmp_path, text, message):
    path = _scenario(tmp_path, text)
    with pytest.raises(ScenarioError, match=message) as error:
        load_scenario(path)
    assert "\n" not in str(error.value) and str(error.value).startswith(f"scenario {path}")


def test_a_hostile_scenario_exits_2_without_a_traceback_in_every_command(tmp_path, capsys):
    path = _scenario(tmp_path, "workcell: {robot_model: 'file:///etc/passwd'}\n")
    for command in (["run", str(path), "--scripted", "--out", str(tmp_path / "o")],
                    ["show", str(path), "--html", str(tmp_path / "w.html")],
                    ["diagram", str(path), "--out", str(tmp_path / "d")]):
        assert main(command) == 2, command
        err = capsys.readouterr().err
        assert err.startswith("tcirl-drake: error: scenario ") and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "d").exists()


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


@pytest.mark.parametrize("workers", ["0", "-1", "two"])
def test_a_cluster_of_no_workers_is_refused_before_anything_runs(tmp_path, capsys, workers):
    # a local cluster without workers would wait for one for ever
    for command in (["run", str(PAPER)], ["table3", "--scripted"], ["sweep", "x.yaml"]):
        with pytest.raises(SystemExit) as stop:
            main(command + ["--out", str(tmp_path / "o"), "--workers", workers])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert "argument --workers: must be" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_a_run_simulates_every_demonstration_at_once_unless_told_otherwise():
    # the collaboration waits for the last demonstration: none of them waits for a worker
    assert run_workers(None, demonstrations=3, cores=2) == 3
    assert run_workers(None, demonstrations=3, cores=8) == 8
    assert run_workers(1, demonstrations=3, cores=2) == 1
