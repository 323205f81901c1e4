"""The Meshcat page as a person sees it, in headless Chromium."""

from pathlib import Path

import pytest

from tcirl_drake.viewer.browser import browser_available, meshcat_page, scene_paths, seek
from tcirl_drake.cli import main
from tcirl_drake.task import paper_catalogue

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(browser_available() is not None,
                                reason=str(browser_available()))


@pytest.fixture(scope="module")
def static_page(tmp_path_factory):
    page = tmp_path_factory.mktemp("show") / "workcell.html"
    assert main(["show", str(ROOT / "scenarios" / "paper_4x3.yaml"), "--html", str(page),
                 "--seconds", "0.2"]) == 0
    return page


def test_static_page_scene_holds_robot_parts_and_hands(static_page):
    with meshcat_page(static_page) as page:
        paths = set(scene_paths(page))
        seek(page, 0.2)
        webgl2 = page.evaluate("() => !!document.createElement('canvas').getContext('webgl2')")
    assert webgl2
    base = "/drake/visualizer"
    assert f"{base}/yumi/yumi_body" in paths
    for side in ("r", "l"):
        assert f"{base}/yumi/gripper_{side}_base" in paths
        assert all(f"{base}/yumi/yumi_link_{k}_{side}" in paths for k in range(1, 8))
    for info in paper_catalogue():                 # all 18 parts and 15 fasteners
        assert f"{base}/{info.id}" in paths, info.id
    assert f"{base}/human/left_hand" in paths and f"{base}/human/right_hand" in paths
    assert f"{base}/desk/desk" in paths
