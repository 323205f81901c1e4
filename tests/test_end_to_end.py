"""The main job end to end on the smallest scenario: teaching, learning, extension and
collaboration simulated in Drake, the report, the plots and the Meshcat replay, which a
headless browser opens to check where the parts ended up."""

import json
import re
from pathlib import Path

import pytest

from tcirl_drake.viewer.browser import browser_available, meshcat_page, seek
from tcirl_drake.cli import main
from tcirl_drake.workcell.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "scenarios" / "small_2x2.yaml"

_POSITION = """(path) => {
  let node = viewer.scene_tree;
  for (const name of path.split('/').filter(s => s.length)) {
    node = node.children[name];
    if (!node) return null;
  }
  return {xyz: Array.from(node.object.matrix.elements).slice(12, 15), visible: node.object.visible};
}"""


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("small")
    status = main(["run", str(SMALL), "--out", str(out), "--json", str(out / "report.json")])
    return status, out, json.loads((out / "report.json").read_text())


def test_small_scenario_runs_end_to_end(small_run):
    status, out, report = small_run
    assert status == 0
    collaboration = report["collaboration"]
    assert collaboration["stopped"] is None
    assert collaboration["counts"] == {"prediction": [2, 2], "pick": [4, 4], "handover": [4, 4]}
    assert collaboration["initial"] == [3, 2] and collaboration["final"] == [3, 2, 1, 0]
    assert [row["prediction"] for row in collaboration["table1"]] == [1, 0]
    # fluency of the two assisted steps, and the same person alone over the same steps
    fluency, alone = collaboration["fluency"], collaboration["alone"]
    assert [s["location"] for s in fluency["steps"]] == [1, 0]
    assert [s["location"] for s in alone["steps"]] == [1, 0]
    for step in fluency["steps"] + alone["steps"]:
        assert 0 < step["cycle_s"] < 60
        assert step["functional_delay_s"] <= min(step["person_idle_s"], step["cycle_s"] - step["robot_idle_s"]) + 1e-9
    for step in fluency["steps"]:      # how the robot brought each step's objects
        assert step["delivery"].startswith(("both arms at once", "one arm after the other"))
    for step in alone["steps"]:        # no robot: idle all along, nobody to wait for
        assert step["delivery"] is None
        assert step["robot_idle_s"] == pytest.approx(step["cycle_s"], abs=0.06)
        assert step["functional_delay_s"] == 0 and step["concurrent_s"] == 0
    # the demonstrations ran as Dask tasks side by side, the person alone after the
    # collaboration (the cluster is on this machine)
    assert "side by side on the Dask cluster" in report["timing"]["teaching"]
    assert "after the collaboration" in report["timing"]["alone"]
    assert collaboration["assisted_over_alone"] == pytest.approx(
        fluency["total"]["cycle_s"] / alone["total"]["cycle_s"], rel=1e-3)
    # learned from the simulated tracker's logs: red above, blue below, hands as taught
    assert report["model"]["c_loc"] == [{"colour": "red"}, {"colour": "red"},
                                        {"colour": "blue"}, {"colour": "blue"}]
    for path in ["demonstration_1.jsonl", "demonstration_2.jsonl", "demonstration_3.jsonl",
                 "plan.png", "timeline.png", "replay.html"]:
        assert (out / path).stat().st_size > 10_000, path
    assert sorted(Path(f).name for f in report["files"]) == ["plan.png", "replay.html", "timeline.png"]
    assert (out / "replay.html").stat().st_size > 1_000_000    # the recording, not an empty scene


@pytest.mark.skipif(browser_available() is not None, reason=str(browser_available()))
def test_replay_ends_with_every_placed_part_in_its_cell(small_run):
    _, out, report = small_run
    scenario = load_scenario(SMALL)
    grid = scenario.collaboration.grid.grid()
    placement = scenario.workcell.grid_placement()
    parts = {int(k): v for k, v in report["collaboration"]["final_parts"].items()}
    assert sorted(parts) == [0, 1, 2, 3]
    with meshcat_page(out / "replay.html") as page:
        duration = page.evaluate("() => viewer.animator.duration")
        simulated = float(re.search(r"([\d.]+) s simulated", report["timing"]["collaboration"])[1])
        assert duration == pytest.approx(simulated, abs=0.5)      # the whole collaboration
        first_step = report["collaboration"]["table1"][0]["prediction"]
        seek(page, 0.0)
        assert not page.evaluate(_POSITION, "/tcirl/prediction")["visible"]
        seek(page, duration)
        for location, part in parts.items():
            kind = part.rsplit("_", 1)[0]
            body = page.evaluate(_POSITION, f"/drake/visualizer/{part}/{kind}")
            assert body is not None, part
            x, y, z = body["xyz"]
            cx, cy, _ = placement.cell_centre(grid, location)
            half = placement.cell_size / 2
            assert abs(x - cx) < half and abs(y - cy) < half and z < 0.03, (part, location, body)
        # while the robot assisted its first step, the predicted cell was lit
        seek(page, report["collaboration"]["table1"][0]["predicted_at_s"] + 1.0)
        marker = page.evaluate(_POSITION, "/tcirl/prediction")
        assert marker["visible"]
        cx, cy, _ = placement.cell_centre(grid, first_step)
        assert abs(marker["xyz"][0] - cx) < 1e-6 and abs(marker["xyz"][1] - cy) < 1e-6, (marker, cx, cy)

