"""The workcell as one Drake diagram (layer 4): a scenario becomes MultibodyPlant +
SceneGraph with the YuMi, the desk, the stack of parts and fasteners, the human's hands
and (optionally) Meshcat.

Models are placed with Drake model directives; every object is a free body resting on
the desk at its stack pose. The YuMi's and the hands' joints are held by the plant's own
PD controllers (SAP), whose desired states come from the diagram's inputs, so the
physics runs in C++ at every step and Python systems only set targets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.geometry import (Box, CollisionFilterDeclaration, GeometrySet, MeshcatVisualizer, MeshcatVisualizerParams, Role,
                              SceneGraph)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import (AddModel, AddWeld, ModelDirective, ModelDirectives,
                                       Parser, ProcessModelDirectives)
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from tcirl_drake.models.package import (YUMI_URL, add_model_package, model_file_url, object_body_name,
                                object_model_file, WORKSPACE)
from tcirl_drake.systems.simulated_human import HAND_HOLD_OFFSET, HANDS
from tcirl_drake.models.yumi import ARM_JOINTS, SYNC_POSE_DEG, TCP_OFFSET
from tcirl_drake.workcell.scenario import Scenario
from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.task.layout import PERSON_POSITION
from tcirl_drake.task.objects import ObjectInfo
from tcirl_drake.task.stock import Stock

# yumi_body sits 0.1 m above the desk (the body's underside at z = -0.1, facts §1), facing
# +x; the human's torso frame is on the far side of the desk (workcell.person_position).
YUMI_POSE = RigidTransform([-0.30, 0.0, 0.10])
FINGER_OPEN = 0.02
HAND_HOME = {"x": -0.25, "y": 0.0, "z": -0.10}   # hand slides, from the shoulder points
# Stiff, because SAP's joint PD is implicit: at p = 3000 the arm holds the sync pose to
# 2 mrad against gravity (TCP within 1 mm), with no Python gravity compensation.
ARM_GAINS = PdControllerGains(p=5000.0, d=250.0)
WRIST_GAINS = PdControllerGains(p=1000.0, d=50.0)
FINGER_GAINS = PdControllerGains(p=400.0, d=10.0)
HAND_GAINS = PdControllerGains(p=800.0, d=80.0)


def directives(stock: Stock, robot_url: str = YUMI_URL,
               person: tuple[float, float] = PERSON_POSITION) -> ModelDirectives:
    """Model directives of the whole workcell, the person standing at ``person`` (x, y)."""
    def weld(parent: str, child: str, pose: RigidTransform) -> ModelDirective:
        return ModelDirective(add_weld=AddWeld(
            parent=parent, child=child,
            X_PC=Transform(translation=pose.translation(),
                           rotation=Rotation.Rpy(deg=np.degrees(pose.rotation().ToRollPitchYaw().vector())))))
    items = [ModelDirective(add_model=AddModel(name="desk", file=f"{WORKSPACE}/desk.sdf")),
             weld("world", "desk::desk", RigidTransform()),
             ModelDirective(add_model=AddModel(name="yumi", file=robot_url)),
             weld("world", "yumi::yumi_body", YUMI_POSE),
             ModelDirective(add_model=AddModel(name="human", file=f"{WORKSPACE}/human.sdf")),
             weld("world", "human::torso", RigidTransform([person[0], person[1], 0.0]))]
    for item in stock:
        x, y, z = item.position
        pose = Transform(translation=[x, y, z + resting_height(item.info)])
        items.append(ModelDirective(add_model=AddModel(
            name=item.id, file=object_model_file(item.info),
            default_free_body_pose={object_body_name(item.info): pose})))
    return ModelDirectives(directives=items)


GRASPERS = ("robot_left", "robot_right", "human_left", "human_right")
GRASP_TCP_HEIGHT = 0.035              # TCP above the desk when grasping: fingertips 13 mm up


def grasp_offset(grasper: str, info: ObjectInfo) -> RigidTransform:
    """X_GO: where a grasped object sits in the grasper's body frame. The gripper holds it
    centred between the fingers with the TCP z axis pointing down into it; a hand (which
    only translates) holds it upright in front of its fingers, towards the robot, so a
    hand can take an object that a gripper holds from above."""
    centre = resting_height(info) - 0.001          # object centre above its base
    if grasper.startswith("robot"):
        return RigidTransform(RotationMatrix.MakeXRotation(math.pi),
                              [0.0, 0.0, TCP_OFFSET + GRASP_TCP_HEIGHT - centre])
    return RigidTransform(-HAND_HOLD_OFFSET)


def grasper_body_name(grasper: str) -> str:
    return {"robot_left": "gripper_l_base", "robot_right": "gripper_r_base",
            "human_left": "left_hand", "human_right": "right_hand"}[grasper]


def resting_height(info: ObjectInfo) -> float:
    """Height of an object's origin above the surface it stands on (its feet reach 1 mm
    below its base, see models/workspace/make_workspace.py)."""
    return (0.02 if info.is_part else 0.03) / 2 + 0.001


@dataclass
class Station:
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    meshcat: object | None
    stock: Stock
    grid: AssemblyGrid
    object_bodies: dict[str, object] = field(default_factory=dict)
    grasp_constraints: dict[tuple[str, str], object] = field(default_factory=dict)
    directives: ModelDirectives | None = None      # what the plant was built from

    def initialize(self, root_context) -> None:
        """Put a new diagram context in the starting state: nothing is held."""
        context = self.plant.GetMyMutableContextFromRoot(root_context)
        for constraint in self.grasp_constraints.values():
            self.plant.SetConstraintActiveStatus(context, constraint, False)

    def create_context(self):
        context = self.diagram.CreateDefaultContext()
        self.initialize(context)
        return context

    def set_held(self, root_context, grasper: str, object_id: str, held: bool) -> None:
        """Switch the weld between a grasper and an object (from the loop that advances
        the simulator: the status lives in the plant's context)."""
        context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetConstraintActiveStatus(context, self.grasp_constraints[grasper, object_id], held)

    def held_by(self, root_context, grasper: str) -> list[str]:
        context = self.plant.GetMyContextFromRoot(root_context)
        return [object_id for (g, object_id), c in self.grasp_constraints.items()
                if g == grasper and self.plant.GetConstraintActiveStatus(context, c)]

    def yumi(self):
        return self.plant.GetModelInstanceByName("yumi")

    def human(self):
        return self.plant.GetModelInstanceByName("human")


def _register_grid_cells(plant: MultibodyPlant, scenario: Scenario, grid: AssemblyGrid) -> None:
    placement = scenario.workcell.grid_placement()
    size = 0.9 * placement.cell_size
    for location in range(grid.n):
        x, y, z = placement.cell_centre(grid, location)
        plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([x, y, z + 0.0005]),
                                     Box(size, size, 0.001), f"grid_cell_{location}",
                                     np.array([0.92, 0.92, 0.85, 1.0]))


def _add_grasp_constraints(plant: MultibodyPlant, stock: Stock) -> dict:
    """One weld constraint (SAP) per grasper and object; the station starts them off."""
    constraints = {}
    for grasper in GRASPERS:
        body = plant.GetBodyByName(grasper_body_name(grasper))
        for item in stock:
            target = plant.GetBodyByName(object_body_name(item.info),
                                         plant.GetModelInstanceByName(item.id))
            constraints[grasper, item.id] = plant.AddWeldConstraint(
                body, grasp_offset(grasper, item.info), target, RigidTransform())
    return constraints


def _hands_pass_through_objects(plant: MultibodyPlant, scene_graph: SceneGraph, stock: Stock) -> None:
    """The simulated hands do not collide with the objects, the robot or each other: a
    real person's fingers find their way between parts and around the robot, and the
    simulated person plans no such paths; box-shaped palms would knock things over or
    push the gripper. (What a hand holds still collides with everything.)"""
    hands = GeometrySet([g for side in ("left", "right")
                         for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(f"{side}_hand"))])
    objects = GeometrySet([g for item in stock for g in plant.GetCollisionGeometriesForBody(
        plant.GetBodyByName(object_body_name(item.info), plant.GetModelInstanceByName(item.id)))])
    robot = GeometrySet([g for b in plant.GetBodyIndices(plant.GetModelInstanceByName("yumi"))
                         for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))])
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeBetween(hands, objects).ExcludeBetween(hands, robot)
        .ExcludeWithin(hands))


def _set_gains(plant: MultibodyPlant) -> None:
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        name = actuator.joint().name()
        if name.startswith("gripper_"):
            gains = FINGER_GAINS
        elif name.startswith("yumi_joint_"):
            gains = WRIST_GAINS if name.split("_")[2] in ("4", "5", "6") else ARM_GAINS
        else:
            gains = HAND_GAINS
        actuator.set_controller_gains(gains)


def _set_default_poses(plant: MultibodyPlant) -> None:
    for side, degrees in SYNC_POSE_DEG.items():
        for number, angle in zip(ARM_JOINTS, degrees):
            plant.GetJointByName(f"yumi_joint_{number}_{side}").set_default_angle(math.radians(angle))
        for finger in ("joint", "joint_m"):
            plant.GetJointByName(f"gripper_{side}_{finger}").set_default_translation(FINGER_OPEN)
    for side in ("left", "right"):
        for axis, value in HAND_HOME.items():
            plant.GetJointByName(f"{side}_hand_{axis}").set_default_translation(value)


def hand_origins(plant) -> dict[str, np.ndarray]:
    """Where each of the person's palms is with its slides at zero (the person's model
    defines it)."""
    context = plant.CreateDefaultContext()
    for hand in HANDS:
        for axis in ("x", "y", "z"):
            plant.GetJointByName(f"{hand}_hand_{axis}").set_translation(context, 0.0)
    return {hand: plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"{hand}_hand")).translation()
            for hand in HANDS}


def hand_rests(plant) -> dict[str, np.ndarray]:
    """Where each of the person's palms rests between placements, and waits for an object
    held out: its slides at HAND_HOME."""
    home = np.array([HAND_HOME[axis] for axis in ("x", "y", "z")])
    return {hand: origin + home for hand, origin in hand_origins(plant).items()}


def default_desired_state(plant: MultibodyPlant, model) -> np.ndarray:
    """The desired state [q; v] of a model instance's PD-controlled actuators (in actuator
    order) that holds it at its default positions."""
    context = plant.CreateDefaultContext()
    q = plant.GetPositions(context)
    joints = [plant.get_joint_actuator(i).joint() for i in plant.GetJointActuatorIndices(model)]
    positions = [q[joint.position_start()] for joint in joints]
    return np.concatenate([positions, np.zeros(len(positions))])


def build_station(scenario: Scenario, meshcat=None, grid: AssemblyGrid | None = None,
                  add_systems=None, publish_period: float = 1 / 32) -> Station:
    """The workcell of ``scenario`` (its collaboration grid unless ``grid`` is given).

    ``add_systems(builder, station)`` adds the systems that drive the robot's and the
    hands' PD targets and connects them before the diagram is built; without it the
    targets are constant (everything holds its default pose)."""
    grid = grid or scenario.collaboration.grid.grid()
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(
        time_step=scenario.simulation.time_step,
        discrete_contact_approximation=scenario.simulation.discrete_contact_approximation,
        contact_model="point")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    parser = Parser(plant)
    add_model_package(parser)
    workcell = scenario.workcell
    catalogue = workcell.catalogue()
    stock = workcell.stack_placement().stock(catalogue)
    robot_url = model_file_url(workcell.robot_model, scenario.folder)
    workcell_directives = directives(stock, robot_url, tuple(workcell.person_position))
    ProcessModelDirectives(workcell_directives, plant, parser)
    _register_grid_cells(plant, scenario, grid)
    constraints = _add_grasp_constraints(plant, stock)
    _set_gains(plant)
    _set_default_poses(plant)
    plant.Finalize()
    _hands_pass_through_objects(plant, scene_graph, stock)
    bodies = {item.id: plant.GetBodyByName(object_body_name(item.info),
                                           plant.GetModelInstanceByName(item.id))
              for item in stock}
    station = Station(None, plant, scene_graph, meshcat, stock, grid, bodies, constraints,
                      workcell_directives)
    if add_systems is None:
        for name in ("yumi", "human"):
            model = plant.GetModelInstanceByName(name)
            source = builder.AddNamedSystem(f"{name}_default_desired_state",
                                            ConstantVectorSource(default_desired_state(plant, model)))
            builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(model))
    else:
        add_systems(builder, station)
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams(
            role=Role.kIllustration, publish_period=publish_period))
    station.diagram = builder.Build()
    station.diagram.set_name("tcirl_station")
    return station


def frame_workcell(meshcat) -> None:
    """A view of the whole workcell from the side (robot left, person right), without
    Meshcat's floor grid and axes."""
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    meshcat.SetCameraPose(camera_in_world=np.array([0.35, -1.45, 0.95]),
                          target_in_world=np.array([0.15, 0.0, 0.10]))


def station_graphviz(station: Station) -> str:
    """The station's diagram in Graphviz (see ``diagram_graphviz``)."""
    return diagram_graphviz(station.diagram)


def diagram_graphviz(diagram: Diagram) -> str:
    """A diagram in Graphviz, with Drake's system ids renumbered in order of appearance
    and the edges sorted, so the text is the same in every process."""
    import re

    numbers: dict[str, str] = {}

    def renumber(match: re.Match) -> str:
        return match.group(1) + numbers.setdefault(match.group(2), str(len(numbers)))

    text = diagram.GetGraphvizString(max_depth=1)
    lines = re.sub(r"\b(_|cluster|s)(\d+)", renumber, text).splitlines()
    edges = [k for k, line in enumerate(lines) if " -> " in line]
    for k, line in zip(edges, sorted(lines[k] for k in edges)):
        lines[k] = line
    return "\n".join(lines) + "\n\n"
