"""SimulatedHuman: the person, driving their two hands through the plant.

Inputs ``body_poses``, ``robot_grasp`` (which object each robot gripper holds) and
``task_state`` (the estimator's view of what is placed). Outputs ``desired_state`` for
the hands' x-y-z slides (the plant's PD moves them) and ``grasp`` (which object each hand
holds; the loop advancing the simulator switches the weld constraints to match).

Its decisions come from its scenario style, never from the learned model:
- where: the first free location in its own order (``WorkingStyle.next_location``);
- what: a part its attribute rules allow there and the fastener that fits it, in its
  preferred hands (part hand and ``tool_hand``);
- teaching, and the first ``human_first`` placements of the collaboration: it fetches
  both objects from the stack itself;
- afterwards it waits for the robot to hold an object out at a handover pose and takes it
  with the hand it uses for that kind of object, and places it where *it* wants to work
  next: with the part in hand and the fastener not yet held out, it sets the part down on
  its cell, then takes the fastener and puts it on; with both in hand, the part and then
  the fastener on it. A part that does not fit there is refused (left in the gripper,
  listed in ``refused``) and the person fetches a fitting part from the stack instead
  (one that fits the fastener already in hand, else a part and its fastener), waiting
  while an arm is in the hand's way (see ``_waiting_for_arm``). A person the robot brings
  nothing they lack for PATIENCE_S fetches it themselves.

Every motion of a hand is one MTM-1 element (reach, grasp, move, position, release; see
mtm1.py) and takes the element's time: the hand follows the element's path (over the
work at TRAVEL_HEIGHT when it is long) on one smooth-step profile, without stopping
between the path's corners.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from tcirl_drake.systems.assembly_state import TaskState
from tcirl_drake.models.yumi import TCP_OFFSET
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.motion import Motion
from tcirl_drake.systems.mtm1 import element_s
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.task.layout import GridPlacement
from tcirl_drake.task.objects import PartKind, ToolKind
from tcirl_drake.task.rules import AttributeRules
from tcirl_drake.task.style import WorkingStyle

HANDS = ("left", "right")
# A hand holds an object in front of its fingers (towards -x, the robot) and a little
# below the palm's centre; see tcirl_drake.workcell.station.grasp_offset.
HAND_HOLD_OFFSET = np.array([0.085, 0.0, 0.005])  # palm minus held object (world frame): at
                                                   # 0.08 the palm's front came within 2-3 mm of
                                                   # the gripper's finger at every handover
LIFT = 0.10
# Long moves rise to this palm height first, cross, and come down, as people lift their
# hands over the work (and over what the robot holds out) instead of sweeping through it.
TRAVEL_HEIGHT = 0.30
TRAVEL_FROM = 0.12                # horizontal distance (m) above which a move travels
TAKE_APPROACH = 0.10              # in front of an object held out (m), short of TRAVEL_FROM:
                                  # backing out of a handover at 12 cm rose to TRAVEL_HEIGHT
                                  # when rounding made it longer, palm first into the gripper
SET_DOWN_FROM = 0.02              # the last stretch of putting an object down (m): P1SE
OFFER_SPEED = 0.01                # a robot-held object slower than this ...
OFFER_STILL_S = 0.1               # ... for this long is being offered, once it is: the
                                  # person watches the arm come in while the hands work (the
                                  # eye focus, EF 0.26 s, overlaps its approach) and reaches
                                  # once it has stopped; at 0.3 s each handover began late
OFFER_CLEAR_OF_STACK = 0.055      # this far in front of the stack's front row (m): an arm
                                  # waiting over the stack with an object, or at its staging
                                  # pose 4 cm in front of it, is not offering it (the person
                                  # reached for one there as the arm moved on into the hand)
PATIENCE_S = 12.0                 # with one object in hand and the robot's grippers empty,
                                  # how long to wait for the other object
ARM_CLEARANCE = 0.12              # a hand about to place keeps its palm and what it holds
                                  # this far from the robot's forearms, wrists, grippers and
                                  # fingers (points along them, m) ...
ARM_PATIENCE_S = 3.0              # ... waiting for an arm in the way at most this long
                                  # after it last moved (one moving is going somewhere)
ARM_MOVED = 0.02                  # an arm point this far (m) from where it was has moved
ARM_APPROACH = 0.01               # a move starting nearer an arm than ARM_CLEARANCE is in its
                                  # way only where it comes this much nearer still (m)


@dataclass(frozen=True)
class HumanStep(Immutable):
    kind: str                     # "move", "grasp", "release"
    hand: str
    target: np.ndarray | None = None   # palm position (world) for "move"
    object_id: str = ""
    element: str = ""             # the MTM-1 element a "move" belongs to; consecutive moves
                                  # of one hand in the same element are one motion


@dataclass(frozen=True)
class HumanState(Immutable):
    steps: tuple[HumanStep, ...] = ()
    index: int = 0
    motion: Motion | None = None
    q: np.ndarray | None = None           # slide targets [left xyz, right xyz]
    held: tuple[str | None, str | None] = (None, None)
    placed: tuple[int, ...] = ()          # what this person has placed, in order
    goal: int | None = None               # the location being worked on
    seen: tuple[tuple[str, tuple], ...] = ()   # robot-held objects: (last position, still since)
    waiting_since: float | None = None         # holding one object, waiting for the other
    part_down: tuple[int, str] | None = None   # (location, part) set down, its fastener to come
    arm_in_the_way_since: float | None = None  # waiting for an arm in the way to move away,
    arm_seen: np.ndarray | None = None         # and where its points were then
    fetching_own: int | None = None            # refused what was held out for this location
    mistakes: tuple[tuple[float, int], ...] = ()              # (t, location) wrong part placed
    deviations: tuple[tuple[float, int, int], ...] = ()       # (t, style's location, chosen)
    refused: tuple[tuple[float, str, int], ...] = ()          # (t, object, location)


class SimulatedHuman(LeafSystem):
    def __init__(self, scene: SceneIndex, grid: AssemblyGrid, placement: GridPlacement,
                 shoulders: dict[str, np.ndarray], home_q: np.ndarray,
                 resting_heights: dict[str, float], style: WorkingStyle, rules: AttributeRules,
                 fits: Callable[[PartKind, ToolKind], bool], tool_hand: str = "left",
                 fetch_all: bool = False, human_first: int = 2, rate_hz: float = 50.0,
                 variety: int = 0, error_rate: float = 0.0, deviation_rate: float = 0.0,
                 seed: int = 0):
        super().__init__()
        self._scene, self._grid, self._placement = scene, grid, placement
        self._shoulder = {h: np.asarray(shoulders[h], float) for h in HANDS}
        self._home_q = np.asarray(home_q, float)
        self._rest = resting_heights
        self._stack_front = max((slot[0] for slot in scene.slots.values()), default=0.0)
        self._style, self._rules, self._fits = style, rules, fits
        self.tool_hand = tool_hand
        self.part_hand = "right" if tool_hand == "left" else "left"
        self._fetch_all, self._first = fetch_all, human_first
        self._variety = variety       # shifts which fitting kind is taken (e.g. per demonstration)
        self._error_rate, self._deviation_rate, self._seed = error_rate, deviation_rate, seed
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._robot = self.DeclareAbstractInputPort("robot_grasp", AbstractValue.Make((None, None)))
        self._task = self.DeclareAbstractInputPort("task_state", AbstractValue.Make(TaskState()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(HumanState()))
        self._desired = self.DeclareDiscreteState(np.concatenate([self._home_q, np.zeros(6)]))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        self.DeclareVectorOutputPort("desired_state", BasicVector(12),
                                     lambda c, o: o.SetFromVector(c.get_discrete_state_vector().value()))
        self.DeclareAbstractOutputPort("grasp", lambda: AbstractValue.Make((None, None)),
                                       lambda c, o: o.set_value(c.get_abstract_state(self._state).get_value().held))

    # ---------------------------------------------------------------- geometry

    def idle(self, context) -> bool:
        s: HumanState = context.get_abstract_state(self._state).get_value()
        return s.index >= len(s.steps) and s.goal is None

    def active(self, context) -> bool:
        """The hands carry out a motion (reach, carry, place, go home); not waiting."""
        s: HumanState = context.get_abstract_state(self._state).get_value()
        return s.index < len(s.steps)

    def doing(self, context) -> str:
        """What the person is doing, in words (for a report of a run that got stuck)."""
        s: HumanState = context.get_abstract_state(self._state).get_value()
        holds = [f"{o} in the {h} hand" for h, o in zip(HANDS, s.held) if o is not None]
        words = "the person holding " + " and ".join(holds) if holds else "the person's hands empty"
        if s.goal is not None:
            words += f", working on location {self._grid.label(s.goal)}"
        return words

    def refused(self, context) -> tuple[tuple[float, str, int], ...]:
        """Each part refused: (t, the part, the location the person wanted it for)."""
        return context.get_abstract_state(self._state).get_value().refused

    def placed_by_me(self, context) -> tuple[int, ...]:
        return context.get_abstract_state(self._state).get_value().placed

    def _palm_for(self, object_position) -> np.ndarray:
        return np.asarray(object_position, float) + HAND_HOLD_OFFSET

    def _q_for(self, q: np.ndarray, hand: str, palm: np.ndarray) -> np.ndarray:
        out = q.copy()
        k = 3 * HANDS.index(hand)
        out[k:k + 3] = palm - self._shoulder[hand]
        return out

    def _on_stack(self, poses, object_id: str) -> bool:
        p = poses[self._scene.object_bodies[object_id]].translation()
        return bool(np.linalg.norm(p[:2] - np.asarray(self._scene.slots[object_id][:2])) < 0.015)

    # ---------------------------------------------------------------- plans

    def _fetch(self, poses, hand: str, object_id: str) -> list[HumanStep]:
        p = poses[self._scene.object_bodies[object_id]].translation()
        palm = self._palm_for(p)
        up = palm + [0, 0, LIFT]
        return [HumanStep("move", hand, up, element="R-B"), HumanStep("move", hand, palm, element="R-B"),
                HumanStep("move", hand, palm, element="G1A"), HumanStep("grasp", hand, object_id=object_id),
                HumanStep("move", hand, up, element="M-B")]

    def _place(self, hand: str, object_id: str, position) -> list[HumanStep]:
        """Over the spot and down to just above it (M-C), set the object down (P1SE), let
        go (RL1) and lift the hand out of the way. The set-down ends at rest: released
        while the hand still moved, a part hit the desk at 0.5 m/s and tipped over."""
        palm = self._palm_for(position)
        up = palm + [0, 0, LIFT]
        return [HumanStep("move", hand, up, element="M-C"),
                HumanStep("move", hand, palm + [0, 0, SET_DOWN_FROM], element="M-C"),
                HumanStep("move", hand, palm, element="P1SE"),
                HumanStep("move", hand, palm, element="RL1"),
                HumanStep("release", hand, object_id=object_id), HumanStep("move", hand, up, element="R-E")]

    def _placing(self, location: int, part: str, tool: str) -> list[HumanStep]:
        x, y, _ = self._placement.cell_centre(self._grid, location)
        part_z = self._rest[part]
        on_top = part_z + (part_z - 0.001) + self._rest[tool] + 0.002
        return (self._place(self.part_hand, part, (x, y, part_z + 0.001))
                + self._place(self.tool_hand, tool, (x, y, on_top)))

    def _home(self) -> list[HumanStep]:
        return [HumanStep("move", h, self._rest_palm(h), element="R-E") for h in HANDS]

    def _rest_palm(self, hand: str) -> np.ndarray:
        """Where ``hand``'s palm rests between placements."""
        k = 3 * HANDS.index(hand)
        return self._home_q[k:k + 3] + self._shoulder[hand]

    def _draw(self, purpose: int, turn: int) -> np.random.Generator:
        """The random source of one decision: fixed by the run's seed, what it is for, the
        demonstration and the placement, so a run replays identically."""
        return np.random.default_rng([self._seed, purpose, self._variety, turn])

    def choose_objects(self, poses, location: int, turn: int = 0, wrong: bool = False,
                       for_tool: str | None = None) -> tuple[str, str] | None:
        """A part the person's rules allow at ``location`` (``wrong``: one they do not) and
        its fastener, from the stack (``for_tool``: a part that fits this fastener, and
        the fastener). People vary what they pick: the kinds that fit are taken in turn
        (``turn`` + the person's ``variety``), so demonstrations show several shapes per
        location."""
        return next(self._choices(poses, location, turn, wrong, for_tool), None)

    def _choices(self, poses, location: int, turn: int, wrong: bool = False,
                 for_tool: str | None = None):
        """Each (part, fastener) ``choose_objects`` could take, the one it takes first."""
        parts = [k for k, o in sorted(self._scene.objects.items())
                 if o.is_part and self._on_stack(poses, k)
                 and self._rules.allows(self._grid, location, o.kind) != wrong
                 and (for_tool is None or self._fits(o.kind, self._scene.objects[for_tool].kind))]
        kinds = sorted({self._scene.objects[k].kind for k in parts})
        if kinds:
            first = kinds[(turn + self._variety) % len(kinds)]
            parts.sort(key=lambda k: self._scene.objects[k].kind != first)
        for part in parts:
            if for_tool is not None:
                yield part, for_tool
                continue
            kind = self._scene.objects[part].kind
            for tool in sorted(k for k, o in self._scene.objects.items()
                               if o.is_tool and self._on_stack(poses, k) and self._fits(kind, o.kind)):
                yield part, tool

    # ---------------------------------------------------------------- running

    def _update(self, context, state):
        t = context.get_time()
        s: HumanState = context.get_abstract_state(self._state).get_value()
        if s.q is None:
            s = replace(s, q=self._home_q.copy())
        poses = self._poses.Eval(context)
        # the person watches the arms while the hands work: an object held still while
        # they finished a motion is seen as held out the moment the hands are free
        offer, seen = self._offered(poses, context, dict(s.seen), t)
        s = replace(s, seen=tuple(seen.items()))
        if s.index >= len(s.steps):
            s = self._decide(s, poses, context, t, offer)
        s = self._advance(s, t)
        state.get_mutable_abstract_state(self._state).set_value(s)
        q, v = (s.motion.sample(t) if s.motion is not None else (s.q, np.zeros(6)))
        state.get_mutable_discrete_state().set_value(np.concatenate([q, v]))

    def _decide(self, s: HumanState, poses, context, t: float, offer) -> HumanState:
        """What to do next, the hands free; ``offer``: what an arm holds out (``_offered``)."""
        task: TaskState = self._task.Eval(context)
        placed = tuple(dict.fromkeys(task.placed + s.placed))
        hands_full = all(h is not None for h in s.held)
        if s.goal is not None and hands_full:
            part, tool = (s.held[HANDS.index(self.part_hand)], s.held[HANDS.index(self.tool_hand)])
            placing = self._placing(s.goal, part, tool)
            part_down = placing[:next(i for i, step in enumerate(placing) if step.kind == "release")]
            waiting = self._waiting_for_arm(s, part_down, self._arm_points(poses), t)
            if waiting is not None:
                return waiting
            return replace(s, steps=tuple(placing + self._home()), index=0,
                           placed=s.placed + (s.goal,), goal=None, arm_in_the_way_since=None)
        if s.part_down is not None:
            return self._fastener_for_part_down(s, poses, context, t, offer)
        location = self._style.next_location(self._grid, placed)
        if location is None:
            return s
        turn = len(placed)
        if self._fetch_all or turn < self._first:
            wrong = self._fetch_all and self._draw(0, turn).random() < self._error_rate
            if wrong and (t, location) not in s.mistakes[-1:]:
                s = replace(s, mistakes=s.mistakes + ((t, location),))
            return self._fetch_both(s, poses, location, turn, wrong)
        others = [a for a in range(self._grid.n) if a not in placed and a != location]
        draw = self._draw(1, turn)
        if others and draw.random() < self._deviation_rate:
            # Work somewhere else this time, with a part and fastener of one's own.
            chosen = others[draw.integers(len(others))]
            if not s.deviations or s.deviations[-1][1:] != (location, chosen):
                s = replace(s, deviations=s.deviations + ((t, location, chosen),))
            return self._fetch_instead(s, poses, chosen, turn, t)
        if s.fetching_own == location:
            return self._fetch_instead(s, poses, location, turn, t)
        part = s.held[HANDS.index(self.part_hand)]
        if s.goal is not None and part is not None and s.held[HANDS.index(self.tool_hand)] is None \
                and (offer is None or self._scene.objects[offer[0]].is_part):
            return self._set_part_down(s, poses, part, t)
        if offer is None:
            return self._maybe_fetch_missing(s, poses, location, t, self._robot.Eval(context), turn)
        object_id, position = offer
        info = self._scene.objects[object_id]
        hand = self.part_hand if info.is_part else self.tool_hand
        if s.held[HANDS.index(hand)] is not None:
            return s
        if info.is_part and not self._rules.allows(self._grid, location, info.kind):
            # Not what this person wants here: leave it in the gripper and fetch their own.
            if not any(r[1] == object_id for r in s.refused):
                s = replace(s, refused=s.refused + ((t, object_id, location),))
            return self._fetch_instead(replace(s, fetching_own=location), poses, location, turn, t)
        return replace(s, steps=tuple(self._taking(hand, object_id, position)), index=0,
                       goal=location)

    def _set_part_down(self, s: HumanState, poses, part: str, t: float) -> HumanState:
        """With the part in hand and its fastener not yet held out, put the part on its
        cell now and take the fastener when it comes: a worker does not stand holding a
        part while the robot brings the fastener (the middle handovers come one after the
        other)."""
        x, y, _ = self._placement.cell_centre(self._grid, s.goal)
        placing = self._place(self.part_hand, part, (x, y, self._rest[part] + 0.001))
        waiting = self._waiting_for_arm(s, placing[:-2], self._arm_points(poses), t)
        if waiting is not None:
            return waiting
        # the part hand stays over the cell until the fastener is in the other hand or
        # the robot has none to hold out: the person model moves one hand at a time, so a
        # move home first would hold back the reach for the fastener
        return replace(s, steps=tuple(placing), index=0, placed=s.placed + (s.goal,),
                       part_down=(s.goal, part), arm_in_the_way_since=None)

    def _fastener_for_part_down(self, s: HumanState, poses, context, t: float,
                                offer) -> HumanState:
        """The part is on its cell: put the fastener on it once in hand; until then take
        a fastener held out (nothing else), or fetch one if the robot brings none."""
        location, part = s.part_down
        tool = s.held[HANDS.index(self.tool_hand)]
        rest = self._rest_palm(self.part_hand)
        part_hand_home = [] if np.linalg.norm(self._palm(s.q, self.part_hand) - rest) < 1e-3 \
            else [HumanStep("move", self.part_hand, rest, element="R-E")]
        if tool is not None:        # the part hand out of the way, then the fastener on
            x, y, _ = self._placement.cell_centre(self._grid, location)
            on_top = self._rest[part] + (self._rest[part] - 0.001) + self._rest[tool] + 0.002
            placing = self._place(self.tool_hand, tool, (x, y, on_top))
            waiting = self._waiting_for_arm(s, part_hand_home + placing[:-2],
                                            self._arm_points(poses), t)
            if waiting is not None:
                return waiting
            return replace(s, steps=tuple(part_hand_home + placing + self._home()), index=0,
                           goal=None, part_down=None, waiting_since=None, arm_in_the_way_since=None)
        if offer is not None and self._scene.objects[offer[0]].is_tool:
            return replace(s, steps=tuple(self._taking(self.tool_hand, *offer)), index=0,
                           waiting_since=None)
        if part_hand_home and not self._arm_in_the_way(s.q, part_hand_home, self._arm_points(poses)):
            # nothing held out yet: the part hand goes home, unless an arm stands in its
            # way (one holding the fastener out over the cell: rising from the cell, the
            # palm met its elbow); then it stays over the cell
            return replace(s, steps=tuple(part_hand_home), index=0)
        return self._maybe_fetch_missing(s, poses, location, t, self._robot.Eval(context))

    def _taking(self, hand: str, object_id: str, position) -> list[HumanStep]:
        """Taking an object held out at ``position``: in front of it, to it, grasp, and back
        level towards where the hand rests, out of the way of the other hand (the robot
        may hold the next object out at the same place, in the middle)."""
        palm = self._palm_for(position)
        approach = palm + [TAKE_APPROACH, 0, 0]
        towards_rest = (self._rest_palm(hand) - palm) * [1, 1, 0]
        back = palm + TAKE_APPROACH * towards_rest / max(np.linalg.norm(towards_rest), 1e-9)
        return [HumanStep("move", hand, approach, element="R-B"), HumanStep("move", hand, palm, element="R-B"),
                HumanStep("move", hand, palm, element="G1A"), HumanStep("grasp", hand, object_id=object_id),
                HumanStep("move", hand, back, element="M-B")]

    def take_and_assemble_s(self, location: int, part: str, tool: str, held_out) -> float:
        """How long this person's hands take, from home and back, to take ``part`` and
        ``tool`` held out at ``held_out`` (hand -> position) and place both at
        ``location``: the same motions, timed the same way, as in a run (the person's
        share of a step's lower bound)."""
        steps = (self._taking(self.part_hand, part, held_out[self.part_hand])
                 + self._taking(self.tool_hand, tool, held_out[self.tool_hand])
                 + self._placing(location, part, tool) + self._home())
        q, total, i = self._home_q.copy(), 0.0, 0
        while i < len(steps):
            if steps[i].kind != "move":
                i += 1
                continue
            end = self._element_end(steps, i)
            motion = self._element_motion(q, steps[i:end], 0.0)
            total, q, i = total + motion.duration, motion.q1, end
        return total

    def _fetch_both(self, s: HumanState, poses, location: int, turn: int,
                    wrong: bool = False) -> HumanState:
        """Plan to fetch a fitting part and its fastener from the stack for ``location``."""
        chosen = self.choose_objects(poses, location, turn, wrong)
        if chosen is None:
            return s
        part, tool = chosen
        steps = self._fetch(poses, self.part_hand, part) + self._fetch(poses, self.tool_hand, tool)
        return replace(s, steps=tuple(steps), index=0, goal=location)

    def _fetch_instead(self, s: HumanState, poses, location: int, turn: int,
                       t: float) -> HumanState:
        """Fetch a part for ``location`` from the stack instead of taking one from the
        robot (refusing the one held out, or working elsewhere): one that fits the fastener
        already in hand, if one does, else a part and its fastener, the fastener in hand
        put back on its slot first. Not through an arm in the way: the arm holding out the
        refused part stands between the hand and the stack, and an arm at its ready pose
        over the stack's back row; the person takes objects the arms leave free if any."""
        tool = s.held[HANDS.index(self.tool_hand)]
        choices = list(self._choices(poses, location, turn, for_tool=tool))
        back = []
        if tool is not None and not choices:
            x, y, _ = self._scene.slots[tool]
            back = self._place(self.tool_hand, tool, (x, y, self._rest[tool] + 0.001))
            tool, choices = None, list(self._choices(poses, location, turn))
        if not choices:
            return s
        arm = self._arm_points(poses)

        def fetching(part, new_tool):
            return back + self._fetch(poses, self.part_hand, part) + (
                self._fetch(poses, self.tool_hand, new_tool) if new_tool != tool else [])
        steps = next((steps for steps in (fetching(*c) for c in choices)
                      if not self._arm_in_the_way(s.q, steps, arm)), fetching(*choices[0]))
        waiting = self._waiting_for_arm(s, steps, arm, t)
        if waiting is not None:
            return waiting
        return replace(s, steps=tuple(steps), index=0, goal=location, fetching_own=None,
                       arm_in_the_way_since=None)

    def _maybe_fetch_missing(self, s: HumanState, poses, location: int, t: float,
                             robot_holds, turn: int = 0) -> HumanState:
        """With the robot carrying nothing the person lacks for PATIENCE_S (it could not
        bring it, or holds out only what the person cannot take yet): holding one object,
        fetch the other one; holding none, fetch both."""
        holding = [o for o in s.held if o is not None] or \
            ([s.part_down[1]] if s.part_down is not None else [])
        wanted_tool = bool(holding) and self._scene.objects[holding[0]].is_part
        bringing = any(o is not None and self._scene.objects[o].is_tool == wanted_tool
                       for o in robot_holds)
        if len(holding) > 1 or bringing:
            return replace(s, waiting_since=None)
        if s.waiting_since is None:
            return replace(s, waiting_since=t)
        if t - s.waiting_since < PATIENCE_S:
            return s
        if not holding:
            return replace(self._fetch_instead(s, poses, location, turn, t),
                           waiting_since=None)
        info = self._scene.objects[holding[0]]
        candidates = [k for k, o in sorted(self._scene.objects.items()) if self._on_stack(poses, k)
                      and (o.is_tool and self._fits(info.kind, o.kind) if wanted_tool else
                           o.is_part and self._fits(o.kind, info.kind)
                           and self._rules.allows(self._grid, location, o.kind))]
        if not candidates:
            return s
        hand = self.tool_hand if wanted_tool else self.part_hand
        steps = self._fetch(poses, hand, candidates[0])
        waiting = self._waiting_for_arm(s, steps, self._arm_points(poses), t)
        if waiting is not None:
            return waiting
        return replace(s, steps=tuple(steps), index=0, goal=location, waiting_since=None,
                       arm_in_the_way_since=None)

    def _offered(self, poses, context, seen: dict, t: float):
        """An object a robot gripper has held still for OFFER_STILL_S, out of the stack zone
        (and the updated memory of where robot-held objects were and since when they have
        been still). A gripper that only slows down on its way is not offering."""
        offer, now = None, {}
        for object_id in self._robot.Eval(context):
            if object_id is None:
                continue
            pose = poses[self._scene.object_bodies[object_id]].translation()
            previous = seen.get(object_id)
            still = previous is not None and \
                np.linalg.norm(pose - np.asarray(previous[0])) < OFFER_SPEED / 50
            since = previous[1] if still else t
            now[object_id] = (tuple(pose), since)
            if offer is None and still and t - since >= OFFER_STILL_S and pose[2] > 0.1 \
                    and pose[0] > self._stack_front + OFFER_CLEAR_OF_STACK:
                offer = (object_id, pose)
        return offer, now

    def _arm_points(self, poses) -> np.ndarray:
        """Points along both robot arms where they are now: the bodies' origins, then the
        fingertips (the TCP: a part set down on a cell behind a handover pose met the
        fingers of the gripper that had just let go of it, 14 cm from the gripper's base),
        and the points half-way between."""
        points = []
        for chain in self._scene.arm_chains:
            along = [poses[body].translation() for body in chain]
            along.append(poses[chain[-1]].multiply(np.array([0.0, 0.0, TCP_OFFSET])))
            points += along + [(a + b) / 2 for a, b in zip(along, along[1:])]
        return np.array(points).reshape(-1, 3)

    def _waiting_for_arm(self, s: HumanState, steps, arm: np.ndarray, t: float) -> HumanState | None:
        """The person waiting before ``steps`` for an arm in their way, or None to go on:
        none is, or it has stood still there for ARM_PATIENCE_S (so a robot waiting for
        the person does not wait for ever). One that moves is going somewhere: the
        person waits on. ``arm``: points along the arms (``_arm_points``)."""
        if not self._arm_in_the_way(s.q, steps, arm):
            return None
        moved = s.arm_seen is None or s.arm_seen.shape != arm.shape or \
            float(np.max(np.linalg.norm(arm - s.arm_seen, axis=1))) > ARM_MOVED
        if s.arm_in_the_way_since is None or moved:
            return replace(s, arm_in_the_way_since=t, arm_seen=arm)
        return s if t - s.arm_in_the_way_since < ARM_PATIENCE_S else None

    def _arm_in_the_way(self, q: np.ndarray, steps, arm: np.ndarray) -> bool:
        """Some point of the hands' paths for ``steps`` from q (the palm, and what it holds
        in front of it) passes within ARM_CLEARANCE of ``arm`` (points along the robot
        arms), nearer to it than where that move starts: a person does not carry a part
        into a robot arm (one going back from a handover is slow near the hands, and the
        path to a cell behind the handover pose crossed it), but carries one away from the
        arm that has just handed it over. The person looks before putting the part down;
        by the time the fastener follows, the arms have gone on."""
        if not len(arm):
            return False

        def clearance(palm):
            return min(float(np.min(np.linalg.norm(arm - point, axis=1)))
                       for point in (palm, palm - HAND_HOLD_OFFSET))
        for step in steps:
            if step.kind != "move":
                continue
            start = self._palm(q, step.hand)
            limit = min(ARM_CLEARANCE, clearance(start) - ARM_APPROACH)
            for end in self._waypoints(q, step):
                n = max(1, int(np.ceil(np.linalg.norm(end - start) / 0.02)))
                if any(clearance(palm) < limit for palm in np.linspace(start, end, n + 1)):
                    return True
                start = end
            q = self._q_for(q, step.hand, step.target)
        return False

    def _palm(self, q: np.ndarray, hand: str) -> np.ndarray:
        k = 3 * HANDS.index(hand)
        return q[k:k + 3] + self._shoulder[hand]

    def _needs_travel(self, q: np.ndarray, step: HumanStep) -> bool:
        start = self._palm(q, step.hand)
        return (np.linalg.norm(step.target[:2] - start[:2]) > TRAVEL_FROM
                and min(start[2], step.target[2]) < TRAVEL_HEIGHT - 1e-6)

    def _waypoints(self, q: np.ndarray, step: HumanStep) -> list[np.ndarray]:
        """The palm positions a move passes through from q: a long one rises to
        TRAVEL_HEIGHT, crosses and comes down."""
        if not self._needs_travel(q, step):
            return [step.target]
        start = self._palm(q, step.hand)
        return [np.array([start[0], start[1], TRAVEL_HEIGHT]),
                np.array([step.target[0], step.target[1], TRAVEL_HEIGHT]), step.target]

    @staticmethod
    def _element_end(steps, i: int) -> int:
        """Where the element that begins with move ``steps[i]`` ends: the moves that follow
        with the same hand and element belong to it."""
        j = i + 1
        while j < len(steps) and steps[j].kind == "move" and steps[j].hand == steps[i].hand \
                and steps[j].element == steps[i].element:
            j += 1
        return j

    def _element_motion(self, q: np.ndarray, steps, t: float) -> Motion:
        """One element's moves as one motion through their waypoints, taking the
        element's MTM-1 time for the hand's path length."""
        points = [q]
        for step in steps:
            for palm in self._waypoints(points[-1], step):
                target = self._q_for(points[-1], step.hand, palm)
                if np.linalg.norm(target - points[-1]) > 1e-9:
                    points.append(target)
        path = sum(float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:]))
        return Motion.along(points, t, element_s(steps[0].element, path))

    def _advance(self, s: HumanState, t: float) -> HumanState:
        while s.index < len(s.steps):
            step = s.steps[s.index]
            k = HANDS.index(step.hand)
            if step.kind == "move":
                end = self._element_end(s.steps, s.index)
                if s.motion is None:
                    s = replace(s, motion=self._element_motion(s.q, s.steps[s.index:end], t))
                if t < s.motion.t1:
                    return s
                s = replace(s, q=s.motion.q1.copy(), motion=None, index=end)
            else:
                held = list(s.held)
                held[k] = step.object_id if step.kind == "grasp" else None
                s = replace(s, held=tuple(held), index=s.index + 1)
        return s
