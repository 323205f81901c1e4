"""Unit tests of the LeafSystems with fixed input ports (no station)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from tcirl_drake.learning.assistance import Assistance, NoAssistance
from tcirl_drake.learning.model import END, extend_task_model, learn_task_model
from tcirl_drake.systems.assembly_state import AssemblyStateEstimator, TaskState
from tcirl_drake.systems.hand_tracking import HandTrackingSensor
from tcirl_drake.systems.policy import TcirlPolicy
from tcirl_drake.task import AssemblyGrid
from tcirl_drake.task.layout import DEFAULT_ARM_HOMES, GridPlacement

GRID = AssemblyGrid(4, 3)
PLACEMENT = GridPlacement()
REST = 0.011


def _poses(scene, hands=((0.5, -0.2, 0.2), (0.5, 0.2, 0.2)), moved=None):
    poses = [RigidTransform(list(hands[0])), RigidTransform(list(hands[1]))]
    for object_id in sorted(scene.object_bodies, key=scene.object_bodies.get):
        x, y, z = scene.slots[object_id]
        poses.append(RigidTransform([x, y, z + REST]))
    for object_id, position in (moved or {}).items():
        poses[scene.object_bodies[object_id]] = RigidTransform(list(position))
    return poses


def _run(system, poses, seconds):
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.get_input_port(0).FixValue(context, poses)
    simulator.AdvanceTo(seconds)
    return simulator, context


def _rest(scene):
    return {k: REST for k in scene.object_bodies}


def test_sensor_reports_the_object_lifted_in_each_hand(scene):
    sensor = HandTrackingSensor(scene, rate_hz=100, resting_heights=_rest(scene))
    poses = _poses(scene, moved={"part_red_hex_1": (0.415, 0.2, 0.195),   # in front of the right
                                 "fastener_hex_1": (0.42, -0.2, 0.19)})   # and the left fingers
    _, context = _run(sensor, poses, 0.3)
    assert sensor.GetOutputPort("held_objects").Eval(context) == ("fastener_hex_1", "part_red_hex_1")
    np.testing.assert_allclose(sensor.GetOutputPort("hand_positions").Eval(context),
                               [0.5, -0.2, 0.2, 0.5, 0.2, 0.2])
    samples = sensor.samples(context)
    assert len(samples) == 30 and samples[-1].right == "part_red_hex_1"     # t = 0 .. 0.29
    assert [s.t for s in samples] == pytest.approx(np.arange(30) / 100)      # oldest first
    assert samples[0].right is None              # before a 0.2 s window has been seen


def test_an_object_on_the_desk_near_a_hand_is_not_held(scene):
    sensor = HandTrackingSensor(scene, resting_heights=_rest(scene))
    x, y, _ = scene.slots["part_red_hex_1"]
    # still beside the palm for longer than the co-motion window: only the lift tells
    _, context = _run(sensor, _poses(scene, hands=((0.5, -0.2, 0.2), (x, y, 0.05))), 0.3)
    assert sensor.GetOutputPort("held_objects").Eval(context) == (None, None)


def test_a_palm_stopped_beside_an_object_held_out_is_not_holding_it(scene):
    """Lifted from its cell after setting a fastener down, the right palm stands still 8 cm
    from a fastener an arm holds out beside it (both still for longer than the co-motion
    window): it is not in the hand, which holds objects in front of its fingers."""
    sensor = HandTrackingSensor(scene, resting_heights=_rest(scene))
    palm, beside = np.array([0.28, 0.07, 0.144]), np.array([0.25, 0.14, 0.16])
    assert np.linalg.norm(beside - palm) < HAND_HOLD_OFFSET[0]     # nearer than a held object
    poses = _poses(scene, hands=((0.5, -0.2, 0.2), tuple(palm)),
                   moved={"fastener_square_2": tuple(beside)})
    _, context = _run(sensor, poses, 0.3)
    assert sensor.GetOutputPort("held_objects").Eval(context) == (None, None)


def test_sensor_noise_dropout_and_misidentification_statistics(scene):
    def faulty(seed):
        return HandTrackingSensor(scene, rate_hz=100, position_noise_m=0.01, dropout=0.2,
                                  misidentification=0.05, seed=seed, resting_heights=_rest(scene))
    sensor = faulty(3)
    poses = _poses(scene, moved={"part_red_hex_1": (0.415, 0.2, 0.195)})
    samples = sensor.samples(_run(sensor, poses, 20.0)[1])
    frames = 2000
    kept = len(samples)
    assert abs(1 - kept / frames - 0.2) < 0.03                         # dropout
    right_x = np.array([s.right_pos[0] for s in samples])
    assert right_x.std() == pytest.approx(0.01, rel=0.1)               # noise
    wrong = sum(s.right != "part_red_hex_1" for s in samples) / kept
    assert abs(wrong - 0.05) < 0.015                                   # misidentification
    # seeded, and kept in the context: the same system run again from a fresh context,
    # or another with the same seed, records the same frames; another seed does not
    assert sensor.samples(_run(sensor, poses, 20.0)[1]) == samples
    twin, other = faulty(3), faulty(4)
    assert twin.samples(_run(twin, poses, 20.0)[1]) == samples
    assert other.samples(_run(other, poses, 20.0)[1]) != samples


def _estimator(scene):
    return AssemblyStateEstimator(scene, GRID, PLACEMENT, _rest(scene), rate_hz=20, debounce_s=0.3)


def test_estimator_places_a_part_that_rests_in_a_cell(scene):
    estimator = _estimator(scene)
    cell = PLACEMENT.cell_centre(GRID, 11)
    fastener_on_top = (cell[0], cell[1], REST + 0.025)
    poses = _poses(scene, moved={"part_blue_crisscross_1": (cell[0], cell[1], REST),
                                 "fastener_crisscross_1": fastener_on_top})
    _, context = _run(estimator, poses, 0.2)
    assert estimator.GetOutputPort("task_state").Eval(context).placed == ()     # not yet
    _, context = _run(estimator, poses, 0.6)
    state = estimator.GetOutputPort("task_state").Eval(context)
    assert state.placed == (11,) and state.mask == 1 << 11 and state.last == 11
    assert state.parts == ((11, "part_blue_crisscross_1"),)
    assert state.tools == ((11, "fastener_crisscross_1"),)
    (event,) = estimator.GetOutputPort("placements").Eval(context)
    assert (event.location, event.part, event.tool) == (11, "part_blue_crisscross_1", "fastener_crisscross_1")


def test_estimator_ignores_a_part_carried_over_a_cell(scene):
    estimator = _estimator(scene)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    cell = PLACEMENT.cell_centre(GRID, 5)
    for k in range(20):   # moves 5 mm per frame across the cell, at desk height
        x = cell[0] - 0.05 + 0.005 * k
        estimator.get_input_port(0).FixValue(context, _poses(scene, moved={"part_red_hex_1": (x, cell[1], REST)}))
        simulator.AdvanceTo(0.05 * (k + 1))
    assert estimator.GetOutputPort("task_state").Eval(context).placed == ()
    # ... and one lifted above a cell (in a hand) does not count either.
    estimator.get_input_port(0).FixValue(context, _poses(scene, moved={"part_red_hex_1": (cell[0], cell[1], 0.1)}))
    simulator.AdvanceTo(2.0)
    assert estimator.GetOutputPort("task_state").Eval(context).placed == ()


@pytest.fixture(scope="module")
def paper_extended(paper_logs, catalogue):
    return extend_task_model(learn_task_model(paper_logs, candidate_parts=catalogue.part_kinds), GRID)


def test_policy_commands_for_table_1_states(scene, paper_extended):
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES, human_first=2)
    context = policy.CreateDefaultContext()
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene))
    expected = {(11, 10): 9, (11, 10, 9): 8, (11, 10, 9, 8, 7, 6): 5, tuple(range(11, 0, -1)): 0}
    for placed, location in expected.items():
        policy.GetInputPort("task_state").FixValue(context, TaskState(placed))
        command = policy.GetOutputPort("command").Eval(context)
        assert command.prediction == location
        part, tool = command.outcome.part, command.outcome.tool
        assert part.kind.get("colour") == ("blue" if location >= 6 else "red")
        assert tool.kind.type == part.kind.get("shape")
        assert (part.hand, tool.hand) == ("right", "left")
    policy.GetInputPort("task_state").FixValue(context, TaskState((11,)))
    assert policy.GetOutputPort("command").Eval(context).prediction is None     # wait
    policy.GetInputPort("task_state").FixValue(context, TaskState(tuple(range(11, -1, -1))))
    assert policy.GetOutputPort("command").Eval(context).prediction == END


def test_policy_follows_the_hands_the_person_places_with(scene, paper_extended):
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES)
    context = policy.CreateDefaultContext()
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene))
    for hands, expected in (((), ("right", "left")),                        # as taught
                            (((11, "left", "right"),), ("left", "right"))):   # as seen
        policy.GetInputPort("task_state").FixValue(context, TaskState((11, 10), hands=hands))
        outcome = policy.GetOutputPort("command").Eval(context).outcome
        assert (outcome.part.hand, outcome.tool.hand) == expected


def test_policy_prefers_pairs_given_the_fastener_of_the_last_location_placed(scene, paper_extended):
    """``prefer`` is asked with the stock item of the fastener on the last location placed
    (where it lay on the stack), None before there is one, and its preferences choose."""
    asked = []

    def prefer(last_tool):
        asked.append(last_tool)
        return (lambda part, part_hand, tool, tool_hand: part.id == "part_blue_square_2",)
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES, prefer=prefer)
    context = policy.CreateDefaultContext()
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene))
    policy.GetInputPort("task_state").FixValue(context, TaskState(
        (11, 10), parts=((11, "part_blue_crisscross_1"), (10, "part_blue_hex_1")),
        tools=((11, "fastener_crisscross_1"), (10, "fastener_hex_1"))))
    command = policy.GetOutputPort("command").Eval(context)
    assert asked[0].id == "fastener_hex_1" and asked[0].position == tuple(scene.slots["fastener_hex_1"])
    assert command.outcome.part.object_id == "part_blue_square_2"
    assert asked[-1].id == command.outcome.tool.object_id     # for ``ahead``, the one offered
    policy.GetInputPort("task_state").FixValue(context, TaskState((11, 10), parts=(
        (11, "part_blue_crisscross_1"), (10, "part_blue_hex_1")), tools=((11, None), (10, None))))
    policy.GetOutputPort("command").Eval(context)
    assert None in asked


def test_policy_replans_from_the_observed_state_and_stock(scene, paper_extended):
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES)
    context = policy.CreateDefaultContext()
    # The person deviated: after 11, 10 they placed 7 instead of 9.
    policy.GetInputPort("task_state").FixValue(context, TaskState((11, 10, 7)))
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene))
    first = policy.GetOutputPort("command").Eval(context)
    assert first.placed == (11, 10, 7) and first.prediction not in (11, 10, 7)
    # Take away every blue part: the robot says what is missing instead of guessing.
    gone = {k: (0.3, 0.0, 0.5) for k, o in scene.objects.items()
            if o.is_part and o.kind.get("colour") == "blue"}
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene, moved=gone))
    command = policy.GetOutputPort("command").Eval(context)
    assert command.prediction == first.prediction >= 6        # the lower half is blue
    assert isinstance(command.outcome, NoAssistance) and "colour blue" in command.outcome.reason


@pytest.mark.parametrize("held_out", [True, False])
def test_policy_does_not_offer_again_a_fastener_held_out_for_a_part_already_placed(
        scene, paper_extended, held_out):
    """The person set the part for 9 down before taking its fastener, which a gripper still
    holds out, or has just closed on at its slot: that fastener is not among those the
    policy chooses from for the next step. Once every placed part has its fastener, a
    fastener in a gripper (fetched ahead) is."""
    held = "fastener_square_2"
    gone = {k: (0.3, 0.0, 0.5) for k, o in scene.objects.items() if o.is_tool and k != held}
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES)
    context = policy.CreateDefaultContext()
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={
        **gone, **({held: (0.15, 0.0, 0.20)} if held_out else {})}))
    policy.GetInputPort("robot_grasp").FixValue(context, (held, None))
    parts = ((11, "part_blue_square_1"), (10, "part_blue_hex_1"), (9, "part_blue_square_2"))
    tools = ((11, "fastener_square_1"), (10, "fastener_hex_1"))
    for fastener_on_9, offered in ((None, False), ("fastener_square_3", True)):
        policy.GetInputPort("task_state").FixValue(context, TaskState(
            (11, 10, 9), parts, tools + ((9, fastener_on_9),)))
        outcome = policy.GetOutputPort("command").Eval(context).outcome
        assert (isinstance(outcome, Assistance) and outcome.tool.object_id == held) == offered


def test_estimator_attaches_a_fastener_put_on_later(scene):
    estimator = _estimator(scene)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    cell = PLACEMENT.cell_centre(GRID, 11)
    part_only = _poses(scene, moved={"part_blue_hex_1": (cell[0], cell[1], REST)})
    estimator.get_input_port(0).FixValue(context, part_only)
    simulator.AdvanceTo(1.0)
    assert estimator.GetOutputPort("task_state").Eval(context).tools == ((11, None),)
    with_tool = _poses(scene, moved={"part_blue_hex_1": (cell[0], cell[1], REST),
                                     "fastener_hex_2": (cell[0], cell[1], REST + 0.026)})
    estimator.get_input_port(0).FixValue(context, with_tool)
    simulator.AdvanceTo(1.5)
    assert estimator.GetOutputPort("task_state").Eval(context).tools == ((11, "fastener_hex_2"),)
    assert estimator.GetOutputPort("placements").Eval(context)[0].tool == "fastener_hex_2"


def test_estimator_records_the_hands_each_placed_object_was_held_in(scene):
    estimator = _estimator(scene)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    held = estimator.GetInputPort("held_objects")
    cell = PLACEMENT.cell_centre(GRID, 11)
    # carried: the part in the left hand, the fastener in the right (one misread frame)
    estimator.get_input_port(0).FixValue(context, _poses(scene))
    for k, pair in enumerate([("part_blue_hex_1", "fastener_hex_2")] * 8
                             + [("fastener_hex_2", "part_blue_hex_1")]):
        held.FixValue(context, pair)
        simulator.AdvanceTo(0.05 * (k + 1))
    held.FixValue(context, (None, None))
    estimator.get_input_port(0).FixValue(context, _poses(scene, moved={
        "part_blue_hex_1": (cell[0], cell[1], REST),
        "fastener_hex_2": (cell[0], cell[1], REST + 0.026)}))
    simulator.AdvanceTo(1.5)
    assert estimator.GetOutputPort("task_state").Eval(context).hands == ((11, "left", "right"),)


from tcirl_drake.learning.scripted import same_shape_tool
from tcirl_drake.systems.simulated_human import HAND_HOLD_OFFSET, SimulatedHuman
from tcirl_drake.task.rules import paper_rules
from tcirl_drake.task.style import WorkingStyle

SHOULDERS = {"left": np.array([0.7, -0.2, 0.3]), "right": np.array([0.7, 0.2, 0.3])}
HOME = np.array([-0.25, 0.0, -0.1, -0.25, 0.0, -0.1])


def _human(scene, style, tool_hand="left", fetch_all=True):
    return SimulatedHuman(scene, GRID, PLACEMENT, SHOULDERS, HOME, _rest(scene), style,
                          paper_rules(), same_shape_tool, tool_hand, fetch_all=fetch_all)


def _one_decision(human, scene, task):
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene))
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))
    human.GetInputPort("task_state").FixValue(context, task)
    simulator.AdvanceTo(0.001)                      # the update at t = 0
    return context.get_abstract_state(0).get_value()


def alone_at_the_stack(scene):
    """A person teaching a 2 x 2 task (parts right, fasteners left), alone with the full
    stack, in a Simulator with fixed inputs: (person, simulator, context)."""
    human = SimulatedHuman(scene, AssemblyGrid(2, 2), PLACEMENT, SHOULDERS, HOME, _rest(scene),
                           WorkingStyle("rows", "near_to_far", "right_to_left"), paper_rules(),
                           same_shape_tool, tool_hand="left", fetch_all=True)
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene))
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))
    human.GetInputPort("task_state").FixValue(context, TaskState())
    return human, simulator, context


@pytest.mark.parametrize("style, placed, expected", [
    (WorkingStyle(), (), 11),
    (WorkingStyle(), (11, 10, 9), 8),
    (WorkingStyle("rows", "far_to_near", "left_to_right"), (0,), 1),
    (WorkingStyle("columns", "near_to_far", "right_to_left"), (11,), 8),
    (WorkingStyle("rows", "near_to_far", "right_to_left", snake=True), (11, 10, 9), 6),
])
def test_human_works_where_its_own_style_says(scene, style, placed, expected):
    human = _human(scene, style, tool_hand="right")
    s = _one_decision(human, scene, TaskState(placed))
    assert s.goal == expected
    grasps = [(step.hand, step.object_id) for step in s.steps if step.kind == "grasp"]
    (part_hand, part), (tool_hand, tool) = grasps
    assert (part_hand, tool_hand) == ("left", "right")           # parts left, tools right
    kind = scene.objects[part].kind
    assert paper_rules().allows(GRID, expected, kind)             # its colour rule
    assert scene.objects[tool].kind.type == kind.get("shape")    # the fitting fastener


def test_human_waits_for_the_robot_after_its_first_placements(scene):
    human = _human(scene, WorkingStyle(), fetch_all=False)
    assert _one_decision(human, scene, TaskState((11, 10))).steps == ()   # nothing offered yet


def test_a_hand_passing_an_object_held_out_is_not_holding_it(scene):
    sensor = HandTrackingSensor(scene, rate_hz=100, resting_heights=_rest(scene))
    simulator = Simulator(sensor)
    context = simulator.get_mutable_context()
    offered = (0.24, 0.16, 0.15)                       # still, lifted: in a gripper
    for k in range(40):                                # the right palm sweeps past it
        palm = (0.40 - 0.01 * k, 0.16, 0.155)
        sensor.get_input_port(0).FixValue(context, _poses(
            scene, hands=((0.5, -0.2, 0.2), palm), moved={"part_red_hex_1": offered}))
        simulator.AdvanceTo(0.01 * (k + 1))
        assert sensor.GetOutputPort("held_objects").Eval(context)[1] is None
    for k in range(40):                                # now it moves with the palm
        palm = (0.16 + 0.01 * k, 0.16, 0.155)
        obj = (palm[0] - 0.08, palm[1], palm[2] - 0.005)
        sensor.get_input_port(0).FixValue(context, _poses(
            scene, hands=((0.5, -0.2, 0.2), palm), moved={"part_red_hex_1": obj}))
        simulator.AdvanceTo(0.4 + 0.01 * (k + 1))
    assert sensor.GetOutputPort("held_objects").Eval(context)[1] == "part_red_hex_1"


def test_human_varies_the_kinds_it_picks_between_demonstrations(scene):
    shapes = set()
    for variety in range(3):
        human = SimulatedHuman(scene, GRID, PLACEMENT, SHOULDERS, HOME, _rest(scene), WorkingStyle(),
                               paper_rules(), same_shape_tool, "left", fetch_all=True, variety=variety)
        s = _one_decision(human, scene, TaskState())
        part = next(step.object_id for step in s.steps if step.kind == "grasp")
        shapes.add(scene.objects[part].kind.get("shape"))
    assert shapes == {"square", "hex", "crisscross"}


def test_a_motion_through_waypoints_passes_each_without_stopping():
    from tcirl_drake.systems.motion import Motion
    a, b, c = np.zeros(2), np.array([1.0, 0.0]), np.array([1.0, 2.0])
    motion = Motion.along((a, b, c), 0.0, 3.0)
    assert motion.duration == 3.0 and motion.breaks == pytest.approx((0.0, 1 / 3, 1.0))
    np.testing.assert_allclose(motion.sample(0.0)[0], a)
    np.testing.assert_allclose(motion.sample(motion.t1)[0], c)
    np.testing.assert_allclose(motion.sample(motion.t1)[1], 0.0, atol=1e-12)
    # the corner is reached a third of the way along s (by length), moving
    t_corner = next(t for t in np.linspace(0, motion.t1, 100001) if motion.sample(t)[0][1] > 0)
    assert np.linalg.norm(motion.sample(t_corner)[1]) > 0.1
    np.testing.assert_allclose(motion.sample(t_corner)[0], b, atol=1e-3)
    # the path's speed is the smooth step's: at most 1.5 times the average (3 m in 3 s)
    speeds = np.linalg.norm([motion.sample(t)[1] for t in np.linspace(0, motion.t1, 2001)], axis=1)
    assert speeds.max() == pytest.approx(1.5, rel=1e-3)
    still = Motion.along((b,), 1.0, 0.5)                  # a hold: no move, but it takes time
    assert still.t1 == 1.5 and still.via == () and still.breaks == (0.0, 1.0)
    np.testing.assert_allclose(still.sample(1.2)[0], b)


def test_simulated_human_alone_fetches_a_fitting_part_and_fastener_with_its_hands(scene):
    """SimulatedHuman with fixed inputs (no plant): its desired_state drives each hand's
    slides to the object it fetches, and its grasp output names what each hand holds."""
    from tcirl_drake.systems.simulated_human import HAND_HOLD_OFFSET

    shoulders, home = SHOULDERS, HOME
    human, simulator, context = alone_at_the_stack(scene)
    desired, grasp = human.GetOutputPort("desired_state"), human.GetOutputPort("grasp")
    np.testing.assert_allclose(desired.Eval(context), np.concatenate([home, np.zeros(6)]))
    assert grasp.Eval(context) == (None, None)
    seen = {}
    for t in np.arange(0.02, 4.0, 0.02):
        simulator.AdvanceTo(t)
        q = desired.Eval(context)[:6]
        for k, hand in enumerate(("left", "right")):
            held = grasp.Eval(context)[k]
            if held is not None and hand not in seen:
                # at the grasp the palm is commanded to the object's slot, holding it
                palm = shoulders[hand] + q[3 * k:3 * k + 3]
                x, y, z = scene.slots[held]
                np.testing.assert_allclose(palm, np.array([x, y, z + REST]) + HAND_HOLD_OFFSET,
                                           atol=0.01)
                seen[hand] = held
    part, fastener = scene.objects[seen["right"]], scene.objects[seen["left"]]
    assert part.is_part and part.kind.get("colour") == "blue"      # location 3 is in the lower row
    assert fastener.is_tool and fastener.kind.type == part.kind.get("shape")


def test_the_step_after_is_what_the_policy_asks_for_once_the_person_placed_as_predicted(
        scene, paper_extended):
    """``ahead`` (what the arms fetch while the person assembles) is the assistance the
    policy gives once the person has placed the offered part and fastener at the predicted
    cell, with the objects fetched ahead in the robot's grippers (still the robot's), from
    the moment the part is seen in its cell. What was given ahead is the policy's state,
    kept by its periodic update."""
    policy = TcirlPolicy(paper_extended, scene, DEFAULT_ARM_HOMES)
    context = policy.CreateDefaultContext()
    simulator = Simulator(policy, context)

    def command():
        simulator.AdvanceTo(context.get_time() + 0.02)    # one update: what it gives is kept
        return policy.GetOutputPort("command").Eval(context)
    policy.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene))
    first = command()
    step, ahead = first.outcome, first.ahead
    assert first.expected == (11, 10, step.location) and ahead.location != step.location
    assert {ahead.part.object_id, ahead.tool.object_id}.isdisjoint(
        {step.part.object_id, step.tool.object_id})
    # the person takes the step's fastener first, with the part still in a gripper and the
    # objects fetched ahead in the other: for that moment the step's fastener is off the
    # stock, and the step is offered with another fastener and another step after it ...
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={
        step.tool.object_id: (0.35, -0.15, 0.25), step.part.object_id: (0.3, 0.1, 0.3)}))
    policy.GetInputPort("robot_grasp").FixValue(context, (step.part.object_id, ahead.part.object_id))
    meanwhile = command()
    assert meanwhile.outcome.tool.object_id != step.tool.object_id and meanwhile.ahead != ahead
    cell = PLACEMENT.cell_centre(GRID, step.location)
    placed = {step.part.object_id: (cell[0], cell[1], REST),
              step.tool.object_id: (cell[0], cell[1], REST + 0.02),
              ahead.part.object_id: (0.3, 0.1, 0.3), ahead.tool.object_id: (0.3, -0.1, 0.3)}
    policy.GetInputPort("body_poses").FixValue(context, _poses(scene, moved=placed))
    policy.GetInputPort("robot_grasp").FixValue(context, (ahead.part.object_id, ahead.tool.object_id))
    policy.GetInputPort("task_state").FixValue(context, TaskState(
        (11, 10, step.location), parts=((step.location, step.part.object_id),),
        tools=((step.location, step.tool.object_id),),
        hands=((step.location, step.part.hand, step.tool.hand),)))
    assert command().outcome == ahead
    # ... and still is once the person has taken the part fetched ahead from the gripper
    # (it is then neither on its slot nor the robot's) before the placement is seen
    policy.GetInputPort("robot_grasp").FixValue(context, (None, ahead.tool.object_id))
    assert command().outcome == ahead
    # ... and while the estimator has seen the part in its cell but not yet its fastener
    # (the person sets a part down before putting its fastener on)
    policy.GetInputPort("task_state").FixValue(context, TaskState(
        (11, 10, step.location), parts=((step.location, step.part.object_id),),
        tools=((step.location, None),), hands=((step.location, step.part.hand, None),)))
    assert command().outcome == ahead


def test_the_persons_take_and_assemble_time_is_what_their_hands_take(scene):
    """SimulatedHuman.take_and_assemble_s (the person's share of a step's lower bound) is
    the time the same person's hands take, in a simulation with fixed inputs, to take a
    part and a fastener held out still and place both: the same motions, timed alike,
    but for the wait of up to one update period (20 ms) after each motion."""
    human = _human(scene, WorkingStyle(), fetch_all=False)
    part, tool = "part_blue_square_1", "fastener_square_1"
    held_out = {"right": (0.24, 0.16, 0.15), "left": (0.24, -0.16, 0.15)}   # part right, tool left
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={
        part: held_out["right"], tool: held_out["left"]}))
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    robot = human.GetInputPort("robot_grasp")
    robot.FixValue(context, (tool, part))
    t, started, last, steps_begun = 0.0, None, None, 0
    while t < 30.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        started = started if started is not None or not s.steps else t    # decided at t
        steps_begun += (len(s.steps), s.index) != last
        last = (len(s.steps), s.index)
        robot.FixValue(context, tuple(o if o not in s.held else None for o in (tool, part)))
        if s.placed and human.idle(context):
            break
    expected = human.take_and_assemble_s(s.placed[-1], part, tool, held_out)
    assert s.placed == (9,) and 3.0 < expected < 15.0
    assert expected - 0.02 <= t - started <= expected + 0.02 * steps_begun


@pytest.mark.parametrize("held_out", [(0.15, 0.0, 0.165), (0.22, 0.0, 0.165), (0.23, 0.16, 0.165)])
def test_a_hand_backs_out_of_a_handover_level_not_up_into_the_gripper(scene, held_out):
    """Having taken an object held out (here in front of a person standing 0.12 m back),
    the hand backs out towards the person at the height it took it: rising to travel
    height from under the gripper drove the palm 5.8 mm into the gripper's base."""
    shoulders = {"left": np.array([0.82, -0.2, 0.3]), "right": np.array([0.82, 0.2, 0.3])}
    human = SimulatedHuman(scene, GRID, PLACEMENT, shoulders, HOME, _rest(scene), WorkingStyle(),
                           paper_rules(), same_shape_tool, "left", fetch_all=False)
    part = "part_blue_square_1"
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={part: held_out}))
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    human.GetInputPort("robot_grasp").FixValue(context, (None, part))
    heights, t, take = [], 0.0, None
    while t < 5.0:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        steps = context.get_abstract_state(0).get_value().steps
        right_palm = shoulders["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6]
        if take is not None and steps is not take:     # backed out (then it sets the part down)
            break
        if human.GetOutputPort("grasp").Eval(context)[1] == part:
            take = steps
            heights.append(right_palm[2])
    assert len(heights) > 10
    grasped_at = held_out[2] + 0.005                # the palm over the object it holds
    assert max(heights) - grasped_at < 0.01


def _after_two_placements(scene, robot_holds, moved):
    """The person (parts right, fasteners left) after their own first two placements,
    waiting for the robot, which holds ``robot_holds`` (left gripper, right gripper) with
    those objects at ``moved``: (person, simulator, context)."""
    human = _human(scene, WorkingStyle(), fetch_all=False)
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene, moved=moved))
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    human.GetInputPort("robot_grasp").FixValue(context, robot_holds)
    return human, simulator, context


def test_a_hand_that_took_an_object_in_the_middle_clears_the_middle_for_the_other_hand(scene):
    """Both objects of a step can be held out in the middle, one after the other: the hand
    that took the first backs out towards its own side, not straight towards the person,
    where the other hand reaches in for the second."""
    part, middle = "part_blue_square_1", (0.15, 0.0, 0.20)
    human, simulator, context = _after_two_placements(scene, (None, part), {part: middle})
    palms, t, take = [], 0.0, None
    while t < 5.0:                              # from the grasp until it has backed out
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        steps = context.get_abstract_state(0).get_value().steps
        if take is not None and steps is not take:
            break
        if human.GetOutputPort("grasp").Eval(context)[1] == part:
            take = steps
            palms.append(SHOULDERS["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6])
    assert len(palms) > 10
    grasped_at = np.asarray(middle) + HAND_HOLD_OFFSET       # the palm over the object
    backed_out = palms[-1]
    assert np.linalg.norm(backed_out - grasped_at) == pytest.approx(0.10, abs=0.01)
    assert backed_out[1] > 0.06                 # the right hand on the person's right (+y)
    assert abs(backed_out[2] - grasped_at[2]) < 0.01


@pytest.mark.parametrize("waiting_at", [(0.085, 0.11, 0.18), (0.125, 0.16, 0.17)],
                         ids=["over_the_stack", "at_the_staging_pose"])
def test_an_object_held_still_over_the_stack_is_not_taken_for_one_held_out(scene, waiting_at):
    """An arm waits over the stack's front row with the fastener until the other arm has
    left the middle, or at its staging pose (STAGE_X) until the hand it brings the object
    to is free: the person does not reach for it there."""
    from tcirl_drake.systems.delivery_planner import STAGE_X
    assert waiting_at[0] <= STAGE_X + 0.005     # the object a few mm off the TCP
    tool, over_the_stack = "fastener_square_1", waiting_at
    human, simulator, context = _after_two_placements(scene, (tool, None), {tool: over_the_stack})
    simulator.AdvanceTo(2.0)
    assert human.GetOutputPort("desired_state").Eval(context)[:6] == pytest.approx(HOME)
    held_out = (0.15, 0.0, 0.20)                # the same object, now in the middle
    human.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={tool: held_out}))
    simulator.AdvanceTo(3.0)
    assert human.GetOutputPort("desired_state").Eval(context)[:6] != pytest.approx(HOME)


@pytest.mark.parametrize("arm_leaves", [True, False])
def test_a_person_about_to_place_waits_for_an_arm_in_the_way(scene, arm_leaves):
    """Holding both objects, the person waits to carry the part to its cell while a robot
    arm is in the hand's path (an arm going back from a handover, slow near the hands),
    and sets off once it has gone, or after ARM_PATIENCE_S all the same."""
    from dataclasses import replace as replaced
    from tcirl_drake.systems.simulated_human import (ARM_PATIENCE_S, LIFT, TRAVEL_HEIGHT,
                                                     HumanState)
    n = len(_poses(scene))
    human = _human(replaced(scene, arm_chains=((n, n + 1),)), WorkingStyle(), fetch_all=False)
    part, tool, goal = "part_blue_square_1", "fastener_square_1", 9
    x, y, _ = PLACEMENT.cell_centre(GRID, goal)
    home_palm = SHOULDERS["right"] + HOME[3:]
    over_cell = np.array([x, y, REST + 0.001 + LIFT]) + HAND_HOLD_OFFSET
    in_the_way = (np.array([home_palm[0], home_palm[1], TRAVEL_HEIGHT]) +
                  np.array([over_cell[0], over_cell[1], TRAVEL_HEIGHT])) / 2

    def poses(arm_at):
        return _poses(scene) + [RigidTransform(list(arm_at)), RigidTransform(list(arm_at + [0, 0, 0.05]))]
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, poses(in_the_way))
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))
    context.get_mutable_abstract_state(0).set_value(HumanState(q=HOME.copy(), held=(tool, part), goal=goal))

    def right_palm():
        return SHOULDERS["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6]
    simulator.AdvanceTo(1.0)
    assert right_palm() == pytest.approx(home_palm)            # waiting, both in hand
    assert human.GetOutputPort("grasp").Eval(context) == (tool, part)
    if arm_leaves:
        human.GetInputPort("body_poses").FixValue(context, poses(np.array([0.0, -0.2, 0.5])))
        simulator.AdvanceTo(1.5)
    else:
        simulator.AdvanceTo(ARM_PATIENCE_S - 0.1)
        assert right_palm() == pytest.approx(home_palm)
        simulator.AdvanceTo(ARM_PATIENCE_S + 0.5)
    assert np.linalg.norm(right_palm() - home_palm) > 0.02      # on its way to the cell


def test_a_person_carries_a_part_away_from_the_gripper_that_handed_it_over_at_once(scene):
    """The part just taken out of a gripper in the middle, its fingers still there: the
    person carries it on to its cell, away from the arm, without waiting for the arm to
    leave (a path that only comes nearer an arm than it starts is in its way)."""
    from dataclasses import replace as replaced
    from tcirl_drake.models.yumi import TCP_OFFSET
    from tcirl_drake.systems.simulated_human import ARM_CLEARANCE, HumanState
    n = len(_poses(scene))
    human = _human(replaced(scene, arm_chains=((n, n + 1),)), WorkingStyle(), fetch_all=False)
    part, tool, goal, middle = "part_blue_square_1", "fastener_square_1", 8, np.array([0.15, 0.0, 0.20])
    backed_out = middle + HAND_HOLD_OFFSET + [0.073, 0.066, 0.0]    # the palm after M-B
    gripper = [RigidTransform(list(middle - [0.1, 0, 0])), RigidTransform(list(middle - [0, 0, TCP_OFFSET]))]
    assert np.linalg.norm(backed_out - HAND_HOLD_OFFSET - middle) < ARM_CLEARANCE
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, _poses(scene) + gripper)
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))
    q = HOME.copy()
    q[3:6] = backed_out - SHOULDERS["right"]
    context.get_mutable_abstract_state(0).set_value(HumanState(q=q, held=(tool, part), goal=goal))
    simulator.AdvanceTo(0.3)
    palm = SHOULDERS["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6]
    x, y, _ = PLACEMENT.cell_centre(GRID, goal)
    assert palm[0] > backed_out[0] + 0.02                       # on its way to the cell
    assert np.linalg.norm(palm[:2] - [x + HAND_HOLD_OFFSET[0], y]) < np.linalg.norm(backed_out[:2] - [x + HAND_HOLD_OFFSET[0], y])


def test_an_object_held_still_while_the_hands_worked_is_taken_once_they_are_free(scene):
    """The person watches the arms while the hands work: a part held still in the middle
    while the left hand went home is reached for the moment that hand is there, not
    OFFER_STILL_S later."""
    from tcirl_drake.systems.simulated_human import OFFER_STILL_S, HumanState, HumanStep
    part, middle = "part_blue_square_1", (0.15, 0.0, 0.20)
    human, simulator, context = _after_two_placements(scene, (None, part), {part: middle})
    q = HOME.copy()
    q[0:3] += [-0.2, 0.1, 0.0]                                  # the left hand out, going home
    home = SHOULDERS["left"] + HOME[0:3]
    context.get_mutable_abstract_state(0).set_value(HumanState(
        q=q, steps=(HumanStep("move", "left", home, element="R-E"),)))
    t, free, reaching = 0.0, None, None
    while t < 3.0 and reaching is None:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        if free is None and s.motion is not None:
            free = s.motion.t0 + s.motion.duration
        if s.goal is not None:
            reaching = t
    assert free is not None and free > OFFER_STILL_S        # the part still all the while
    assert reaching is not None and reaching - free < 0.06 < OFFER_STILL_S   # three 50 Hz updates


def test_a_person_with_the_part_sets_it_down_before_the_fastener_comes(scene):
    """The part taken from the robot and the fastener not yet held out (the middle
    handovers come one after the other): the person puts the part on its cell, then takes
    the fastener once it is held out and puts it on the part, rather than stand holding
    the part."""
    from tcirl_drake.systems.simulated_human import HumanState
    part, tool, goal, middle = "part_blue_square_1", "fastener_square_1", 9, (0.15, 0.0, 0.20)
    human, simulator, context = _after_two_placements(scene, (None, None), {})
    context.get_mutable_abstract_state(0).set_value(
        HumanState(q=HOME.copy(), held=(None, part), goal=goal))
    x, y, _ = PLACEMENT.cell_centre(GRID, goal)
    lowest, t = np.inf, 0.0
    while t < 4.0 and human.GetOutputPort("grasp").Eval(context)[1] is not None:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
        palm = SHOULDERS["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6]
        lowest = min(lowest, palm[2])
        assert human.GetOutputPort("grasp").Eval(context)[0] is None
    s = context.get_abstract_state(0).get_value()
    assert s.held == (None, None) and s.part_down == (goal, part) and goal in s.placed
    assert palm[:2] == pytest.approx(np.array([x, y]) + HAND_HOLD_OFFSET[:2], abs=1e-6)
    assert lowest == pytest.approx(REST + 0.001 + HAND_HOLD_OFFSET[2], abs=1e-3)   # set down
    human.GetInputPort("robot_grasp").FixValue(context, (tool, None))
    human.GetInputPort("body_poses").FixValue(context, _poses(scene, moved={tool: middle}))
    while t < 12.0 and context.get_abstract_state(0).get_value().part_down is not None:
        t = round(t + 0.02, 6)
        simulator.AdvanceTo(t)
    s = context.get_abstract_state(0).get_value()
    assert s.part_down is None and s.held == (tool, None) and s.goal is None
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))    # the robot let go
    simulator.AdvanceTo(t + 6.0)                               # onto the part, and home
    s = context.get_abstract_state(0).get_value()
    assert s.held == (None, None) and s.index == len(s.steps)
    assert human.GetOutputPort("desired_state").Eval(context)[:6] == pytest.approx(HOME)


@pytest.mark.parametrize("arm_leaves", [True, False])
def test_a_hand_that_set_its_part_down_stays_over_the_cell_while_an_arm_is_in_its_way(
        scene, arm_leaves):
    """The part on its cell and its fastener not yet held out: the part hand goes home,
    but not through a robot arm standing over the cell (one holding the fastener out:
    rising from the cell, the palm met its elbow); it stays over the cell while the arm is
    there and goes once it has gone."""
    from dataclasses import replace as replaced
    from tcirl_drake.systems.simulated_human import LIFT, TRAVEL_HEIGHT, HumanState
    n = len(_poses(scene))
    human = _human(replaced(scene, arm_chains=((n, n + 1),)), WorkingStyle(), fetch_all=False)
    part, goal = "part_blue_square_1", 9
    x, y, _ = PLACEMENT.cell_centre(GRID, goal)
    over_cell = np.array([x, y, REST + 0.001 + LIFT]) + HAND_HOLD_OFFSET
    above_the_cell = np.array([over_cell[0], over_cell[1], TRAVEL_HEIGHT])

    def poses(arm_at):
        return _poses(scene) + [RigidTransform(list(arm_at)), RigidTransform(list(arm_at + [0, 0, 0.05]))]
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    human.GetInputPort("body_poses").FixValue(context, poses(above_the_cell))
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10, goal)))
    human.GetInputPort("robot_grasp").FixValue(context, (None, None))
    q = HOME.copy()
    q[3:6] = over_cell - SHOULDERS["right"]
    context.get_mutable_abstract_state(0).set_value(HumanState(
        q=q, goal=goal, placed=(goal,), part_down=(goal, part)))

    def right_palm():
        return SHOULDERS["right"] + human.GetOutputPort("desired_state").Eval(context)[3:6]
    simulator.AdvanceTo(1.0)
    assert right_palm() == pytest.approx(over_cell)
    if arm_leaves:
        human.GetInputPort("body_poses").FixValue(context, poses(np.array([0.0, -0.2, 0.5])))
    simulator.AdvanceTo(3.0)
    home_palm = SHOULDERS["right"] + HOME[3:]
    assert right_palm() == pytest.approx(home_palm if arm_leaves else over_cell)


@pytest.mark.parametrize("arm", ["none", "standing", "moving"])
def test_a_person_refusing_the_part_keeps_the_fastener_in_hand_and_waits_for_an_arm_in_the_way(
        scene, arm):
    """The person (parts right, fasteners left) holds the fastener the robot handed over
    and is offered a part their rules do not allow at their next cell (9): they refuse it
    and fetch, with the right hand, a part that fits the fastener in the left hand, which
    they keep (the fastener is not swapped for another one from the stack). An arm in the
    hand's way to the stack holds them back: standing still, for ARM_PATIENCE_S; moving
    (going somewhere, as an arm putting back the refused part), as long as it moves."""
    from dataclasses import replace as replaced
    from tcirl_drake.systems.simulated_human import ARM_PATIENCE_S, HumanState
    location, tool = 9, "fastener_square_1"
    refused = next(k for k, o in sorted(scene.objects.items()) if o.is_part
                   and not paper_rules().allows(GRID, location, o.kind))
    held_out = (0.24, 0.16, 0.17)
    n = len(_poses(scene))
    human = _human(replaced(scene, arm_chains=((n, n + 1),)), WorkingStyle(), fetch_all=False)
    simulator = Simulator(human)
    context = simulator.get_mutable_context()
    # over the stack's middle, where every fetch passes (or far away)
    arm_at = np.array([0.12, 0.0, 0.30]) if arm != "none" else np.array([-1.0, 0.0, 1.0])

    def poses(t):
        at = arm_at + ([0.0, 0.05 * np.sin(4 * t), 0.0] if arm == "moving" else 0.0)
        return _poses(scene, moved={refused: held_out}) + [RigidTransform(list(at)),
                                                            RigidTransform(list(at + [0, 0, 0.05]))]
    human.GetInputPort("task_state").FixValue(context, TaskState((11, 10)))
    human.GetInputPort("robot_grasp").FixValue(context, (None, refused))
    context.get_mutable_abstract_state(0).set_value(HumanState(q=HOME.copy(), held=(tool, None)))
    t, set_off = 0.0, None
    while t < 3 * ARM_PATIENCE_S and set_off is None:
        t = round(t + 0.02, 6)
        human.GetInputPort("body_poses").FixValue(context, poses(t))
        simulator.AdvanceTo(t)
        s = context.get_abstract_state(0).get_value()
        if s.index < len(s.steps):
            set_off = t
    assert [r[1:] for r in s.refused] == [(refused, location)]
    if arm == "moving":
        assert set_off is None                  # still waiting, the arm still moving
        return
    assert set_off is not None and s.held == (tool, None)
    assert (set_off > ARM_PATIENCE_S) == (arm == "standing") and set_off < ARM_PATIENCE_S + 0.5
    (hand, part), = [(step.hand, step.object_id) for step in s.steps if step.kind == "grasp"]
    assert hand == "right" and paper_rules().allows(GRID, location, scene.objects[part].kind)
    assert same_shape_tool(scene.objects[part].kind, scene.objects[tool].kind)


@pytest.mark.parametrize("holding", [False, True])
def test_a_person_the_robot_brings_nothing_they_lack_fetches_it_after_patience_s(scene, holding):
    """After their first two placements the person waits for the robot. Holding nothing,
    with the robot's grippers empty (it could bring neither object, or left the step to
    the person), they fetch a part and its fastener after PATIENCE_S; with a part set down
    on its cell, the robot carrying only another part (the next step's, over the stack),
    they fetch its fastener after PATIENCE_S (before, a robot holding anything kept them
    waiting)."""
    from tcirl_drake.systems.simulated_human import PATIENCE_S, HumanState
    part, other = "part_blue_square_1", "part_blue_square_2"
    robot = (None, other) if holding else (None, None)
    human, simulator, context = _after_two_placements(scene, robot, {other: (0.085, 0.11, 0.18)})
    context.get_mutable_abstract_state(0).set_value(HumanState(q=HOME.copy()) if not holding else
                                                    HumanState(q=HOME.copy(), goal=9, placed=(9,),
                                                               part_down=(9, part)))
    simulator.AdvanceTo(PATIENCE_S - 0.1)
    s = context.get_abstract_state(0).get_value()
    assert s.index >= len(s.steps)                   # still waiting
    simulator.AdvanceTo(PATIENCE_S + 0.2)
    s = context.get_abstract_state(0).get_value()
    grasps = [(step.hand, step.object_id) for step in s.steps if step.kind == "grasp"]
    if holding:
        (hand, tool), = grasps
        assert hand == "left" and same_shape_tool(scene.objects[part].kind, scene.objects[tool].kind)
    else:
        (part_hand, fetched), (tool_hand, tool) = grasps
        assert (part_hand, tool_hand) == ("right", "left") and s.goal == 9
        assert paper_rules().allows(GRID, 9, scene.objects[fetched].kind)
        assert same_shape_tool(scene.objects[fetched].kind, scene.objects[tool].kind)
