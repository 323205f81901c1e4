"""One diagram, one Simulator: the station with the sensor, the estimator, the policy,
the dual-arm controller and the simulated human wired to it, and the loop that runs it.

The loop advances the simulator in short chunks and, between them, switches the weld
constraints so that each gripper and hand holds what its system says (Drake keeps a
constraint's status in the plant context, so it is set from outside the systems), and
puts to sleep the objects at rest that nothing comes near (``resting.RestingObjects``). A
handover is the moment the person's hand takes an object a gripper holds: the hand's weld
goes on and the gripper's goes off in the same instant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantValueSource

from tcirl_drake.learning.model import ExtendedTaskModel
from tcirl_drake.learning.scripted import same_shape_tool
from tcirl_drake.workcell.resting import CHECK_PERIOD, RestingObjects
from tcirl_drake.workcell.scenario import HumanConfig, Scenario
from tcirl_drake.workcell.station import (GRASP_TCP_HEIGHT, HAND_HOME, YUMI_POSE, Station,
                                 build_station, grasp_offset, hand_origins, hand_rests,
                                 resting_height)
from tcirl_drake.systems.arm_planner import ArmPlanner
from tcirl_drake.systems.assembly_state import AssemblyStateEstimator
from tcirl_drake.systems.delivery_planner import DeliveryPlanner, pair_preferences
from tcirl_drake.systems.dual_arm_controller import DualArmController
from tcirl_drake.systems.hand_tracking import HandTrackingSensor
from tcirl_drake.systems.policy import PolicyCommand, TcirlPolicy
from tcirl_drake.systems.safety_monitor import SafetyMonitor
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.systems.simulated_human import HANDS, SimulatedHuman
from tcirl_drake.systems.planning_model import PlanningModel
from tcirl_drake.task.grid import AssemblyGrid



@dataclass
class Workcell:
    station: Station
    sensor: HandTrackingSensor
    estimator: AssemblyStateEstimator
    controller: DualArmController
    human: SimulatedHuman
    policy: TcirlPolicy | None
    monitor: SafetyMonitor
    simulator: Simulator | None = None
    resting: RestingObjects | None = None       # None: every object stays awake
    held: set = field(default_factory=set)      # active (grasper, object) welds
    handovers: list = field(default_factory=list)
    handed_over: set = field(default_factory=set)     # (gripper, object) given to a hand

    @property
    def context(self):
        return self.simulator.get_context()

    def violations(self) -> tuple:
        """What the safety monitor measured in the plant so far (Violation episodes)."""
        return self.monitor.GetOutputPort("violations").Eval(
            self.monitor.GetMyContextFromRoot(self.context))

    def arm_notes(self):
        """What the controller's planning noted so far (PlanNotes)."""
        return self.controller.notes(self.controller.GetMyContextFromRoot(self.context))

    def arm_waits(self) -> tuple:
        """Each time an arm held a move back to keep clear of the other: (t, arm, s)."""
        return self.controller.waits(self.controller.GetMyContextFromRoot(self.context))

    def arm_aheads(self) -> tuple:
        """Each step fetched ahead: (t, location, whether the prediction held)."""
        return self.controller.aheads(self.controller.GetMyContextFromRoot(self.context))

    def arm_stops(self) -> tuple:
        """Each protective stop of both arms for an object in the person's hands:
        (t, object, s)."""
        return self.controller.stops(self.controller.GetMyContextFromRoot(self.context))

    def arm_declines(self) -> tuple:
        """Each object held out that the person did not take and the arm put back:
        (t, object)."""
        return self.controller.declines(self.controller.GetMyContextFromRoot(self.context))

    def arm_fastest(self) -> tuple:
        """Each assistance planned: (t, location, the left lane's and the right lane's
        time at the speed limits, nothing waited for)."""
        return self.controller.fastest(self.controller.GetMyContextFromRoot(self.context))

    def tracker_samples(self) -> list:
        """Every frame the hand-tracking sensor recorded so far (HandSamples)."""
        return self.sensor.samples(self.sensor.GetMyContextFromRoot(self.context))

    def task_state(self):
        return self.estimator.GetOutputPort("task_state").Eval(
            self.estimator.GetMyContextFromRoot(self.context))


def delivery_controller(station: Station, seed: int, fetch_ahead: bool = False) -> DualArmController:
    """The DualArmController of ``station``, with its planner and path check."""
    scene = SceneIndex.of(station.plant, station.stock)
    model = PlanningModel(station.directives, station.stock, {
        o: grasp_offset("robot_left", info) for o, info in scene.objects.items()},
        scene.object_bodies, scene.hand_bodies)
    planner = ArmPlanner(YUMI_POSE, seed=seed, model=model)
    return DualArmController(station.plant, DeliveryPlanner(
        planner, {item.id: GRASP_TCP_HEIGHT for item in station.stock}, clearance=model),
        fetch_ahead=fetch_ahead, hand_rests=hand_rests(station.plant))


def build_workcell(scenario: Scenario, grid: AssemblyGrid, human: HumanConfig, *,
                   model: ExtendedTaskModel | None = None, fixed_command: PolicyCommand | None = None,
                   fetch_all: bool = False, human_first: int = 2, meshcat=None,
                   variety: int = 0, publish_period: float = 0.1) -> Workcell:
    """The collaboration (a policy from ``model``, or ``fixed_command``) or, with
    ``fetch_all`` and neither, the teaching phase, where the robot stands by."""
    parts = {}
    seed = scenario.random_seed

    def add_systems(builder, station: Station):
        plant = station.plant
        scene = SceneIndex.of(plant, station.stock)
        rest = {item.id: resting_height(item.info) for item in station.stock}
        sensor_config = scenario.sensor
        sensor = builder.AddNamedSystem("hand_tracking_sensor", HandTrackingSensor(
            scene, sensor_config.rate_hz, sensor_config.position_noise_m,
            sensor_config.dropout_rate, sensor_config.misidentification_rate, seed, rest))
        estimator = builder.AddNamedSystem("assembly_state_estimator", AssemblyStateEstimator(
            scene, grid, scenario.workcell.grid_placement(), rest))
        controller = builder.AddNamedSystem("dual_arm_controller", delivery_controller(
            station, seed, scenario.collaboration.fetch_ahead))
        shoulders = hand_origins(plant)
        home = np.array([HAND_HOME[a] for _ in HANDS for a in ("x", "y", "z")])
        person = builder.AddNamedSystem("simulated_human", SimulatedHuman(
            scene, grid, scenario.workcell.grid_placement(), shoulders, home, rest,
            human.style(), human.attribute_rules(), same_shape_tool, human.tool_hand,
            fetch_all=fetch_all, human_first=human_first, variety=variety,
            error_rate=human.error_rate, deviation_rate=human.deviation_rate,
            seed=scenario.random_seed))
        poses = plant.get_body_poses_output_port()
        for system in (sensor, estimator, person, controller):
            builder.Connect(poses, system.GetInputPort("body_poses"))
        policy = None
        if model is not None:
            policy = builder.AddNamedSystem("tcirl_policy", TcirlPolicy(
                model, scene, scenario.workcell.arm_homes(), human_first,
                prefer=pair_preferences if scenario.collaboration.pair_for_both_arms else None))
            builder.Connect(poses, policy.GetInputPort("body_poses"))
            builder.Connect(estimator.GetOutputPort("task_state"), policy.GetInputPort("task_state"))
            command = policy.GetOutputPort("command")
        else:
            source = builder.AddNamedSystem("fixed_command", ConstantValueSource(AbstractValue.Make(
                fixed_command or PolicyCommand((), None))))
            command = source.get_output_port()
        builder.Connect(command, controller.GetInputPort("command"))
        builder.Connect(sensor.GetOutputPort("held_objects"), controller.GetInputPort("human_holds"))
        builder.Connect(sensor.GetOutputPort("held_objects"), estimator.GetInputPort("held_objects"))
        yumi, human_model = plant.GetModelInstanceByName("yumi"), plant.GetModelInstanceByName("human")
        builder.Connect(plant.get_state_output_port(yumi), controller.GetInputPort("robot_state"))
        builder.Connect(controller.GetOutputPort("desired_state"), plant.get_desired_state_input_port(yumi))
        builder.Connect(person.GetOutputPort("desired_state"), plant.get_desired_state_input_port(human_model))
        builder.Connect(controller.GetOutputPort("grasp"), person.GetInputPort("robot_grasp"))
        if policy is not None:      # what the grippers hold is still the robot's to give
            builder.Connect(controller.GetOutputPort("grasp"), policy.GetInputPort("robot_grasp"))
        monitor = builder.AddNamedSystem("safety_monitor", SafetyMonitor(
            plant, station.scene_graph, scene, scenario.simulation.time_step))
        builder.Connect(station.scene_graph.get_query_output_port(),
                        monitor.GetInputPort("geometry_query"))
        builder.Connect(poses, monitor.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        monitor.GetInputPort("body_spatial_velocities"))
        builder.Connect(controller.GetOutputPort("grasp"), monitor.GetInputPort("robot_grasp"))
        builder.Connect(controller.GetOutputPort("handling"), monitor.GetInputPort("robot_handling"))
        builder.Connect(estimator.GetOutputPort("task_state"), person.GetInputPort("task_state"))
        parts.update(sensor=sensor, estimator=estimator, controller=controller, human=person,
                     policy=policy, monitor=monitor)

    station = build_station(scenario, meshcat=meshcat, grid=grid, add_systems=add_systems,
                            publish_period=publish_period)
    _check_hand_actuators(station)
    station.diagram.set_name("tcirl_collaboration" if parts["policy"] else "tcirl_workcell")
    workcell = Workcell(station, **parts)
    workcell.simulator = Simulator(station.diagram, station.create_context())
    if scenario.simulation.sleep_resting_objects:
        workcell.resting = RestingObjects(station.plant, station.scene_graph,
                                          SceneIndex.of(station.plant, station.stock))
    return workcell


def _check_hand_actuators(station: Station) -> None:
    plant = station.plant
    names = [plant.get_joint_actuator(i).joint().name()
             for i in plant.GetJointActuatorIndices(plant.GetModelInstanceByName("human"))]
    expected = [f"{h}_hand_{a}" for h in HANDS for a in ("x", "y", "z")]
    if names != expected:
        raise RuntimeError(f"the human model's actuators are {names}, expected {expected}")


def sync_grasps(workcell: Workcell) -> None:
    """Make the weld constraints match what the controller and the person hold."""
    context = workcell.simulator.get_mutable_context()
    controller, human = workcell.controller, workcell.human
    robot = controller.GetOutputPort("grasp").Eval(controller.GetMyContextFromRoot(context))
    hands = human.GetOutputPort("grasp").Eval(human.GetMyContextFromRoot(context))
    wanted = {(f"human_{h}", o) for h, o in zip(HANDS, hands) if o is not None}
    in_hands = {o for _, o in wanted}
    claims = {(f"robot_{a}", o) for a, o in zip(("left", "right"), robot) if o is not None}
    # Once an object has gone from a gripper to a hand, that gripper's claim on it is stale
    # until the controller lets go: welding it back from wherever the person put it would
    # pull it across the workcell in one step.
    workcell.handed_over &= claims
    wanted |= {c for c in claims if c[1] not in in_hands and c not in workcell.handed_over}
    for pair in workcell.held - wanted:
        workcell.station.set_held(context, *pair, False)
    for pair in wanted - workcell.held:
        if pair[0].startswith("human") and any(g.startswith("robot") and o == pair[1]
                                               for g, o in workcell.held):
            workcell.handovers.append((context.get_time(), pair[1], pair[0]))
            workcell.handed_over |= {(g, o) for g, o in workcell.held
                                     if g.startswith("robot") and o == pair[1]}
        workcell.station.set_held(context, *pair, True)
    workcell.held = wanted


def _advance(workcell: Workcell, until: float) -> None:
    """The simulator advanced to ``until``; with sleeping objects, CHECK_PERIOD at a time,
    each after waking the objects something may reach in it and putting the others to
    sleep (``RestingObjects``)."""
    simulator = workcell.simulator
    if workcell.resting is None:
        simulator.AdvanceTo(until)
        return
    held = {o for _, o in workcell.held}
    t = simulator.get_context().get_time()
    while t < until - 1e-9:
        workcell.resting.update(simulator.get_mutable_context(), held)
        t = min(t + CHECK_PERIOD, until)
        simulator.AdvanceTo(t)


def run(workcell: Workcell, until: Callable[[Workcell], bool], max_time: float,
        chunk: float = 0.02, progress: Callable[[Workcell], None] | None = None) -> dict:
    """Advance until ``until(workcell)`` or ``max_time`` simulated seconds; returns timing,
    and under "failed" one sentence if the simulation itself failed (the state up to
    the last good chunk is kept, so what was done can still be reported)."""
    simulator = workcell.simulator
    start_wall, start_sim = time.perf_counter(), simulator.get_context().get_time()
    failed = None
    while simulator.get_context().get_time() < max_time and not until(workcell):
        t = simulator.get_context().get_time()
        try:
            _advance(workcell, t + chunk)
        except RuntimeError as e:
            failed = (f"the simulation failed at t = {t:.2f} s simulated "
                      f"({str(e).splitlines()[0]})")
            break
        sync_grasps(workcell)
        if progress:
            progress(workcell)
    wall = time.perf_counter() - start_wall
    simulated = simulator.get_context().get_time() - start_sim
    return {"wall_s": wall, "simulated_s": simulated, "failed": failed,
            "real_time_factor": simulated / wall if wall > 0 else float("nan")}
