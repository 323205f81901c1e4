"""Robot assistance generation (Sec. IV-B): location -> part -> arm -> fastener -> arm ->
hands.

Given the predicted location, the parts in stock that satisfy C_loc there are paired with
the arm whose work home is nearest (minimal Euclidean distance over all arm-part pairs);
the fastener kind comes from C_obj and is paired with an arm the same way; the hands come
from C_hand. Ties go to the shorter distance, then the left arm, then stock order, so the
choice is deterministic. A part is preferred when its fastener is still in stock.

What cannot be served is a typed outcome, not an exception: NoAssistance says which
location and what is missing.

Beyond the paper, a caller that knows its robot can pass ``prefer``: a test of a part and
fastener pair (with the hands they would go to) that the robot delivers faster, for
instance both arms at once, or several such tests, best first. The pair is then the
nearest, by the same distances, among the pairs the first test that any pair passes
prefers; when none does (or without ``prefer``) the choice is the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from tcirl_drake.learning.constraints import (HandConstraints, LocationConstraints,
                                              ObjectConstraints)
from tcirl_drake.task.objects import PartKind, ToolKind
from tcirl_drake.task.stock import Stock, StockItem

ARMS = ("left", "right")


@dataclass(frozen=True)
class Delivery:
    """One object for the robot to fetch with ``arm`` and hand to the person's ``hand``."""

    object_id: str
    kind: PartKind | ToolKind
    arm: str
    distance: float       # from the arm's work home to the object (m)
    hand: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)   # where the object lies


@dataclass(frozen=True)
class Assistance:
    location: int
    part: Delivery
    tool: Delivery


@dataclass(frozen=True)
class NoAssistance:
    location: int
    reason: str           # one sentence for the person


def _nearest(items: list[StockItem], arm_homes: Mapping[str, tuple]) -> tuple[StockItem, str, float]:
    best = None
    for order, item in enumerate(items):
        for arm_rank, arm in enumerate(ARMS):
            d = float(np.linalg.norm(np.subtract(item.position, arm_homes[arm])))
            key = (round(d, 9), arm_rank, order)
            if best is None or key < best[0]:
                best = (key, item, arm, d)
    return best[1], best[2], best[3]


# (part, its hand, fastener, its hand) -> the robot delivers this pair faster
PairPreference = Callable[[StockItem, str, StockItem, str], bool]


def _preferred_pair(parts: list[StockItem], c_obj: ObjectConstraints, c_hand: HandConstraints,
                    stock: Stock, arm_homes: Mapping[str, tuple], prefer: PairPreference
                    ) -> tuple[StockItem, StockItem] | None:
    """The nearest part and fastener pair that ``prefer`` accepts: part first by its
    distance to the nearer arm, then the fastener by its own."""
    def nearest_d(item):
        return min(float(np.linalg.norm(np.subtract(item.position, arm_homes[arm]))) for arm in ARMS)
    best = None
    for p_order, part in enumerate(parts):
        tool_kind = c_obj.tool_for(part.kind)
        hands = c_hand.hands_for(part.kind, tool_kind)
        if hands is None:
            continue
        for t_order, tool in enumerate(stock.tools()):
            if tool.kind == tool_kind and prefer(part, hands[0], tool, hands[1]):
                key = (round(nearest_d(part), 9), p_order, round(nearest_d(tool), 9), t_order)
                if best is None or key < best[0]:
                    best = (key, part, tool)
    return None if best is None else best[1:]


def generate_assistance(location: int, c_loc: LocationConstraints, c_obj: ObjectConstraints,
                        c_hand: HandConstraints, stock: Stock,
                        arm_homes: Mapping[str, tuple],
                        prefer: PairPreference | Sequence[PairPreference] | None = None
                        ) -> Assistance | NoAssistance:
    label = c_loc.grid.label(location)
    missing_arms = [arm for arm in ARMS if arm not in arm_homes]
    if missing_arms:
        raise ValueError(f"no work-home position for the {missing_arms[0]} arm")
    parts = [item for item in stock.parts() if c_loc.allows(location, item.kind)]
    if not parts:
        return NoAssistance(location, f"no part in stock has {c_loc.describe(location)}, "
                                      f"which location {label} needs")
    with_tool = [p for p in parts if c_obj.tool_for(p.kind) is not None]
    if not with_tool:
        kinds = ", ".join(sorted({p.kind.name for p in parts}))
        return NoAssistance(location, f"no fastener is known for the parts that fit location "
                                      f"{label} ({kinds}): the demonstrations never showed one")
    in_stock = [p for p in with_tool
                if any(t.kind == c_obj.tool_for(p.kind) for t in stock.tools())]
    if not in_stock:
        tools = ", ".join(sorted({c_obj.tool_for(p.kind).name for p in with_tool}))
        return NoAssistance(location, f"the fasteners for the parts that fit location {label} "
                                      f"({tools}) are used up")
    tests = () if prefer is None else (prefer,) if callable(prefer) else tuple(prefer)
    pair = next((found for test in tests if (found := _preferred_pair(
        in_stock, c_obj, c_hand, stock, arm_homes, test)) is not None), None)
    part, part_arm, part_distance = _nearest([pair[0]] if pair else in_stock, arm_homes)
    tool_kind = c_obj.tool_for(part.kind)
    tool, tool_arm, tool_distance = _nearest(
        [pair[1]] if pair else [t for t in stock.tools() if t.kind == tool_kind], arm_homes)
    hands = c_hand.hands_for(part.kind, tool_kind)
    if hands is None:
        return NoAssistance(location, f"no hand preference was learned for {part.kind.name} "
                                      f"with {tool_kind.name}")
    return Assistance(location,
                      Delivery(part.id, part.kind, part_arm, part_distance, hands[0], part.position),
                      Delivery(tool.id, tool_kind, tool_arm, tool_distance, hands[1], tool.position))
