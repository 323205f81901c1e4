"""What the systems need to know about the station's bodies, as plain indices, so each
system can be built and tested from a plant alone."""

from __future__ import annotations

from dataclasses import dataclass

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
        return SceneIndex(hands, bodies, objects, slots)
