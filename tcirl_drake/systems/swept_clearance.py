"""SweptClearance: how close one arm comes to the workcell's objects along a motion.

The ArmPlanner checks collisions only at the poses it solves for; between them an arm
moves along a straight joint-space segment, and such a segment can swing a link through
the stack (seen in the simulated Table III runs: an arm coming back from a handover swept
a fastener off its slot, and the fastener wedged against its neighbours until the plant
state went non-finite). This class has its own plant, the YuMi, the desk and every
object of the stock as a free body, whose poses are copied from the station's measured
body poses; a check samples the segment and measures signed distances between the
moving arm (with what it holds) and the objects and the other arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometryId, GeometrySet
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import (AddModel, ModelDirective, ModelDirectives,
                                       ProcessModelDirectives)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from tcirl_drake.models.package import YUMI_URL, object_body_name, object_model_file
from tcirl_drake.systems.arm_planner import add_robot_and_desk
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.models.yumi import ARM_SIDE

SAMPLE_STEP = 0.02   # rad: the largest joint change between two samples of a segment
LIFTED_M = 0.06      # an object's centre this high is held by something: on the desk 11-16 mm,
                     # a fastener on its part in the grid about 37 mm


@dataclass(frozen=True)
class Clearance:
    distance: float          # m, smallest signed distance along the segment (inf: none near)
    what: str = ""           # the object or arm that came closest


def _arm_of(body_name: str) -> str | None:
    """'left'/'right' for the YuMi's arm links, grippers and fingers; None for its body."""
    for arm, side in ARM_SIDE.items():   # grippers first: gripper_r_finger_l is the right's
        if body_name.startswith(f"gripper_{side}_"):
            return arm
    for arm, side in ARM_SIDE.items():
        if body_name.startswith("yumi_link_") and body_name.endswith(f"_{side}"):
            return arm
    return None


class SweptClearance:
    def __init__(self, yumi_pose: RigidTransform, scene: SceneIndex,
                 grasp_offsets: dict[str, RigidTransform], robot_url: str = YUMI_URL):
        """``grasp_offsets``: object id -> where it sits in a gripper's base frame."""
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = add_robot_and_desk(self.plant, yumi_pose, robot_url)
        ProcessModelDirectives(ModelDirectives(directives=[
            ModelDirective(add_model=AddModel(name=o, file=object_model_file(info)))
            for o, info in scene.objects.items()]), self.plant, parser)
        self.plant.Finalize()
        self._filter_static_pairs(scene)
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant_context = self.plant.GetMyMutableContextFromRoot(self._context)
        self._query_context = self.scene_graph.GetMyMutableContextFromRoot(self._context)
        self._station_bodies = scene.object_bodies
        self._grasp_offsets = grasp_offsets
        self._object_body = {o: self.plant.GetBodyByName(object_body_name(info),
                                                         self.plant.GetModelInstanceByName(o))
                             for o, info in scene.objects.items()}
        # what each collision geometry belongs to: an object id, or "arm:left"/"arm:right"
        self._owner: dict[GeometryId, str] = {}
        for o, body in self._object_body.items():
            for g in self.plant.GetCollisionGeometriesForBody(body):
                self._owner[g] = o
        yumi = self.plant.GetModelInstanceByName("yumi")
        for b in self.plant.GetBodyIndices(yumi):
            body = self.plant.get_body(b)
            arm = _arm_of(body.name())
            if arm:
                for g in self.plant.GetCollisionGeometriesForBody(body):
                    self._owner[g] = f"arm:{arm}"
        self._gripper = {arm: self.plant.GetBodyByName(f"gripper_{side}_base")
                         for arm, side in ARM_SIDE.items()}
        # the YuMi's joints come first in both this plant and the ArmPlanner's
        self._yumi, self._yumi_positions = yumi, self.plant.num_positions(yumi)

    def _filter_static_pairs(self, scene: SceneIndex) -> None:
        """Only pairs with an arm in them are ever asked for: leave the objects against
        each other and the desk, and each arm against itself and the robot's body, out of
        the query."""
        plant = self.plant
        bodies = lambda names: GeometrySet([g for b in names for g in  # noqa: E731
                                            plant.GetCollisionGeometriesForBody(b)])
        yumi = [plant.get_body(b) for b in plant.GetBodyIndices(plant.GetModelInstanceByName("yumi"))]
        still = bodies([plant.GetBodyByName("desk")] + [
            plant.GetBodyByName(object_body_name(info), plant.GetModelInstanceByName(o))
            for o, info in scene.objects.items()])
        declaration = CollisionFilterDeclaration().ExcludeWithin(still)
        for arm in ARM_SIDE:
            declaration.ExcludeWithin(bodies([b for b in yumi if _arm_of(b.name()) in (arm, None)]))
        self.scene_graph.collision_filter_manager().Apply(declaration)

    def observe(self, body_poses) -> frozenset[str]:
        """Copy the objects' poses from the station's ``body_poses`` output. Returns the
        objects seen off the desk (centre above LIFTED_M): something holds them, and
        they will not be where they were seen when the arm gets there."""
        lifted = set()
        for o, body in self._object_body.items():
            X = body_poses[self._station_bodies[o]]
            self.plant.SetFreeBodyPose(self._plant_context, body, X)
            if X.translation()[2] > LIFTED_M:
                lifted.add(o)
        return frozenset(lifted)

    def along(self, q0: np.ndarray, q1: np.ndarray, arm: str, held: str | None = None,
              ignore: frozenset[str] = frozenset(), allowance: dict[str, float] | None = None
              ) -> Clearance:
        """The smallest distance between ``arm`` (and ``held``, carried in its gripper)
        and any object not in ``ignore`` or the other arm, on the way from q0 to q1
        (YuMi positions in ArmPlanner order), sampled every SAMPLE_STEP of joint travel.
        ``allowance`` (object -> m) is added to an object's distance: the object about to
        be grasped may come closer than the others, the fingers close around it."""
        allowance = allowance or {}
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        samples = max(2, int(math.ceil(np.max(np.abs(q1 - q0)) / SAMPLE_STEP)) + 1)
        moving = {f"arm:{arm}"} | ({held} if held else set())
        skip = set(ignore) | moving
        worst = Clearance(math.inf)
        query_port = self.scene_graph.get_query_output_port()
        filters = self.scene_graph.collision_filter_manager(self._query_context)
        carried = None
        if held:   # what the gripper carries can hit the other objects
            seen_at = self.plant.GetFreeBodyPose(self._plant_context, self._object_body[held])
            carried = filters.ApplyTransient(CollisionFilterDeclaration().AllowBetween(
                self._geometries([held]), self._geometries(set(self._object_body) - skip)))
        for s in np.linspace(0.0, 1.0, samples):
            q = q0 + s * (q1 - q0)
            self.plant.SetPositions(self._plant_context, self._yumi, q[: self._yumi_positions])
            if held:
                X_WG = self.plant.EvalBodyPoseInWorld(self._plant_context, self._gripper[arm])
                self.plant.SetFreeBodyPose(self._plant_context, self._object_body[held],
                                           X_WG @ self._grasp_offsets[held])
            query = query_port.Eval(self._query_context)
            for pair in query.ComputeSignedDistancePairwiseClosestPoints(max(0.0, min(worst.distance, 0.05))):
                a, b = self._owner.get(pair.id_A), self._owner.get(pair.id_B)
                if a in moving and b not in skip and b is not None:
                    other = b
                elif b in moving and a not in skip and a is not None:
                    other = a
                else:
                    continue
                distance = pair.distance + allowance.get(other, 0.0)
                if distance < worst.distance:
                    worst = Clearance(distance, other.replace("arm:", "the ") +
                                      (" arm" if other.startswith("arm:") else ""))
        if carried is not None:
            filters.RemoveDeclaration(carried)
            self.plant.SetFreeBodyPose(self._plant_context, self._object_body[held], seen_at)
        return worst

    def _geometries(self, objects) -> GeometrySet:
        return GeometrySet([g for o in objects
                            for g in self.plant.GetCollisionGeometriesForBody(self._object_body[o])])
