"""PlanningModel: the workcell as the robot's planner sees it, on Drake's planning stack.

One ``RobotDiagram`` (``RobotDiagramBuilder``) built from the station's own model
directives, each object loaded without the feet it stands on in the physics
(``planning_model_url``), and one ``SceneGraphCollisionChecker`` on it. Every collision
question of the planning goes to that checker: whether an IK solution is clear, whether a
joint-space move is, and, for a move that is not, how close it comes and to what. The person's palms are in
the model but out of the checker's questions (filtered, and far below the desk in its q):
plans are made for where the hands will not be; only ``robot_to``, the protective stop's
question, measures the arms against the palms where they were last seen.

Paddings (the clearance a check demands): MIN_CLEARANCE between the two arms, between an
arm and the robot's body, and between the robot and every object and the desk;
-SELF_TOUCH between an arm's own links that the model does not filter; 0 between the arm
and the object it is about to grasp (``allowance``).

The checker's q holds the YuMi's 18 positions, 7 for each free object and 3 for each of
the person's hands. The objects sit where the station's ``body_poses`` last showed them
(``observe``); an object the plan must not count on (the person holds it, or it is being
carried) is put far below the desk for the check. What a gripper carries is added to the
gripper as collision shapes (``AddCollisionShapeToBody``) for the checks of that move.

Both arms are checked at every sample of a move, the one standing still too.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.tree import SpatialInertia
from pydrake.planning import RobotDiagramBuilder, SceneGraphCollisionChecker

from tcirl_drake.models.package import (add_model_package, object_body_name,
                                        object_model_file, planning_model_url)
from tcirl_drake.models.yumi import ARM_SIDE
from tcirl_drake.systems.scene import bounding_sphere
from tcirl_drake.task.stock import Stock

MIN_CLEARANCE = 0.005     # m: the robot's closest approach to anything it is not after
EDGE_STEP = 0.02          # rad: the checker's step along a joint-space move
LIFTED_M = 0.06           # an object's centre this high is held by something: on the desk
                          # 11-16 mm, a fastener on its part in the grid about 37 mm
DESK_GRAZE = 0.004        # m: what a gripper carries may reach this far into the desk: its
                          # base is 1 mm above the desk (on its feet) as it is lifted, and IK
                          # puts the TCP within 2 mm of the grasp height
SELF_TOUCH = 0.002        # m: an arm's own links may touch this deep (their capsules are the
                          # model's, r 5 cm, not the real links; the joint limits keep them apart)
OFF = -10.0               # m: the padding of a pair that is not to be checked
AWAY = RigidTransform([0.0, 0.0, -10.0])   # where the objects out of the check go: the
AWAY_APART = 0.2          # first there, each next this much further along x (m); piled up in
                          # one place, their pairs made a check half as slow again


@dataclass(frozen=True)
class Clearance:
    distance: float          # m: the closest approach, less the padding it was held to, plus
                             # MIN_CLEARANCE (below MIN_CLEARANCE: a padding broken; inf: none near)
    what: str = ""           # the object, "the left arm"/"the right arm", "the desk"
    signed: float = math.inf  # m: the signed distance itself (negative: interpenetration)

    @property
    def ok(self) -> bool:
        return self.distance >= MIN_CLEARANCE

    def __str__(self) -> str:
        return f"comes {-1e3 * self.signed:.0f} mm into {self.what}" if self.signed < 0 else \
            f"comes within {1e3 * self.signed:.0f} mm of {self.what}"


def arm_of(body_name: str) -> str | None:
    """'left'/'right' for the YuMi's arm links, grippers and fingers; None for its body."""
    for arm, side in ARM_SIDE.items():   # grippers first: gripper_r_finger_l is the right's
        if body_name.startswith(f"gripper_{side}_"):
            return arm
    for arm, side in ARM_SIDE.items():
        if body_name.startswith("yumi_link_") and body_name.endswith(f"_{side}"):
            return arm
    return None


def _as_planned(directives: ModelDirectives) -> ModelDirectives:
    """``directives`` with each object's model as the planner sees it (``planning_model_url``)."""
    out = copy.deepcopy(directives)
    for directive in out.directives:
        if directive.add_model is not None:
            directive.add_model.file = planning_model_url(directive.add_model.file)
    return out


class PlanningModel:
    def __init__(self, directives: ModelDirectives, stock: Stock,
                 grasp_offsets: dict[str, RigidTransform], station_bodies: dict[str, int],
                 station_hands: dict[str, int] | None = None):
        """``directives``: the station's (see ``station.directives``); ``grasp_offsets``:
        object id -> where it sits in a gripper's base frame; ``station_bodies``: object
        id -> its body index in the station's plant (to read ``body_poses``);
        ``station_hands``: "left"/"right" -> the person's hand bodies there (without them
        ``robot_to`` does not measure the palms)."""
        self._station_bodies = station_bodies
        self._station_hands = station_hands or {}
        builder = RobotDiagramBuilder(time_step=0.0)
        add_model_package(builder.parser())
        ProcessModelDirectives(_as_planned(directives), builder.plant(), builder.parser())
        self._yumi = builder.plant().GetModelInstanceByName("yumi")
        carried = self._add_carried_bodies(builder, stock, grasp_offsets)
        self.diagram = builder.Build()
        plant = self.plant = self.diagram.plant()
        drake_log = logging.getLogger("drake")
        level = drake_log.level
        drake_log.setLevel(logging.WARNING)     # not its "Allocating contexts ..." line in every run
        try:
            self.checker = SceneGraphCollisionChecker(
                model=self.diagram, robot_model_instances=[self._yumi], edge_step_size=EDGE_STEP,
                env_collision_padding=MIN_CLEARANCE, self_collision_padding=MIN_CLEARANCE,
                configuration_distance_function=lambda a, b: float(np.max(np.abs(a - b))))
        finally:
            drake_log.setLevel(level)
        self._root = self.diagram.CreateDefaultContext()
        self._context = self.diagram.mutable_plant_context(self._root)
        # where the YuMi's 18 positions sit in the checker's q
        plant.SetPositions(self._context, np.arange(plant.num_positions(), dtype=float))
        self._yumi_q = plant.GetPositions(self._context, self._yumi).astype(int)
        self._bodies = {item.id: plant.GetBodyByName(object_body_name(item.info),
                                                     plant.GetModelInstanceByName(item.id))
                        for item in stock}
        self._object_q = {o: slice(b.floating_positions_start(), b.floating_positions_start() + 7)
                          for o, b in self._bodies.items()}
        self._object_ids = list(self._bodies)
        self._object_slices = [self._object_q[o] for o in self._object_ids]
        self._seen_frames = np.full((len(self._object_ids), 3, 4), np.nan)   # none seen yet
        self._grasp_offsets = grasp_offsets
        self._seen = plant.GetPositions(self.diagram.plant_context(self.diagram.CreateDefaultContext()))
        self._away = self._seen.copy()
        for k, o in enumerate(self._bodies):
            self._away[self._object_q[o]] = self._free_body_q(
                RigidTransform([k * AWAY_APART, 0.0, 0.0]) @ AWAY)
        # each palm's x, y, z slides, and where the palm is with them at 0
        self._palms = {side: plant.GetBodyByName(f"{side}_hand") for side in ("left", "right")}
        self._hand_q = {side: np.array([plant.GetJointByName(f"{side}_hand_{axis}").position_start()
                                        for axis in "xyz"]) for side in self._palms}
        zero = self._seen.copy()
        for q in self._hand_q.values():
            zero[q] = 0.0
        plant.SetPositions(self._context, zero)
        self._palm_at_zero = {side: body.EvalPoseInWorld(self._context).translation()
                              for side, body in self._palms.items()}
        self._palm_seen: dict[str, np.ndarray] = {}
        for q in self._hand_q.values():
            self._seen[q] = self._away[q] = AWAY.translation()

        self._names = {}
        for o, b in self._bodies.items():
            self._names[b.index()] = o
        robot = [plant.get_body(b) for b in plant.GetBodyIndices(self._yumi)]
        self._arm_bodies = {arm: [b for b in robot if arm_of(b.name()) == arm] for arm in ARM_SIDE}
        for b in robot:
            arm = arm_of(b.name())
            self._names[b.index()] = f"the {arm} arm" if arm else "the robot's body"
        self._desk = plant.GetBodyByName("desk")
        self._names[self._desk.index()] = "the desk"
        self._gripper = {arm: plant.GetBodyByName(f"gripper_{side}_base")
                         for arm, side in ARM_SIDE.items()}
        # (arm, object id) -> the body standing for that object in that gripper
        self._carried = {(arm, o): plant.GetBodyByName(name) for (arm, o), name in carried.items()}
        # the collision geometries of every body robot_to measures, looked up once
        self._geometries = {body.index(): list(plant.GetCollisionGeometriesForBody(body))
                            for body in robot + list(self._carried.values())
                            + list(self._bodies.values()) + list(self._palms.values())}
        # and a sphere around each one's geometry (centre in the body frame, radius), so
        # that robot_to measures only the pairs of bodies that can be that near
        inspector = self.diagram.scene_graph().model_inspector()
        self._spheres = {int(index): np.append(*sphere[:2]) for index in self._geometries
                         if (sphere := bounding_sphere(plant, inspector, plant.get_body(index)))}
        self._arm_geometry_bodies = {arm: [b for b in bodies if int(b.index()) in self._spheres]
                                     for arm, bodies in self._arm_bodies.items()}
        for (arm, _), body in self._carried.items():
            self._names[body.index()] = f"what the {arm} gripper carries"
        # Paddings and filters are set as whole matrices: one call per pair would take a
        # second for the carried bodies alone (each call updates every checker context).
        padding = self.checker.GetPaddingMatrix().copy()
        body_index = lambda b: int(b.index())  # noqa: E731
        for bodies in self._arm_bodies.values():     # an arm's own links
            own = [body_index(b) for b in bodies]
            for i in own:
                for j in own:
                    if i != j:
                        padding[i, j] = -SELF_TOUCH
        filters = self.checker.GetFilteredCollisionMatrix().copy()
        robot_bodies = [body_index(b) for b in robot] + [body_index(b) for b in self._carried.values()]
        environment = [body_index(b) for b in self._bodies.values()] + [body_index(self._desk)]
        for palm in self._palms.values():
            for j in robot_bodies:
                filters[body_index(palm), j] = filters[j, body_index(palm)] = 1
        for (arm, _), body in self._carried.items():
            i = body_index(body)
            others = {body_index(b) for b in self._arm_bodies["right" if arm == "left" else "left"]}
            for j in robot_bodies:        # it meets the other arm's links and the environment
                if j != i and j not in others:
                    filters[i, j] = filters[j, i] = 1
            for j in list(others) + environment:   # and, until it is carried, nothing at all
                padding[i, j] = padding[j, i] = OFF
        self.checker.SetPaddingMatrix(padding)
        self.checker.SetCollisionFilterMatrix(filters)

    # ------------------------------------------------------------- the scene

    @staticmethod
    def _free_body_q(X: RigidTransform) -> np.ndarray:
        """A free body's 7 positions for pose X: its quaternion (w, x, y, z), then where it is
        (the plant's layout; derived here, not set and read back, as ``observe`` does it for
        each object that moved, every 20 ms while an arm moves)."""
        return np.concatenate([X.rotation().ToQuaternion().wxyz(), X.translation()])

    def observe(self, body_poses) -> frozenset[str]:
        """Take the objects' poses from the station's ``body_poses`` output. Returns the objects
        seen off the desk (centre above LIFTED_M): something holds them, and they will not
        be where they were seen when the arm gets there."""
        poses = [body_poses[self._station_bodies[o]] for o in self._bodies]
        frames = np.array([X.GetAsMatrix34() for X in poses])
        # most objects lie still (asleep): only those that moved need their quaternion
        moved = np.nonzero((frames != self._seen_frames).any(axis=(1, 2)))[0]
        for k in moved:
            self._seen[self._object_slices[k]] = self._free_body_q(poses[k])
        self._seen_frames = frames
        for side, index in self._station_hands.items():
            self._palm_seen[side] = body_poses[index].translation()
        return frozenset(self._object_ids[k] for k in np.nonzero(frames[:, 2, 3] > LIFTED_M)[0])

    def position(self, body_poses, object_id: str) -> np.ndarray:
        """Where the station's ``body_poses`` have the object (its origin, m)."""
        return body_poses[self._station_bodies[object_id]].translation()

    def full_q(self, q: np.ndarray, without: frozenset[str] | set[str] = frozenset(),
               objects: bool = True) -> np.ndarray:
        """The checker's q: the YuMi at ``q`` (its 18 positions), the objects as seen
        (or, without ``objects``, none of them), those in ``without`` out of the way."""
        out = (self._seen if objects else self._away).copy()
        out[self._yumi_q] = np.asarray(q, float)[: len(self._yumi_q)]
        for o in without:
            out[self._object_q[o]] = self._away[self._object_q[o]]
        return out

    def yumi_indices(self) -> np.ndarray:
        """Where the YuMi's 18 positions sit in the checker's q."""
        return self._yumi_q

    def yumi_q(self, full_q: np.ndarray) -> np.ndarray:
        return np.asarray(full_q)[self._yumi_q]

    # ------------------------------------------------------------- checks

    def robot_clear(self, q: np.ndarray, arm: str) -> Clearance:
        """The YuMi at q against itself and the desk (no objects), named from ``arm``'s
        side: the test an IK solution for ``arm`` passes when nothing more is asked."""
        full = self.full_q(q, objects=False)
        if self.checker.CheckConfigCollisionFree(full):
            return Clearance(math.inf)
        return self._closest(full, full, arm, None)

    def clear_at(self, q: np.ndarray, arm: str, held: str | None = None,
                 ignore: frozenset[str] = frozenset(), allowance: dict[str, float] | None = None
                 ) -> Clearance:
        """How close the YuMi at q comes to anything, ``arm`` carrying ``held`` (see
        ``along``); ``.ok`` when it keeps every padding."""
        return self.along(q, q, arm, held, ignore, allowance)

    def along(self, q0: np.ndarray, q1: np.ndarray, arm: str, held: str | None = None,
              ignore: frozenset[str] = frozenset(), allowance: dict[str, float] | None = None,
              measure: bool = True) -> Clearance:
        """The smallest distance between ``arm`` (and ``held``, carried in its gripper) and
        any object not in ``ignore``, the desk, or the other arm, on the straight
        joint-space move from q0 to q1 (YuMi positions). ``allowance`` (object -> m) is
        added to an object's distance: the object about to be grasped may be touched.
        When the move keeps every padding, the distance returned is only known to be at
        least MIN_CLEARANCE (the checker's edge test stops at that); without ``measure``,
        a move that does not is only known to come closer (-inf)."""
        allowance = allowance or {}
        without = set(ignore) | ({held} if held else set())
        a, b = self.full_q(q0, without), self.full_q(q1, without)
        touching = [(body, self._bodies[o], MIN_CLEARANCE - extra)
                    for o, extra in allowance.items() if o in self._bodies and o not in without
                    for body in self._arm_bodies[arm]]
        for robot_body, other, padding in touching:
            self.checker.SetPaddingBetween(robot_body, other, padding)
        if held:
            self._carry(arm, held)
        try:
            if self.checker.CheckEdgeCollisionFree(a, b):
                return Clearance(math.inf)
            return self._closest(a, b, arm, held) if measure else Clearance(-math.inf)
        finally:
            if held:
                self._carry(arm, None, previous=held)
            for robot_body, other, _ in touching:
                self.checker.SetPaddingBetween(robot_body, other, MIN_CLEARANCE)

    def arms_apart(self, qs, held: tuple[str | None, str | None] = (None, None)) -> Clearance:
        """The closest the two arms (each with what it carries, ``held`` for left and
        right) come to each other over ``qs``: YuMi configurations at the same instants
        of both arms' motions. The first one closer than MIN_CLEARANCE is returned (so a
        refused check stops early); ``inf`` when every instant keeps clear. Objects, the
        desk and the robot's body are the planning's business, not this check's."""
        for arm, o in zip(ARM_SIDE, held):
            if o:
                self._carry(arm, o)
        try:
            left = {b.index() for b in self._arm_bodies["left"]} | \
                {self._carried[("left", o)].index() for o in held[:1] if o}
            right = {b.index() for b in self._arm_bodies["right"]} | \
                {self._carried[("right", o)].index() for o in held[1:] if o}
            for q in qs:
                full = self.full_q(q, objects=False)
                if self.checker.CheckConfigCollisionFree(full):
                    continue
                clearance = self.checker.CalcRobotClearance(full, 2 * MIN_CLEARANCE)
                for a, b, distance in zip(clearance.robot_indices(), clearance.other_indices(),
                                          clearance.distances()):
                    if (a in left and b in right) or (a in right and b in left):
                        if distance < 0.0:        # the padding (MIN_CLEARANCE) is broken
                            signed = distance + self.checker.GetPaddingBetween(a, b)
                            return Clearance(float(distance + MIN_CLEARANCE),
                                             "the other arm", float(signed))
            return Clearance(math.inf)
        finally:
            for arm, o in zip(ARM_SIDE, held):
                if o:
                    self._carry(arm, None, previous=o)

    def robot_to(self, q: np.ndarray, objects, held: tuple[str | None, str | None] = (None, None),
                 within: float = math.inf) -> Clearance:
        """The signed distance between the YuMi's arms at q (each gripper with what it
        carries, ``held`` for left and right) and the nearest of ``objects`` and the
        person's palms, where they were last seen (``inf``: none of them, or none nearer
        than ``within``). Exact pair queries on the planning model's own context, only
        for the bodies whose bounding spheres come nearer than ``within``: about 0.2 ms
        while nothing is that near, half of what measuring every pair took."""
        objects = [o for o in objects if o in self._bodies and o not in held]
        targets = [(o, self._bodies[o]) for o in objects] + [
            (f"the person's {side} hand", self._palms[side]) for side in self._palm_seen]
        targets = [(what, body) for what, body in targets if int(body.index()) in self._spheres]
        if not targets:
            return Clearance(math.inf)
        plant = self.plant
        full = self.full_q(q)
        for side, palm in self._palm_seen.items():
            full[self._hand_q[side]] = palm - self._palm_at_zero[side]
        plant.SetPositions(self._context, full)
        robot = self._robot_with(held)
        pairs = [(a, b, what) for what, b in targets for a in robot]
        if math.isfinite(within):
            poses = plant.get_body_poses_output_port().Eval(self._context)
            bodies = [int(b.index()) for b in robot] + [int(b.index()) for _, b in targets]
            frames = np.array([poses[b].GetAsMatrix34() for b in bodies])
            local = np.array([self._spheres[b] for b in bodies])       # [body, x y z radius]
            centres = np.einsum("kij,kj->ki", frames[:, :, :3], local[:, :3]) + frames[:, :, 3]
            n = len(robot)
            gaps = np.linalg.norm(centres[n:, None, :] - centres[None, :n, :], axis=2) \
                - local[n:, None, 3] - local[None, :n, 3]              # [target, robot]
            pairs = [pairs[k] for k in np.nonzero(gaps.ravel() < within)[0]]
        if not pairs:
            return Clearance(math.inf)
        query = plant.get_geometry_query_input_port().Eval(self._context)
        best = Clearance(math.inf)
        for a, b, what in pairs:
            for g in self._geometries[a.index()]:
                for h in self._geometries[b.index()]:
                    signed = query.ComputeSignedDistancePairClosestPoints(g, h).distance
                    if signed < best.signed:
                        best = Clearance(float(signed), what, float(signed))
        return best

    def _robot_with(self, held: tuple[str | None, str | None]) -> list:
        """The YuMi's bodies with collision geometry, each gripper's carried object's
        (``held``, left and right) among them."""
        return [body for arm, o in zip(ARM_SIDE, held)
                for body in self._arm_geometry_bodies[arm] + ([self._carried[(arm, o)]] if o else [])]

    def _closest(self, a: np.ndarray, b: np.ndarray, arm: str, held: str | None) -> Clearance:
        """The nearest approach of ``arm`` along a move the edge test refused, sampled at
        the checker's step: each distance with the padding it was held to taken off and
        MIN_CLEARANCE put back, so that below MIN_CLEARANCE means the padding is broken."""
        samples = max(2, int(math.ceil(np.max(np.abs(b - a)) / EDGE_STEP)) + 1)
        mine = {body.index() for body in self._arm_bodies[arm]}
        if held:
            mine.add(self._carried[(arm, held)].index())
        best = Clearance(math.inf)
        for s in np.linspace(0.0, 1.0, samples):
            q = a + s * (b - a)
            if self.checker.CheckConfigCollisionFree(q):    # fast, no gradients
                continue
            clearance = self.checker.CalcRobotClearance(q, 2 * MIN_CLEARANCE)
            for robot, other, distance in zip(clearance.robot_indices(), clearance.other_indices(),
                                              clearance.distances()):
                if robot in mine and other in mine:    # the arm against itself
                    what = "the arm itself"
                elif robot in mine or other in mine:
                    what = self._names.get(other if robot in mine else robot, "?")
                else:                                  # the arm standing still
                    what = f"{self._names.get(robot, '?')} (standing) against {self._names.get(other, '?')}"
                if distance + MIN_CLEARANCE < best.distance:
                    signed = distance + self.checker.GetPaddingBetween(robot, other)
                    best = Clearance(float(distance + MIN_CLEARANCE), what, float(signed))
        return best

    def _add_carried_bodies(self, builder, stock: Stock, grasp_offsets) -> dict:
        """Before the plant is finalized: for each arm and each object model of the stock,
        a body welded to the gripper where a grasped object sits, with that object's
        collision shapes. Switched on (by its paddings) only while the arm carries such an
        object: adding shapes to the checker at each move would cost 90 ms a move."""
        plant, inspector = builder.plant(), builder.scene_graph().model_inspector()
        by_model = {}
        for item in stock:
            by_model.setdefault(object_model_file(item.info), []).append(item)
        names = {}
        for arm, side in ARM_SIDE.items():
            gripper = plant.GetBodyByName(f"gripper_{side}_base")
            for k, items in enumerate(by_model.values()):
                first = items[0]
                source = plant.GetBodyByName(object_body_name(first.info),
                                             plant.GetModelInstanceByName(first.id))
                name = f"carried_{side}_{k}"
                body = plant.AddRigidBody(name, self._yumi, SpatialInertia.SolidSphereWithMass(0.01, 0.01))
                for g in plant.GetCollisionGeometriesForBody(source):
                    plant.RegisterCollisionGeometry(
                        body, inspector.GetPoseInFrame(g), inspector.GetShape(g),
                        f"{name}_{inspector.GetName(g).split('::')[-1]}",
                        inspector.GetProximityProperties(g))
                plant.WeldFrames(gripper.body_frame(), body.body_frame(), grasp_offsets[first.id])
                for item in items:
                    names[(arm, item.id)] = name
        return names

    def _set_carried_padding(self, arm: str, body, held: str | None) -> None:
        """A carried body off (a padding no distance reaches) or, while it stands for
        ``held``, held to MIN_CLEARANCE from the objects and the other arm, and allowed
        to graze the desk it is lifted from."""
        on = held is not None
        self.checker.SetPaddingOneRobotBodyAllEnvironmentPairs(body.index(), MIN_CLEARANCE if on else OFF)
        for other in self._arm_bodies["right" if arm == "left" else "left"]:
            self.checker.SetPaddingBetween(body, other, MIN_CLEARANCE if on else OFF)
        self.checker.SetPaddingBetween(body, self._desk, -DESK_GRAZE if on else OFF)

    def _carry(self, arm: str, held: str | None, previous: str | None = None) -> None:
        if previous is not None:
            self._set_carried_padding(arm, self._carried[(arm, previous)], None)
        if held is not None:
            self._set_carried_padding(arm, self._carried[(arm, held)], held)
