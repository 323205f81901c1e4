"""SafetyMonitor: what the plant itself says about separation and speed, every plant step.

Inputs ``geometry_query`` (SceneGraph's query object), ``body_poses`` and
``body_spatial_velocities`` (the plant's), ``robot_grasp`` (what each gripper holds) and
``robot_handling`` (the object each arm is fetching, holding or letting go of). At every
plant step it measures, from the geometry as simulated (not as planned):

- the signed distance between the robot and every object it is not handling (the object
  an arm is after may be touched by that arm's gripper; one it has just let go of, until
  the gripper is clear of it);
- between the two arms;
- between the robot and the person's hands (their palms, which the physics lets pass
  through the robot, so a plan that reaches into a hand shows up here and nowhere else);
- the speed of each TCP while it is within NEAR_HAND of a palm's centre.

A distance below MIN_CLEARANCE or a speed above NEAR_HAND_SPEED is a violation; the
``violations`` output lists each as one episode (steps with the same bodies, less than
MERGE_GAP apart),
with when it began and ended and its worst amount. An empty list is what a run should
give. The record is the system's abstract state, so it lives in the context.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, QueryObject
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem

from tcirl_drake.models.yumi import TCP_OFFSET
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.scene import SceneIndex, bounding_radius, bounding_sphere

MIN_CLEARANCE = 0.005        # m, between the robot and what it is not handling, and arm to arm
NEAR_HAND = 0.20             # m: within this of a palm's centre the TCP must go slowly ...
NEAR_HAND_SPEED = 0.25       # m/s: ... at most this (ISO 10218-1's reduced speed)
SLOT_TOLERANCE = 0.002       # m: an object this close to its stack pose is resting there
MERGE_GAP = 0.1              # s: the same violation again within this is the same episode
                             # (a speed around the limit would otherwise be dozens of them)
ARMS = ("left", "right")


@dataclass(frozen=True)
class Violation(Immutable):
    kind: str                # "clearance" or "speed"
    what: str                # the bodies, in words
    start: float             # s, simulated
    end: float
    worst: float             # the smallest distance (m) or the highest speed (m/s)
    limit: float

    def describe(self) -> str:
        if self.kind == "speed":
            return (f"{self.start:.2f}-{self.end:.2f} s: {self.what} at up to "
                    f"{self.worst:.2f} m/s (limit {self.limit:.2f} m/s)")
        return (f"{self.start:.2f}-{self.end:.2f} s: {self.what} {self.worst * 1e3:.1f} mm "
                f"apart (limit {self.limit * 1e3:.0f} mm)")


@dataclass(frozen=True)
class SafetyRecord(Immutable):
    closed: tuple[Violation, ...] = ()
    open: tuple[Violation, ...] = ()          # still going on at the last step
    released: tuple[str | None, str | None] = (None, None)  # let go of, gripper not yet clear
    last_grasp: tuple[str | None, str | None] = (None, None)

    @property
    def violations(self) -> tuple[Violation, ...]:
        return tuple(sorted(self.closed + self.open, key=lambda v: v.start))


def _arm_of(body_name: str) -> str:
    """'left' or 'right' for the YuMi's arm links and grippers (yumi_link_3_l,
    gripper_r_finger_l), '' for its body."""
    if body_name.startswith("gripper_"):
        side = body_name.split("_")[1]
    elif body_name.startswith("yumi_link_"):
        side = body_name.split("_")[-1]
    else:
        return ""
    return {"l": "left", "r": "right"}[side]


@dataclass(frozen=True)
class _Part:
    """Collision geometry of one body, as the monitor sees it: a bounding sphere (centre
    in the body frame, radius) around all of it, to skip pairs that are far apart before
    asking SceneGraph for exact signed distances."""
    name: str
    body: int
    centre: np.ndarray
    radius: float
    geometries: tuple


class SafetyMonitor(LeafSystem):
    def __init__(self, plant: MultibodyPlant, scene_graph, scene: SceneIndex, period: float):
        super().__init__()
        inspector = scene_graph.model_inspector()
        yumi = plant.GetModelInstanceByName("yumi")

        def part(name: str, body) -> _Part | None:
            sphere = bounding_sphere(plant, inspector, body)
            return None if sphere is None else _Part(name, int(body.index()), *sphere)

        self._arms: dict[str, list[_Part]] = {"left": [], "right": [], "": []}
        for index in plant.GetBodyIndices(yumi):
            body = plant.get_body(index)
            name = body.name()
            arm = _arm_of(name)
            found = part(name, body)
            if found is not None:
                self._arms[arm].append(found)
        self._arm_links = self._arms["left"] + self._arms["right"]
        self._objects = [part(object_id, plant.get_body(BodyIndex(index)))
                         for object_id, index in scene.object_bodies.items()]
        default = plant.CreateDefaultContext()
        # where each object's bounding centre is while it rests on its stack slot
        self._at_slot = np.array([plant.EvalBodyPoseInWorld(
            default, plant.get_body(BodyIndex(p.body))).multiply(p.centre) for p in self._objects])
        self._palms = {hand: part(f"the person's {hand} hand", plant.get_body(BodyIndex(index)))
                       for hand, index in scene.hand_bodies.items()}
        # Every part in one order (arm links, the robot's body, objects, palms), so each
        # step finds the near pairs in one vectorised pass.
        self._parts = self._arm_links + self._arms[""] + self._objects + list(self._palms.values())
        n_arm, n_base, n_obj = len(self._arm_links), len(self._arms[""]), len(self._objects)
        self._bodies = [p.body for p in self._parts]
        self._local = np.array([p.centre for p in self._parts])
        self._radius = radius = np.array([p.radius for p in self._parts])
        self._reach = radius[:, None] + radius[None, :] + MIN_CLEARANCE
        kind = np.array(["left"] * len(self._arms["left"]) + ["right"] * len(self._arms["right"])
                        + ["body"] * n_base + ["object"] * n_obj + ["palm"] * len(self._palms))
        # the pairs whose bounding spheres are compared: an arm link against an object, the
        # other arm or a palm (the robot's body against the objects is a box test, below)
        arm = (kind == "left") | (kind == "right")
        watched = (arm[:, None] & ((kind == "object") | (kind == "palm"))[None, :]) | \
            ((kind == "left")[:, None] & (kind == "right")[None, :])
        self._pair_i, self._pair_j = np.nonzero(watched)
        self._pair_reach2 = self._reach[self._pair_i, self._pair_j] ** 2
        self._object_slice = slice(n_arm + n_base, n_arm + n_base + n_obj)
        self._body_rows = slice(n_arm, n_arm + n_base)
        # The robot's body is welded in place: each of its geometries as a box in the world
        # ([k, 2, 3] corners, lower and upper), far tighter than a sphere around the body.
        self._body_boxes = []
        for base in self._arms[""]:
            X_WB = plant.EvalBodyPoseInWorld(default, plant.get_body(BodyIndex(base.body)))
            boxes = []
            for g in base.geometries:
                X_WG = X_WB.multiply(inspector.GetPoseInFrame(g))
                shape = inspector.GetShape(g)
                if isinstance(shape, Box):
                    half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
                    corners = np.array([X_WG.multiply(half * s) for s in
                                        np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)])
                else:
                    r = bounding_radius(shape)
                    corners = X_WG.translation() + np.array([[-r] * 3, [r] * 3])
                boxes.append((corners.min(axis=0), corners.max(axis=0)))
            self._body_boxes.append(np.array(boxes))
        self._hand_body = dict(scene.hand_bodies)
        self._tcp_body = {arm: int(plant.GetBodyByName(f"gripper_{arm[0]}_base").index()) for arm in ARMS}
        # where the grippers' and the palms' frames are in the frames measured each step
        self._tcp_rows = [self._bodies.index(self._tcp_body[arm]) for arm in ARMS]
        self._palm_rows = [self._bodies.index(self._hand_body[hand]) for hand in self._hand_body]
        self._query = self.DeclareAbstractInputPort("geometry_query", AbstractValue.Make(QueryObject()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", AbstractValue.Make([SpatialVelocity()]))
        self._grasp = self.DeclareAbstractInputPort("robot_grasp", AbstractValue.Make((None, None)))
        self._handling = self.DeclareAbstractInputPort("robot_handling",
                                                       AbstractValue.Make((None, None)))
        self._state = self.DeclareAbstractState(AbstractValue.Make(SafetyRecord()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "violations", lambda: AbstractValue.Make(()),
            lambda c, o: o.set_value(c.get_abstract_state(self._state).get_value().violations))

    # ---------------------------------------------------------------- measuring

    @staticmethod
    def _closest(query: QueryObject, a: _Part, b: _Part) -> float:
        return min(query.ComputeSignedDistancePairClosestPoints(g, h).distance
                   for g in a.geometries for h in b.geometries)

    def measure(self, context, released=frozenset()) -> dict[tuple[str, str], tuple[float, float]]:
        """This step's violations: (kind, what) -> (amount, limit); contact with the
        objects ``released`` (just let go of) is allowed."""
        query: QueryObject = self._query.Eval(context)
        poses = self._poses.Eval(context)
        handling = self._handling.Eval(context)
        found: dict[tuple[str, str], tuple[float, float]] = {}

        def note(kind, what, amount, limit, worse):
            key = (kind, what)
            if key not in found or worse(amount, found[key][0]):
                found[key] = (amount, limit)

        t = context.get_time()
        frames = np.array([poses[b].GetAsMatrix34() for b in self._bodies])       # [k, 3, 4]
        centres = np.einsum("kij,kj->ki", frames[:, :, :3], self._local) + frames[:, :, 3]
        near = np.zeros((len(self._parts), len(self._parts)), dtype=bool)
        apart = centres[self._pair_i] - centres[self._pair_j]
        close = np.einsum("ki,ki->k", apart, apart) < self._pair_reach2
        near[self._pair_i[close], self._pair_j[close]] = True
        objects = centres[self._object_slice]
        radii = self._radius[self._object_slice] + MIN_CLEARANCE
        for k, boxes in enumerate(self._body_boxes):   # the robot's body: box against sphere
            outside = np.maximum(boxes[None, :, 0, :] - objects[:, None, :], 0.0) + \
                np.maximum(objects[:, None, :] - boxes[None, :, 1, :], 0.0)
            reach = np.linalg.norm(outside, axis=2).min(axis=1) < radii
            if t > 0.0:     # it does not move: only objects off their slots can come closer
                reach &= np.linalg.norm(objects - self._at_slot, axis=1) > SLOT_TOLERANCE
            near[self._body_rows.start + k, self._object_slice] = reach
        for i, j in zip(*np.nonzero(near)):
            a, b = self._parts[i], self._parts[j]
            arm = _arm_of(a.name)
            if b.name in released or (arm and handling[ARMS.index(arm)] == b.name):
                continue
            distance = self._closest(query, a, b)
            if distance >= MIN_CLEARANCE:
                continue
            what = f"the left and right arms ({a.name}, {b.name})" if _arm_of(b.name) else \
                f"{a.name} and {b.name}"
            note("clearance", what, distance, MIN_CLEARANCE, min)
        # each TCP against each palm's origin, from the frames above: [arm, hand]
        tcps = frames[self._tcp_rows, :, 2] * TCP_OFFSET + frames[self._tcp_rows, :, 3]
        palms = frames[self._palm_rows, :, 3]
        offsets = tcps[:, None, :] - palms[None, :, :]
        within = np.einsum("ahi,ahi->ah", offsets, offsets) < NEAR_HAND ** 2
        velocities = None
        for a in np.nonzero(within.any(axis=1))[0]:
            arm, index = ARMS[a], self._tcp_body[ARMS[a]]
            near_hands = [hand for h, hand in enumerate(self._hand_body) if within[a, h]]
            velocities = velocities or self._velocities.Eval(context)
            V = velocities[index]
            lever = tcps[a] - frames[self._tcp_rows[a], :, 3]
            speed = float(np.linalg.norm(V.translational() + np.cross(V.rotational(), lever)))
            if speed > NEAR_HAND_SPEED:
                note("speed", f"the {arm} TCP near the person's {' and '.join(near_hands)} hand",
                     speed, NEAR_HAND_SPEED, max)
        return found

    def _still_touching(self, context, object_id: str, arm: str) -> bool:
        """Whether ``arm`` is within MIN_CLEARANCE of the object (only asked in the moments
        after it lets go, so exact distances to every link are affordable)."""
        query: QueryObject = self._query.Eval(context)
        thing = next(p for p in self._objects if p.name == object_id)
        return any(self._closest(query, link, thing) < MIN_CLEARANCE for link in self._arms[arm])

    def _update(self, context, state):
        t = context.get_time()
        record: SafetyRecord = context.get_abstract_state(self._state).get_value()
        grasp = tuple(self._grasp.Eval(context))
        # An object a gripper has just let go of (into a hand, or back on its slot) may
        # still touch its fingers until the gripper is clear of it.
        released = list(record.released)
        for k, arm in enumerate(ARMS):
            if record.last_grasp[k] and record.last_grasp[k] != grasp[k]:
                released[k] = record.last_grasp[k]
            if released[k] and not self._still_touching(context, released[k], arm):
                released[k] = None
        found = self.measure(context, frozenset(o for o in released if o))
        if not found and not record.open and tuple(released) == record.released and \
                grasp == record.last_grasp:
            return                                   # the usual step: nothing to record
        record = replace(record, released=tuple(released), last_grasp=grasp)
        open_now, closed = [], list(record.closed)
        by_key = {(v.kind, v.what): v for v in record.open}
        for key, episode in by_key.items():
            if key not in found:        # over once it has not come back for MERGE_GAP
                (closed if t - episode.end > MERGE_GAP else open_now).append(episode)
        for (kind, what), (amount, limit) in found.items():
            episode = by_key.get((kind, what))
            worse = max if kind == "speed" else min
            if episode is None:
                open_now.append(Violation(kind, what, t, t, amount, limit))
            else:
                open_now.append(replace(episode, end=t, worst=worse(episode.worst, amount)))
        state.get_mutable_abstract_state(self._state).set_value(
            replace(record, closed=tuple(closed), open=tuple(open_now)))
