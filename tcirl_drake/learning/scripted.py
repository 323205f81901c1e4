"""Scripted demonstrations: demonstration logs made from a written-down person, without
a simulator.

The teaching phase of the simulation produces logs by tracking simulated hands; this
module writes the same format directly from a style, a rule set and a tool-matching rule,
with a plain timing model (reach, carry, place, return). It is what the learning tests,
the benchmarks and the learning-only command use, and it is the reference a simulated
log can be compared with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from tcirl_drake.learning.demo_log import DemonstrationLog, HandSample, Placement
from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.task.objects import ObjectCatalogue, ObjectInfo, PartKind, ToolKind
from tcirl_drake.task.rules import AttributeRules
from tcirl_drake.task.style import WorkingStyle


def same_shape_tool(part: PartKind, tool: ToolKind) -> bool:
    """The paper's mechanics: a part and a fastener fit when they have the same type."""
    return part.get("shape") == tool.type


@dataclass(frozen=True)
class ScriptedPerson:
    style: WorkingStyle
    rules: AttributeRules
    tool_hand: str = "left"                 # the hand that holds the fastener
    fits: Callable[[PartKind, ToolKind], bool] = same_shape_tool
    error_rate: float = 0.0                 # chance per step of a wrong part or swapped hands
    deviation_rate: float = 0.0             # collaboration: chance per step of working
                                            # somewhere else than the style says
    reach_s: float = 0.6                    # hands empty, going to the stack
    carry_s: float = 1.2                    # part and fastener in hand
    return_s: float = 0.5                   # hands empty, back to the work home

    @property
    def part_hand(self) -> str:
        return "right" if self.tool_hand == "left" else "left"


def scripted_demonstration(person: ScriptedPerson, grid: AssemblyGrid,
                           catalogue: ObjectCatalogue, round_number: int = 0,
                           rate_hz: float = 100.0,
                           rng: np.random.Generator | None = None) -> DemonstrationLog:
    """One demonstration: every location of ``grid`` in the person's order, each with a
    part that satisfies the rules (shapes rotating with the round and the step, so that
    several demonstrations show several shapes per location) and its fastener.

    With ``person.error_rate`` > 0 (and ``rng``), a step is a mistake with that
    probability: half of the mistakes place a part the rules do not allow there, half
    swap the hands."""
    unused = list(catalogue)
    log = DemonstrationLog(grid, rate_hz, catalogue, source=f"<scripted round {round_number + 1}>")
    t = 0.0
    dt = 1.0 / rate_hz

    def hold(duration: float, left: str | None, right: str | None):
        nonlocal t
        for _ in range(int(round(duration * rate_hz))):
            log.samples.append(HandSample(round(t, 6), left, right))
            t += dt

    for step, location in enumerate(person.style.placement_order(grid)):
        mistake = rng is not None and person.error_rate > 0 and rng.random() < person.error_rate
        wrong_part = mistake and rng.random() < 0.5
        part = _pick_part(unused, grid, location, person.rules, round_number + step, wrong_part)
        unused.remove(part)
        tool = next((o for o in unused if o.is_tool and person.fits(part.kind, o.kind)), None)
        if tool is None:
            raise ValueError(f"no fastener fits {part.kind} for location {grid.label(location)}")
        unused.remove(tool)
        hold(person.reach_s, None, None)
        part_hand, tool_hand = person.part_hand, person.tool_hand
        if mistake and not wrong_part:
            part_hand, tool_hand = tool_hand, part_hand
        in_hands = {part_hand: part.id, tool_hand: tool.id}
        hold(person.carry_s, in_hands.get("left"), in_hands.get("right"))
        log.placements.append(Placement(round(t, 6), location, part.id, tool.id))
        hold(person.return_s, None, None)
    return log


def _pick_part(unused: list[ObjectInfo], grid: AssemblyGrid, location: int,
               rules: AttributeRules, turn: int, wrong: bool = False) -> ObjectInfo:
    fitting = [o for o in unused if o.is_part and rules.allows(grid, location, o.kind) != wrong]
    if not fitting:
        raise ValueError(f"no part left that the rules allow at {grid.label(location)}")
    kinds = sorted({o.kind for o in fitting})
    kind = kinds[turn % len(kinds)]
    return next(o for o in fitting if o.kind == kind)


def scripted_demonstrations(person: ScriptedPerson, grid: AssemblyGrid,
                            catalogue: ObjectCatalogue, rounds: int = 3,
                            rate_hz: float = 100.0,
                            rng: np.random.Generator | None = None) -> list[DemonstrationLog]:
    """``rounds`` demonstrations, each on a fresh workspace (the full catalogue)."""
    return [scripted_demonstration(person, grid, catalogue, k, rate_hz, rng)
            for k in range(rounds)]


def corrupt_samples(log: DemonstrationLog, rng: np.random.Generator, dropout: float = 0.0,
                    misidentification: float = 0.0) -> DemonstrationLog:
    """A copy of ``log`` as a faulty tracker would record it: a share of frames dropped
    and a share with the held object swapped for another object of the catalogue."""
    ids = [o.id for o in log.objects]
    samples = []
    for s in log.samples:
        if rng.random() < dropout:
            continue
        left, right = s.left, s.right
        if left is not None and rng.random() < misidentification:
            left = ids[rng.integers(len(ids))]
        if right is not None and rng.random() < misidentification:
            right = ids[rng.integers(len(ids))]
        samples.append(HandSample(s.t, left, right, s.left_pos, s.right_pos))
    return DemonstrationLog(log.grid, log.rate_hz, log.objects, samples, list(log.placements),
                            log.source)
