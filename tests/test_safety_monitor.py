"""The safety monitor in the station's plant: nothing at rest, and each kind of
violation when the plant is deliberately put into it (the initial state of a context,
not a move in the middle of a run)."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from tcirl_drake.models.yumi import TCP_OFFSET
from tcirl_drake.runs.report import safety_text
from tcirl_drake.systems.safety_monitor import MIN_CLEARANCE, NEAR_HAND_SPEED, SafetyMonitor
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.station import build_station, default_desired_state

PAPER_4X3 = Path(__file__).resolve().parents[1] / "scenarios" / "paper_4x3.yaml"
PART = "part_red_hex_1"


def _monitored(handling=(None, None)):
    scenario = load_scenario(PAPER_4X3)
    parts = {}

    def add(builder, station):
        plant = station.plant
        for name in ("yumi", "human"):
            model = plant.GetModelInstanceByName(name)
            source = builder.AddSystem(ConstantVectorSource(default_desired_state(plant, model)))
            builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(model))
        monitor = builder.AddNamedSystem("safety_monitor", SafetyMonitor(
            plant, station.scene_graph, SceneIndex.of(plant, station.stock),
            scenario.simulation.time_step))
        builder.Connect(station.scene_graph.get_query_output_port(), monitor.GetInputPort("geometry_query"))
        builder.Connect(plant.get_body_poses_output_port(), monitor.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        monitor.GetInputPort("body_spatial_velocities"))
        for port, value in (("robot_grasp", (None, None)), ("robot_handling", handling)):
            source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(value)))
            builder.Connect(source.get_output_port(), monitor.GetInputPort(port))
        parts["monitor"] = monitor

    station = build_station(scenario, add_systems=add)
    context = station.create_context()
    return station, parts["monitor"], context


def _violations(station, monitor, context, seconds=0.002):
    simulator = Simulator(station.diagram, context)
    simulator.AdvanceTo(seconds)       # the update at t = 0 measures the state as set
    return monitor.GetOutputPort("violations").Eval(monitor.GetMyContextFromRoot(context))


def _tcp(station, context, arm="right"):
    plant = station.plant
    X = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                  plant.GetBodyByName(f"gripper_{arm[0]}_base"))
    return X.multiply(np.array([0.0, 0.0, TCP_OFFSET]))


def test_nothing_is_reported_at_rest_over_half_a_second():
    station, monitor, context = _monitored()
    assert _violations(station, monitor, context, 0.5) == ()


@pytest.mark.parametrize("handling, reported", [((None, None), True), ((None, PART), False)])
def test_an_object_between_the_fingers_is_a_violation_unless_that_arm_is_after_it(handling, reported):
    station, monitor, context = _monitored(handling)
    plant = station.plant
    body = plant.GetBodyByName("part_red_hex", plant.GetModelInstanceByName(PART))
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), body,
                          RigidTransform(_tcp(station, context)))
    violations = _violations(station, monitor, context)
    ours = [v for v in violations if PART in v.what]
    assert bool(ours) is reported, violations
    if reported:
        assert ours[0].kind == "clearance" and ours[0].worst < MIN_CLEARANCE
        assert ours[0].what.startswith(("gripper_r_", "yumi_link_7_r"))
        assert "1 clearance violation" in safety_text(violations) or "clearance violations" in safety_text(violations)


def _put_hand(station, context, hand, position):
    plant = station.plant
    c = plant.GetMyMutableContextFromRoot(context)
    palm = plant.EvalBodyPoseInWorld(c, plant.GetBodyByName(f"{hand}_hand")).translation()
    for axis, k in zip("xyz", range(3)):
        joint = plant.GetJointByName(f"{hand}_hand_{axis}")
        joint.set_translation(c, joint.get_translation(c) + position[k] - palm[k])


def test_a_palm_on_the_gripper_is_a_violation_though_the_physics_lets_it_pass():
    station, monitor, context = _monitored()
    _put_hand(station, context, "left", _tcp(station, context, "right") + [0.0, 0.0, 0.02])
    violations = _violations(station, monitor, context)
    assert any(v.kind == "clearance" and v.what.endswith("the person's left hand")
               and v.what.startswith(("gripper_r_", "yumi_link_")) for v in violations), violations


@pytest.mark.parametrize("hand_offset, reported", [(0.15, True), (0.40, False)])
def test_a_fast_tcp_is_a_violation_only_near_a_hand(hand_offset, reported):
    station, monitor, context = _monitored()
    plant = station.plant
    c = plant.GetMyMutableContextFromRoot(context)
    _put_hand(station, context, "right", _tcp(station, context, "right") + [hand_offset, 0.0, 0.0])
    joint = plant.GetJointByName("yumi_joint_1_r")           # the shoulder swings the arm
    joint.set_angular_rate(c, 2.0)
    violations = [v for v in _violations(station, monitor, context) if v.kind == "speed"]
    assert bool(violations) is reported, violations
    if reported:
        assert violations[0].what == "the right TCP near the person's right hand"
        assert violations[0].worst > NEAR_HAND_SPEED
