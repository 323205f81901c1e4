"""Objects at rest that nothing comes near sleep (their free joints locked, out of SAP's
contact problem) and wake before anything can reach them."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.workcell.resting import WAKE_GAP, RestingObjects
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.station import build_station

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def station():
    return build_station(load_scenario(ROOT / "scenarios" / "paper_4x3.yaml"))


def _resting(station) -> RestingObjects:
    return RestingObjects(station.plant, station.scene_graph, SceneIndex.of(station.plant, station.stock))


def _centre(station, context, object_id):
    plant = station.plant
    return plant.EvalBodyPoseInWorld(context, station.object_bodies[object_id]).translation()


def _put_palm(station, context, hand, position):
    plant = station.plant
    palm = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"{hand}_hand")).translation()
    for k, axis in enumerate("xyz"):
        joint = plant.GetJointByName(f"{hand}_hand_{axis}")
        joint.set_translation(context, joint.get_translation(context) + position[k] - palm[k])


def test_the_stack_sleeps_and_a_palm_wakes_what_it_comes_near(station):
    resting, plant = _resting(station), station.plant
    root = station.create_context()
    context = plant.GetMyMutableContextFromRoot(root)
    resting.update(root)
    everything = {item.id for item in station.stock}
    assert resting.asleep(context) == everything     # the arms and the hands are far away
    target = "part_red_square_1"
    centre = _centre(station, context, target)
    home = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("right_hand")).translation().copy()
    _put_palm(station, context, "right", centre + [0.0, 0.0, 0.10])   # a palm 10 cm above it
    resting.update(root)
    awake = everything - resting.asleep(context)
    assert target in awake
    # only the objects near the palm woke
    assert all(np.linalg.norm(_centre(station, context, o) - centre) < 0.1 + WAKE_GAP + 0.1
               for o in awake), awake
    _put_palm(station, context, "right", home)
    resting.update(root)
    assert resting.asleep(context) == everything


def test_a_held_or_moving_object_stays_awake(station):
    resting, plant = _resting(station), station.plant
    root = station.create_context()
    context = plant.GetMyMutableContextFromRoot(root)
    resting.update(root, held={"fastener_hex_2"})
    assert "fastener_hex_2" not in resting.asleep(context)
    body = station.object_bodies["part_blue_hex_1"]
    resting.update(root)
    assert "part_blue_hex_1" in resting.asleep(context)
    plant.GetJointByName(body.name(), body.model_instance()).Unlock(context)
    plant.SetFreeBodySpatialVelocity(context, body, SpatialVelocity(np.zeros(3), [0.0, 0.05, 0.0]))
    resting.update(root)
    assert "part_blue_hex_1" not in resting.asleep(context)


def test_a_sleeping_object_is_held_where_it_lay_and_falls_back_on_the_desk_once_woken(station):
    # Lifted 2 cm off its slot and at rest, with nothing near: it sleeps in the air (the
    # lock holds it), and the physics moves it again as soon as it wakes.
    resting, plant = _resting(station), station.plant
    simulator = Simulator(station.diagram, station.create_context())
    root = simulator.get_mutable_context()
    context = plant.GetMyMutableContextFromRoot(root)
    body = station.object_bodies["part_yellow_hex_1"]
    on_slot = plant.EvalBodyPoseInWorld(context, body).translation().copy()
    lifted = RigidTransform(on_slot + [0, 0, 0.02])
    plant.SetFreeBodyPose(context, body, lifted)
    resting.update(root)
    assert "part_yellow_hex_1" in resting.asleep(context)
    simulator.AdvanceTo(0.3)
    assert np.allclose(plant.EvalBodyPoseInWorld(context, body).translation(), lifted.translation())
    resting.update(root, held={"part_yellow_hex_1"})     # woken
    simulator.AdvanceTo(1.0)
    # on the desk again, not through it (its contact with the desk is back)
    assert plant.EvalBodyPoseInWorld(context, body).translation() == pytest.approx(on_slot, abs=0.002)


def _pairs_between(station, root, a: str, b: str) -> int:
    """How many contact points SceneGraph finds between objects a and b."""
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    query = station.scene_graph.get_query_output_port().Eval(station.scene_graph.GetMyContextFromRoot(root))
    bodies = {station.object_bodies[a].index(), station.object_bodies[b].index()}
    return sum({plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index() for g in (p.id_A, p.id_B)}
               == bodies for p in query.ComputePointPairPenetration())


def test_objects_asleep_one_on_another_leave_the_contact_problem_until_one_wakes(station):
    # A fastener resting on its part (as on an assembled cell): asleep together, the
    # contact between them is filtered out; awake again, it is back.
    resting, plant = _resting(station), station.plant
    root = station.create_context()
    context = plant.GetMyMutableContextFromRoot(root)
    part, fastener = "part_blue_hex_1", "fastener_hex_2"
    top = _centre(station, context, part) + [0.0, 0.0, 0.01]          # parts are 2 cm high
    plant.SetFreeBodyPose(context, station.object_bodies[fastener],
                          RigidTransform(top + [0.0, 0.0, 0.015 + 0.001 - 0.0005]))  # feet 0.5 mm in
    assert _pairs_between(station, root, part, fastener) > 0
    resting.update(root)
    assert {part, fastener} <= resting.asleep(context)
    assert _pairs_between(station, root, part, fastener) == 0
    resting.update(root, held={part})
    assert part not in resting.asleep(context) and fastener in resting.asleep(context)
    assert _pairs_between(station, root, part, fastener) > 0
