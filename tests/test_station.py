"""The workcell in Drake: our own models, offline, at the facts sheet's numbers."""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from tcirl_drake.models.package import MODELS_DIR, YUMI_URL, add_model_package
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.workcell.station import build_station
from tcirl_drake.models.yumi import ARM_JOINTS, SYNC_POSE_DEG

ROOT = Path(__file__).resolve().parents[1]
# (lower, upper, velocity) per ABB axis, facts §3.
LIMITS = {1: (-2.94088, 2.94088, 3.14159), 2: (-2.50455, 0.75922, 3.14159),
          7: (-2.94088, 2.94088, 3.14159), 3: (-2.15548, 1.39626, 3.14159),
          4: (-5.06145, 5.06145, 6.98132), 5: (-1.53589, 2.40855, 6.98132),
          6: (-3.99680, 3.99680, 6.98132)}


@pytest.fixture(scope="module")
def yumi():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_model_package(parser)
    model = parser.AddModels(url=YUMI_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("yumi_body"))
    plant.Finalize()
    return plant, model


@pytest.fixture(scope="module")
def station():
    return build_station(load_scenario(ROOT / "scenarios" / "paper_4x3.yaml"))


def _load_generator(path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_model_files_are_up_to_date():
    assert (MODELS_DIR / "yumi" / "yumi.urdf").read_text() == \
        _load_generator(MODELS_DIR / "yumi" / "make_yumi.py").urdf(), \
        "run python models/yumi/make_yumi.py"
    for name, text in _load_generator(MODELS_DIR / "workspace" / "make_workspace.py").files().items():
        assert (MODELS_DIR / "workspace" / name).read_text() == text, \
            "run python models/workspace/make_workspace.py"


def test_station_loads_with_the_network_unavailable(tmp_path):
    # A fresh network namespace has no interfaces at all: any download (for example of
    # package://drake_models) would fail.
    if subprocess.run(["unshare", "--net", "true"], capture_output=True).returncode != 0:
        pytest.skip("unshare --net is not permitted here, so the network cannot be cut off")
    code = ("from tcirl_drake.workcell.scenario import load_scenario\n"
            "from tcirl_drake.workcell.station import build_station\n"
            f"s = build_station(load_scenario({str(ROOT / 'scenarios' / 'paper_4x3.yaml')!r}))\n"
            "print(s.plant.num_bodies())")
    out = subprocess.run(["unshare", "--net", sys.executable, "-c", code], capture_output=True,
                         text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) > 50


def test_yumi_has_14_arm_joints_and_4_fingers_with_the_facts_limits(yumi):
    plant, model = yumi
    for side in "rl":
        for number, (lower, upper, velocity) in LIMITS.items():
            joint = plant.GetJointByName(f"yumi_joint_{number}_{side}")
            assert joint.position_lower_limits()[0] == pytest.approx(lower)
            assert joint.position_upper_limits()[0] == pytest.approx(upper)
            assert joint.velocity_upper_limits()[0] == pytest.approx(velocity)
        for finger in ("joint", "joint_m"):
            joint = plant.GetJointByName(f"gripper_{side}_{finger}")
            assert (joint.position_lower_limits()[0], joint.position_upper_limits()[0]) == (0, 0.025)
    assert plant.num_positions() == 18 and plant.num_actuators() == 18
    mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(model))
    assert 36 < mass < 40          # ABB: 38 kg


def test_arm_joints_are_in_physical_order(yumi):
    plant, _ = yumi
    # Joint 7 (the arm-angle axis) is third from the body: its child is link 3.
    assert plant.GetJointByName("yumi_joint_7_r").child_body().name() == "yumi_link_3_r"
    assert plant.GetJointByName("yumi_joint_3_r").child_body().name() == "yumi_link_4_r"


def test_tcps_at_the_synchronisation_pose(yumi):
    plant, _ = yumi
    context = plant.CreateDefaultContext()
    for side, degrees in SYNC_POSE_DEG.items():
        for number, angle in zip(ARM_JOINTS, degrees):
            plant.GetJointByName(f"yumi_joint_{number}_{side}").set_angle(context, math.radians(angle))
    expected = {"r": (0.0892, -0.1563, 0.1464), "l": (0.0886, 0.1573, 0.1466)}  # facts §7
    for side, position in expected.items():
        X = plant.CalcRelativeTransform(context, plant.GetFrameByName("yumi_body"),
                                        plant.GetFrameByName(f"tcp_{side}"))
        assert np.linalg.norm(X.translation() - position) < 0.005
        # The TCP is 0.1142 m along the flange's z axis.
        X_flange = plant.CalcRelativeTransform(context, plant.GetFrameByName(f"gripper_{side}_base"),
                                               plant.GetFrameByName(f"tcp_{side}"))
        assert X_flange.translation() == pytest.approx([0, 0, 0.1142])


def test_nothing_collides_in_the_default_state(station):
    context = station.diagram.CreateDefaultContext()
    query = station.scene_graph.get_query_output_port().Eval(
        station.scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    for pair in query.ComputePointPairPenetration():
        names = sorted((inspector.GetName(pair.id_A), inspector.GetName(pair.id_B)))
        # Only the feet an object stands on may touch the desk, and only just.
        assert names[0] == "desk::top" and "::foot_" in names[1], names
        assert pair.depth < 1e-6
    robot = [p for p in query.ComputeSignedDistancePairwiseClosestPoints(0.05)
             if "yumi::" in inspector.GetName(p.id_A) + inspector.GetName(p.id_B)]
    assert all(p.distance > 0.005 for p in robot)


def test_every_stack_object_rests_at_its_pose_after_one_second(station):
    simulator = Simulator(station.diagram, station.create_context())
    plant = station.plant
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    start = {k: plant.EvalBodyPoseInWorld(context, b).translation().copy()
             for k, b in station.object_bodies.items()}
    for item in station.stock:  # the bodies start on their stack slots
        assert start[item.id][:2] == pytest.approx(item.position[:2])
    simulator.AdvanceTo(1.0)
    for k, body in station.object_bodies.items():
        assert np.linalg.norm(plant.EvalBodyPoseInWorld(context, body).translation() - start[k]) < 1e-3
        assert np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(context, body).translational()) < 1e-3
    assert len(station.object_bodies) == 33


def test_show_writes_a_static_page(tmp_path):
    from tcirl_drake.cli import main
    page = tmp_path / "show.html"
    assert main(["show", str(ROOT / "scenarios" / "paper_4x3.yaml"), "--html", str(page),
                 "--seconds", "0.1"]) == 0
    text = page.read_text()
    assert len(text) > 1_000_000 and "meshcat" in text.lower()  # the scene is checked in a browser


def test_committed_diagrams_are_up_to_date(tmp_path):
    from tcirl_drake.cli import main
    assert main(["diagram", str(ROOT / "scenarios" / "paper_4x3.yaml"), "--out", str(tmp_path)]) == 0
    for name in ("station", "collaboration"):
        assert (ROOT / "diagrams" / f"{name}.dot").read_text() == (tmp_path / f"{name}.dot").read_text(), \
            "run: tcirl-drake diagram scenarios/paper_4x3.yaml"


def test_the_collaboration_diagram_names_every_system_and_wires_the_loop():
    from tcirl_drake.runs.main_job import scripted_run
    from tcirl_drake.workcell.simulation import build_workcell
    scenario = load_scenario(ROOT / "scenarios" / "small_2x2.yaml")
    extended = scripted_run(scenario, None).extended
    workcell = build_workcell(scenario, extended.grid, scenario.collaboration_human, model=extended)
    diagram = workcell.station.diagram
    assert diagram.get_name() == "tcirl_collaboration"
    names = {system.get_name() for system in diagram.GetSystems()}
    assert {"plant", "scene_graph", "hand_tracking_sensor", "assembly_state_estimator",
            "tcirl_policy", "dual_arm_controller", "simulated_human"} <= names
    assert not any(name.startswith("drake/") for name in names), names   # Drake's unnamed default
    connections = {(source.get_name(), source.get_output_port(int(output)).get_name(),
                    sink.get_name(), sink.get_input_port(int(input_)).get_name())
                   for (sink, input_), (source, output) in diagram.connection_map().items()}
    assert ("tcirl_policy", "command", "dual_arm_controller", "command") in connections
    assert ("assembly_state_estimator", "task_state", "tcirl_policy", "task_state") in connections
    assert ("hand_tracking_sensor", "held_objects", "dual_arm_controller", "human_holds") in connections
    assert ("dual_arm_controller", "desired_state", "plant", "yumi_desired_state") in connections


def test_no_lcm_in_the_station(station):
    names = [type(system).__name__ for system in station.diagram.GetSystems()]
    assert not any("Lcm" in name for name in names), names
