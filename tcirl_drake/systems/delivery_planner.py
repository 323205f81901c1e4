"""Delivery planning: the poses and moves of a part or fastener delivery, before any arm moves.

A ``DeliveryPlanner`` plans, with the ArmPlanner's IK, each delivery of an Assistance (the
part, then the fastener), by the arm on the receiving hand's side: above the object, down
to it, grasp, lift, to a staging pose in front of the stack, straight along x into the
handover pose in front of the receiving hand, hold it out until the person takes it,
straight back out, and back to the arm's ready pose (one configuration per arm, solved
once). So an arm crosses the desk only on the robot's side of it, and enters the
person's side only on the line to its handover pose. A target neither arm can reach is
noted in ``PlanNotes.failures`` (object, arm, reason) and the delivery is skipped.

With a PlanningModel (Drake's SceneGraphCollisionChecker on the workcell), every pose is
solved clear of the objects, and every move of a plan is checked against the objects and
the other arm before anything moves; one that comes closer than MIN_CLEARANCE is split at
the TCP's straight-line midpoint (solved by IK from the joint-space midpoint),
recursively, so the arm follows the Cartesian line between two poses instead of swinging
through the stack. An arm leaving the synchronisation pose (where a run starts) goes to
its ready pose first with its fingers closed: open, they brush the robot's body on the
straight way out. ``PlanNotes.detours`` lists each split move, ``tight`` each one that
could not be cleared.

Everything here is a function of its arguments (and of the ready poses, solved once): no
Simulator, no context. The DualArmController runs the plans and keeps the notes in its
state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from pydrake.math import RigidTransform

from tcirl_drake.learning.assistance import Assistance, Delivery
from tcirl_drake.systems.arm_planner import ArmPlanner, UnreachableTarget, top_down
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.planning_model import MIN_CLEARANCE, PlanningModel

ARMS = ("left", "right")
APPROACH_HEIGHT = 0.09           # TCP above the grasp height before going down (m)
TRANSIT_HEIGHT = 0.18            # TCP height for moving over the stack (m)
STAGE_X = 0.12                   # TCP x of the staging pose in front of each handover pose:
                                 # the robot's side of the desk (the person's palms stay
                                 # beyond x = 0.23 while they assemble)
DESCENT_STEP = 0.03              # IK waypoints this far apart on the way down and up, so the
                                 # joint-space segments stay close to a vertical line
FINGERS_OPEN, FINGERS_HOLD, FINGERS_CLOSED = 0.025, 0.021, 0.0
MAX_PUSH = 0.002                 # an uncleared move may graze an object this deep, no deeper (m)
MAX_SPLITS = 4                   # a segment is split into at most 2^MAX_SPLITS pieces
RAISES = (0.06, 0.12)            # how far the middle of a split segment may be lifted (m)
BRANCH_JUMP = 0.5                # rad: a joint change this large between 3 cm apart poses is
                                 # IK switching branch, not moving along the line
PERSON_SIDE_X = 0.20             # m: beyond this x an arm moves only along the line into its
                                 # handover pose (the palms stay beyond x = 0.23 while the person
                                 # assembles, and wait further out for an object)
FAR_SIDE = (0.15, 0.0, 0.20)     # m: the far-side arm's handover pose (``handover_point``)
SWEEP_STEP = 0.1                 # rad: the largest joint change between sampled configurations


def last_back(steps, arm: str) -> tuple:
    """Where the object ``arm`` last picked goes back (a step's ``back``), or ()."""
    return next((step.back for step in reversed(steps) if step.arm == arm and step.back), ())


def other_arm(arm: str) -> str:
    return "right" if arm == "left" else "left"


def hand_side_arm(hand: str) -> str:
    """The arm on the side of the person's ``hand`` (the robot faces the person: its left
    arm is on the person's right)."""
    return "left" if hand == "right" else "right"


def _on_its_side(delivery: Delivery) -> bool:
    """The object lies on its arm's half of the stack (or on the middle line). An arm
    fetching from the column next to it on the other half, alongside the other arm,
    stalled a Table III run: each arm waiting for the other, one holding a part."""
    return _on_the_half_of(delivery.arm, delivery.position)


def _arm_of_its_half(delivery: Delivery) -> str:
    """The arm on whose half of the stack the object lies; on the middle line, the arm
    on its receiving hand's side."""
    arm = hand_side_arm(delivery.hand)
    return arm if _on_the_half_of(arm, delivery.position) else other_arm(arm)


def _on_the_half_of(arm: str, position) -> bool:
    return np.sign(ready_point(arm)[1]) * position[1] >= -0.01


def both_arms_at_once(part, part_hand: str, tool, tool_hand: str) -> bool:
    """A part and fastener (stock items) that ``plan_assistance`` delivers with both arms
    at once: each on the half of its hand's arm, or each on the other's (through the
    middle). A pair on one half goes by one arm, the objects one after the other: a step
    about twice as long. (The policy's ``prefer``; see ``generate_assistance``.)"""
    part_arm, tool_arm = hand_side_arm(part_hand), hand_side_arm(tool_hand)
    if part_arm == tool_arm:
        return False
    return (_on_the_half_of(part_arm, part.position) and _on_the_half_of(tool_arm, tool.position)) \
        or (_on_the_half_of(tool_arm, part.position) and _on_the_half_of(part_arm, tool.position))


def pair_preferences(last_tool) -> tuple:
    """The policy's preferences among part and fastener pairs (``generate_assistance``),
    best first, after a step whose fastener was ``last_tool`` (a stock item, or None):
    both arms at once with the part on the half of the arm that did not bring that
    fastener, then both arms at once. The next step is planned while the last fastener
    may still be held out: the arm that brought the step's part is free first, and a part
    on the other half waited for that fastener's arm (31 of the Table III suite's 144
    steps, 3.1 s over their bounds on average against 0.9 s for the others)."""
    halves = [arm for arm in ARMS
              if last_tool is not None and _on_the_half_of(arm, last_tool.position)]
    if len(halves) != 1:            # none, or on the middle line: either arm may bring it
        return (both_arms_at_once,)
    busy = halves[0]

    def part_from_the_free_arm(part, part_hand, tool, tool_hand):
        return both_arms_at_once(part, part_hand, tool, tool_hand) and \
            not _on_the_half_of(busy, part.position)
    return part_from_the_free_arm, both_arms_at_once


AT_ONCE = "both arms at once"
THROUGH_THE_MIDDLE = "both arms at once, to the middle in turn"
IN_TURN = "one arm after the other"


def ready_point(arm: str) -> tuple[float, float, float]:
    """The arm's TCP between deliveries: over its side of the stack, above the transit
    height, so no move to or from it sweeps low through the stack."""
    return (0.0, 0.20 if arm == "left" else -0.20, 0.20)


def handover_point(hand: str, arm: str | None = None) -> tuple[float, float, float]:
    """Where ``arm`` presents an object (TCP position) for the person's ``hand`` (the
    person's right is +y): in front of that hand, beside the grid and out of the reach
    the person uses for the stack, so a hand fetching from the stack never stops next to
    an object held out (the tracker could not tell that from taking it). The arm on the
    other side (when the hand's own arm cannot take the object) holds it out in the
    middle instead, on the robot's side of the grid (FAR_SIDE): in front of the hand, the
    pose is on another IK branch, and the swing there sweeps through where the person's
    hands wait; further out in the middle, it is over the grid's near row, where the
    person places. (It is 7 cm in front of the stack's front row: a hand fetching from
    there passes close to it.)"""
    if arm is not None and arm != hand_side_arm(hand):
        return FAR_SIDE
    return (0.24, 0.16 if hand == "right" else -0.16, 0.17)


def _largest_step(qs) -> float:
    """The largest single-joint change between consecutive configurations (rad)."""
    return max((float(np.max(np.abs(b - a))) for a, b in zip(qs, qs[1:])), default=0.0)


def _points_down(X: RigidTransform) -> bool:
    """The TCP's tool axis within 5 degrees of straight down (the poses this plans)."""
    return X.rotation().matrix()[2, 2] < -np.cos(np.radians(5.0))


def _obstacles_along(steps, elsewhere: frozenset[str], target: str):
    """Each step with the objects the path check must ignore at it (``elsewhere``, and
    what the plan has let go of or held out so far: not where the checker saw them), and
    the allowance for ``target`` (touching, until the plan has let go of it)."""
    away = set(elsewhere)
    for step in steps:
        yield step, frozenset(away), ({} if target in away else {target: MIN_CLEARANCE})
        if step.kind in ("release", "offer"):
            away.add(step.object_id)


@dataclass(frozen=True)
class Step(Immutable):
    kind: str                      # "move", "grasp", "release", "offer", "wait_released",
                                   # "after" (wait for the other arm's lane)
    arm: str = ""
    q: np.ndarray | None = None    # move: the 18 YuMi positions to reach
    object_id: str = ""
    fingers: float = FINGERS_OPEN
    back: tuple = ()               # (q above the slot, q at the slot): to put the object back
    starts: str = ""               # the object whose delivery begins with this step
    via: tuple = ()                # move: waypoints to pass through on the way to q
    until: int = 0                 # after: how many of its steps the other lane has done
    hand: str = ""                 # offer: the person's hand that takes the object
    line: bool = False             # move: on the vertical line over the object; a run of
                                   # them is one smooth motion (see ``smoothed``)


class PathNote(NamedTuple):
    """A move the path check re-routed or could not clear."""
    t: float
    arm: str
    doing: str                     # "moving" or "carrying <object>"
    near: str                      # the object, or "the left arm" / "the right arm"
    distance: float                # m, closest approach before re-routing
    start: tuple                   # TCP position where the move begins (m)
    end: tuple                     # and where it ends


@dataclass
class ClearedPlan:
    """Steps after the path check, the configuration they end in, the moves it re-routed
    and those it could not clear."""
    steps: list[Step]
    q: np.ndarray
    detours: list[PathNote] = field(default_factory=list)
    tight: list[PathNote] = field(default_factory=list)
    target: str = ""

    def _pushes(self) -> list[PathNote]:
        """Uncleared moves near an object other than the target. What this guards against
        is knocking objects off the stack: the target is about to be grasped (a push on
        it ends in the gripper). (Moves near the other arm are ``blocked``.)"""
        return [n for n in self.tight if n.near != self.target and not n.near.endswith(" arm")]

    @property
    def blocked(self) -> list[PathNote]:
        """Uncleared moves near the other arm, even with it tucked away by ``_cleared``: the
        controller, which keeps the arms MIN_CLEARANCE apart at every instant, would hold
        such a move back for ever."""
        return [n for n in self.tight if n.near.endswith(" arm")]

    @property
    def worst(self) -> float:
        """The closest such a move comes to an object (m; inf when all keep clear)."""
        return min((n.distance for n in self._pushes()), default=math.inf)

    @property
    def nearest(self) -> str:
        pushes = self._pushes()
        return min(pushes, key=lambda n: n.distance).near if pushes else "nothing"


@dataclass
class DeliveryPlan:
    """One delivery after the path check: ``fetch`` up to holding the object out,
    ``away`` from the person taking it back to the ready pose."""
    arm: str
    delivery: Delivery
    fetch: ClearedPlan
    away: ClearedPlan

    @property
    def steps(self) -> list[Step]:
        return self.fetch.steps + self.away.steps

    @property
    def alone(self) -> bool:
        """Only its own arm moves (the other is not tucked out of its way)."""
        return all(step.arm == self.arm for step in self.steps)

    @property
    def q(self) -> np.ndarray:
        return self.away.q

    @property
    def detours(self) -> list[PathNote]:
        return self.fetch.detours + self.away.detours

    @property
    def tight(self) -> list[PathNote]:
        return self.fetch.tight + self.away.tight

    @property
    def blocked(self) -> list[PathNote]:
        return self.fetch.blocked + self.away.blocked

    @property
    def worst(self) -> float:
        return min(self.fetch.worst, self.away.worst)

    @property
    def nearest(self) -> str:
        return min((self.fetch, self.away), key=lambda p: p.worst).nearest


@dataclass(frozen=True)
class PlanNotes(Immutable):
    """What planning noted: deliveries skipped, planned, objects put back, moves re-routed
    and moves that could not be cleared. Added up over a run in the controller's state."""
    failures: tuple[tuple[str, str, str], ...] = ()       # (object, arm, reason)
    plans: tuple[tuple[float, str, str, str], ...] = ()   # (t, object, arm, hand)
    returned: tuple[tuple[float, str, str], ...] = ()     # (t, object, arm) put back
    started: tuple[tuple[float, str, str], ...] = ()      # (t, object, arm) arm sets off
    detours: tuple[PathNote, ...] = ()
    tight: tuple[PathNote, ...] = ()
    steps: tuple[tuple[float, int, str], ...] = ()        # (t, location, how it goes)
    # (t, object, arm, m from between the fingers): not where the plan had it at its grasp
    missed: tuple[tuple[float, str, str, float], ...] = ()

    def __add__(self, other: "PlanNotes") -> "PlanNotes":
        return PlanNotes(*(getattr(self, f) + getattr(other, f) for f in self.__dataclass_fields__))



class _Notes:
    """PlanNotes while they are being gathered."""

    def __init__(self):
        self.failures, self.plans, self.returned = [], [], []

    def frozen(self, detours=(), tight=()) -> PlanNotes:
        return PlanNotes(tuple(self.failures), tuple(self.plans), tuple(self.returned), (),
                         tuple(detours), tuple(tight))


class Planned(NamedTuple):
    """Steps for each arm (left, right), what planning noted and, for a step's two
    deliveries, how they go (``plan_assistance``)."""
    lanes: tuple[tuple[Step, ...], tuple[Step, ...]]
    notes: PlanNotes
    how: str = ""

    @property
    def steps(self) -> list[Step]:
        """Both lanes' steps, the left's first (without the lanes' "after" steps)."""
        return [step for lane in self.lanes for step in lane if step.kind != "after"]


def smoothed(steps: list[Step]) -> list[Step]:
    """``steps`` with each run of moves along a vertical line (``line``, none re-routed by
    the path check) made one move through their targets, played as one smooth motion
    instead of stopping every DESCENT_STEP: the joint-space spline through points of the
    line keeps closer to it than the straight pieces between them did. A move in which IK
    changed branch (a joint turning more than BRANCH_JUMP) stays a straight piece of its
    own, as the path check saw it: in a spline its neighbours overshoot (a run of 0.1-0.2 rad
    pieces around one of 2.4 rad swept the gripper 7.5 mm into the next column's objects)."""
    out: list[Step] = []
    previous_q = None
    for step in steps:
        if step.kind == "move" and step.line and step.via:      # re-routed: as it is
            step = replace(step, line=False)
        if step.kind == "move":
            if step.line and previous_q is not None and \
                    _largest_step([previous_q, step.q]) > BRANCH_JUMP:
                step = replace(step, line=False)
            previous_q = step.q
        last = out[-1] if out else None
        if step.kind == "move" and step.line and last is not None and last.kind == "move" \
                and last.line and (last.arm, last.fingers, last.object_id) == \
                (step.arm, step.fingers, step.object_id):
            out[-1] = replace(step, via=last.via + (last.q,), starts=last.starts, back=last.back)
        else:
            out.append(step)
    return out


def in_turn(steps: list[Step]) -> tuple[tuple[Step, ...], tuple[Step, ...]]:
    """Lanes that run ``steps`` in their order: where the arm changes, the new arm's lane
    first waits ("after") until the other's has done everything before."""
    lanes: dict[str, list[Step]] = {"left": [], "right": []}
    previous = None
    for step in steps:
        if previous is not None and step.arm != previous:
            lanes[step.arm].append(Step("after", step.arm, until=len(lanes[previous])))
        lanes[step.arm].append(step)
        previous = step.arm
    return tuple(lanes["left"]), tuple(lanes["right"])


class DeliveryPlanner:
    def __init__(self, planner: ArmPlanner, grasp_heights: dict[str, float],
                 clearance: PlanningModel | None = None):
        """``grasp_heights``: object id -> TCP height for grasping it; ``clearance``: the
        path check (none: IK's test of the robot alone, no check of the moves)."""
        self._planner = planner
        self._clearance = clearance
        self._grasp_heights = grasp_heights
        p = planner.plant
        self._finger_q = {arm: [p.GetJointByName(f"gripper_{arm[0]}_{j}").position_start()
                                for j in ("joint", "joint_m")] for arm in ARMS}
        self._ready_q: dict[str, np.ndarray] = {}   # each arm's joints at its ready pose

    @property
    def planner(self) -> ArmPlanner:
        return self._planner

    @property
    def clearance(self) -> PlanningModel | None:
        return self._clearance

    def finger_indices(self, arm: str) -> list[int]:
        return self._finger_q[arm]

    def plan_delivery(self, delivery: Delivery, q: np.ndarray, body_poses) -> DeliveryPlan | None:
        """One delivery from q with the objects at ``body_poses`` (the station's output),
        as a run plans it; None when it is skipped."""
        if self._clearance is not None:
            self._clearance.observe(body_poses)
        return self._plan_delivery(delivery, q, frozenset(), 0.0, _Notes())

    def plan_assistance(self, assistance: Assistance, q_start: np.ndarray, t: float,
                        person_holds=()) -> Planned:
        """Both deliveries of ``assistance`` from q_start, as one lane of steps per arm.

        Each object goes by the arm on the side of the hand that receives it (``hand_side_arm``):
        an arm handing over on the far side reaches there only on another IK branch, a
        swing of about 4 rad that sweeps the gripper through where the person's hands
        are. So the arms cross, when they must, at the stack, on the robot's side of the
        desk, not at the handover poses. Both arms at once when neither plan needs the
        other arm moved out of its way (the controller keeps the arms apart on one time
        base) and each object lies on its arm's half of the stack (else one arm would pick
        from under the other; ``_on_its_side``). When instead each lies on the other arm's
        half, both arms at once all the same, each with the object on its half, to the
        middle one after the other (``_through_the_middle``). Otherwise the deliveries
        follow each other, the part first, each object by the arm of its half of the stack
        (``_arm_of_its_half``; both on one half: that arm brings both, and the other is
        free for the step before's fastener or the step after), the second arm setting off
        as soon as the first has left the stack when it can (``_second_sets_off_early``).
        (The part's own arm fetching it from the other's half had to wait for that arm to
        be done and home: on paper_4x3 a step that went so took 12.0-13.3 s.) An arm that
        brings both goes straight on from the first handover to the second object
        (``_straight_on``)."""
        notes = _Notes()
        elsewhere = frozenset(o for o in person_holds if o)   # not where they were seen
        tool_elsewhere = elsewhere | {assistance.part.object_id}
        part_delivery = replace(assistance.part, arm=hand_side_arm(assistance.part.hand))
        tool_delivery = replace(assistance.tool, arm=hand_side_arm(assistance.tool.hand))
        part_arm, tool_arm = part_delivery.arm, tool_delivery.arm
        refused = _Notes()           # why neither way of both arms at once was taken
        if part_arm != tool_arm and all(_on_its_side(d) for d in (part_delivery, tool_delivery)):
            # each planned with the other arm tucked away: where that arm really is at each
            # instant is the controller's business (it keeps the two apart at run time)
            part = self._plan_delivery(part_delivery, self._planner.with_arm_at_sync(
                q_start, tool_arm), elsewhere, t, refused, only=True)
            tool = part and part.alone and self._plan_delivery(
                tool_delivery, self._planner.with_arm_at_sync(q_start, part_arm),
                tool_elsewhere, t, refused, only=True)
            if tool and tool.alone:
                notes.plans += [(t, part_delivery.object_id, part_arm, part_delivery.hand),
                                (t, tool_delivery.object_id, tool_arm, tool_delivery.hand)]
                lanes = {part_arm: tuple(part.steps), tool_arm: tuple(tool.steps)}
                return Planned((lanes["left"], lanes["right"]),
                               notes.frozen(detours=part.detours + tool.detours,
                                            tight=part.tight + tool.tight), AT_ONCE)
            why = "both arms at once was refused"
        swapped = (replace(part_delivery, arm=tool_arm), replace(tool_delivery, arm=part_arm))
        if part_arm != tool_arm and all(_on_its_side(d) for d in swapped):
            crossed = self._through_the_middle(*swapped, q_start,
                                               elsewhere, tool_elsewhere, t, refused)
            if crossed is not None:
                return crossed
            why = "going through the middle was refused"
        if part_arm == tool_arm:
            why = f"both go to the person's {assistance.part.hand} hand"
        elif not refused.failures:
            half = part_arm if _on_its_side(part_delivery) else tool_arm
            why = f"both lie on the {half} arm's half of the stack"
        else:
            why += f": {refused.failures[-1][2]}"
        part_delivery, tool_delivery = (replace(d, arm=_arm_of_its_half(d))
                                        for d in (part_delivery, tool_delivery))
        part = self._plan_delivery(part_delivery, q_start, elsewhere, t, notes)
        tool = self._straight_on(part, tool_delivery, tool_elsewhere, t, notes)
        if tool is not None:            # the part's last move, home, is left out
            steps = part.steps[:-1] + tool.steps
        else:
            tool = self._plan_delivery(tool_delivery, part.q if part else q_start,
                                       tool_elsewhere, t, notes)
            steps = [step for plan in (part, tool) if plan is not None for step in plan.steps]
        plans = [p for p in (part, tool) if p is not None]
        lanes = in_turn(steps)
        if part and tool and part.arm != tool.arm and tool.alone and \
                _on_its_side(replace(tool_delivery, arm=tool.arm)):
            lanes = self._second_sets_off_early(lanes, part.arm)
        return Planned(self._setting_off_with_tucks(lanes),
                       notes.frozen(detours=[n for p in plans for n in p.detours],
                                    tight=[n for p in plans for n in p.tight]),
                       f"{IN_TURN} ({why})")

    def _straight_on(self, part: DeliveryPlan | None, tool_delivery: Delivery,
                     elsewhere: frozenset[str], t: float, notes: _Notes) -> DeliveryPlan | None:
        """The fastener's delivery by the arm that has just handed the part over, from
        where it has backed out of the handover pose straight to the fastener rather than
        by its ready pose; None when that is not how it goes (another arm, or a plan that
        would need the other arm moved), and the caller plans it from the ready pose."""
        if part is None or part.arm != tool_delivery.arm or not part.alone:
            return None
        moves = [step for step in part.away.steps if step.kind == "move"]
        if len(moves) < 2 or part.away.steps[-1] is not moves[-1]:
            return None
        q = part.q.copy()
        k = self._planner.arm_indices(part.arm)
        q[k] = moves[-2].q[k]
        tried = _Notes()
        tool = self._plan_delivery(tool_delivery, q, elsewhere, t, tried, only=True)
        if tool is None or not tool.alone or tool.arm != part.arm:
            return None
        notes.plans += tried.plans
        return tool

    def _through_the_middle(self, part_delivery: Delivery, tool_delivery: Delivery,
                            q_start: np.ndarray, elsewhere: frozenset[str],
                            tool_elsewhere: frozenset[str], t: float,
                            refused: _Notes) -> Planned | None:
        """The part lies on the half of the stack (or the middle line) of the arm on the
        fastener's hand's side, and the fastener on the other's (so at least one of them is
        away from its own hand's arm): each goes by the arm of its half (the nearer, as
        Sec. IV-B pairs them) to the pose in the middle (FAR_SIDE), the part first. Both
        arms fetch at once; the fastener's arm holds its object over its slot until the
        part's arm has backed out of the middle, then brings it in. Otherwise one arm would
        fetch both in turn, or the arms would cross over the stack one after the other: a
        step about twice as long. None when either arm cannot do its delivery alone, or the
        part's arm cannot keep clear of the fastener's arm waiting over its slot; the
        caller then plans them in turn. (Waiting beside the middle instead saved 0.1 s of
        the fastener's way in and put the part's arm on a detour of 2 s around it.) What
        refused it is added to ``refused``."""
        tool = self._plan_delivery(tool_delivery, self._planner.with_arm_at_sync(
            q_start, part_delivery.arm), tool_elsewhere, t, refused, only=True)
        if not tool or not tool.alone:
            return None
        steps = tuple(tool.steps)
        stage = self._out_of_the_stack(steps, tool.arm)
        if stage is None or steps[stage - 1].kind != "move":
            refused.failures.append((tool_delivery.object_id, tool.arm,
                                     f"the {tool.arm} arm has no pose to wait in over "
                                     f"{tool_delivery.object_id}"))
            return None
        waiting = q_start.copy()
        k = self._planner.arm_indices(tool.arm)
        waiting[k] = steps[stage - 1].q[k]
        part = self._plan_delivery(part_delivery, waiting, elsewhere, t, refused, only=True)
        if not part or not part.alone:
            return None
        part_steps = tuple(part.steps)
        released = next(i for i, step in enumerate(part_steps) if step.kind == "wait_released")
        # the part's arm has done its move back out of the middle
        out_of_the_middle = released + 2
        tool_lane = steps[:stage] + (Step("after", tool.arm, until=out_of_the_middle),) + steps[stage:]
        lanes = {part.arm: part_steps, tool.arm: tool_lane}
        notes = _Notes()
        notes.plans += [(t, part_delivery.object_id, part.arm, part_delivery.hand),
                        (t, tool_delivery.object_id, tool.arm, tool_delivery.hand)]
        return Planned((lanes["left"], lanes["right"]),
                       notes.frozen(detours=part.detours + tool.detours,
                                    tight=part.tight + tool.tight), THROUGH_THE_MIDDLE)

    def _swing_out(self, steps: list[Step], q: np.ndarray) -> float | None:
        """How far (x, m) an arm's elbow, wrist or gripper swings out on ``steps`` from q,
        if a move takes it beyond PERSON_SIDE_X and beyond both its ends (by more than a
        centimetre); else None. Sampled along each move that is not on a line into or out
        of a handover pose (those are straight along x, where the person expects the arm).
        An arm handing over on the far side takes another IK branch, and its swing can
        sweep through where the person's hands wait (a Table III run: the gripper to
        x = 0.34 m, through the hand holding the part)."""
        worst, q = None, q.copy()
        for step in steps:
            if step.kind != "move":
                continue
            k = self._planner.arm_indices(step.arm)
            for target in (*step.via, step.q):
                end = q.copy()
                end[k] = target[k]
                if not step.line:
                    n = max(1, int(np.ceil(np.max(np.abs(end[k] - q[k])) / SWEEP_STEP)))
                    xs = [self._planner.farthest_forward(q + s * (end - q), step.arm)
                          for s in np.linspace(0.0, 1.0, n + 1)]
                    reach = max(xs)
                    if reach > max(PERSON_SIDE_X, xs[0] + 0.01, xs[-1] + 0.01) and \
                            (worst is None or reach > worst):
                        worst = reach
                q = end
        return worst

    def _setting_off_with_tucks(self, lanes):
        """``lanes`` with an arm that waits for the other to tuck out of its way setting
        off as the other starts tucking: the controller holds each of its moves back
        until it keeps clear of the tucking arm where that arm is at each instant, and the
        plan has it clear of the arm once tucked."""
        out = [list(lane) for lane in lanes]
        for k, lane in enumerate(lanes):
            other = lanes[1 - k]
            for i, step in enumerate(lane):
                j = step.until - 1
                tuck = other[j] if step.kind == "after" and 0 <= j < len(other) else None
                if tuck is not None and tuck.kind == "move" and tuck.fingers == FINGERS_CLOSED \
                        and self.at_sync(tuck.q, tuck.arm):
                    out[k][i] = replace(step, until=j)
        return tuple(tuple(lane) for lane in out)

    def _second_sets_off_early(self, lanes, first_arm: str):
        """``lanes`` (in turn: the first arm's delivery, then the other's) with the second
        arm setting off once the first has left the stack with its object (its TCP at the
        staging line, x >= STAGE_X), rather than once it is home. For an object on the
        second arm's own half that asks nothing of the first arm, what the first still has
        to do (hold out, go home over its own half) is out of the second's way; where the
        two would meet all the same, the controller's run-time check holds a move back."""
        k = ARMS.index(first_arm)
        first, second = lanes[k], lanes[1 - k]
        left_stack = self._out_of_the_stack(first, first_arm)
        waits = [i for i, step in enumerate(second) if step.kind == "after"]
        if not left_stack or not waits or second[waits[-1]].until != len(first):
            return lanes
        second = second[:waits[-1]] + (replace(second[waits[-1]], until=left_stack + 1),) + \
            second[waits[-1] + 1:]
        return (first, second) if k == 0 else (second, first)

    def _out_of_the_stack(self, steps, arm: str) -> int | None:
        """The index of the first move after the grasp in ``steps`` that takes ``arm``'s TCP
        to the staging line (x >= STAGE_X) with its object, or None."""
        grasp = next((i for i, step in enumerate(steps) if step.kind == "grasp"), None)
        if grasp is None:
            return None
        return next((i for i, step in enumerate(steps) if i > grasp and step.kind == "move" and
                     self._planner.tcp_pose(step.q, arm).translation()[0] >= STAGE_X - 0.01), None)

    def _candidates(self, delivery: Delivery, q: np.ndarray, only: bool = False):
        """(arm, steps before its poses, the configuration they start from), in the order
        tried: the chosen arm, then with the other arm first tucked back into its home
        pose, then the other arm, alone and with the chosen one tucked (an arm at its ready
        point can block the outer stack column beside it: seen in the Table III runs, the
        left arm could not get above (0.01, 0.165) m past the right)."""
        for arm in (delivery.arm, other_arm(delivery.arm)):
            yield arm, [], q
            if only:               # that arm, without moving the other
                return
            tucked = self._planner.with_arm_at_sync(q, other_arm(arm))
            if not np.allclose(tucked, q):
                yield arm, [Step("move", other_arm(arm), tucked, fingers=FINGERS_CLOSED)], tucked

    def _plan_delivery(self, delivery: Delivery, q: np.ndarray, elsewhere: frozenset[str],
                       t: float, notes: _Notes, only: bool = False) -> DeliveryPlan | None:
        """One delivery, planned before anything moves: IK for every pose, then the path
        check (``_cleared``) of every move. The first candidate (``_candidates``) whose
        moves all keep clear of the objects is taken. When none does, the one that comes
        least close is, unless it would still push into an object by more than MAX_PUSH:
        then the delivery is skipped and reported in ``failures``, for an arm that sweeps
        through the stack knocks objects off it, and one that wedges can make the plant
        state non-finite (two Table III runs ended so). A candidate with a move that cannot
        keep clear of the other arm (``blocked``) is never taken: the controller would hold
        it back for ever (a Table III run stalled so). None when nothing is planned."""
        reasons, best = [], None
        for arm, before, start in self._candidates(delivery, q, only):
            tucked = f" (with the {other_arm(arm)} arm tucked back)" if before else ""
            try:
                poses = before + self._poses_for(arm, delivery, start, delivery.position, elsewhere)
            except UnreachableTarget as e:
                reasons.append(f"{e}{tucked}")
                continue
            k = next(i for i, step in enumerate(poses) if step.kind == "offer") + 1
            fetch = self._cleared(poses[:k], q, elsewhere, delivery.object_id, t)
            away = self._cleared(poses[k:], fetch.q, elsewhere | {delivery.object_id},
                                 delivery.object_id, t)
            fetch.steps, away.steps = smoothed(fetch.steps), smoothed(away.steps)
            plan = DeliveryPlan(arm, delivery, fetch, away)
            swing = self._swing_out(plan.steps, q)
            if swing is not None:
                reasons.append(f"the {arm} arm{tucked} would swing out to x = {swing:.2f} m, "
                               f"into the person's side of the desk")
                continue
            if plan.blocked:
                near = min(plan.blocked, key=lambda n: n.distance)
                reasons.append(f"the {arm} arm{tucked} would pass {1e3 * near.distance:.0f} mm "
                               f"from {near.near}")
                continue
            if best is None or plan.worst > best.worst:
                best = plan
            if plan.worst >= MIN_CLEARANCE:
                break
            reasons.append(f"the {arm} arm{tucked} would pass {-1e3 * plan.worst:.0f} mm into "
                           f"{plan.nearest}")
        if best is None or best.worst < -MAX_PUSH:
            notes.failures.append((delivery.object_id, delivery.arm, "; ".join(reasons)))
            return None
        notes.plans.append((t, delivery.object_id, best.arm, delivery.hand))
        return best

    def _pose_tests(self, arm: str, what: str, elsewhere: frozenset[str]):
        """The collision tests of the poses of a delivery of ``what`` by ``arm``: on the way
        to it (which it may touch) and carrying it; None each without a PlanningModel (the
        planner's own test of the robot alone)."""
        model = self._clearance
        if model is None:
            return None, None

        fingers = self._as_commanded
        return (lambda q: model.clear_at(fingers(q, arm, FINGERS_OPEN), arm, None, elsewhere,
                                         {what: MIN_CLEARANCE}),
                lambda q: model.clear_at(fingers(q, arm, FINGERS_HOLD), arm, what, elsewhere))

    def _as_commanded(self, q: np.ndarray, arm: str, opening: float) -> np.ndarray:
        """q with the fingers as a move of ``arm`` commands them: its own at ``opening``,
        the other arm's open (IK leaves them as it found them)."""
        q = q.copy()
        for a in ARMS:
            q[self._finger_q[a]] = opening if a == arm else FINGERS_OPEN
        return q

    def _poses_for(self, arm: str, delivery: Delivery, q: np.ndarray, position,
                   elsewhere: frozenset[str] = frozenset()) -> list[Step]:
        """Every pose of one delivery by ``arm``, from q, each clear of the objects not
        ``elsewhere`` (IK's collision test, with the PlanningModel)."""
        x, y, _ = position
        h = self._grasp_heights[delivery.object_id]
        what = delivery.object_id
        empty, carrying = self._pose_tests(arm, what, elsewhere)

        def solve(target, seed, words, clear, **options):
            return self._planner.solve(arm, top_down(target), seed, words, clear=clear, **options).q

        def waypoint(target, seed, clear):
            """A pose for a better path; skipped (None) when IK finds none."""
            try:
                return solve(target, seed, "a waypoint", clear, fallback=False)
            except UnreachableTarget:
                return None

        high = waypoint((x, y, TRANSIT_HEIGHT), q, empty)
        heights = np.arange(h + APPROACH_HEIGHT, h, -DESCENT_STEP)    # a vertical line
        down, seed = [], q if high is None else high
        for z in heights:
            seed = solve((x, y, z), seed, f"above {what}", empty)
            down.append(seed)
        at = solve((x, y, h), seed, what, empty)
        if _largest_step(down + [at]) > BRANCH_JUMP:
            # IK changed branch on the way down (the seeded solve failed and a restart
            # found another), so the last few centimetres would swing the wrist among the
            # neighbours: build the line from the grasp up instead, and change branch up
            # where there is room.
            up, seed = [], at
            for z in heights[::-1]:
                seed = solve((x, y, z), seed, f"above {what}", empty)
                up.append(seed)
            if _largest_step([at] + up) < _largest_step(down + [at]):
                down = up[::-1]
        hx, hy, hz = handover_point(delivery.hand, arm)
        handover = solve((hx, hy, hz), down[0], f"the handover pose for {what}", carrying)
        # A waypoint a few centimetres from the pose it leads to, on another IK branch,
        # would turn that short move into a swing of several seconds (8 s seen at the
        # handover): solve it from that pose instead, or leave it out.
        high = self._same_branch(arm, high, down[0], (x, y, TRANSIT_HEIGHT), empty)
        stage, reach = self._reach_line(arm, handover, (hx, hy, hz), carrying)
        # Back to the configuration the arm set off from when that was its ready pose: solved
        # from the handover pose (on the far side of the other arm, another IK branch), the
        # ready pose put the next delivery's first move on a 5 s swing (paper_2x5).
        ready = q if self.at_ready(q, arm) else self._ready_configuration(handover, arm)
        back = (down[0], at)
        keep = lambda poses: [p for p in poses if p is not None]  # noqa: E731
        vertical = keep([high] + down + [at])           # from the first on: over the object
        path_down = [Step("move", arm, p, back=back, line=k > 0) for k, p in enumerate(vertical)]
        path_down[0] = replace(path_down[0], starts=what)
        up = keep(down[::-1] + [high])
        # Into the person's side of the desk and out of it only straight along x, from and
        # to the staging pose in front of the stack: the moves across the desk stay on the
        # robot's side, out of the hands' way.
        path_up = [Step("move", arm, p, what, FINGERS_HOLD, back=back, line=True) for p in up] + [
            Step("move", arm, p, what, FINGERS_HOLD, back=back, line=k > 0)
            for k, p in enumerate(keep([stage]) + reach)]
        path_away = [Step("move", arm, p, line=True) for p in reach[-2::-1] + keep([stage])] + \
            [Step("move", arm, ready if ready is not None else q)]
        return path_down + [Step("grasp", arm, at, what, FINGERS_HOLD, back=back)] + path_up + [
                Step("offer", arm, handover, what, FINGERS_HOLD, back=back, hand=delivery.hand),
                Step("wait_released", arm, handover, what)] + path_away

    def _reach_line(self, arm: str, handover: np.ndarray, target, clear):
        """(the staging pose, the points from it to ``handover``): IK points every
        DESCENT_STEP on the straight line back from the handover pose (at ``target``) to
        x = STAGE_X, each solved from its neighbour; (None, [handover]) when a point cannot
        be solved on the same branch."""
        hx, hy, hz = target
        points, seed = [handover], handover
        for x in np.arange(hx - DESCENT_STEP, STAGE_X - 1e-3, -DESCENT_STEP):
            try:
                seed = self._planner.solve(arm, top_down((x, hy, hz)), seed, near_seed=True,
                                           fallback=False, clear=clear).q
            except UnreachableTarget:
                return None, [handover]
            points.append(seed)
        if len(points) < 2 or _largest_step(points) > BRANCH_JUMP:
            return None, [handover]
        return points[-1], points[-2::-1]

    def _same_branch(self, arm: str, waypoint: np.ndarray | None, pose: np.ndarray,
                     target, clear=None) -> np.ndarray | None:
        """``waypoint`` (at ``target``) if the move from it to ``pose`` is no IK branch
        change; else the waypoint solved from ``pose``, or None if that changes branch too."""
        if waypoint is None or _largest_step([waypoint, pose]) <= BRANCH_JUMP:
            return waypoint
        try:
            again = self._planner.solve(arm, top_down(target), pose, near_seed=True,
                                        fallback=False, clear=clear).q
        except UnreachableTarget:
            return None
        return again if _largest_step([again, pose]) <= BRANCH_JUMP else None

    # ---------------------------------------------------------------- the path check

    def _cleared(self, steps: list[Step], q: np.ndarray, elsewhere: frozenset[str], target: str,
                 t: float) -> ClearedPlan:
        """``steps`` (from q, delivering ``target``) with each move that passes closer
        than MIN_CLEARANCE to an object not ``elsewhere`` split into pieces that do not
        (the target itself: closer than touching, before it is grasped); when it is the
        other arm that is in the way, that arm is first tucked back into its home pose.
        In each move the other arm stays where it is."""
        if self._clearance is None:
            return ClearedPlan(steps, steps[-1].q if steps else q, target=target)
        out, tucked = [], False
        taken = {}                   # the waypoints of each move so far, by its two ends
        detours, tight = [], []
        q = q.copy()
        for step, ignore, allowance in _obstacles_along(steps, elsewhere, target):
            if step.kind != "move":
                out.append(step)
                continue
            goal = step.q.copy()
            still = self._planner.arm_indices(other_arm(step.arm))
            goal[still] = q[still]
            q = self._as_commanded(q, step.arm, step.fingers)
            goal = self._as_commanded(goal, step.arm, step.fingers)
            held = step.object_id if step.fingers == FINGERS_HOLD and step.object_id else None
            first = self._clearance.along(q, goal, step.arm, held, ignore, allowance)
            other = other_arm(step.arm)
            if first.distance < MIN_CLEARANCE and first.what == f"the {other} arm" and \
                    not tucked:
                home = self._planner.with_arm_at_sync(q, other)
                home[self._finger_q[other]] = FINGERS_CLOSED
                if not np.allclose(home, q) and \
                        self._clearance.along(q, home, other, None, ignore).distance >= MIN_CLEARANCE:
                    tucked = True
                    out.append(Step("move", other, home, fingers=FINGERS_CLOSED))
                    q = home
                    goal[still] = home[still]
                    first = self._clearance.along(q, goal, step.arm, held, ignore, allowance)
            if first.distance < MIN_CLEARANCE and self.at_sync(q, step.arm) and held is None:
                ready = self._leaving_sync(q, step.arm, ignore)
                if ready is not None:     # the delivery starts with this move, then
                    out.append(Step("move", step.arm, ready, fingers=FINGERS_CLOSED,
                                    starts=step.starts))
                    step = replace(step, starts="")
                    q = ready.copy()
                    q[self._finger_q[step.arm]] = step.fingers
                    first = self._clearance.along(q, goal, step.arm, held, ignore, allowance)
            pieces = [goal]
            if first.distance < MIN_CLEARANCE:
                def clear(a, b, arm=step.arm, held=held, ignore=ignore, allowance=allowance):
                    return self._clearance.along(a, b, arm, held, ignore, allowance,
                                                 measure=False).distance >= MIN_CLEARANCE
                split = self._way_back(taken, q, goal, step.arm, clear) or \
                    self._split(step.arm, q, goal, clear)
                record = PathNote(
                    t, step.arm, f"carrying {held}" if held else "moving", first.what,
                    round(first.distance, 4),
                    tuple(np.round(self._planner.tcp_pose(q, step.arm).translation(), 3)),
                    tuple(np.round(self._planner.tcp_pose(goal, step.arm).translation(), 3)))
                (tight if split is None else detours).append(record)
                pieces = split or pieces
            taken[self._key(q, goal, step.arm)] = pieces
            out.append(replace(step, q=goal, via=tuple(pieces[:-1])))
            q = goal
        return ClearedPlan(out, q, detours, tight, target)

    def at_sync(self, q: np.ndarray, arm: str) -> bool:
        k = self._planner.arm_indices(arm)
        return bool(np.allclose(q[k], self._planner.with_arm_at_sync(q, arm)[k], atol=0.02))

    def _ready_configuration(self, q: np.ndarray, arm: str) -> np.ndarray | None:
        """q with ``arm`` at its ready pose, always in the same configuration (solved once,
        from the synchronisation pose), so every delivery starts and ends where the other
        arm's plans expect it; None if IK cannot reach it."""
        if arm not in self._ready_q:
            try:
                self._ready_q[arm] = self._planner.solve(
                    arm, top_down(ready_point(arm)), self._planner.with_arm_at_sync(q, arm),
                    "the ready pose").q[self._planner.arm_indices(arm)]
            except UnreachableTarget:
                return None
        ready = q.copy()
        ready[self._planner.arm_indices(arm)] = self._ready_q[arm]
        return ready

    def untucking(self, q: np.ndarray, arm: str) -> Step | None:
        """The move of ``arm``, tucked back into its home pose at q, to its ready pose,
        if that keeps clear: deliveries are planned from there (planned from the home
        pose, IK's answers for some objects swung the elbow out over the person's side)."""
        ready = self._leaving_sync(q, arm, frozenset())
        return None if ready is None else Step("move", arm, ready, fingers=FINGERS_CLOSED)

    def _leaving_sync(self, q: np.ndarray, arm: str, ignore: frozenset[str]) -> np.ndarray | None:
        """q with ``arm`` moved from the synchronisation pose to its ready pose, fingers
        closed, if that move keeps clear; else None. Open, the fingers brush the robot's
        body on the way (3 mm into it, the right arm, measured)."""
        ready = self._ready_configuration(q, arm)
        if ready is None:
            return None
        start = q.copy()
        start[self._finger_q[arm]] = ready[self._finger_q[arm]] = FINGERS_CLOSED
        if self._clearance.along(start, ready, arm, None, ignore).distance < MIN_CLEARANCE:
            return None
        return ready

    def _key(self, q0, q1, arm) -> tuple[bytes, bytes]:
        k = self._planner.arm_indices(arm)
        return q0[k].tobytes(), q1[k].tobytes()

    def _way_back(self, taken, q0, q1, arm, clear) -> list[np.ndarray] | None:
        """The waypoints of an earlier move from q1 to q0, reversed, if they keep clear
        now (a lift retraces a descent that had to be split, with the object held)."""
        back = taken.get(self._key(q1, q0, arm))
        if back is None or len(back) < 2:
            return None
        way = [p.copy() for p in back[-2::-1]] + [q1]
        for p in way[:-1]:
            for a in ARMS:
                p[self._finger_q[a]] = q1[self._finger_q[a]]
        start = q0
        for p in way:
            if not clear(start, p):
                return None
            start = p
        return way

    def _split(self, arm, q0, q1, clear) -> list[np.ndarray] | None:
        """Waypoints from q0 (exclusive) to q1 whose segments are all ``clear``, or None: the
        TCP's straight line between the two, bisected, or failing that a line over a
        raised middle point."""
        if not all(_points_down(self._planner.tcp_pose(q, arm)) for q in (q0, q1)):
            return None
        for raise_by in (0.0,) + RAISES:
            way = self._bisect(arm, q0, q1, clear, 0, raise_by)
            if way is not None:
                return way
        return None

    def _bisect(self, arm, q0, q1, clear, depth, raise_by=0.0) -> list[np.ndarray] | None:
        if clear(q0, q1):
            return [q1]
        if depth == MAX_SPLITS:
            return None
        ends = [self._planner.tcp_pose(q, arm).translation() for q in (q0, q1)]
        middle = (ends[0] + ends[1]) / 2 + [0.0, 0.0, raise_by]
        try:
            qm = self._planner.solve(arm, top_down(middle), (q0 + q1) / 2, near_seed=True,
                                     fallback=False).q
        except UnreachableTarget:
            return None
        first = self._bisect(arm, q0, qm, clear, depth + 1)
        second = self._bisect(arm, qm, q1, clear, depth + 1) if first is not None else None
        return None if second is None else first + second

    def at_ready(self, q: np.ndarray, arm: str) -> bool:
        return bool(np.linalg.norm(self._planner.tcp_pose(q, arm).translation()
                                   - ready_point(arm)) < 0.01)

    def plan_return(self, q: np.ndarray, arms, person_holds, t: float,
                    out_of_the_way: bool = False) -> Planned:
        """After an abort (the person moved on during a delivery), from q: each arm of
        ``arms`` ((arm, held, back, letting_go), in the order they go) lets go of what the
        person took (``letting_go``), or puts back what it holds (``back``: as Step.back),
        or rises above the stack; then goes home: to its ready pose, or
        (``out_of_the_way``) tucked back into the YuMi's home pose, clear of the stack, for
        the person to fetch from it. Each move is checked like a delivery's."""
        ignore = frozenset(o for o in person_holds if o)
        notes, steps, detours, tight = _Notes(), [], [], []
        for arm, held, back, letting_go in arms:
            plan = self._cleared(self._going_home(arm, q, held, back, letting_go, t, notes,
                                                  out_of_the_way), q, ignore, held or "", t)
            detours += plan.detours
            tight += plan.tight
            steps += plan.steps
            q = plan.q
        return Planned(in_turn(steps), notes.frozen(detours, tight))

    def _going_home(self, arm: str, q: np.ndarray, held: str | None, back: tuple,
                    letting_go: str | None, t: float, notes: _Notes,
                    out_of_the_way: bool = False) -> list[Step]:
        """One arm's way home after an abort, from q; out of the way: on from the ready
        configuration into the home pose, fingers closed (the way back of
        ``_leaving_sync``: straight from above the stack, the forearm went 70 mm into the
        robot's body)."""
        home = self._ready_configuration(q, arm) if out_of_the_way else None
        tuck = []
        if home is not None:
            tucked = self._planner.with_arm_at_sync(home, arm)
            tucked[self._finger_q[arm]] = FINGERS_CLOSED
            tuck = [Step("move", arm, tucked, fingers=FINGERS_CLOSED)]
        else:
            try:
                home = self._planner.solve(arm, top_down(ready_point(arm)), q, "the ready pose").q
            except UnreachableTarget:
                home = q
        steps = []
        if letting_go is not None:
            steps = [Step("wait_released", arm, object_id=letting_go)]
        elif held is not None and back:
            above, at = back
            notes.returned.append((t, held, arm))
            steps = [Step("move", arm, above, held, FINGERS_HOLD),
                     Step("move", arm, at, held, FINGERS_HOLD), Step("release", arm, at, held),
                     Step("move", arm, above)]
        else:
            x, y, z = self._planner.tcp_pose(q, arm).translation()
            if z < TRANSIT_HEIGHT:
                try:
                    steps = [Step("move", arm, self._planner.solve(
                        arm, top_down((x, y, TRANSIT_HEIGHT)), q, "a pose above the stack").q)]
                except UnreachableTarget:
                    pass
        return steps + [Step("move", arm, home)] + tuck

