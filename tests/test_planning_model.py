"""The PlanningModel (Drake's SceneGraphCollisionChecker on the workcell) and the
controller's use of it, on the real station geometry."""

import numpy as np
import pytest

from pydrake.math import RigidTransform

from tcirl_drake.learning.assistance import Assistance, Delivery
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.station import GRASP_TCP_HEIGHT, YUMI_POSE, build_station, grasp_offset
from tcirl_drake.systems.arm_planner import ArmPlanner, top_down
from tcirl_drake.systems.delivery_planner import (FAR_SIDE, DeliveryPlanner, handover_point,
                                                  ready_point)
from tcirl_drake.systems.dual_arm_controller import DualArmController, Lane
from tcirl_drake.systems.planning_model import MIN_CLEARANCE, Clearance, PlanningModel
from tcirl_drake.systems.scene import SceneIndex

PAPER_4X3 = "scenarios/paper_4x3.yaml"


@pytest.fixture(scope="module")
def station():
    return build_station(load_scenario(PAPER_4X3))


def planning_model(station, model=PlanningModel) -> PlanningModel:
    scene = SceneIndex.of(station.plant, station.stock)
    return model(station.directives, station.stock,
                         {o: grasp_offset("robot_left", info) for o, info in scene.objects.items()},
                         scene.object_bodies)


@pytest.fixture(scope="module")
def clearance(station):
    checker = planning_model(station)
    context = station.create_context()
    checker.observe(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(context)))
    return checker


# A planner per test: its random IK restarts then do not depend on which tests ran before.
@pytest.fixture
def planner(clearance):
    return ArmPlanner(YUMI_POSE, model=clearance)


@pytest.fixture
def at_ready(planner):
    q = planner.with_arm_at_sync(planner.with_arm_at_sync(np.zeros(18), "left"), "right")
    return planner.solve("left", top_down(ready_point("left")), q).q


def _fingers_as_commanded(deliveries, q, step):
    """q with the moving arm's fingers as the step commands them from its start."""
    q = q.copy()
    q[deliveries.finger_indices(step.arm)] = step.fingers
    return q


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
    # carried low over the neighbouring slot, the fastener goes through the neighbour
    nx, ny, _ = _slot(station, "fastener_hex_3")
    over = planner.solve("left", top_down((nx, ny, GRASP_TCP_HEIGHT + 0.02)), lifted).q
    swept = clearance.along(lifted, over, "left", held="fastener_hex_2")
    assert swept.distance < 0 and swept.what == "fastener_hex_3"
    # the carried fastener, 1.5 cm below the fingertips, comes closer than the fingers
    empty = clearance.along(lifted, over, "left", ignore=frozenset({"fastener_hex_2"}))
    assert swept.distance < empty.distance - 0.005


def test_every_segment_of_a_planned_delivery_keeps_its_clearance(station, clearance, planner,
                                                                 at_ready):
    deliveries = DeliveryPlanner(planner, {"fastener_hex_2": GRASP_TCP_HEIGHT}, clearance=clearance)
    kind = next(i.kind for i in station.stock if i.id == "fastener_hex_2")
    fastener = Delivery("fastener_hex_2", kind, "left", 0.0, "left", _slot(station, "fastener_hex_2"))
    planned = deliveries.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert planned.notes.failures == () and planned.notes.tight == ()
    q = at_ready
    for step in planned.steps:
        if step.kind == "move":
            held = step.object_id or None
            q = _fingers_as_commanded(deliveries, q, step)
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
    controller = DeliveryPlanner(planner, {"fastener_hex_2": GRASP_TCP_HEIGHT}, clearance=clearance)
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
    from tcirl_drake.systems.delivery_planner import TRANSIT_HEIGHT
    from tcirl_drake.systems.dual_arm_controller import ControllerState
    deliveries = DeliveryPlanner(planner, {"fastener_crisscross_3": GRASP_TCP_HEIGHT}, clearance=clearance)
    controller = DualArmController(station.plant, deliveries)
    kind = next(i.kind for i in station.stock if i.id == "fastener_crisscross_3")
    fastener = Delivery("fastener_crisscross_3", kind, "left", 0.0, "right", _slot(station, "fastener_crisscross_3"))
    steps, right = deliveries.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0).lanes
    k = [s.kind for s in steps].index("grasp") - 1            # the last move down
    before = steps[k - 1].q
    motion = controller._retimer.motion(before, steps[k].q)
    t = 10.0 + motion.duration / 2
    s = ControllerState(lanes=(Lane(steps, k, motion, motion.duration / 2), Lane(right)),
                        q=before, progress_t=t)
    aborted = controller._abort(s, t)
    now = motion.sample_at(motion.duration / 2)[0]
    arm = planner.arm_indices("left")
    np.testing.assert_array_equal(aborted.q[arm], now[arm])  # no jump back to the move's start
    steps = aborted.lanes[0].steps
    first = steps[0]
    # the right arm, which has not set off, stays where it is
    assert first.kind == "move" and first.arm == "left" and aborted.lanes[1].steps == ()
    assert planner.tcp_pose(first.q, "left").translation()[2] > TRANSIT_HEIGHT - 0.005
    q = now
    for step in steps:
        assert step.kind == "move"
        q = _fingers_as_commanded(deliveries, q, step)
        for p in (*step.via, step.q):
            assert clearance.along(q, p, step.arm, None, frozenset(),
                                   {"fastener_crisscross_3": MIN_CLEARANCE}).distance >= MIN_CLEARANCE
            q = p
    assert aborted.returning and aborted.lanes[0].index == 0


def test_a_delivery_no_arm_can_make_without_pushing_into_an_object_is_skipped(station, planner,
                                                                              at_ready):
    scene = SceneIndex.of(station.plant, station.stock)
    checker = planning_model(station)
    poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    # a neighbour knocked onto the target: every way down to it goes through the neighbour
    x, y, _ = _slot(station, "fastener_crisscross_3")
    neighbour = scene.object_bodies["fastener_crisscross_2"]
    seen = poses[neighbour]
    poses[neighbour] = RigidTransform([x, y, 0.07])
    checker.observe(poses)
    deliveries = DeliveryPlanner(planner, {"fastener_crisscross_3": GRASP_TCP_HEIGHT}, clearance=checker)
    kind = next(i.kind for i in station.stock if i.id == "fastener_crisscross_3")
    fastener = Delivery("fastener_crisscross_3", kind, "left", 0.0, "right", (x, y, 0.0))
    planned = deliveries.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert planned.steps == []
    object_id, arm, reason = planned.notes.failures[0]
    assert (object_id, arm) == ("fastener_crisscross_3", "left")
    assert "the left arm cannot reach" in reason and "fastener_crisscross_2" in reason
    assert "the right arm" in reason
    assert planned.notes.plans == () and planned.notes.tight == ()
    # put back where it was, the same delivery is planned and keeps clear
    poses[neighbour] = seen
    checker.observe(poses)
    planned = deliveries.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert planned.steps
    assert planned.notes.plans[0][1:3] == ("fastener_crisscross_3", "left")


class _LeftArmInTheWay(PlanningModel):
    """The workcell as it is, except that every move of the right arm carrying anything
    comes 0 mm from the left arm, wherever the left arm is (tucked or not)."""

    def along(self, q0, q1, arm, held=None, ignore=frozenset(), allowance=None, measure=True):
        if arm == "right" and held is not None and not np.array_equal(q0, q1):
            return Clearance(0.0, "the left arm", 0.0)
        return super().along(q0, q1, arm, held, ignore, allowance, measure)


def test_a_delivery_the_other_arm_blocks_is_never_planned_through_it(station, at_ready):
    """The controller holds back every move that would bring the arms within MIN_CLEARANCE,
    so a plan with such a move would wait for ever (a Table III run stalled so): the
    planner takes the other arm instead, or skips the delivery."""
    checker = planning_model(station, _LeftArmInTheWay)
    checker.observe(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    deliveries = DeliveryPlanner(ArmPlanner(YUMI_POSE, model=checker),
                                 {"fastener_hex_3": GRASP_TCP_HEIGHT}, clearance=checker)
    kind = next(i.kind for i in station.stock if i.id == "fastener_hex_3")
    # on the right arm's half, for the person's left hand: the right arm's delivery
    fastener = Delivery("fastener_hex_3", kind, "right", 0.0, "left", _slot(station, "fastener_hex_3"))
    planned = deliveries.plan_assistance(Assistance(0, fastener, fastener), at_ready, 0.0)
    assert all(arm == "left" for _, _, arm, _ in planned.notes.plans), planned.notes.plans
    assert all(step.arm == "left" for step in planned.steps if step.object_id)
    assert not any(n.near.endswith(" arm") for n in planned.notes.tight)
    failures = [reason for _, _, reason in planned.notes.failures]
    assert planned.notes.plans or any("0 mm from the left arm" in r for r in failures)


def test_objects_seen_off_the_desk_are_reported_as_held(station):
    scene = SceneIndex.of(station.plant, station.stock)
    checker = planning_model(station)
    poses = list(station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.create_context())))
    assert checker.observe(poses) == frozenset()             # everything rests on the desk
    x, y, _ = _slot(station, "fastener_square_4")
    poses[scene.object_bodies["fastener_square_4"]] = RigidTransform([x, y, 0.157])
    assert checker.observe(poses) == {"fastener_square_4"}   # in a hand the tracker missed


def test_an_abort_while_the_other_arm_holds_a_part_out_puts_both_away(station, clearance,
                                                                      planner, at_ready):
    """Deliveries by both arms at once, aborted while the left arm goes down for the
    fastener and the right arm holds the part out: the left arm rises and goes home, then
    the right arm puts the part back on its slot, unless the person already has it: then
    it lets go."""
    from dataclasses import replace
    from tcirl_drake.systems.dual_arm_controller import ControllerState, Offer
    heights = {"part_blue_square_1": GRASP_TCP_HEIGHT, "fastener_square_1": GRASP_TCP_HEIGHT}
    controller = DualArmController(station.plant, DeliveryPlanner(planner, heights, clearance=clearance))
    kinds = {i.id: i.kind for i in station.stock}
    part = Delivery("part_blue_square_1", kinds["part_blue_square_1"], "right", 0.0, "left",
                    _slot(station, "part_blue_square_1"))
    tool = Delivery("fastener_square_1", kinds["fastener_square_1"], "left", 0.0, "right",
                    _slot(station, "fastener_square_1"))
    left, right = controller.delivery_planner.plan_assistance(Assistance(0, part, tool),
                                                              at_ready, 0.0).lanes
    # both at once: each lane one arm's, neither waits for the other
    assert {s.arm for s in left} == {"left"} and {s.arm for s in right} == {"right"}
    assert "after" not in [s.kind for s in left + right]
    offer = next(k for k, s in enumerate(right) if s.kind == "offer")
    k = next(k for k, s in enumerate(left) if s.kind == "grasp") - 1
    holding_out = Offer("part_blue_square_1", right[offer].back)
    q = left[k - 1].q.copy()
    q[planner.arm_indices("right")] = right[offer].q[planner.arm_indices("right")]
    s = ControllerState(lanes=(Lane(left, k), Lane(right, offer + 1)), q=q,
                        held=(None, "part_blue_square_1"), offers=(None, holding_out))

    aborted = controller._abort(s, 20.0)
    assert aborted.offers == (None, None) and aborted.returning
    left, right = (lane.steps for lane in aborted.lanes)
    assert {step.arm for step in left + right} == {"left", "right"}
    # the left arm's moves first, then the right's
    assert right[0].kind == "after" and right[0].until == len(left)
    assert [step.kind for step in right[1:]] == ["move", "move", "release", "move", "move"]
    assert right[3].object_id == "part_blue_square_1"
    assert [o for _, o, _ in aborted.notes.returned] == ["part_blue_square_1"]

    taken = controller._abort(replace(s, offers=(None, replace(holding_out, since=19.9))), 20.0)
    right = [step for step in taken.lanes[1].steps if step.kind != "after"]
    assert [step.kind for step in right] == ["wait_released", "move"]
    assert taken.offers == (None, replace(holding_out, since=19.9))


@pytest.mark.parametrize("object_id, arm, hand", [("fastener_crisscross_5", "left", "left"),
                                                   ("part_red_square_1", "right", "right")])
def test_the_moves_into_and_out_of_the_handover_pose_stay_on_its_ik_branch(station, object_id,
                                                                           arm, hand):
    """The waypoint above the handover pose is 1 cm from it; on another IK branch the move
    between them swung the wrist for 8 s (paper_4x3, the right arm handing over on the
    person's right). Before the fix the first case changed a joint by 0.56 rad."""
    from tcirl_drake.systems.delivery_planner import BRANCH_JUMP
    planner = ArmPlanner(YUMI_POSE)
    q = planner.with_arm_at_sync(planner.with_arm_at_sync(np.zeros(18), "left"), "right")
    q = planner.solve(arm, top_down(ready_point(arm)), q).q
    controller = DeliveryPlanner(planner, {object_id: GRASP_TCP_HEIGHT})
    kind = next(i.kind for i in station.stock if i.id == object_id)
    delivery = Delivery(object_id, kind, arm, 0.0, hand, _slot(station, object_id))
    steps = controller._poses_for(arm, delivery, q, delivery.position)
    offer = next(k for k, s in enumerate(steps) if s.kind == "offer")
    held_out = steps[offer].q
    at = planner.tcp_pose(held_out, arm).translation()
    assert at == pytest.approx(handover_point(hand, arm), abs=0.005)
    joints = planner.arm_indices(arm)
    for step in steps[offer - 2:offer + 3]:
        if step.kind == "move" and np.linalg.norm(planner.tcp_pose(step.q, arm).translation() - at) < 0.03:
            assert np.max(np.abs(step.q[joints] - held_out[joints])) <= BRANCH_JUMP


def test_objects_on_the_far_halves_go_by_both_arms_at_once_one_after_the_other_in_the_middle(
        station, clearance, planner, at_ready):
    """The part lies on the right arm's half and goes to the person's right hand (the left
    arm's side); the fastener the other way round. Each arm fetches the object on its own
    half, both at once, and hands it over in the middle; the fastener's arm waits over its
    slot, holding the fastener, until the part's arm has backed out of the middle. (Before,
    the right arm fetched both in turn: 10.5 s against 4.6 s for the longer lane now.)"""
    heights = {"part_red_square_1": GRASP_TCP_HEIGHT, "fastener_square_1": GRASP_TCP_HEIGHT}
    deliveries = DeliveryPlanner(planner, heights, clearance=clearance)
    kinds = {i.id: i.kind for i in station.stock}
    part = Delivery("part_red_square_1", kinds["part_red_square_1"], "left", 0.0, "right",
                    _slot(station, "part_red_square_1"))
    tool = Delivery("fastener_square_1", kinds["fastener_square_1"], "right", 0.0, "left",
                    _slot(station, "fastener_square_1"))
    planned = deliveries.plan_assistance(Assistance(0, part, tool), at_ready, 0.0)
    assert planned.how == "both arms at once, to the middle in turn"
    left, right = planned.lanes
    assert {s.arm for s in left} == {"left"} and {s.arm for s in right} == {"right"}
    assert [s.object_id for s in right if s.kind == "grasp"] == ["part_red_square_1"]
    assert [s.object_id for s in left if s.kind == "grasp"] == ["fastener_square_1"]
    for lane, arm in ((left, "left"), (right, "right")):
        offer = next(s for s in lane if s.kind == "offer")
        assert planner.tcp_pose(offer.q, arm).translation() == pytest.approx(FAR_SIDE, abs=0.005)
    assert "after" not in [s.kind for s in right]
    waits = [k for k, s in enumerate(left) if s.kind == "after"]
    assert len(waits) == 1
    wait = left[waits[0]]
    grasp = next(k for k, s in enumerate(left) if s.kind == "grasp")
    assert waits[0] > grasp       # it fetches before it waits
    # it waits over the stack (behind its front row), holding the fastener
    before = left[waits[0] - 1]
    assert before.object_id == "fastener_square_1"
    assert planner.tcp_pose(before.q, "left").translation()[0] < 0.09
    # until the part's arm has let go and moved back out of the middle, not before
    released = next(k for k, s in enumerate(right) if s.kind == "wait_released")
    assert wait.until == released + 2 and right[released + 1].kind == "move"
    backed_out = planner.tcp_pose(right[released + 1].q, "right").translation()
    assert backed_out[0] < FAR_SIDE[0] - 0.02


def test_a_pair_goes_by_both_arms_at_once_unless_both_lie_on_one_arms_half():
    """The policy's preference (``both_arms_at_once``) follows ``plan_assistance``: the
    part for the right hand goes by the left arm (+y half), the fastener for the left hand
    by the right arm (-y half); the middle line belongs to both halves."""
    from types import SimpleNamespace
    from tcirl_drake.systems.delivery_planner import both_arms_at_once

    def at(y):
        return SimpleNamespace(position=(0.05, y, 0.01))
    assert both_arms_at_once(at(0.11), "right", at(-0.165), "left")      # each on its own
    assert both_arms_at_once(at(-0.11), "right", at(0.165), "left")      # through the middle
    assert both_arms_at_once(at(0.0), "right", at(0.22), "left")
    assert not both_arms_at_once(at(0.055), "right", at(0.22), "left")   # one arm, in turn
    assert not both_arms_at_once(at(-0.055), "right", at(-0.22), "left")
    assert not both_arms_at_once(at(0.11), "right", at(-0.165), "right")  # one hand's arm


def test_after_a_fastener_from_one_half_the_next_part_is_preferred_from_the_other():
    """``pair_preferences``: the arm that brought the last fastener may still hold it out
    when the next step is planned, so a pair both arms deliver at once with the part on
    the other arm's half comes first; a fastener from the middle line, or none, leaves
    only both arms at once."""
    from types import SimpleNamespace
    from tcirl_drake.systems.delivery_planner import both_arms_at_once, pair_preferences

    def at(y):
        return SimpleNamespace(position=(0.05, y, 0.01))
    first, then = pair_preferences(at(0.22))               # the left arm brought it
    assert then is both_arms_at_once
    assert first(at(-0.11), "right", at(0.165), "left")     # the part by the right arm
    assert not first(at(0.11), "right", at(-0.165), "left")  # by the left arm: it waits
    assert not first(at(-0.11), "right", at(-0.165), "left")  # one arm: not at once
    first, _ = pair_preferences(at(-0.22))                  # the right arm brought it
    assert first(at(0.11), "right", at(-0.165), "left") and not first(at(-0.11), "right", at(0.165), "left")
    assert pair_preferences(at(0.0)) == pair_preferences(None) == (both_arms_at_once,)


def test_the_checkers_verdict_agrees_with_the_plants_signed_distances(station, clearance, planner,
                                                                      at_ready):
    # The arm's TCP at random points just over and beside the stack's objects: the checker
    # (which sees each object without its feet) against the station's own plant (with them).
    plant, rng = station.plant, np.random.default_rng(3)
    context = station.create_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    yumi = plant.GetModelInstanceByName("yumi")
    arm_bodies = {b for b in plant.GetBodyIndices(yumi)
                  if (name := plant.get_body(b).name()).startswith("gripper_l_")
                  or (name.startswith("yumi_link_") and name.endswith("_l"))}
    inspector = station.scene_graph.model_inspector()
    person = plant.GetModelInstanceByName("human")
    near = clear = 0
    samples = [(item, (item.position[0] + rng.uniform(-0.03, 0.03),
                       item.position[1] + rng.uniform(-0.03, 0.03),
                       GRASP_TCP_HEIGHT + rng.uniform(0.0, 0.02)))
               for item in station.stock if item.position[1] > -0.05   # the left arm's half
               for _ in range(2)]
    for item, target in samples[::2]:
        q = planner.solve("left", top_down(target), at_ready,
                          clear=lambda q: Clearance(float("inf"))).q
        plant.SetPositions(plant_context, yumi, q)
        query = station.scene_graph.get_query_output_port().Eval(
            station.scene_graph.GetMyContextFromRoot(context))
        closest = float("inf")
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.02):
            bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in (pair.id_A, pair.id_B)]
            mine = [b.index() in arm_bodies for b in bodies]
            if sum(mine) == 1 and not any(b.model_instance() == person for b in bodies):
                closest = min(closest, pair.distance)
        verdict = clearance.clear_at(q, "left")
        if closest < MIN_CLEARANCE - 0.001:
            near += 1
            assert not verdict.ok and verdict.signed == pytest.approx(closest, abs=0.001), \
                (item.id, target, closest, verdict)
        elif closest > MIN_CLEARANCE + 0.001:
            clear += 1
            assert verdict.ok, (item.id, target, closest, verdict)
    assert near >= 2 and clear >= 2, (near, clear)


def test_the_clearance_bounded_by_spheres_is_the_exact_one_when_nearer_than_the_bound(
        station, clearance, planner, at_ready):
    # robot_to(within=d) measures only the body pairs whose bounding spheres come within d:
    # below d it must be the exact distance, above it never below d.
    rng = np.random.default_rng(5)
    items = [item for item in station.stock if item.position[1] > -0.05]     # the left half
    nearer = farther = 0
    for item in items[::3]:
        target = (item.position[0] + rng.uniform(-0.02, 0.02), item.position[1] + rng.uniform(-0.02, 0.02),
                  GRASP_TCP_HEIGHT + rng.uniform(0.01, 0.06))
        q = planner.solve("left", top_down(target), at_ready,
                          clear=lambda q: Clearance(float("inf"))).q
        objects = [item.id, items[0].id]
        exact = clearance.robot_to(q, objects)
        bounded = clearance.robot_to(q, objects, within=0.03)
        if exact.signed < 0.03:
            nearer += 1
            assert (bounded.signed, bounded.what) == (exact.signed, exact.what)
        else:
            farther += 1
            assert bounded.signed >= 0.03
    assert nearer and farther
