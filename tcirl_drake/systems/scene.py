"""What the systems need to know about the station's bodies, as plain indices, so each
system can be built and tested from a plant alone."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from tcirl_drake.models.package import object_body_name
from tcirl_drake.task.objects import ObjectInfo
from tcirl_drake.task.stock import Stock


@dataclass(frozen=True)
class SceneIndex:
    hand_bodies: dict[str, int]                      # "left"/"right" -> body index
    object_bodies: dict[str, int]                    # object id -> body index
    objects: dict[str, ObjectInfo]
    slots: dict[str, tuple[float, float, float]]     # object id -> stack position (desk)
    # each arm's forearm, wrist and gripper bodies in order along the arm (none without a robot)
    arm_chains: tuple[tuple[int, ...], ...] = ()

    @staticmethod
    def of(plant: MultibodyPlant, stock: Stock) -> "SceneIndex":
        hands = {side: int(plant.GetBodyByName(f"{side}_hand").index()) for side in ("left", "right")}
        bodies, objects, slots = {}, {}, {}
        for item in stock:
            body = plant.GetBodyByName(object_body_name(item.info),
                                       plant.GetModelInstanceByName(item.id))
            bodies[item.id] = int(body.index())
            objects[item.id] = item.info
            slots[item.id] = item.position
        chains = tuple(tuple(int(plant.GetBodyByName(name).index()) for name in
                             [f"yumi_link_{k}_{side}" for k in (4, 5, 6, 7)] + [f"gripper_{side}_base"])
                       for side in ("l", "r")) if plant.HasBodyNamed("gripper_l_base") else ()
        return SceneIndex(hands, bodies, objects, slots, chains)


def bounding_radius(shape) -> float:
    """The radius of a sphere about a shape's origin that holds the whole shape."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Mesh, Sphere
    if isinstance(shape, Box):
        return 0.5 * float(np.linalg.norm([shape.width(), shape.depth(), shape.height()]))
    if isinstance(shape, Capsule):
        return shape.radius() + shape.length() / 2
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius(), shape.length() / 2))
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, (Convex, Mesh)):
        hull = shape.GetConvexHull()       # in the shape's frame, scale applied
        return max(float(np.linalg.norm(hull.vertex(k))) for k in range(hull.num_vertices()))
    raise ValueError(f"no bounding radius for a {type(shape).__name__}")


def bounding_sphere(plant: MultibodyPlant, inspector, body) -> tuple[np.ndarray, float, tuple] | None:
    """(centre in the body frame, radius, the geometries) of a sphere around all of
    ``body``'s collision geometry; None for a body without any."""
    geometries = [g for g in plant.GetCollisionGeometriesForBody(body)
                  if inspector.GetProximityProperties(g) is not None]
    if not geometries:
        return None
    centres = [inspector.GetPoseInFrame(g).translation() for g in geometries]
    centre = np.mean(centres, axis=0)
    radius = max(np.linalg.norm(c - centre) + bounding_radius(inspector.GetShape(g))
                 for c, g in zip(centres, geometries))
    return centre, float(radius), tuple(geometries)
