"""ArmMotion (Toppra retiming) and the controller's slow-down near the person's hands, on
the YuMi model."""

import numpy as np
import pytest

from tcirl_drake.systems.arm_motion import ACCELERATION_LIMIT, TCP_SPEED_LIMIT
from tcirl_drake.systems.arm_planner import top_down
from tcirl_drake.systems.dual_arm_controller import (SLOW_SPEED, ControllerState, Step,
                                                     handover_point, ready_point)
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.simulation import delivery_controller
from tcirl_drake.workcell.station import build_station


@pytest.fixture(scope="module")
def station():
    return build_station(load_scenario("scenarios/paper_4x3.yaml"))


@pytest.fixture(scope="module")
def controller(station):
    return delivery_controller(station, seed=0)


@pytest.fixture(scope="module")
def poses(controller):
    p = controller.planner
    sync = p.with_arm_at_sync(p.with_arm_at_sync(np.zeros(18), "left"), "right")
    ready = p.solve("left", top_down(ready_point("left")), sync).q
    high = p.solve("left", top_down((0.05, 0.15, 0.18)), ready).q
    handover = p.solve("left", top_down(handover_point("right")), high).q
    across = p.solve("left", top_down(handover_point("left")), ready).q   # the far side
    return sync, ready, high, handover, across


def _tcp_path(controller, motion, arm, samples=400):
    ts = np.linspace(0.0, motion.duration, samples)
    points = np.array([controller.planner.tcp_pose(motion.sample_at(t)[0], arm).translation()
                       for t in ts])
    return ts, points


def test_a_motion_keeps_the_joint_and_tcp_limits_and_starts_and_ends_at_rest(controller, poses):
    sync, ready, high, handover, _ = poses
    motion = controller._retimer.motion(ready, handover, via=(high,))
    limits = controller._velocity_limits
    ts = np.linspace(0.0, motion.duration, 600)
    v = np.array([motion.sample_at(t)[1] for t in ts])
    assert np.all(np.abs(v) <= limits * (1 + 1e-3) + 1e-6)
    a = np.diff(v, axis=0) / np.diff(ts)[:, None]
    assert np.max(np.abs(a)) <= ACCELERATION_LIMIT * 1.05
    ts, points = _tcp_path(controller, motion, "left")
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(ts)
    assert speed.max() <= TCP_SPEED_LIMIT * 1.02
    for t, q in ((0.0, ready), (motion.duration, handover)):
        q_t, v_t = motion.sample_at(t)
        np.testing.assert_allclose(q_t, q, atol=1e-9)
        assert np.max(np.abs(v_t)) < 1e-6
    # it stops at the waypoint on the way: the path the checker cleared, not a shortcut
    at_via = motion.starts[1]
    q_via, v_via = motion.sample_at(at_via)
    np.testing.assert_allclose(q_via, high, atol=1e-6)
    assert np.max(np.abs(v_via)) < 1e-6


def test_the_tcp_speed_limit_holds_where_the_joint_limits_alone_would_break_it(controller, poses):
    from tcirl_drake.systems.arm_motion import Retimer
    _, ready, _, _, across = poses
    plant = controller.planner.plant
    frames = [plant.GetFrameByName("tcp_l"), plant.GetFrameByName("tcp_r")]

    def fastest(limit):
        motion = Retimer(plant, frames, controller._velocity_limits, tcp_speed_limit=limit).motion(
            ready, across)                                  # the whole arm swings over
        ts, points = _tcp_path(controller, motion, "left")
        return (np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(ts)).max()
    assert fastest(100.0) > 1.0                             # the joint limits alone
    assert 0.5 * 0.95 <= fastest(0.5) <= 0.5 * 1.02


def test_a_motion_is_faster_than_the_half_speed_profile_it_replaced(controller, poses):
    from tcirl_drake.systems.motion import Motion
    _, ready, _, handover, _ = poses
    toppra = controller._retimer.motion(ready, handover)
    smooth_step = Motion.timed(ready, handover, 0.0, controller._velocity_limits)
    assert toppra.duration < smooth_step.duration


def test_near_a_hand_the_motion_is_played_back_at_the_reduced_speed(station, controller, poses):
    _, ready, _, handover, _ = poses
    motion = controller._retimer.motion(ready, handover)
    ts, points = _tcp_path(controller, motion, "left")
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(ts)
    fastest = int(np.argmax(speed))
    tau = ts[fastest]
    s = ControllerState(steps=(Step("move", "left", handover),), index=0, motion=motion,
                        q=ready, progress=tau, progress_t=0.0)
    context = controller.CreateDefaultContext()
    body_poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    controller.GetInputPort("body_poses").FixValue(context, body_poses)
    assert controller._rate(s, context) == 1.0            # the hands far away
    hand = station.plant.GetBodyByName("right_hand").index()
    from pydrake.math import RigidTransform
    body_poses[hand] = RigidTransform(points[fastest] + [0.0, 0.0, 0.15])
    controller.GetInputPort("body_poses").FixValue(context, body_poses)
    rate = controller._rate(s, context)
    assert speed[fastest] > 2 * SLOW_SPEED and 0.0 < rate < 1.0
    assert rate * speed[fastest] <= SLOW_SPEED * 1.05
