"""Objects at rest with nothing near them sleep: their free joint is locked.

Most of a plant step went to the contact problem of the objects resting on the desk
(paper_4x3: 33 objects, each on four feet), which nothing touches for most of a run. As
rigid-body engines put resting bodies to sleep, an object here sleeps while it is at
rest and no arm link, palm or moving object comes within WAKE_GAP of it: its free joint
is locked (``Joint.Lock``; SAP leaves a locked body's velocities out of the problem) and
its shapes' contact with the desk and with every other sleeping object (a fastener asleep
on its part) is filtered out of SceneGraph's query (which still found the pairs and had
the plant assemble them: 40-70 pairs by the end of paper_4x3). It wakes, at rest where it
lay, as soon as something comes that near, before it can reach it: the loop checks every
CHECK_PERIOD, and the fastest bodies of a paper_4x3 collaboration, the palms, go 1.4 m/s:
2.8 cm in 20 ms. An object a gripper or a hand holds never sleeps. Drake keeps a joint's lock in
the plant context and the collision filters in SceneGraph's, so, like the welds, they
are set from the loop between advances (``simulation.run``).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.tree import BodyIndex

from tcirl_drake.systems.planning_model import arm_of
from tcirl_drake.systems.scene import SceneIndex, bounding_sphere

WAKE_GAP = 0.05        # m between the bounding spheres of an object and anything moving
CHECK_PERIOD = 0.02    # s between checks
REST_SPEED = 0.005     # m/s: an object slower than this (any point of it) is at rest


class RestingObjects:
    def __init__(self, plant, scene_graph, scene: SceneIndex):
        inspector = scene_graph.model_inspector()
        self._plant, self._scene_graph = plant, scene_graph
        self._ids = list(scene.object_bodies)
        objects = [plant.get_body(BodyIndex(scene.object_bodies[o])) for o in self._ids]
        yumi = plant.GetModelInstanceByName("yumi")
        movers = [plant.get_body(b) for b in plant.GetBodyIndices(yumi) if arm_of(plant.get_body(b).name())]
        movers += [plant.get_body(BodyIndex(b)) for b in scene.hand_bodies.values()]
        movers = [(b, sphere) for b in movers if (sphere := bounding_sphere(plant, inspector, b))]
        spheres = [bounding_sphere(plant, inspector, b) for b in objects] + [s for _, s in movers]
        # the objects' bodies, then the movers': each bounding sphere's centre in its body's
        # frame, and its radius
        self._bodies = [int(b.index()) for b in objects] + [int(b.index()) for b, _ in movers]
        self._local = np.array([centre for centre, _, _ in spheres])
        radius = np.array([r for _, r, _ in spheres])
        self._object_radius, self._mover_radius = radius[: len(objects)], radius[len(objects):]
        # each object's shapes, filtered out of the contact query with the desk's and the
        # other sleeping objects' while it sleeps: their contact pairs were still assembled
        # for the locked bodies
        self._desk_ids = list(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("desk")))
        self._shape_ids = [list(shapes) for _, _, shapes in spheres[: len(objects)]]
        self._shapes = [GeometrySet(ids) for ids in self._shape_ids]
        self._joints = [next(plant.get_joint(j) for j in plant.GetJointIndices(b.model_instance())
                             if plant.get_joint(j).child_body().index() == b.index()) for b in objects]
        # each free joint's six velocities (angular, then translational, in the world frame:
        # the body's spatial velocity), read from the plant's velocity vector at once
        self._twist_indices = np.array([joint.velocity_start() + np.arange(6) for joint in self._joints])

    def asleep(self, plant_context) -> frozenset[str]:
        """The objects whose joints are locked."""
        return frozenset(o for o, joint in zip(self._ids, self._joints) if joint.is_locked(plant_context))

    def update(self, root_context, held: frozenset[str] | set[str] = frozenset()) -> None:
        """Put to sleep each object at rest with nothing within WAKE_GAP, wake every other
        (``held``: the objects a gripper or a hand holds), in the diagram's ``root_context``."""
        plant_context = self._plant.GetMyMutableContextFromRoot(root_context)
        poses = self._plant.get_body_poses_output_port().Eval(plant_context)
        frames = np.array([poses[b].GetAsMatrix34() for b in self._bodies])     # [k, 3, 4]
        centres = np.einsum("kij,kj->ki", frames[:, :, :3], self._local) + frames[:, :, 3]
        objects, movers = centres[: len(self._ids)], centres[len(self._ids):]
        twists = self._plant.GetVelocities(plant_context)[self._twist_indices]
        speeds = np.linalg.norm(twists[:, 3:], axis=1) + \
            np.linalg.norm(twists[:, :3], axis=1) * self._object_radius
        moving = speeds >= REST_SPEED
        near = (_gaps(objects, self._object_radius, movers, self._mover_radius) < WAKE_GAP).any(axis=1)
        if moving.any():    # what a moving object may reach
            k = np.nonzero(moving)[0]
            gaps = _gaps(objects, self._object_radius, objects[k], self._object_radius[k])
            gaps[k, np.arange(len(k))] = np.inf       # not itself
            near |= (gaps < WAKE_GAP).any(axis=1)
        awake = moving | near | np.array([o in held for o in self._ids])
        locked = np.array([joint.is_locked(plant_context) for joint in self._joints])
        waking, falling_asleep = np.nonzero(awake & locked)[0], np.nonzero(~awake & ~locked)[0]
        if not (waking.size or falling_asleep.size):
            return
        filters = self._scene_graph.collision_filter_manager(
            self._scene_graph.GetMyMutableContextFromRoot(root_context))
        for k in waking:       # it touches the desk and every object again
            self._joints[k].Unlock(plant_context)
            filters.Apply(CollisionFilterDeclaration().AllowBetween(
                self._shapes[k], self._desk_and(np.arange(len(self._ids)) != k)))
        for k in falling_asleep:     # not the desk, nor what sleeps with it (one on another)
            self._joints[k].Lock(plant_context)
            others = ~awake
            others[k] = False
            filters.Apply(CollisionFilterDeclaration().ExcludeBetween(
                self._shapes[k], self._desk_and(others)))

    def _desk_and(self, objects: np.ndarray) -> GeometrySet:
        """The desk's shapes and those of the ``objects`` (a mask over them)."""
        return GeometrySet(self._desk_ids + [g for k in np.nonzero(objects)[0] for g in self._shape_ids[k]])


def _gaps(centres, radii, others, other_radii) -> np.ndarray:
    """[i, j]: the gap between sphere i and other sphere j (negative: they overlap)."""
    return np.linalg.norm(centres[:, None, :] - others[None, :, :], axis=2) \
        - radii[:, None] - other_radii[None, :]
