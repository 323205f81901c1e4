"""One diagram, one Simulator: the robot picks a part with one arm and a fastener with
the other, hands both to the person's hands, and the person places them at a cell."""

from pathlib import Path

import numpy as np
import pytest

from tcirl_drake.learning.assistance import Assistance, Delivery
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.simulation import build_workcell, run
from tcirl_drake.workcell.station import build_station
from tcirl_drake.systems.arm_planner import ArmPlanner
from tcirl_drake.systems.delivery_planner import DeliveryPlanner
from tcirl_drake.systems.policy import PolicyCommand
from tcirl_drake.workcell.station import GRASP_TCP_HEIGHT, YUMI_POSE
from tcirl_drake.task import AssemblyGrid

ROOT = Path(__file__).resolve().parents[1]
GRID = AssemblyGrid(4, 3)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "scenarios" / "paper_4x3.yaml")


def _delivery(stock, object_id, arm, hand):
    item = stock[object_id]
    return Delivery(item.id, item.kind, arm, 0.0, hand, item.position)


def test_one_handover_ends_with_the_part_in_its_cell(scenario):
    stock = {i.id: i for i in scenario.workcell.stack_placement().stock(scenario.workcell.catalogue())}
    command = PolicyCommand((), 11, Assistance(
        11, _delivery(stock, "part_blue_hex_1", "right", "right"),
        _delivery(stock, "fastener_hex_3", "left", "left")))
    workcell = build_workcell(scenario, GRID, scenario.teaching.human, fixed_command=command,
                              human_first=0)

    def done(w):
        h = w.human.GetMyContextFromRoot(w.context)
        return 11 in w.human.placed_by_me(h) and w.human.idle(h) and 11 in w.task_state().placed

    ports = []     # (handling, grasp) of the controller whenever they change
    chunks = []    # after each chunk: the objects asleep (workcell/resting.py), the grasp

    def watch(w):
        c = w.controller.GetMyContextFromRoot(w.context)
        chunks.append((w.resting.asleep(w.station.plant.GetMyContextFromRoot(w.context)),
                       w.controller.GetOutputPort("grasp").Eval(c)))
        now = (w.controller.GetOutputPort("handling").Eval(c), w.controller.GetOutputPort("grasp").Eval(c))
        if not ports or ports[-1] != now:
            ports.append(now)

    timing = run(workcell, done, max_time=60.0, progress=watch)
    assert timing["failed"] is None
    assert timing["simulated_s"] < 60.0, "the handover did not finish"
    # Each arm is after its object before it grasps it, and after nothing once it has let go
    # (what the safety monitor lets that gripper touch).
    # (both lie on the right arm's half: the right arm brings both, the part first, not
    # the policy's nearer arm, and the left arm stays out of the stack)
    assert [(o, a) for _, o, a, _ in workcell.arm_notes().plans] == [
        ("part_blue_hex_1", "right"), ("fastener_hex_3", "right")]
    k, seen = 1, []
    for handling, grasp in ports:
        if (handling[k], grasp[k]) != (seen[-1] if seen else (None, None)):
            seen.append((handling[k], grasp[k]))
    assert seen == [("part_blue_hex_1", None), ("part_blue_hex_1", "part_blue_hex_1"), (None, None),
                    ("fastener_hex_3", None), ("fastener_hex_3", "fastener_hex_3"), (None, None)]
    assert all(handling[0] is None and grasp[0] is None for handling, grasp in ports)
    assert ports[-1] == ((None, None), (None, None))
    # Both slept on the stack until an arm came for them, and had woken before its gripper
    # closed on them; most of the stack slept through the run.
    for object_id in ("part_blue_hex_1", "fastener_hex_3"):
        assert object_id in chunks[0][0]
        grasped = next(i for i, (_, grasp) in enumerate(chunks) if grasp[k] == object_id)
        assert object_id not in chunks[grasped - 1][0]
    assert np.mean([len(a) for a, _ in chunks]) > len(stock) - 8
    # The monitor measured the run in the plant; whatever it found names bodies and times.
    for v in workcell.violations():
        assert v.kind in ("clearance", "speed") and 0.0 <= v.start <= v.end <= timing["simulated_s"]
    # From the plant's state alone: the part lies in cell 11, the fastener on it.
    plant = workcell.station.plant
    context = plant.GetMyContextFromRoot(workcell.context)
    cell = np.array(scenario.workcell.grid_placement().cell_centre(GRID, 11))
    half = scenario.workcell.cell_size / 2
    part = plant.EvalBodyPoseInWorld(context, workcell.station.object_bodies["part_blue_hex_1"]).translation()
    tool = plant.EvalBodyPoseInWorld(context, workcell.station.object_bodies["fastener_hex_3"]).translation()
    assert np.all(np.abs(part[:2] - cell[:2]) < half) and part[2] < 0.02
    assert np.linalg.norm(tool[:2] - part[:2]) < 0.01 and tool[2] > part[2] + 0.015
    # Each object went from its arm to the hand the person uses for it.
    assert [(o, g) for _, o, g in workcell.handovers] == [
        ("part_blue_hex_1", "human_right"), ("fastener_hex_3", "human_left")]
    assert workcell.held == set()
    assert workcell.task_state().tools == ((11, "fastener_hex_3"),)


def test_both_arms_fetch_at_once(scenario):
    """Part and fastener from opposite sides of the stack, each to the hand on its own
    side: the two arms set off together (the left arm for the fastener long before the
    person has taken the part from the right arm), and both still end up placed."""
    from dataclasses import replace
    stock = {i.id: i for i in scenario.workcell.stack_placement().stock(scenario.workcell.catalogue())}
    command = PolicyCommand((), 11, Assistance(
        11, _delivery(stock, "part_blue_square_1", "right", "left"),
        _delivery(stock, "fastener_square_1", "left", "right")))
    workcell = build_workcell(scenario, GRID, replace(scenario.teaching.human, tool_hand="right"),
                              fixed_command=command, human_first=0)

    def done(w):
        h = w.human.GetMyContextFromRoot(w.context)
        return 11 in w.task_state().placed and w.human.idle(h) and \
            w.controller.idle(w.controller.GetMyContextFromRoot(w.context))

    timing = run(workcell, done, max_time=60.0)
    assert timing["failed"] is None
    assert timing["simulated_s"] < 60.0, "the handover did not finish"
    started = {o: t for t, o, _ in workcell.arm_notes().started}
    taken = {o: t for t, o, _ in workcell.handovers}
    assert abs(started["fastener_square_1"] - started["part_blue_square_1"]) < 0.05
    assert started["fastener_square_1"] < taken["part_blue_square_1"] - 2.0
    assert [(o, g) for _, o, g in workcell.handovers] == [
        ("part_blue_square_1", "human_left"), ("fastener_square_1", "human_right")]
    assert workcell.task_state().tools == ((11, "fastener_square_1"),)
    assert workcell.held == set() and workcell.arm_notes().tight == ()


def test_an_unreachable_delivery_is_reported_before_any_arm_moves(scenario):
    station = build_station(scenario)
    deliveries = DeliveryPlanner(ArmPlanner(YUMI_POSE, seeds=3), {"part_red_hex_1": GRASP_TCP_HEIGHT})
    stock = {i.id: i for i in station.stock}
    far = Delivery("part_red_hex_1", stock["part_red_hex_1"].kind, "left", 0.0, "right",
                   (0.75, 0.0, 0.0))
    planned = deliveries.plan_assistance(Assistance(0, far, far), np.zeros(18), 0.0)
    assert planned.steps == []
    object_id, arm, reason = planned.notes.failures[0]
    assert (object_id, arm) == ("part_red_hex_1", "left")
    assert "the left arm cannot reach" in reason and "the right arm cannot reach" in reason


def test_a_refused_part_goes_back_to_its_slot(scenario, paper_logs, catalogue):
    from dataclasses import replace
    from tcirl_drake.learning.model import LearningSettings, extend_task_model, learn_task_model
    from tcirl_drake.workcell.scenario import RuleConfig
    # The taught model only: learning online, the robot would take the person's red part
    # at 11 as evidence and offer red at 10, and nothing would be refused.
    model = extend_task_model(learn_task_model(paper_logs, LearningSettings(learn_online=False),
                                               catalogue.part_kinds), GRID)
    # The person taught red above and blue below, but now wants the opposite.
    contrary = replace(scenario.teaching.human, rules=[
        RuleConfig({"colour": "blue"}, "upper_half"), RuleConfig({"colour": "red"}, "lower_half")])
    workcell = build_workcell(scenario, GRID, contrary, model=model, human_first=1)

    def done(w):      # the refused part put back, and everything let go of
        refused = w.human.refused(w.human.GetMyContextFromRoot(w.context))
        return len(w.task_state().placed) >= 2 and refused and \
            refused[0][1] in [o for _, o, _ in w.arm_notes().returned] \
            and not any(g.startswith("robot") for g, _ in w.held)

    timing = run(workcell, done, max_time=120.0)
    assert timing["failed"] is None and timing["simulated_s"] < 120.0
    state = workcell.task_state()
    assert state.placed[:2] == (11, 10)
    parts = dict(state.parts)
    assert all(catalogue[parts[k]].kind.get("colour") == "red" for k in (11, 10))
    (t, refused, location), = workcell.human.refused(workcell.human.GetMyContextFromRoot(workcell.context))
    assert location == 10 and catalogue[refused].kind.get("colour") == "blue"
    # the refused part goes back, and so does any fastener fetched for it: the person
    # left it held out, so the arm put it back before they fetched their own, making room
    # at the stack, and no hand went through an arm on its way there
    assert refused in [o for _, o in workcell.arm_declines()]
    assert not [v.describe() for v in workcell.violations() if "hand" in v.what]
    returned = [o for _, o, _ in workcell.arm_notes().returned]
    assert refused in returned and all(not catalogue[o].is_part for o in returned if o != refused)
    plant = workcell.station.plant
    context = plant.GetMyContextFromRoot(workcell.context)
    for object_id in returned:
        slot = np.array(workcell.station.stock.item(object_id).position)
        where = plant.EvalBodyPoseInWorld(context, workcell.station.object_bodies[object_id]).translation()
        assert np.linalg.norm(where[:2] - slot[:2]) < 0.01      # back on its stack slot


def _policy_beside_a_plant(scenario, tmp_path):
    """The workcell's policy, a mutable plant context to move objects in, and a function
    that evaluates the policy's body_poses input (what it sees)."""
    from tcirl_drake.runs.main_job import run_scenario
    extended = run_scenario(scenario, tmp_path, scripted=True).extended
    workcell = build_workcell(scenario, GRID, scenario.collaboration_human, model=extended)
    plant, policy = workcell.station.plant, workcell.policy
    context = plant.GetMyMutableContextFromRoot(workcell.simulator.get_mutable_context())

    def body(object_id):
        kind = object_id.rsplit("_", 1)[0]
        return plant.GetBodyByName(kind, plant.GetModelInstanceByName(object_id))

    def seen():
        return policy.GetInputPort("body_poses").Eval(policy.GetMyContextFromRoot(workcell.context))
    return policy, plant, context, body, seen


def test_an_object_knocked_off_the_stack_no_longer_counts_as_stock_and_is_named(scenario, tmp_path):
    from pydrake.math import RigidTransform
    from tcirl_drake.systems.assembly_state import TaskState
    policy, plant, context, body, seen = _policy_beside_a_plant(scenario, tmp_path)
    plant.SetFreeBodyPose(context, body("fastener_square_3"), RigidTransform([0.05, 0.40, 0.01]))
    poses = seen()
    assert "fastener_square_3" not in {item.id for item in policy.stock(poses)}
    strays = policy.strays(poses, TaskState(), set())
    assert [o for o, _ in strays] == ["fastener_square_3"]
    np.testing.assert_allclose(strays[0][1], [0.05, 0.40, 0.01])
    assert policy.strays(poses, TaskState(), {"fastener_square_3"}) == []


def test_an_object_lifted_straight_up_from_its_slot_is_not_stock(scenario, tmp_path):
    # seen in a Table III run: fastener_square_4 16 cm above its slot, just under the left
    # gripper (which the controller believed empty), and the robot set off to fetch it
    from pydrake.math import RigidTransform
    policy, plant, context, body, seen = _policy_beside_a_plant(scenario, tmp_path)
    resting = plant.GetFreeBodyPose(context, body("fastener_square_4")).translation()
    assert "fastener_square_4" in {item.id for item in policy.stock(seen())}
    plant.SetFreeBodyPose(context, body("fastener_square_4"), RigidTransform(resting + [0.0, 0.0, 0.15]))
    assert "fastener_square_4" not in {item.id for item in policy.stock(seen())}


def test_the_policy_learns_from_the_parts_the_estimator_reports(scenario, tmp_path):
    """The simulation's policy passes the placements it observes to the learner: a red
    part where blue was taught turns the next offer near it red."""
    from tcirl_drake.systems.assembly_state import TaskState
    from tcirl_drake.task.stock import Stock
    policy, plant, context, body, seen = _policy_beside_a_plant(scenario, tmp_path)
    stock = policy.stock(seen())
    placed = {colour: [item.id for item in stock.parts() if item.kind.get("colour") == colour][:2]
              for colour in ("red", "blue")}
    rest = Stock([item for item in stock if item.id not in sum(placed.values(), [])])

    def offered(colour):
        state = TaskState(placed=(11, 10), parts=tuple(zip((11, 10), placed[colour])))
        command = policy.command_for(state, rest)
        assert command.prediction == 9
        return command.outcome.part.kind.get("colour")
    assert offered("blue") == "blue"          # as taught: the lower rows blue
    assert offered("red") == "red"            # as the person does it today


def test_the_next_step_is_fetched_while_the_person_assembles(scenario):
    """A command with the step after it (``ahead``): once the person has both objects for
    cell 11, the arms fetch the pair for cell 10 and hold it out while the person is still
    placing at 11, so both are there when the person's hands come free; the person takes
    them and places at 10 without fetching anything."""
    stock = {i.id: i for i in scenario.workcell.stack_placement().stock(scenario.workcell.catalogue())}
    command = PolicyCommand((), 11, Assistance(
        11, _delivery(stock, "part_blue_square_1", "right", "right"),
        _delivery(stock, "fastener_square_1", "left", "left")), ahead=Assistance(
        10, _delivery(stock, "part_blue_square_2", "right", "right"),
        _delivery(stock, "fastener_square_2", "left", "left")))
    from dataclasses import replace
    ahead = replace(scenario, collaboration=replace(scenario.collaboration, fetch_ahead=True))
    workcell = build_workcell(ahead, GRID, scenario.teaching.human, fixed_command=command,
                              human_first=0)

    def done(w):
        h = w.human.GetMyContextFromRoot(w.context)
        return {10, 11} <= set(w.task_state().placed) and w.human.idle(h)

    timing = run(workcell, done, max_time=90.0)
    assert timing["failed"] is None and timing["simulated_s"] < 90.0
    state = workcell.task_state()
    assert state.placed == (11, 10)
    assert dict(state.parts) == {11: "part_blue_square_1", 10: "part_blue_square_2"}
    assert dict(state.tools) == {11: "fastener_square_1", 10: "fastener_square_2"}
    # every object came from the robot, none from the person's own fetching
    assert [o for _, o, _ in workcell.handovers] == [
        "part_blue_square_1", "fastener_square_1", "part_blue_square_2", "fastener_square_2"]
    planned = {o: t for t, o, _, _ in workcell.arm_notes().plans}
    handed = {o: t for t, o, _ in workcell.handovers}
    # planned while the person was still assembling at 11: before they had its fastener
    # (each part here lies on the other arm's half of the stack, so that arm first tucks
    # back out of the way)
    assert planned["part_blue_square_2"] < handed["fastener_square_1"]
    assert workcell.held == set()
