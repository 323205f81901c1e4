"""SweptClearance and the controller's use of it, on the real station geometry."""

import numpy as np
import pytest

from pydrake.math import RigidTransform

from tcirl_drake.learning.assistance import Assistance, Delivery
from tcirl_drake.scenario import load_scenario
from tcirl_drake.station import GRASP_TCP_HEIGHT, YUMI_POSE, build_station, grasp_offset
from tcirl_drake.systems.arm_planner import ArmPlanner, top_down
from tcirl_drake.systems.dual_arm_controller import (MIN_CLEARANCE, DualArmController,
                                                     handover_point, ready_point)
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.systems.swept_clearance import SweptClearance

PAPER_4X3 = "scenarios/paper_4x3.yaml"


@pytest.fixture(scope="module")
def station():
    return build_station(load_scenario(PAPER_4X3))


@pytest.fixture(scope="module")
def clearance(station):
    scene = SceneIndex.of(station.plant, station.stock)
    checker = SweptClearance(YUMI_POSE, scene, {o: grasp_offset("robot_left", info)
                                                for o, info in scene.objects.items()})
    context = station.create_context()
    checker.observe(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(context)))
    return checker


@pytest.fixture(scope="module")
def planner():
    return ArmPlanner(YUMI_POSE, seeds=4)


@pytest.fixture(scope="module")
def at_ready(planner):
    q = planner.with_arm_at_sync(planner.with_arm_at_sync(np.zeros(18), "left"), "right")
    return planner.solve("left", top_down(ready_point("left")), q).q


def _slot(station, object_id):
    return next(i.position for i in station.stock if i.id == object_id)


def test_a_straight_joint_move_down_into_the_stack_sweeps_the_neighbour(station, clearance,
                                                                        planner, at_ready):
    x, y, _ = _slot(station, "fastener_hex_2")
    grasp = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT)), at_ready).q
    direct = clearance.along(at_ready, grasp, "left", ignore=frozenset({"fastener_hex_2"}))
    assert direct.distance < 0 and direct.what == "fastener_hex_3"
    # at the grasp itself the fingers are clear of the neighbours
    assert clearance.along(grasp, grasp, "left", ignore=frozenset({"fastener_hex_2"})).distance > 0.01
    # without ignoring it, the object being grasped is the nearest
    assert clearance.along(grasp, grasp, "left").what == "fastener_hex_2"


def test_what_the_gripper_carries_is_checked_against_the_other_objects(station, clearance,
                                                                       planner, at_ready):
    x, y, _ = _slot(station, "fastener_hex_2")
    grasp = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT)), at_ready).q
    lifted = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT + 0.005)), grasp).q
    empty = clearance.along(grasp, lifted, "left", ignore=frozenset({"fastener_hex_2"}))
    carrying = clearance.along(grasp, lifted, "left", held="fastener_hex_2")
    assert empty.distance > 0.01 and carrying.distance > 0.01   # straight up: clear
    handover = planner.solve("left", top_down(handover_point("left")), at_ready).q
    swept = clearance.along(grasp, handover, "left", held="fastener_hex_2")
    assert swept.distance < 0 and swept.what.startswith(("fastener", "part"))


def test_every_segment_of_a_planned_delivery_keeps_its_clearance(station, clearance, planner,
                                                                 at_ready):
    controller = DualArmController(station.plant, planner, {"fastener_hex_2": GRASP_TCP_HEIGHT},
                                   clearance=clearance)
    kind = next(i.kind for i in station.stock if i.id == "fastener_hex_2")
    fastener = Delivery("fastener_hex_2", kind, "left", 0.0, "left", _slot(station, "fastener_hex_2"))
    steps = controller.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert controller.failures == [] and controller.tight == []
    q = at_ready
    for step in steps:
        if step.kind == "move":
            held = step.object_id or None
            for p in (*step.via, step.q):          # a re-routed move passes its waypoints
                c = clearance.along(q, p, step.arm, held, frozenset({"fastener_hex_2"}))
                assert c.distance >= MIN_CLEARANCE, (step, c)
                q = p


def test_a_lift_retraces_the_waypoints_of_a_descent_that_had_to_be_split(station, clearance,
                                                                          planner, at_ready):
    x, y, _ = _slot(station, "fastener_hex_2")
    at = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT)), at_ready).q
    above = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT + 0.06)), at).q
    middle = planner.solve("left", top_down((x, y, GRASP_TCP_HEIGHT + 0.03)), at).q
    controller = DualArmController(station.plant, planner, {"fastener_hex_2": GRASP_TCP_HEIGHT},
                                   clearance=clearance)
    taken = {controller._key(above, at, "left"): [middle, at]}    # the descent, split once
    arm = planner.arm_indices("left")
    way = controller._way_back(taken, at, above, "left", lambda a, b: True)
    assert [list(p[arm]) for p in way] == [list(middle[arm]), list(above[arm])]
    assert controller._way_back(taken, at, above, "left", lambda a, b: False) is None
    assert controller._way_back(taken, above, at, "left", lambda a, b: True) is None  # same way
    # and the real check: lifting the fastener back up that way keeps clear of the stack
    assert controller._way_back(taken, at, above, "left", lambda a, b: clearance.along(
        a, b, "left", "fastener_hex_2").distance >= MIN_CLEARANCE) is not None


def test_an_aborted_descent_rises_from_where_the_arm_is_and_keeps_clear(station, clearance,
                                                                        planner, at_ready):
    from tcirl_drake.systems.dual_arm_controller import TRANSIT_HEIGHT, ControllerState
    from tcirl_drake.systems.motion import Motion
    controller = DualArmController(station.plant, planner, {"fastener_hex_2": GRASP_TCP_HEIGHT},
                                   clearance=clearance)
    kind = next(i.kind for i in station.stock if i.id == "fastener_hex_2")
    fastener = Delivery("fastener_hex_2", kind, "left", 0.0, "left", _slot(station, "fastener_hex_2"))
    steps = controller.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    k = [s.kind for s in steps].index("grasp") - 1            # the last move down
    before = steps[k - 1].q
    motion = Motion.timed(before, steps[k].q, 10.0, controller._velocity_limits)
    t = 10.0 + motion.duration / 2
    s = ControllerState(steps=tuple(steps), index=k, motion=motion, q=before)
    aborted = controller._abort(s, t)
    now = motion.sample(t)[0]
    np.testing.assert_array_equal(aborted.q, now)            # no jump back to the move's start
    first = aborted.steps[0]
    assert first.kind == "move" and first.arm == "left"
    assert planner.tcp_pose(first.q, "left").translation()[2] > TRANSIT_HEIGHT - 0.005
    q = now
    for step in aborted.steps:
        assert step.kind == "move"
        for p in (*step.via, step.q):
            assert clearance.along(q, p, "left", None, frozenset(),
                                   {"fastener_hex_2": MIN_CLEARANCE}).distance >= MIN_CLEARANCE
            q = p
    assert aborted.returning and aborted.index == 0


def test_a_delivery_no_arm_can_make_without_pushing_into_an_object_is_skipped(station, planner,
                                                                              at_ready):
    scene = SceneIndex.of(station.plant, station.stock)
    checker = SweptClearance(YUMI_POSE, scene, {o: grasp_offset("robot_left", info)
                                                for o, info in scene.objects.items()})
    poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    # a neighbour knocked onto the target: every way down to it goes through the neighbour
    x, y, _ = _slot(station, "fastener_hex_2")
    neighbour = scene.object_bodies["fastener_hex_3"]
    seen = poses[neighbour]
    poses[neighbour] = RigidTransform([x, y, 0.07])
    checker.observe(poses)
    controller = DualArmController(station.plant, planner, {"fastener_hex_2": GRASP_TCP_HEIGHT},
                                   clearance=checker)
    kind = next(i.kind for i in station.stock if i.id == "fastener_hex_2")
    fastener = Delivery("fastener_hex_2", kind, "left", 0.0, "left", (x, y, 0.0))
    assert controller.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0) == []
    object_id, arm, reason = controller.failures[0]
    assert (object_id, arm) == ("fastener_hex_2", "left")
    assert "the left arm would pass" in reason and "mm into fastener_hex_3" in reason
    assert "the right arm" in reason
    assert controller.plans == [] and controller.tight == []
    # put back where it was, the same delivery is planned and keeps clear
    poses[neighbour] = seen
    checker.observe(poses)
    assert controller.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert [(o, a) for _, o, a, _ in controller.plans] == [("fastener_hex_2", "left")] * 2


def test_objects_seen_off_the_desk_are_reported_as_held(station):
    scene = SceneIndex.of(station.plant, station.stock)
    checker = SweptClearance(YUMI_POSE, scene, {o: grasp_offset("robot_left", info)
                                                for o, info in scene.objects.items()})
    poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    assert checker.observe(poses) == frozenset()             # everything rests on the desk
    x, y, _ = _slot(station, "fastener_square_4")
    poses[scene.object_bodies["fastener_square_4"]] = RigidTransform([x, y, 0.157])
    assert checker.observe(poses) == {"fastener_square_4"}   # in a hand the tracker missed
