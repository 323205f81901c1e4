"""ArmMotion (Toppra retiming) and the controller's slow-down near the person's hands, on
the YuMi model."""

import numpy as np
import pytest

from tcirl_drake.systems.arm_motion import ACCELERATION_LIMIT, TCP_SPEED_LIMIT
from tcirl_drake.systems.arm_planner import top_down
from tcirl_drake.systems.delivery_planner import Step, handover_point, ready_point
from tcirl_drake.systems.dual_arm_controller import (LET_GO_DELAY, SLOW_SPEED, STOP_DISTANCE,
                                                     ControllerState, Lane)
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
    _, ready, _, handover, _ = poses
    toppra = controller._retimer.motion(ready, handover)
    # a smooth step (peak 1.5 times the average) whose slowest joint peaks at half its limit
    smooth_step_s = 1.5 * np.max(np.abs(handover - ready) / (0.5 * controller._velocity_limits))
    assert toppra.duration < smooth_step_s


def test_near_a_hand_the_motion_is_played_back_at_the_reduced_speed(station, controller, poses):
    _, ready, _, handover, _ = poses
    motion = controller._retimer.motion(ready, handover)
    ts, points = _tcp_path(controller, motion, "left")
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(ts)
    fastest = int(np.argmax(speed))
    tau = ts[fastest]
    s = ControllerState(lanes=(Lane((Step("move", "left", handover),), motion=motion, progress=tau),
                               Lane()), q=ready, progress_t=0.0)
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


def test_near_a_hand_a_motion_speeding_up_stays_at_the_reduced_speed_until_the_next_update(
        station, controller, poses):
    """The rate holds until the next update: it is set for the fastest the motion goes by
    then, not for how fast it goes now (speeding up out of a handover pose, an arm passed
    the safety monitor's limit before the next update could slow it)."""
    _, ready, _, handover, _ = poses
    motion = controller._retimer.motion(ready, handover)
    period = 1.0 / 50.0                                   # the controller's default update
    ts, points = _tcp_path(controller, motion, "left", samples=2000)
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(ts)
    k = int(np.argmax(speed > SLOW_SPEED))                # still speeding up, too fast already
    window = (ts[:-1] >= ts[k]) & (ts[:-1] <= ts[k] + period)
    assert speed[window].max() > 1.1 * speed[k]
    s = ControllerState(lanes=(Lane((Step("move", "left", handover),), motion=motion, progress=ts[k]),
                               Lane()), q=ready, progress_t=0.0)
    context = controller.CreateDefaultContext()
    body_poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    from pydrake.math import RigidTransform
    body_poses[station.plant.GetBodyByName("right_hand").index()] = RigidTransform(points[k] + [0.0, 0.0, 0.15])
    controller.GetInputPort("body_poses").FixValue(context, body_poses)
    rate = controller._rate(s, context)
    # at that rate the motion covers less of the window in 20 ms, so this is conservative
    assert rate * speed[window].max() <= SLOW_SPEED * 1.05


def test_a_lanes_share_of_the_lower_bound_ends_at_its_last_handover(controller, poses):
    # The person can go on once the last object is taken: the arm going back after it is
    # not part of the step's lower bound, and a lane that hands nothing over bounds nothing.
    _, ready, high, handover, _ = poses
    out = Step("move", "left", handover)
    offer = Step("offer", "left", handover, "part_blue_square_1", hand="right")
    lane = (Step("move", "left", high), out, offer, Step("wait_released", "left", handover),
            Step("move", "left", high), Step("move", "left", ready))
    to_handover = controller._motion(ready, 0, lane[0]).duration + \
        controller._motion(high, 0, out).duration + LET_GO_DELAY
    assert controller._lane_time(ready, 0, lane) == pytest.approx(to_handover)
    assert controller._lane_time(ready, 0, lane[:2]) == 0.0


def test_a_move_into_the_other_arms_way_waits_until_it_has_gone(controller, poses):
    """The right arm in front of the robot, about to go back to its ready pose, and the
    left arm about to cross over to the handover pose on the right's side, through where
    the right arm is: the left arm waits (a time shift) until the right arm's motion has
    taken it out of the way, and at every instant of both motions, on one time base, the
    arms keep MIN_CLEARANCE."""
    from dataclasses import replace
    from tcirl_drake.systems.planning_model import MIN_CLEARANCE
    p, clearance = controller.planner, controller.delivery_planner.clearance
    sync, ready, _, _, across = poses
    both_ready = p.solve("right", top_down(ready_point("right")), ready).q
    in_front = p.solve("right", top_down((0.26, 0.02, 0.17)), both_ready).q
    left_arm, right_arm = p.arm_indices("left"), p.arm_indices("right")
    start = in_front.copy()
    start[left_arm] = ready[left_arm]
    crossing = controller._retimer.motion(start, np.where(np.isin(np.arange(18), left_arm), across, start))
    standing = [start.copy() for _ in range(2)]
    for q, tau in zip(standing, (crossing.duration / 2, crossing.duration)):
        q[left_arm] = crossing.sample_at(tau)[0][left_arm]
    assert clearance.arms_apart(standing).distance < MIN_CLEARANCE   # the right arm is in the way

    s = ControllerState(lanes=(Lane((Step("move", "left", across),)),
                               Lane((Step("move", "right", both_ready),))), q=start)
    t, starts, motions = 0.0, {}, {}
    while t < 10.0 and not all(lane.done for lane in s.lanes):
        s = controller._advance(s, t, None)
        for arm, lane in zip(("left", "right"), s.lanes):
            if lane.motion is not None and arm not in starts:
                starts[arm], motions[arm] = t, lane.motion
        t = round(t + 0.02, 6)
        s = replace(s, lanes=tuple(replace(lane, progress=lane.progress + 0.02) for lane in s.lanes))
    assert all(lane.done for lane in s.lanes)
    assert starts["right"] == 0.0 and starts["left"] > 0.0    # the left arm waited
    assert [arm for _, arm, _ in s.waits] == ["left"]
    qs = []
    for t in np.arange(0.0, max(starts[a] + motions[a].duration for a in starts), 0.01):
        q = start.copy()
        q[left_arm] = motions["left"].sample_at(t - starts["left"])[0][left_arm]
        q[right_arm] = motions["right"].sample_at(t - starts["right"])[0][right_arm]
        qs.append(q)
    assert clearance.arms_apart(qs).distance >= MIN_CLEARANCE
    np.testing.assert_allclose(s.q[left_arm], across[left_arm])
    np.testing.assert_allclose(s.q[right_arm], both_ready[right_arm])


def _lanes_played(controller, s, until=30.0, dt=0.02):
    """The controller's lanes from state s, stepped alone every dt, the person taking each
    object as soon as it is held out: (t, the state just updated at t)."""
    from dataclasses import replace
    context = controller.CreateDefaultContext()
    controller.GetInputPort("human_holds").FixValue(context, (None, None))
    t = 0.0
    while t < until:
        s = controller._advance(s, t, context)
        yield t, s
        controller.GetInputPort("human_holds").FixValue(context, tuple(
            (o.object_id if o is not None else None) for o in s.offers))
        t = round(t + dt, 6)
        s = replace(s, lanes=tuple(replace(lane, progress=lane.progress + dt) for lane in s.lanes))


def test_two_arms_that_block_each_other_do_not_wait_for_ever(station):
    """Each arm picking from the other's side of the stack (paper_4x3's blue hex part by
    the left arm, a square fastener by the right, each 0.11 m into the other's half): from
    their ready poses each arm's way down goes under the other. One tucks back into its home pose
    and returns once the other has gone by, and both reach their handover poses (the
    person taking each object held out)."""
    from tcirl_drake.learning.assistance import Delivery
    controller = delivery_controller(station, seed=0)   # IK's restarts as in a fresh run
    deliveries = controller.delivery_planner
    deliveries.clearance.observe(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    stock = {i.id: i for i in station.stock}

    def delivery(object_id, arm, hand):
        return Delivery(object_id, stock[object_id].kind, arm, 0.0, hand, stock[object_id].position)
    p = controller.planner
    q = p.with_arm_at_sync(p.with_arm_at_sync(np.zeros(18), "left"), "right")
    # (a run plans these two one after the other; here both lanes start at once)
    poses = station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context()))
    lanes = [deliveries.plan_delivery(delivery(object_id, arm, hand), q, poses)
             for object_id, arm, hand in (("part_blue_hex_1", "left", "right"),
                                          ("fastener_square_1", "right", "left"))]
    assert [plan.arm for plan in lanes] == ["left", "right"] and all(plan.alone for plan in lanes)
    s = ControllerState(lanes=(Lane(tuple(lanes[0].steps)), Lane(tuple(lanes[1].steps))), q=q)
    offered = {}
    for t, s in _lanes_played(controller, s):
        for arm, lane in zip(("left", "right"), s.lanes):
            if lane.step is not None and lane.step.kind == "wait_released":
                offered.setdefault(arm, t)
        if len(offered) == 2:
            break
    assert set(offered) == {"left", "right"}, s.lanes
    tucks = [step for lane in s.lanes for step in lane.steps
             if step.kind == "move" and np.allclose(step.q, p.with_arm_at_sync(step.q, step.arm))]
    assert tucks and s.waits


def test_a_move_on_which_ik_changed_branch_is_not_smoothed_into_its_neighbours():
    """A vertical line whose IK points turn a joint by 0.1-0.2 rad each, but by 2.4 rad
    between two of them: the points before the jump are one smooth move, the jump is a
    straight move of its own (as the path check saw it; in a spline its neighbours swung
    the gripper into the next column's objects), and the points after it are one more."""
    from tcirl_drake.systems.delivery_planner import smoothed
    turns = [0.0, 0.15, 0.3, 2.7, 2.85, 3.0]
    qs = [np.r_[t, np.zeros(17)] for t in turns]
    steps = [Step("move", "right", qs[0])] + \
        [Step("move", "right", q, "fastener_hex_5", line=True) for q in qs[1:]]
    out = smoothed(steps)
    assert [(len(step.via), step.line) for step in out] == [(0, False), (1, True), (0, False),
                                                            (1, True)]
    np.testing.assert_array_equal(out[2].q, qs[3])
    assert [q[0] for q in out[1].via + out[3].via] == [0.15, 2.85]


def test_the_way_down_to_an_object_is_one_smooth_motion_on_its_vertical_line(station, controller):
    """The descent's IK points, 3 cm apart, are one move played as one spline: it is
    quicker than stopping at each point, and the TCP stays on the vertical line."""
    from tcirl_drake.learning.assistance import Delivery
    deliveries = controller.delivery_planner
    poses = station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context()))
    item = next(i for i in station.stock if i.id == "part_blue_square_1")
    p = controller.planner
    q = p.with_arm_at_sync(p.with_arm_at_sync(np.zeros(18), "left"), "right")
    q = p.solve("right", top_down(ready_point("right")), q).q
    plan = deliveries.plan_delivery(Delivery(item.id, item.kind, "right", 0.0, "right",
                                             item.position), q, poses)
    grasp = next(k for k, s in enumerate(plan.steps) if s.kind == "grasp")
    down = plan.steps[grasp - 1]
    assert down.line and len(down.via) >= 3
    start = plan.steps[grasp - 2].q
    smooth = controller._retimer.motion(start, down.q, via=down.via, smooth=True)
    stopping = controller._retimer.motion(start, down.q, via=down.via)
    assert smooth.duration < 0.7 * stopping.duration
    # the line through the IK points (each within IK's 2 mm of the object's vertical)
    x, y = np.mean([p.tcp_pose(q, "right").translation()[:2] for q in (start, *down.via, down.q)], axis=0)
    for t in np.linspace(0.0, smooth.duration, 50):
        tcp = p.tcp_pose(smooth.sample_at(t)[0], "right").translation()
        assert np.hypot(tcp[0] - x, tcp[1] - y) < 0.002
    v = np.array([smooth.sample_at(t)[1] for t in np.linspace(0.0, smooth.duration, 200)])
    assert np.all(np.abs(v) <= controller._velocity_limits * (1 + 1e-3) + 1e-6)


def _from_the_ready_poses(station):
    """A fresh controller (IK's restarts as in a fresh run) that sees the stack as it is,
    the stock, and both arms at their ready poses."""
    controller = delivery_controller(station, seed=0)
    controller.delivery_planner.clearance.observe(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    p = controller.planner
    q = p.with_arm_at_sync(p.with_arm_at_sync(np.zeros(18), "left"), "right")
    for arm in ("left", "right"):
        q = p.solve(arm, top_down(ready_point(arm)), q).q
    return controller, {i.id: i for i in station.stock}, q


@pytest.mark.parametrize("part_id, tool_id, arms, how", [
    ("part_blue_square_2", "fastener_hex_3", ("right", "right"), "one arm after the other"),
    ("part_yellow_hex_1", "fastener_hex_2", ("left", "right"), "both arms at once")])
def test_an_arm_enters_the_persons_side_only_straight_towards_its_handover_pose(
        station, part_id, tool_id, arms, how):
    """Each object goes by the arm on its receiving hand's side when it lies on that arm's
    half of the stack, else by the other arm to the middle; beyond the staging poses (the
    person's side of the desk) a gripper moves only along the line into its handover pose
    and back: the arm handing over on the far side swung its gripper 10 cm into the
    person's side, through a waiting hand (paper_4x3, before)."""
    from tcirl_drake.learning.assistance import Assistance, Delivery
    from tcirl_drake.systems.delivery_planner import STAGE_X
    controller, stock, q = _from_the_ready_poses(station)
    deliveries, p = controller.delivery_planner, controller.planner
    # the policy's arms: the right arm for both (each object goes by its hand's)
    part, tool = (Delivery(o, stock[o].kind, "right", 0.0, hand, stock[o].position)
                  for o, hand in ((part_id, "right"), (tool_id, "left")))
    planned = deliveries.plan_assistance(Assistance(0, part, tool), q, 0.0)
    assert planned.notes.failures == ()
    assert {(o, a) for _, o, a, _ in planned.notes.plans} == {(part_id, arms[0]), (tool_id, arms[1])}
    assert planned.how.split(" (")[0] == how
    for arm, lane in zip(("left", "right"), planned.lanes):
        lines = [p.tcp_pose(step.q, arm).translation()[1] for step in lane if step.kind == "offer"]
        at = q.copy()
        for step in lane:
            if step.kind != "move":
                continue
            own = np.isin(np.arange(18), p.arm_indices(arm))
            motion = controller._retimer.motion(at, np.where(own, step.q, at), via=tuple(
                np.where(own, v, at) for v in step.via), smooth=step.line)
            _, points = _tcp_path(controller, motion, arm, samples=60)
            beyond = points[:, 0] > STAGE_X + 0.015
            assert np.all(np.min(np.abs(points[beyond, 1][:, None] - lines), axis=1) < 0.02), \
                (arm, step)
            at = np.where(own, step.q, at)


def test_the_second_arm_sets_off_once_the_first_has_left_the_stack(station):
    """paper_4x3's blue hex part (on the right arm's half) and a crisscross fastener (on
    the left arm's half) cannot go both at once: the right arm, bringing the part to the
    middle, would come into the left arm waiting over the fastener. So each goes by the
    arm of its half, one after the other, and the left arm sets off as soon as the right
    arm has carried the part out of the stack, not once it is home (the person waited for
    the fastener)."""
    from tcirl_drake.learning.assistance import Assistance, Delivery
    controller, stock, q = _from_the_ready_poses(station)
    deliveries = controller.delivery_planner
    part, tool = (Delivery(o, stock[o].kind, "left", 0.0, hand, stock[o].position)
                  for o, hand in (("part_blue_hex_2", "right"), ("fastener_crisscross_1", "left")))
    planned = deliveries.plan_assistance(Assistance(0, part, tool), q, 0.0)
    assert {(o, a) for _, o, a, _ in planned.notes.plans} == {("part_blue_hex_2", "right"),
                                                              ("fastener_crisscross_1", "left")}
    assert planned.how.startswith("one arm after the other (going through the middle was refused")
    left, right = planned.lanes
    fetching = next(i for i, step in enumerate(left) if step.starts == "fastener_crisscross_1")
    wait = [step for step in left[:fetching] if step.kind == "after"]
    offer = next(i for i, step in enumerate(right) if step.kind == "offer")
    assert len(wait) == 1 and wait[0].until <= offer    # not once the right arm is home
    s = ControllerState(lanes=tuple(Lane(lane) for lane in planned.lanes), q=q)
    set_off, right_home = None, None
    for t, s in _lanes_played(controller, s):
        if set_off is None and s.lanes[0].index >= fetching and s.lanes[0].motion is not None:
            set_off = t
        if right_home is None and s.lanes[1].done:
            right_home = t
        if all(lane.done for lane in s.lanes):
            break
    assert all(lane.done for lane in s.lanes), s.lanes
    assert set_off is not None and right_home is not None and set_off < right_home


def test_an_arm_brings_both_objects_on_its_half_and_the_other_stays_free(station):
    """paper_4x3's red hex part and its fastener both lie on the right arm's half: the
    right arm brings both, the part to the middle (the person's right hand is on the left
    arm's side) and then the fastener in front of the person's left hand, and the left arm,
    which may still be holding out the step before's fastener, has nothing to do. (The left
    arm fetching the part from under the right arm waited for it to be done and home: the
    person waited for the part.) Between the two, the right arm goes from the middle
    straight on to the fastener, not by its ready pose."""
    from tcirl_drake.learning.assistance import Assistance, Delivery
    from tcirl_drake.systems.delivery_planner import FAR_SIDE
    controller, stock, q = _from_the_ready_poses(station)
    deliveries, p = controller.delivery_planner, controller.planner
    part, tool = (Delivery(o, stock[o].kind, "left", 0.0, hand, stock[o].position)
                  for o, hand in (("part_red_hex_1", "right"), ("fastener_hex_2", "left")))
    planned = deliveries.plan_assistance(Assistance(0, part, tool), q, 0.0)
    assert planned.how == "one arm after the other (both lie on the right arm's half of the stack)"
    assert [(o, a) for _, o, a, _ in planned.notes.plans] == [("part_red_hex_1", "right"),
                                                              ("fastener_hex_2", "right")]
    assert not any(step.kind == "move" for step in planned.lanes[0])
    offers = {step.object_id: p.tcp_pose(step.q, "right").translation()
              for step in planned.lanes[1] if step.kind == "offer"}
    assert offers["part_red_hex_1"] == pytest.approx(FAR_SIDE, abs=0.005)
    assert offers["fastener_hex_2"] == pytest.approx(handover_point("left"), abs=0.005)
    # from backing out of the middle straight on to the fastener, not by the ready pose
    lane = planned.lanes[1]
    released = next(i for i, step in enumerate(lane) if step.kind == "wait_released")
    grasp = next(i for i, step in enumerate(lane) if step.kind == "grasp" and i > released)
    between = [p.tcp_pose(step.q, "right").translation() for step in lane[released:grasp]
               if step.kind == "move"]
    assert between and all(np.linalg.norm(tcp - ready_point("right")) > 0.05 for tcp in between)


def test_the_next_part_waits_short_of_its_handover_pose_until_the_last_fastener_is_on(station):
    """The step after is planned once the person has set its part down, while its fastener
    is still held out or in the person's hand: the arm bringing the next part stops at its
    staging pose until the person has let go of that fastener, and then goes in. Held
    out, it stood where the hand carrying the fastener to the cell behind the handover
    pose passed (a Table III run: the forearm 5 mm into the fastener)."""
    from dataclasses import replace
    from tcirl_drake.learning.assistance import Assistance, Delivery
    controller, stock, q = _from_the_ready_poses(station)
    part, tool = (Delivery(o, stock[o].kind, "left", 0.0, hand, stock[o].position)
                  for o, hand in (("part_yellow_hex_1", "right"), ("fastener_hex_2", "left")))
    planned = controller.delivery_planner.plan_assistance(Assistance(0, part, tool), q, 0.0)
    lane = planned.lanes[0]                 # the left arm brings the part
    into = next(i for i, step in enumerate(lane) if step.kind == "offer") - 1
    assert lane[into].kind == "move"
    at = q.copy()
    at[controller.planner.arm_indices("left")] = next(
        step.q for step in reversed(lane[:into]) if step.kind == "move")[
        controller.planner.arm_indices("left")]
    s = ControllerState(lanes=(Lane(lane, index=into), Lane()), q=at, held=("part_yellow_hex_1", None),
                        part="part_yellow_hex_1", tool="fastener_hex_2")
    context = controller.CreateDefaultContext()
    for holds, other_arm_holds, goes in (((None, "fastener_square_1"), None, False),
                                         ((None, None), "fastener_square_1", False),
                                         (("fastener_hex_2", None), None, True),
                                         ((None, None), None, True)):
        controller.GetInputPort("human_holds").FixValue(context, holds)
        state = replace(s, held=("part_yellow_hex_1", other_arm_holds))
        after = controller._advance(state, 1.0, context)
        assert (after.lanes[0].motion is not None) == goes, (holds, other_arm_holds)


def test_a_fastener_waits_short_of_its_handover_pose_while_the_step_before_is_in_hand(station):
    """With the step fetched ahead, the arm bringing its fastener stops at the staging pose
    while the person still holds the part or fastener of the step before (the one planned
    before it), or the other arm holds one out: the hand carrying that fastener from
    where it took it, in front of that hand, to its part passed through the forearm (a
    Table III run: 1.3 mm). Any other object the tracker sees near a palm (a fastener
    already on its part, under a still palm) does not hold it back. One the person has
    already taken from the staging pose is let go of there: the arm does not go on into
    the pose, where the hand is."""
    from dataclasses import replace
    from tcirl_drake.learning.assistance import Assistance, Delivery
    controller, stock, q = _from_the_ready_poses(station)
    part, tool = (Delivery(o, stock[o].kind, "left", 0.0, hand, stock[o].position)
                  for o, hand in (("part_yellow_hex_1", "right"), ("fastener_hex_2", "left")))
    planned = controller.delivery_planner.plan_assistance(Assistance(0, part, tool), q, 0.0)
    k = next(k for k, lane in enumerate(planned.lanes)
             if any(step.kind == "offer" and step.object_id == "fastener_hex_2" for step in lane))
    arm = ("left", "right")[k]
    lane = planned.lanes[k]
    into = next(i for i, step in enumerate(lane) if step.kind == "offer"
                and step.object_id == "fastener_hex_2") - 1
    assert lane[into].kind == "move"
    at = q.copy()
    at[controller.planner.arm_indices(arm)] = next(
        step.q for step in reversed(lane[:into]) if step.kind == "move")[
        controller.planner.arm_indices(arm)]
    lanes = [Lane(), Lane()]
    lanes[k] = Lane(lane, index=into)
    held = [None, None]
    held[k] = "fastener_hex_2"
    s = ControllerState(lanes=tuple(lanes), q=at, held=tuple(held), part="part_yellow_hex_1",
                        tool="fastener_hex_2", before=("part_red_hex_2", "fastener_hex_5"))
    context = controller.CreateDefaultContext()
    for holds, other_arm_holds, goes in ((("fastener_hex_5", None), None, False),
                                         ((None, "part_red_hex_2"), None, False),
                                         ((None, None), "fastener_hex_5", False),
                                         (("fastener_square_1", None), None, True),
                                         ((None, "part_yellow_hex_1"), None, True),
                                         ((None, None), None, True)):
        controller.GetInputPort("human_holds").FixValue(context, holds)
        other = list(held)
        other[1 - k] = other_arm_holds
        after = controller._advance(replace(s, held=tuple(other)), 1.0, context)
        assert (after.lanes[k].motion is not None) == goes, (holds, other_arm_holds)
    # taken from the staging pose: held out there, not carried on into the pose
    controller.GetInputPort("human_holds").FixValue(
        context, ("fastener_hex_2", None) if arm == "right" else (None, "fastener_hex_2"))
    after = controller._advance(s, 1.0, context)
    assert after.lanes[k].motion is None and after.lanes[k].index > into + 1
    assert after.offers[k] is not None and after.offers[k].object_id == "fastener_hex_2"
    assert np.allclose(after.q, at)


def test_an_object_its_hands_arm_cannot_reach_is_held_out_in_the_middle_by_the_other(station):
    """fastener_crisscross_5, at the left end of paper_4x3's stack, for the person's left
    hand: the right arm cannot reach it, so the left arm brings it, and holds it out in
    the middle of the desk. In front of the left hand the pose is on another IK branch,
    and the swing there carried the wrist to x = 0.34 m, through the hand waiting with the
    part (a Table III run). No elbow, wrist or gripper goes beyond PERSON_SIDE_X but on
    the straight line into a handover pose."""
    from tcirl_drake.learning.assistance import Assistance, Delivery
    from tcirl_drake.systems.delivery_planner import PERSON_SIDE_X, STAGE_X
    controller, stock, q = _from_the_ready_poses(station)
    deliveries, p = controller.delivery_planner, controller.planner
    part, tool = (Delivery(o, stock[o].kind, "left", 0.0, hand, stock[o].position)
                  for o, hand in (("part_red_crisscross_2", "right"), ("fastener_crisscross_5", "left")))
    planned = deliveries.plan_assistance(Assistance(0, part, tool), q, 0.0)
    assert planned.notes.failures == ()
    assert ("fastener_crisscross_5", "left") in {(o, a) for _, o, a, _ in planned.notes.plans}
    offer = next(step for step in planned.lanes[0] if step.kind == "offer"
                 and step.object_id == "fastener_crisscross_5")
    assert p.tcp_pose(offer.q, "left").translation() == pytest.approx(
        handover_point("left", "left"), abs=0.005)
    assert abs(handover_point("left", "left")[1]) < abs(handover_point("left")[1]) - 0.1
    lines = {handover_point("right")[1], handover_point("left", "left")[1]}
    at = q.copy()
    own = np.isin(np.arange(18), p.arm_indices("left"))
    for step in planned.lanes[0]:
        if step.kind != "move":
            continue
        motion = controller._retimer.motion(at, np.where(own, step.q, at), via=tuple(
            np.where(own, v, at) for v in step.via), smooth=step.line)
        for tau in np.linspace(0.0, motion.duration, 60):
            x = motion.sample_at(tau)[0]
            tcp = p.tcp_pose(x, "left").translation()
            if tcp[0] > STAGE_X + 0.015:
                assert min(abs(tcp[1] - y) for y in lines) < 0.02, (step, tcp)
            elif not step.line:
                assert p.farthest_forward(x, "left") <= PERSON_SIDE_X + 0.01, step
        at = np.where(own, step.q, at)


def _controller_alone(station, fetch_ahead=False):
    """The delivery controller alone in a Simulator, its inputs fixed: the YuMi at its
    default state, every object on its slot, the person holding nothing (set ``command``).
    (controller, simulator, context, stock by id)."""
    from pydrake.systems.analysis import Simulator
    controller = delivery_controller(station, seed=0, fetch_ahead=fetch_ahead)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(station.create_context())
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    controller.GetInputPort("robot_state").FixValue(context, plant.GetPositionsAndVelocities(
        plant_context, plant.GetModelInstanceByName("yumi")))
    controller.GetInputPort("body_poses").FixValue(
        context, plant.get_body_poses_output_port().Eval(plant_context))
    controller.GetInputPort("human_holds").FixValue(context, (None, None))
    return controller, simulator, context, {i.id: i for i in station.stock}


def _person_holds(station, controller, context, held):
    """The person holds ``held`` (left hand, right hand): the tracker says so, and
    ``body_poses`` has each of those objects up in the air on the person's side, not on its
    slot (the arms stop for what the person holds)."""
    from pydrake.math import RigidTransform
    plant = station.plant
    poses = list(plant.get_body_poses_output_port().Eval(
        plant.GetMyContextFromRoot(station.create_context())))
    for k, object_id in enumerate(held):
        if object_id is not None:
            model = plant.GetModelInstanceByName(object_id)
            body = plant.get_body(plant.GetBodyIndices(model)[0])
            poses[body.index()] = RigidTransform([1.2, 0.3 - 0.6 * k, 1.0])
    controller.GetInputPort("body_poses").FixValue(context, poses)
    controller.GetInputPort("human_holds").FixValue(context, tuple(held))


def _delivery_of(stock):
    from tcirl_drake.learning.assistance import Delivery

    def delivery(object_id, hand):        # the arm is the planner's choice (its hand's)
        item = stock[object_id]
        return Delivery(object_id, item.kind, "right", 0.0, hand, item.position)
    return delivery


@pytest.mark.parametrize("handing_over", ["left", "right"])
def test_a_step_notes_how_it_goes_and_what_holds_back_the_arm_that_brings_the_part(
        station, handing_over):
    """The controller plans cell 10 while one arm still holds cell 11's fastener out:
    part_blue_hex_2 for the right hand, fastener_hex_5 for the left. Through the middle,
    the right arm would bring the part past the left arm waiting over fastener_hex_5's
    slot, in the middle of the stack, which the plan refuses; so the objects go one after
    the other, both by the right arm, on whose half they lie (fastener_hex_5 on the middle
    line). The step's note says so, and what holds that arm back: the fastener it still
    has to hand over; the left arm still handing over holds nothing back (the run report
    prints the note)."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.dual_arm_controller import Offer
    controller, _, context, stock = _controller_alone(station)
    controller.delivery_planner.clearance.observe(controller.GetInputPort("body_poses").Eval(context))
    _, _, q = _from_the_ready_poses(station)
    delivery = _delivery_of(stock)
    held, k = "fastener_square_1", ("left", "right").index(handing_over)
    hold_out = (Step("offer", handing_over, q, held), Step("wait_released", handing_over, q, held),
                Step("move", handing_over, q))
    s = ControllerState(lanes=(Lane(hold_out), Lane()) if k == 0 else (Lane(), Lane(hold_out)),
                        q=q, held=(held, None) if k == 0 else (None, held),
                        offers=(Offer(held), None) if k == 0 else (None, Offer(held)))
    s = controller._plan(s, Assistance(10, delivery("part_blue_hex_2", "right"),
                                       delivery("fastener_hex_5", "left")), 3.0, context)
    ((t, location, how),) = s.notes.steps
    assert (t, location) == (3.0, 10)
    assert ("part_blue_hex_2", "right") in {(o, a) for _, o, a, _ in s.notes.plans}
    assert how.startswith("one arm after the other (going through the middle was refused: "
                          "the right arm ")
    if handing_over == "right":
        assert how.endswith("; the right arm, which brings the part, still had "
                            "fastener_square_1 to hand over")
    else:
        assert how.endswith(")") and "brings the part" not in how and "once that" not in how


def _grasped_above_its_slot(controller, stock, object_id, q, arm):
    """The TCP of ``arm`` at q right above the object's slot, at grasp height."""
    from tcirl_drake.workcell.station import GRASP_TCP_HEIGHT
    tcp = controller.planner.tcp_pose(q, arm).translation()
    x, y, z = stock[object_id].position
    np.testing.assert_allclose(tcp[:2], (x, y), atol=0.005)
    assert abs(tcp[2] - (z + GRASP_TCP_HEIGHT)) < 0.02


def test_the_controller_alone_drives_the_moving_arm_and_names_what_each_gripper_holds(station):
    """The controller alone with fixed inputs, asked for one step's two deliveries:
    ``desired_state`` (actuator order) moves only the actuators of an arm that is moving,
    and ``grasp`` names each object from the moment its gripper closes on it at its slot
    (the person takes each object held out). The actuators are the right arm's, then the
    left's; the planner says which arm takes which object."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, stock = _controller_alone(station)
    delivery = _delivery_of(stock)
    plant = station.plant
    names = [plant.get_joint_actuator(i).joint().name()
             for i in plant.GetJointActuatorIndices(plant.GetModelInstanceByName("yumi"))]
    left = np.array([n.endswith("_l") or n.startswith("gripper_l") for n in names])
    assert left.sum() == 9 and (~left).sum() == 9
    part, tool = "part_blue_square_1", "fastener_square_1"
    controller.GetInputPort("command").FixValue(context, PolicyCommand((), 11, Assistance(
        11, delivery(part, "right"), delivery(tool, "left"))))
    desired, grasp = controller.GetOutputPort("desired_state"), controller.GetOutputPort("grasp")
    q_before, taken, grasped, moved, t = desired.Eval(context)[:18].copy(), set(), {}, set(), 0.0
    while t < 40.0 and len(taken) < 2:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        q = desired.Eval(context)[:18]
        moving = [lane.motion is not None for lane in s.lanes]
        for k, side in enumerate((left, ~left)):
            if not moving[k]:                       # an arm standing still keeps its targets
                np.testing.assert_allclose(q[side], q_before[side], atol=1e-9)
            elif np.abs(q[side] - q_before[side]).max() > 1e-6:
                moved.add(k)
        q_before = q.copy()
        assert grasp.Eval(context) == s.held
        for k, arm in enumerate(("left", "right")):
            if s.held[k] is not None and s.held[k] not in grasped:
                grasped[s.held[k]] = arm
                _grasped_above_its_slot(controller, stock, s.held[k], s.q, arm)
        taken |= {o.object_id for o in s.offers if o is not None}
        _person_holds(station, controller, context,
                      tuple(o if o in taken else None for o in (tool, part)))
    assert set(grasped) == {part, tool}
    assert moved == {("left", "right").index(arm) for arm in grasped.values()}


def test_an_arm_does_not_close_on_an_object_moved_off_its_slot_since_the_plan(station):
    """The controller alone, asked for the step for cell 11; once both arms have set off,
    the part is slid 5 cm along the desk (someone took it and set it down). Its arm reaches
    the slot and does not close: ``grasp`` never names the part, the miss is noted with how
    far the part lay from between the fingers, and the arms put back what they hold and go
    home holding nothing."""
    from pydrake.math import RigidTransform
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, stock = _controller_alone(station)
    delivery = _delivery_of(stock)
    part, tool = "part_blue_square_1", "fastener_square_1"
    command = controller.GetInputPort("command")
    command.FixValue(context, PolicyCommand((), 11, Assistance(
        11, delivery(part, "right"), delivery(tool, "left"))))
    plant = station.plant
    poses = list(controller.GetInputPort("body_poses").Eval(context))
    body = plant.get_body(plant.GetBodyIndices(plant.GetModelInstanceByName(part))[0])
    moved = RigidTransform(poses[body.index()].rotation(),
                           poses[body.index()].translation() + [0.0, 0.05, 0.0])
    named, t, s = set(), 0.0, None
    while t < 40.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        if t == 0.2:
            poses[body.index()] = moved
            controller.GetInputPort("body_poses").FixValue(context, poses)
        named |= set(controller.GetOutputPort("grasp").Eval(context))
        if s.notes.missed:
            command.FixValue(context, PolicyCommand((), None))    # the policy now waits
            if not s.returning and all(lane.done for lane in s.lanes):
                break
    assert part not in named
    assert [(object_id, arm) for _, object_id, arm, _ in s.notes.missed] == [(part, "right")]
    assert abs(s.notes.missed[0][3] - 0.05) < 0.03
    assert s.held == (None, None) and all(lane.done for lane in s.lanes)


def test_an_arm_holds_an_object_out_only_once_the_hand_that_takes_it_is_back_at_rest(station):
    """The controller alone, asked for the step for cell 11 (the part to the right hand,
    the fastener to the left). The person's right palm stands 12 cm from where it rests,
    over the grid: the fastener is held out (the left hand takes it), the part waits at
    its staging pose short of the handover pose. Once the palm is back where it rests,
    the part is held out."""
    from pydrake.math import RigidTransform
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.delivery_planner import STAGE_X
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, stock = _controller_alone(station)
    delivery = _delivery_of(stock)
    part, tool = "part_blue_square_1", "fastener_square_1"
    controller.GetInputPort("command").FixValue(context, PolicyCommand((), 11, Assistance(
        11, delivery(part, "right"), delivery(tool, "left"))))
    poses = list(controller.GetInputPort("body_poses").Eval(context))
    palm = station.plant.GetBodyByName("right_hand").index()
    rest = poses[palm]
    poses[palm] = RigidTransform(rest.rotation(), rest.translation() + [-0.12, -0.05, 0.0])
    controller.GetInputPort("body_poses").FixValue(context, poses)

    def offered():
        s = context.get_abstract_state(0).get_value()
        return {o.object_id for o in s.offers if o is not None}, s
    t = 0.0
    while t < 20.0 and tool not in offered()[0]:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
    # the left hand takes the fastener (up on the person's side, out of the arms' way)
    controller.GetInputPort("human_holds").FixValue(context, (tool, None))
    body = station.plant.GetBodyIndices(station.plant.GetModelInstanceByName(tool))[0]
    poses[body] = RigidTransform([1.2, 0.3, 1.0])
    controller.GetInputPort("body_poses").FixValue(context, poses)
    t += 4.0
    simulator.AdvanceTo(t)                       # the part's arm has long been at its staging pose
    held_out, s = offered()
    assert not held_out and s.held.count(part) == 1
    k = ("left", "right").index(next(a for _, o, a, _ in s.notes.plans if o == part))
    lane = s.lanes[k]
    assert lane.motion is None and lane.steps[lane.index + 1].kind == "offer"
    tcp = controller.planner.tcp_pose(s.q, ("left", "right")[k]).translation()
    assert abs(tcp[0] - STAGE_X) < 0.01
    poses[palm] = rest                           # the hand is back
    controller.GetInputPort("body_poses").FixValue(context, poses)
    back = t
    while t < back + 3.0 and part not in offered()[0]:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
    assert part in offered()[0]


def test_what_was_fetched_ahead_for_a_refuted_prediction_goes_back_to_its_slots(station):
    """The controller alone in a Simulator, its inputs fixed: it delivers the step for
    cell 11 (the person taking each object as it is held out), fetches the step after
    (cell 10) ahead, and, as it holds the first of those out, sees the person place at 8
    instead: it counts the prediction refuted, puts what it holds back on its slot and
    lets go, and picks nothing more."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, stock = _controller_alone(station, fetch_ahead=True)
    delivery = _delivery_of(stock)
    first_ids, ahead_ids = ("fastener_square_1", "part_blue_square_1"), \
        ("fastener_square_2", "part_blue_square_2")              # (left hand, right hand)
    command = controller.GetInputPort("command")
    command.FixValue(context, PolicyCommand((), 11, Assistance(
        11, delivery(first_ids[1], "right"), delivery(first_ids[0], "left")), ahead=Assistance(
        10, delivery(ahead_ids[1], "right"), delivery(ahead_ids[0], "left"))))
    refuted_at, taken, picked, released, previous, t = None, {}, set(), {}, (None, None), 0.0
    while t < 60.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        offered = {o.object_id for o in s.offers if o is not None}
        if refuted_at is None and offered & set(ahead_ids):
            refuted_at = t                      # the person places at 8, not at 11
            command.FixValue(context, PolicyCommand((8,), None))
        # the person takes each object of the first step as soon as it is held out, and
        # has put it down 1.5 s later (the next step's part is held out only then)
        taken.update({o: t for o in offered & set(first_ids) if o not in taken})
        _person_holds(station, controller, context,
                      tuple(o if o in taken and t < taken[o] + 1.5 else None for o in first_ids))
        picked |= {o for o in s.held if o is not None}
        for k, arm in enumerate(("left", "right")):
            if refuted_at is not None and previous[k] in ahead_ids and s.held[k] is None:
                released[previous[k]] = (s.q.copy(), arm)
        previous = s.held
        if released and all(lane.done for lane in s.lanes):
            break
    assert set(taken) == set(first_ids) and refuted_at is not None
    assert [(location, held) for _, location, held in s.aheads] == [(10, False)]
    assert s.held == (None, None) and controller.GetOutputPort("grasp").Eval(context) == (None, None)
    # what had been picked ahead went back: let go of right above its slot, at grasp height
    assert set(released) == picked & set(ahead_ids) != set()
    for object_id, (q, arm) in released.items():
        _grasped_above_its_slot(controller, stock, object_id, q, arm)



def _moving_past(station, poses, in_the_way):
    """The controller alone, its left arm moving from the ready pose to a handover pose,
    halfway along its TCP's path ``in_the_way``: part_blue_square_1 lying there ("part")
    or in the person's hand ("held part"), or the person's left palm ("palm").
    Returns (controller, simulator, context, body_poses, the motion)."""
    from pydrake.math import RigidTransform
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, _ = _controller_alone(station)
    _, ready, _, handover, _ = poses
    motion = controller._retimer.motion(ready, handover)
    ts, points = _tcp_path(controller, motion, "left")
    body_poses = list(controller.GetInputPort("body_poses").Eval(context))
    if in_the_way == "palm":
        body = station.plant.GetBodyByName("left_hand")
    else:
        body = station.plant.GetBodyByName("part_blue_square",
                                           station.plant.GetModelInstanceByName("part_blue_square_1"))
    body_poses[body.index()] = RigidTransform(points[len(points) // 2])
    controller.GetInputPort("body_poses").FixValue(context, body_poses)
    controller.GetInputPort("command").FixValue(context, PolicyCommand((), None))
    controller.GetInputPort("human_holds").FixValue(
        context, ("part_blue_square_1", None) if in_the_way == "held part" else (None, None))
    simulator.Initialize()
    context.SetAbstractState(0, ControllerState(
        handled=(), lanes=(Lane((Step("move", "left", handover),), motion=motion), Lane()),
        q=ready, progress_t=context.get_time()))
    return controller, simulator, context, body_poses, motion


def _closest_approach(controller, simulator, context, until, what):
    """Run the controller alone until ``until``; the nearest its arms came to ``what``
    (object ids; the palms are always measured), and its last state."""
    nearest, t = np.inf, context.get_time()
    while t < until:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        q, _ = controller._reference(s, tuple(lane.progress for lane in s.lanes))
        controller._clearance.observe(controller.GetInputPort("body_poses").Eval(context))
        nearest = min(nearest, controller._clearance.robot_to(q, what).signed)
    return nearest, context.get_abstract_state(0).get_value()


def test_the_arms_stop_short_of_what_the_person_holds_and_go_on_when_it_has_moved(station, poses):
    part = ["part_blue_square_1"]
    # lying there, nobody holding it: the plan's business, not the stop's (it goes through)
    run = _moving_past(station, poses, "part")
    nearest, s = _closest_approach(*run[:3], until=run[4].duration + 0.5, what=part)
    assert nearest < 0.0 and s.lanes[0].done and run[0].stops(run[2]) == ()

    # in the person's hand: both motions stop short of it, for as long as it stays
    controller, simulator, context, body_poses, motion = run = \
        _moving_past(station, poses, "held part")
    nearest, s = _closest_approach(controller, simulator, context, motion.duration + 2.0, part)
    assert STOP_DISTANCE - 0.005 < nearest < 0.1 and not s.lanes[0].done and s.rate == 0.0
    (since, what, lasted), = controller.stops(context)
    assert what == "part_blue_square_1" and lasted > 1.5
    # the hand moves on: the motion goes on to its end, and the stop is kept
    original = station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context()))
    controller.GetInputPort("body_poses").FixValue(context, original)
    _, s = _closest_approach(controller, simulator, context, context.get_time() + motion.duration + 1.0,
                             part)                    # slower near the palm at rest
    assert s.lanes[0].done and s.stopped is None
    assert [(w, round(d, 1)) for _, w, d in controller.stops(context)] == \
        [("part_blue_square_1", round(lasted, 1))]


def test_the_arms_stop_short_of_the_persons_palm(station, poses):
    controller, simulator, context, _, motion = _moving_past(station, poses, "palm")
    nearest, s = _closest_approach(controller, simulator, context, motion.duration + 1.0, [])
    assert STOP_DISTANCE - 0.005 < nearest < 0.1 and not s.lanes[0].done and s.rate == 0.0
    assert s.stopped[1] == "the person's left hand"


def _the_step_for_cell_11(station):
    """The controller alone, commanded to deliver part_red_square_1 to the right hand and
    fastener_square_1 to the left for cell 11 (through the middle, the part first).
    (controller, simulator, context, its command port, a Delivery maker)."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, stock = _controller_alone(station)
    delivery = _delivery_of(stock)
    command = controller.GetInputPort("command")
    command.FixValue(context, PolicyCommand((), 11, Assistance(
        11, delivery("part_red_square_1", "right"), delivery("fastener_square_1", "left"))))
    return controller, simulator, context, command, delivery


@pytest.mark.parametrize("cell", [11, 8])
def test_the_part_set_down_before_its_fastener_comes_does_not_stop_the_fastener(station, cell):
    """The controller alone: the step for cell 11 goes through the middle, the part first.
    The person takes the part and sets it down before the fastener is held out, on cell
    11 or on another cell (8): the observed placements change, but to what this step was
    for or to its part placed elsewhere, which the fastener fits all the same, so the
    fastener still comes and nothing is put back."""
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, command, _ = _the_step_for_cell_11(station)
    part, tool = "part_red_square_1", "fastener_square_1"
    taken, placed_at, returning, t = set(), None, False, 0.0
    while t < 40.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        returning |= s.returning
        taken |= {o.object_id for o in s.offers if o is not None}
        if placed_at is None and part in taken and part not in s.held:
            placed_at = t                          # the part lies on cell 11 now
            command.FixValue(context, PolicyCommand((cell,), None))
        _person_holds(station, controller, context, (
            tool if tool in taken else None, part if part in taken and placed_at is None else None))
        if tool in taken and s.held == (None, None) and all(lane.done for lane in s.lanes):
            break
    assert placed_at is not None and tool in taken, s.lanes
    assert not returning and not s.notes.failures


def test_the_next_step_sets_off_once_its_placement_is_seen_while_the_fastener_is_held_out(
        station):
    """The controller alone: the step for cell 11, the part first (both by the right arm,
    the left arm being unable to take the fastener without a swing into the person's
    side). The person takes the part and sets it down on cell 11 while the fastener is
    still on its way; the policy then asks for cell 10, its part on the left arm's half.
    The left arm sets off for it while the right arm still holds cell 11's fastener out
    (before, the next step waited until the person had taken it); once the person has
    taken that fastener and put it on, both of cell 10's objects are held out."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.policy import PolicyCommand
    controller, simulator, context, command, delivery = _the_step_for_cell_11(station)
    part, tool = "part_red_square_1", "fastener_square_1"
    next_part, next_tool = "part_yellow_square_1", "fastener_square_5"
    taken, placed_at, set_off_with_tool_out, tool_taken_at, t = set(), None, False, None, 0.0
    while t < 60.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        offered = {o.object_id for o in s.offers if o is not None}
        taken |= offered - {tool}
        if placed_at is None and part in taken and part not in s.held:
            placed_at = t                          # the part lies on cell 11 now
            command.FixValue(context, PolicyCommand((11,), 10, Assistance(
                10, delivery(next_part, "right"), delivery(next_tool, "left"))))
        set_off_with_tool_out |= s.held[1] == tool and next_part in (s.targets[0], s.held[0])
        if set_off_with_tool_out or (placed_at is not None and t > placed_at + 20.0):
            taken |= offered & {tool}             # only now the person takes the fastener
        if tool in taken and tool_taken_at is None:
            tool_taken_at = t                     # and puts it on 1.5 s later
        _person_holds(station, controller, context, (
            next_tool if next_tool in taken else
            tool if tool in taken and t < tool_taken_at + 1.5 else None,
            next_part if next_part in taken else
            part if part in taken and placed_at is None else None))
        if {next_part, next_tool} <= taken:
            break
    assert placed_at is not None and set_off_with_tool_out, (s.notes.steps, s.notes.plans)
    assert {tool, next_part, next_tool} <= taken and not s.returning and not s.notes.failures


@pytest.mark.parametrize("other_still_hands_over", [True, False])
def test_fetching_ahead_an_arm_waits_to_cross_to_the_half_of_an_arm_still_handing_over(
        station, other_still_hands_over):
    """The next step queued behind the one under way (fetching ahead): the left arm's next
    object lies on the right arm's half. While the right arm still holds its object out
    (its lane has more than moves home), the left arm's new steps wait for the right
    arm's lane to be done, and the right arm's waits for the left are counted past that
    wait; with only moves left it sets off at once. (Planned with the other arm at the
    end of its lane, the two met on the way: each waited for the other for ever.)"""
    from tcirl_drake.systems.delivery_planner import PlanNotes, Planned, Step
    from tcirl_drake.systems.dual_arm_controller import ControllerState, Lane
    controller, _, q = _from_the_ready_poses(station)
    p = controller.planner
    over = p.solve("left", top_down((0.01, -0.055, 0.05)), q).q       # the right arm's half
    home = Step("move", "right", q)
    rest = (Step("offer", "right", q, "part_red_square_1"), Step("wait_released", "right", q),
            home) if other_still_hands_over else (home,)
    s = ControllerState(lanes=(Lane(), Lane(rest)), q=q)
    left = (Step("move", "left", over), Step("grasp", "left", over, "part_blue_hex_2"))
    right = (Step("after", "right", until=2), Step("move", "right", q))
    lanes = controller._run(s, Planned((left, right), PlanNotes())).lanes
    if other_still_hands_over:
        assert lanes[0].steps == (Step("after", "left", until=len(rest)),) + left
        assert lanes[1].steps == rest + (Step("after", "right", until=3), right[1])
    else:
        assert lanes[0].steps == left
        assert lanes[1].steps == rest + right


@pytest.mark.parametrize("person_busy", [False, True])
def test_what_the_person_leaves_held_out_goes_back_and_the_arms_make_room_at_the_stack(
        station, person_busy):
    """The controller alone, asked for the step for cell 11 (part_red_square_1 to the
    right hand, fastener_square_1 to the left). The person takes neither, hands empty. With
    both palms still (the person refused the part and waits for the arms to clear the way
    to the stack), DECLINED_AFTER_S after an object is held out the arms put back what they
    hold, on its slot, and go home tucked back, clear of the stack; nothing is fetched
    again for that state until the person has held something (of their own) and put it
    down, and the next placement is served. With a palm moving once an object is held out
    (the person busy with something else), the objects stay held out."""
    from tcirl_drake.learning.assistance import Assistance
    from tcirl_drake.systems.dual_arm_controller import DECLINED_AFTER_S
    from tcirl_drake.systems.policy import PolicyCommand
    from pydrake.math import RigidTransform
    controller, simulator, context, command, delivery = _the_step_for_cell_11(station)
    plant = station.plant
    still = list(plant.get_body_poses_output_port().Eval(
        plant.GetMyContextFromRoot(station.create_context())))
    palm = plant.GetBodyByName("right_hand").index()
    held_out_at, t = None, 0.0
    while t < 40.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        if held_out_at is None and any(s.offers):
            held_out_at = t
        poses = list(still)
        if person_busy and held_out_at is not None:   # the right palm to and fro, 5 cm
            poses[palm] = RigidTransform(still[palm].translation() + [0, 0.05 * np.sin(3 * t), 0])
        controller.GetInputPort("body_poses").FixValue(context, poses)
        if s.declines and all(lane.done for lane in s.lanes) or \
                person_busy and held_out_at is not None and t > held_out_at + 3 * DECLINED_AFTER_S:
            break
    assert held_out_at is not None
    if person_busy:
        assert not s.declines and not s.returning and any(s.offers)
        return
    declined = {object_id for _, object_id in s.declines}
    assert declined and declined <= {"part_red_square_1", "fastener_square_1"}
    assert min(at for at, _ in s.declines) >= held_out_at + DECLINED_AFTER_S - 0.05
    returned = {object_id for _, object_id, _ in s.notes.returned}
    assert declined <= returned and s.held == (None, None)     # (the fastener: not yet picked)
    assert all(controller.delivery_planner.at_sync(s.q, arm) for arm in ("left", "right"))
    def started():
        return len(context.get_abstract_state(0).get_value().notes.started)
    before = started()
    simulator.AdvanceTo(t + 3.0)                 # the same state: nothing fetched again
    _person_holds(station, controller, context, ("fastener_square_2", None))
    simulator.AdvanceTo(t + 4.0)                 # nor while the person fetches something
    assert started() == before
    _person_holds(station, controller, context, (None, None))
    simulator.AdvanceTo(t + 7.0)                 # and has put it down: served again,
    assert started() > before                    # each arm first back to its ready pose
    s = context.get_abstract_state(0).get_value()
    for k, arm in enumerate(("left", "right")):
        moves = [step for step in s.lanes[k].steps if step.kind == "move"]
        assert not moves or controller.delivery_planner.at_ready(moves[0].q, arm)
    before = started()
    command.FixValue(context, PolicyCommand((8,), 10, Assistance(
        10, delivery("part_red_square_2", "right"), delivery("fastener_square_2", "left"))))
    simulator.AdvanceTo(t + 14.0)                # the person placed at 8: the next step
    assert started() > before


def test_an_object_goes_back_to_its_own_slot_whatever_the_lane_has_done():
    """After an abort an arm puts back what it holds where that object came from: from
    the step carrying it, though the lane was planned with it already in the gripper
    (fetched ahead, the plan queued behind an ``after``: it went home tucked back with
    the fastener and pressed it into the robot's body), and not where an object the lane
    handled before it came from."""
    from tcirl_drake.systems.dual_arm_controller import _back_for
    own, earlier = (np.zeros(18), np.ones(18)), (np.full(18, 2.0), np.full(18, 3.0))
    queued = Lane((Step("after", "left", until=2), Step("move", "left", np.zeros(18), "fastener_square_4",
                                                         back=own),
                   Step("offer", "left", np.zeros(18), "fastener_square_4", back=own)))
    assert _back_for(queued, "left", "fastener_square_4") == own
    done = Lane((Step("grasp", "left", np.zeros(18), "fastener_square_1", back=earlier),
                 Step("move", "left", np.zeros(18), "fastener_square_1", back=earlier),
                 Step("after", "left", until=2), Step("move", "left", np.zeros(18), "fastener_square_4",
                                                      back=own)), index=2)
    assert _back_for(done, "left", "fastener_square_4") == own
    assert _back_for(done, "left", None) == earlier     # nothing held: as before
