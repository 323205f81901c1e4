import math

import numpy as np
import pytest

from tcirl_drake.workcell.station import GRASP_TCP_HEIGHT, YUMI_POSE
from tcirl_drake.models.yumi import SYNC_POSE_DEG
from tcirl_drake.systems.arm_planner import ArmPlanner, UnreachableTarget, top_down
from tcirl_drake.task import paper_catalogue
from tcirl_drake.task.layout import StackPlacement


# A planner per test: its random IK restarts then do not depend on which tests ran before.
@pytest.fixture
def planner():
    return ArmPlanner(YUMI_POSE)


@pytest.fixture
def sync(planner):
    q = np.zeros(planner.plant.num_positions())
    for side, arm in (("r", "right"), ("l", "left")):
        q[planner.arm_indices(arm)] = np.radians(SYNC_POSE_DEG[side])
    return q


@pytest.mark.parametrize("arm, slot", [("right", 0), ("right", 14), ("left", 10), ("left", 30)])
def test_ik_reaches_stack_slots_within_5_mm_and_5_degrees(planner, sync, arm, slot):
    item = list(StackPlacement().stock(paper_catalogue()))[slot]
    x, y, _ = item.position
    target = top_down((x, y, GRASP_TCP_HEIGHT))
    solution = planner.solve(arm, target, sync, item.id)
    X = planner.tcp_pose(solution.q, arm)
    assert np.linalg.norm(X.translation() - target.translation()) < 0.005
    assert X.rotation().InvertAndCompose(target.rotation()).ToAngleAxis().angle() < math.radians(5)
    assert solution.min_distance >= 0.01 - 1e-4
    other = "left" if arm == "right" else "right"
    assert np.allclose(solution.q[planner.arm_indices(other)], sync[planner.arm_indices(other)])
    lower, upper = planner.lower, planner.upper
    assert np.all(solution.q >= lower - 1e-6) and np.all(solution.q <= upper + 1e-6)


def test_both_arms_at_handover_poses_stay_1_cm_apart(planner, sync):
    right = planner.solve("right", top_down((0.18, -0.05, 0.15)), sync, "a handover pose")
    both = planner.solve("left", top_down((0.18, 0.05, 0.15)), right.q, "a handover pose")
    assert both.min_distance >= 0.01 - 1e-4
    assert planner.closest_distance(both.q) >= 0.01 - 1e-4


def test_an_unreachable_target_names_the_arm_and_the_object(planner, sync):
    with pytest.raises(UnreachableTarget, match=r"the left arm cannot reach part_red_hex_1 at "
                                                 r"\(0.700, 0.000, 0.050\) m"):
        planner.solve("left", top_down((0.70, 0.0, 0.05)), sync, "part_red_hex_1")
