"""DualArmController: runs the delivery plans of the policy's assistance command.

Inputs ``command`` (PolicyCommand), ``robot_state`` (the YuMi's [q; v]), ``human_holds``
(the hand-tracking sensor's held objects) and ``body_poses`` (the station's: the objects
for the path check, the person's palms for the speed limit). For an Assistance it asks its
DeliveryPlanner for the two deliveries (``delivery_planner.py``: poses, moves, path
check) as one lane of steps per arm, and runs both lanes at once. Each move is an ArmMotion
(Toppra: time-optimal under the joint velocity and acceleration limits and 1.5 m/s at the
TCP); the ``desired_state`` output (actuator order) is each arm's motion evaluated at the
context's time, so the plant's PD follows a smooth reference. The ``grasp`` output says
which object each gripper holds: the loop that advances the simulator switches the
station's weld constraints to match (Drake keeps their status in the plant context).

The arms share one time base. Before an arm starts a move, the move and what the other
arm is doing meanwhile (the rest of its motion, or standing where it is) are checked
together at the same instants, every ARMS_CHECK_STEP seconds (``PlanningModel.arms_apart``):
a move that would bring them closer than MIN_CLEARANCE waits (a time shift) until it does
not. Each wait is kept in the state (``waits``). Near the person both arms' motions are
played back slower, at the same rate, so the time base stays the one that was checked:
while a moving TCP is within NEAR_HAND + SLOW_MARGIN of a palm, at most SLOW_SPEED (the
safety monitor's limit is 0.25 m/s within NEAR_HAND).

Around the person's palms and what they hold, both motions stop (a protective stop, kept
in ``stops``) while an arm would close within STOP_DISTANCE of them, and go on when the
hand has moved on: the plans see the objects where they lay, not the hand's path.

An arm holding an object out lets go on its own once the person has it (an ``offer``).
When the person does something else during a delivery (the observed placements change
to anything but this step's location placed: the person sets the part down before taking
its fastener), the arms put back what they hold and go home, then it plans afresh (the
step's part, handed over, placed on another cell: its fastener still comes). When the
person leaves what is held out (a hand free, both hands still for DECLINED_AFTER_S: they
refused it and wait for the arms to clear the way to the stack), the arms put it back and
go home tucked back, clear of the stack, kept in ``declines``; that state is not served
again until the person has held something and let go of it.

The next step is planned once the person's placement for the step under way is seen and
both of its objects are off the stack, queued behind what each lane still has to do: the
arm that has handed its part over sets off while the other still holds the fastener out.
It brings the next part as far as its staging pose and goes into the handover pose once
the person has let go of that fastener (``_in_the_way_of_assembling``). Any arm goes from
its staging pose into the handover pose for an empty hand only once that hand is back at
rest (``_hand_not_ready``, from ``hand_rests``).

Fetching ahead (``fetch_ahead``): once both objects of a step are off the stack, the arms
fetch the command's ``ahead`` assistance (the step after, if the person places as
predicted), queued after what each still has to do, and hold it out while the person is
still assembling. An arm whose next object lies on the other arm's half first waits for
that arm to finish while it still hands an object over (without that wait, paper_4x3
stalled: each arm waiting for the other, one of them holding a part). When the
placement the estimator then sees is the predicted one, and the policy's assistance for it
is the same (location, kinds and hands), the delivery under way is that assistance;
otherwise the arms put back what they fetched ahead and deliver what the policy now says.
Each is kept in ``aheads``.

An arm at a grasp closes only on an object that lies between its fingers (GRASP_REACH,
GRASP_DEPTH, from ``body_poses``); one taken or moved since the plan is noted
(``PlanNotes.missed``), and the arms put back what they hold and plan afresh.

What the planning noted (deliveries skipped, made, objects put back, grasps missed,
moves re-routed or not cleared) is added up in the state and read with ``notes(context)``; for each
assistance planned, each lane's time to its last handover at the speed limits (nothing
waited for) with ``fastest(context)``: the robot's share of the step's lower bound.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from tcirl_drake.learning.assistance import Assistance
from tcirl_drake.systems.arm_motion import ArmMotion, Retimer
from tcirl_drake.systems.delivery_planner import (ARMS, FINGERS_CLOSED, FINGERS_OPEN,
                                                  DeliveryPlanner,
                                                  PlanNotes, Planned, Step, last_back)
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.planning_model import MIN_CLEARANCE
from tcirl_drake.systems.policy import ON_SLOT_M, PolicyCommand
from tcirl_drake.systems.safety_monitor import NEAR_HAND, NEAR_HAND_SPEED

# After the tracker sees the person holding the object, the gripper keeps it this long so
# the person's grip is established before it opens (a real robot would feel the pull). The
# tracker sees the grip about 0.1 s after the hand's G1A has closed it, and the person
# already moves the object away (M-B) between the closed fingers: at 0.4 s the arm stood
# at the handover pose 0.2 s longer than the pull needs, in every step's critical path.
LET_GO_DELAY = 0.2
# Near the person the arm slows down: while its TCP is within NEAR_HAND + SLOW_MARGIN of a
# palm, the motion is played back slowly enough that the TCP goes at most SLOW_SPEED. The
# margins cover the 20 ms until the next update and the PD's lag behind the reference.
SLOW_MARGIN = 0.08               # m
SLOW_SPEED = 0.8 * NEAR_HAND_SPEED
ARMS_CHECK_STEP = 0.02           # s between the instants at which the arms are checked apart
ARMS_RETRY = 0.1                 # s between checks of a held-back move while the other arm moves
# An object held out that the person has not taken while a hand was free and both hands
# stood still for this long is not wanted (the person refused it and waits for the arm to
# clear the way to the stack, or cannot take it yet): the robot puts it back and leaves
# that step to the person.
DECLINED_AFTER_S = 1.5
PALM_STILL = 0.01                # m: a palm that stays this close to where it was stands still
HAND_SETTLED_S = 0.1             # s: a palm still this long has come to rest (see _hand_not_ready)
HAND_AT_REST = 0.03              # m: a palm this close to where it rests is back there
# Speed and separation monitoring (after ISO/TS 15066): both motions stop while, STOP_AHEAD
# seconds from now at the speed they go, an arm (or what it carries) would be within
# STOP_DISTANCE of a palm or an object the person holds and closer than now; they go on when the
# person's hand has moved on (the hand's path is the person's, not known to the plan). The
# look-ahead is what the arm covers in five 20 ms updates: the stop comes sooner the faster
# it goes, and the PD's lag behind the reference is inside it.
STOP_DISTANCE = 0.03             # m
STOP_AHEAD = 0.1                 # s
# A gripper closes on an object only if it lies between the fingers: its origin within
# GRASP_REACH of the TCP's vertical line and below the TCP by at most GRASP_DEPTH (the
# fingertips' reach). Otherwise someone has taken or moved it since the plan, and the
# arms put back what they hold and plan afresh (welded from farther, it would be pulled
# across the workcell: a part the person had placed, taken back out of its cell). An
# object the policy counts as on its slot (within ON_SLOT_M) passes, with the few mm
# by which IK's grasp pose misses the slot's centre.
GRASP_REACH = ON_SLOT_M + 0.005  # m
GRASP_DEPTH = 0.035              # m


@dataclass(frozen=True)
class Offer(Immutable):
    """An object an arm holds out at a handover pose until the person takes it."""
    object_id: str
    back: tuple = ()                 # as Step.back: to put it back if the person moves on
    since: float | None = None       # when the tracker first saw the person holding it
    at: float = 0.0                  # when it was held out


@dataclass(frozen=True)
class Lane(Immutable):
    """One arm's steps and where it is in them."""
    steps: tuple[Step, ...] = ()
    index: int = 0
    motion: ArmMotion | None = None
    progress: float = 0.0                 # s into the motion, at ControllerState.progress_t
    blocked_since: float | None = None    # its next move held back to keep the arms apart
    retry: tuple = ()                     # when to check it again: (time, what the other
                                          # arm was doing when it was refused)

    @property
    def done(self) -> bool:
        return self.index >= len(self.steps)

    @property
    def step(self) -> Step | None:
        return None if self.done else self.steps[self.index]

    @property
    def offer_next(self) -> Step | None:
        """The offer that follows the step under way (the move into its handover pose),
        if one does."""
        following = self.steps[self.index + 1] if self.index + 1 < len(self.steps) else None
        return following if following is not None and following.kind == "offer" else None


@dataclass(frozen=True)
class ControllerState(Immutable):
    handled: tuple[int, ...] | None = None         # the placed-state last planned for
    location: int | None = None                    # the location that plan delivers to
    part: str | None = None                        # the part that plan delivers
    tool: str | None = None                        # and its fastener
    before: tuple[str | None, str | None] = (None, None)   # the part and fastener planned before
    lanes: tuple[Lane, Lane] = (Lane(), Lane())
    progress_t: float = 0.0
    rate: float = 1.0                              # motion seconds per second from progress_t
    returning: bool = False                        # putting objects back after an abort
    held: tuple[str | None, str | None] = (None, None)
    fingers: tuple[float, float] = (FINGERS_OPEN, FINGERS_OPEN)
    q: np.ndarray | None = None   # each arm's last reached target (planner order)
    offers: tuple[Offer | None, Offer | None] = (None, None)
    # the object each arm is after, from its first move of a delivery until it lets go
    targets: tuple[str | None, str | None] = (None, None)
    notes: PlanNotes = PlanNotes()
    waits: tuple[tuple[float, str, float], ...] = ()   # (t, arm, s) held back for the other
    ahead_for: tuple[int, ...] | None = None   # the placed-state the lanes fetch ahead for
    ahead: Assistance | None = None
    aheads: tuple[tuple[float, int, bool], ...] = ()   # (t, location, prediction held)
    fastest: tuple[tuple[float, int, float, float], ...] = ()  # (t, location, left s, right s)
    stopped: tuple[float, str] | None = None   # (since, the object) a protective stop under way
    stops: tuple[tuple[float, str, float], ...] = ()   # (t, the object the person held, s)
    palms_still: tuple = ()          # (the palms' positions, since when they stood there)
    palm_still: tuple = ()           # each palm's (position, since when it stood there)
    # the placed-state whose objects were not taken, and whether the person has held
    # something since (once they have let go of it again, they may want them now)
    declined: tuple[tuple[int, ...], bool] | None = None
    made_room: bool = False          # the arms went home tucked back for the person
    declines: tuple[tuple[float, str], ...] = ()       # (t, the object put back untaken)


def _same(outcome, ahead: Assistance) -> bool:
    """The policy's assistance asks for what was fetched ahead: the same location, part
    and fastener kinds and receiving hands (another object of a kind will do: the ones
    fetched are off the stack, so the policy chose among the others)."""
    return isinstance(outcome, Assistance) and outcome.location == ahead.location and all(
        (a.kind, a.hand) == (b.kind, b.hand)
        for a, b in ((outcome.part, ahead.part), (outcome.tool, ahead.tool)))


def _back_for(lane: Lane, arm: str, held: str | None) -> tuple:
    """Where what ``arm`` holds (``held``) goes back (a step's ``back``): from the lane's
    step under way, the last one done that carried it, or the next one that does (a lane
    planned with the object already in the gripper: fetched ahead, the plan queued behind
    what the lane had to do; without it, the arm went home tucked back with a fastener
    and pressed it into the robot's body)."""
    if lane.step is not None and lane.step.back and (held is None or lane.step.object_id == held):
        return lane.step.back
    done, to_do = lane.steps[: lane.index], lane.steps[lane.index:]
    if held is None:
        return last_back(done, arm)
    carrying = [step for step in done if step.object_id == held]
    return last_back(carrying, arm) or last_back([step for step in to_do[::-1] if step.object_id == held], arm)


def _with(pair: tuple, k: int, value) -> tuple:
    out = list(pair)
    out[k] = value
    return tuple(out)


class DualArmController(LeafSystem):
    def __init__(self, station_plant: MultibodyPlant, delivery_planner: DeliveryPlanner,
                 rate_hz: float = 50.0, fetch_ahead: bool = False, hand_rests=None):
        """``hand_rests``: where each of the person's palms rests (hand -> position): an
        arm goes into a handover pose for an empty hand only once that hand is back there
        (None: once it stands still)."""
        super().__init__()
        self._hand_rests = None if hand_rests is None else [
            np.asarray(hand_rests[hand], float) for hand in ("left", "right")]
        self._fetch_ahead = fetch_ahead
        self.delivery_planner = delivery_planner
        planner = self._planner = delivery_planner.planner
        self._clearance = delivery_planner.clearance
        yumi = station_plant.GetModelInstanceByName("yumi")
        actuators = [station_plant.get_joint_actuator(i) for i in station_plant.GetJointActuatorIndices(yumi)]
        p = planner.plant
        self._act_q = np.array([p.GetJointByName(a.joint().name()).position_start() for a in actuators])
        self._arm_q = [planner.arm_indices(arm) for arm in ARMS]
        self._finger_q = [delivery_planner.finger_indices(arm) for arm in ARMS]
        self._velocity_limits = p.GetVelocityUpperLimits()
        self._velocity_limits[self._velocity_limits > 100] = 1.0
        self._retimer = Retimer(p, [p.GetFrameByName(f"tcp_{side}") for side in ("l", "r")],
                                self._velocity_limits)
        self._hand_bodies = [station_plant.GetBodyByName(f"{side}_hand").index()
                             for side in ("left", "right")]
        # robot_state lists the YuMi's positions in increasing plant order.
        starts = sorted(station_plant.get_joint(j).position_start()
                        for j in station_plant.GetJointIndices(yumi)
                        if station_plant.get_joint(j).num_positions())
        by_start = {p.get_joint(j).position_start(): p.get_joint(j).name()
                    for j in p.GetJointIndices() if p.get_joint(j).num_positions()}
        self._station_q = np.array([starts.index(station_plant.GetJointByName(by_start[k]).position_start())
                                    for k in sorted(by_start)])
        self._command = self.DeclareAbstractInputPort(
            "command", AbstractValue.Make(PolicyCommand((), None)))
        self._robot_state = self.DeclareVectorInputPort("robot_state", 36)
        self._human = self.DeclareAbstractInputPort("human_holds", AbstractValue.Make((None, None)))
        # the objects (for the path check) and the person's hands (to slow down near them)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareAbstractState(AbstractValue.Make(ControllerState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self._period = 1.0 / rate_hz
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        # the motions evaluated at the context's time: a smooth reference for the PD
        self.DeclareVectorOutputPort("desired_state", BasicVector(2 * len(actuators)), self._desired,
                                     {self.time_ticket(), self.abstract_state_ticket(self._state)})
        # from the state alone (the policy reads ``grasp``, and the controller its command)
        state_only = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("grasp", lambda: AbstractValue.Make((None, None)),
                                       lambda c, o: o.set_value(self._now(c).held), state_only)
        self.DeclareAbstractOutputPort("handling", lambda: AbstractValue.Make((None, None)),
                                       lambda c, o: o.set_value(self._handling(c)), state_only)

    @property
    def planner(self):
        """The ArmPlanner (IK) the deliveries are planned with."""
        return self._planner

    # ---------------------------------------------------------------- what it is doing

    def _now(self, context) -> ControllerState:
        return context.get_abstract_state(self._state).get_value()

    def notes(self, context) -> PlanNotes:
        """What the planning noted so far in this run."""
        return self._now(context).notes

    def waits(self, context) -> tuple[tuple[float, str, float], ...]:
        """Each time an arm held a move back to keep clear of the other: (t, arm, s)."""
        return self._now(context).waits

    def aheads(self, context) -> tuple[tuple[float, int, bool], ...]:
        """Each step fetched ahead: (t the placement was seen, its location, whether the
        prediction held)."""
        return self._now(context).aheads

    def fastest(self, context) -> tuple[tuple[float, int, float, float], ...]:
        """For each assistance planned: (t, its location, the left lane's and the right
        lane's time to its last handover), each lane's moves retimed at the speed limits
        and nothing waited for (neither the other arm nor the slow-down near the person):
        the robot's share of the step's lower bound."""
        return self._now(context).fastest

    def stops(self, context) -> tuple[tuple[float, str, float], ...]:
        """Each protective stop (both arms) for an object in the person's hands: (t, the
        object, s). One still under way counts up to the context's time."""
        s = self._now(context)
        if s.stopped is None:
            return s.stops
        since, what = s.stopped
        return s.stops + ((since, what, round(context.get_time() - since, 3)),)

    def declines(self, context) -> tuple[tuple[float, str], ...]:
        """Each object held out that the person did not take, and that the arm put back
        (see DECLINED_AFTER_S): (t, object)."""
        return self._now(context).declines

    def _lane_time(self, q: np.ndarray, k: int, steps) -> float:
        """Arm k's time for ``steps`` from q up to its last handover: its moves as the
        controller plays them, plus LET_GO_DELAY for each object it hands over. What it
        does after that (going back) is not in the person's way; a lane that hands
        nothing over takes 0 s."""
        last = max((i for i, step in enumerate(steps) if step.kind == "offer"), default=-1)
        total, q = 0.0, q.copy()
        for step in steps[: last + 1]:
            if step.kind == "offer":
                total += LET_GO_DELAY
            elif step.kind == "move":
                total += self._motion(q, k, step).duration
                q[self._arm_q[k]] = step.q[self._arm_q[k]]
        return total

    def _handling(self, context) -> tuple[str | None, str | None]:
        """The object each arm is fetching, holding or letting go of: the one its gripper
        may touch."""
        s = self._now(context)
        return tuple(target or held for target, held in zip(s.targets, s.held))

    def planned_for(self, context) -> tuple[int, ...] | None:
        """The placed-state whose assistance the arms deliver (or delivered last)."""
        return self._now(context).handled

    def idle(self, context) -> bool:
        """No delivery under way (and nothing being put back)."""
        return all(lane.done for lane in self._now(context).lanes)

    def active(self, context) -> bool:
        """An arm is moving, grasping or letting go (not holding an object out for the
        person, nor waiting for the other arm)."""
        return any(lane.motion is not None or (lane.step is not None and lane.step.kind in
                                               ("grasp", "release", "offer"))
                   for lane in self._now(context).lanes)

    def doing(self, context) -> str:
        """What the arms are doing, in words (for a report of a run that got stuck)."""
        s = self._now(context)
        words = []
        for arm, lane, offer, held in zip(ARMS, s.lanes, s.offers, s.held):
            if offer is not None:
                words.append(f"the {arm} arm holding {offer.object_id} out, waiting for the "
                             "person to take it")
            elif lane.step is not None:
                words.append(f"the {arm} arm at a '{lane.step.kind}' step"
                             + (f" holding {held}" if held else "")
                             + (" (waiting for the other arm)" if lane.step.kind == "move"
                                and lane.blocked_since is not None
                                else ""))
        return "; ".join(words) or "both arms idle"

    # ---------------------------------------------------------------- the reference

    def _measured_q(self, context) -> np.ndarray:
        """The YuMi's positions in planner order (the two plants share the model)."""
        x = self._robot_state.Eval(context)
        q = np.zeros(self._planner.plant.num_positions())
        q[: len(self._station_q)] = x[self._station_q]
        return q

    def _reference(self, s: ControllerState, progress: tuple[float, float]):
        """(q, v) of both arms with each lane's motion ``progress`` seconds in."""
        q, v = s.q.copy(), np.zeros_like(s.q)
        for k, lane in enumerate(s.lanes):
            if lane.motion is not None:
                qm, vm = lane.motion.sample_at(progress[k])
                q[self._arm_q[k]], v[self._arm_q[k]] = qm[self._arm_q[k]], vm[self._arm_q[k]]
        return q, v

    def _initialize(self, context, state):
        state.get_mutable_abstract_state(self._state).set_value(
            replace(self._now(context), q=self._measured_q(context), progress_t=context.get_time()))

    def _desired(self, context, output):
        s = self._now(context)
        if s.q is None:                                   # before initialization
            q, v = self._measured_q(context), np.zeros(self._planner.plant.num_positions())
        else:
            dt = (context.get_time() - s.progress_t) * s.rate
            q, v = self._reference(s, tuple(lane.progress + dt for lane in s.lanes))
            v = v * s.rate
        for k in range(2):
            q[self._finger_q[k]] = s.fingers[k]
            v[self._finger_q[k]] = 0.0
        output.SetFromVector(np.concatenate([q[self._act_q], v[self._act_q]]))

    def _rate(self, s: ControllerState, context) -> float:
        """How fast to play both motions back until the next update: 1, or slower while a
        moving TCP is near either of the person's palms (the same for both arms, so their
        time base stays the one the arms were checked apart on)."""
        if not self._poses.HasValue(context) or all(lane.motion is None for lane in s.lanes):
            return 1.0
        poses = self._poses.Eval(context)
        palms = [poses[h].translation() for h in self._hand_bodies]
        now = self._reference(s, tuple(lane.progress for lane in s.lanes))
        then, rate = None, 1.0
        for arm, lane in zip(ARMS, s.lanes):
            if lane.motion is None:
                continue
            here = self._planner.tcp_pose(now[0], arm).translation()
            if min(np.linalg.norm(palm - here) for palm in palms) > NEAR_HAND + SLOW_MARGIN:
                continue
            # and where the motions will be at the next update: one speeding up out of a
            # handover pose went 0.26 m/s by then at the rate of its slower start
            then = then or self._reference(s, tuple(lane.progress + self._period for lane in s.lanes))
            speed = max(self._tcp_speed(q, v, arm) for q, v in (now, then))
            if speed > SLOW_SPEED:
                rate = min(rate, SLOW_SPEED / speed)
        return rate

    def _tcp_speed(self, q: np.ndarray, v: np.ndarray, arm: str, h: float = 1e-3) -> float:
        """The speed of ``arm``'s TCP at q moving with joint velocities v."""
        here = self._planner.tcp_pose(q, arm).translation()
        return float(np.linalg.norm(self._planner.tcp_pose(q + h * v, arm).translation() - here) / h)

    # ---------------------------------------------------------------- running

    def _observe(self, context) -> tuple:
        """Before planning: the path check sees the objects where they are now; returns
        the objects that will not be where they were seen: what the tracker says the
        person holds, and anything seen off the desk (something holds it that the
        tracker does not report; in a Table III run a fastener 16 cm up under a gripper
        believed empty)."""
        holds = tuple(self._human.Eval(context))
        if self._clearance is not None:
            holds += tuple(self._clearance.observe(self._poses.Eval(context)))
        return holds

    def _update(self, context, state):
        t = context.get_time()
        s = self._now(context)
        dt = (t - s.progress_t) * s.rate
        s = replace(s, lanes=tuple(replace(lane, progress=lane.progress + dt) for lane in s.lanes),
                    progress_t=t)
        command: PolicyCommand = self._command.Eval(context)
        if s.ahead_for is not None and command.placed != s.handled:
            held = command.placed == s.ahead_for and _same(command.outcome, s.ahead)
            s = replace(s, ahead_for=None, ahead=None, handled=command.placed if held else s.handled,
                        location=s.ahead.location if held else s.location,
                        aheads=s.aheads + ((t, s.ahead.location, held),))
        busy = not all(lane.done for lane in s.lanes)
        s = self._watch_palms(s, t, context)
        declined = self._not_taken(s, t, context) if busy and not s.returning else ()
        if declined:
            s = replace(self._abort(s, t, self._observe(context), out_of_the_way=True),
                        declined=(command.placed, False), made_room=True,
                        declines=s.declines + tuple((t, object_id) for object_id in declined))
        elif s.declined is not None:
            s = replace(s, declined=self._still_declined(s.declined, command.placed,
                                                         self._human.Eval(context)))
        if self._placed_elsewhere(s, command.placed):
            s = replace(s, location=command.placed[-1])    # its fastener goes there too
        # the person setting down the part of the step under way, before taking its
        # fastener, is not doing something else
        as_planned = command.placed in (s.handled, self._after_step(s))
        if busy and not s.returning and not as_planned and not self._homeward(s):
            s = self._abort(s, t, self._observe(context))
        elif not busy and s.returning:
            s = replace(s, returning=False, handled=None, location=None)
        homeward = self._homeward(s)      # the next plan starts where the arms are going
        # the placement of the step under way is seen while its fastener is still on its
        # way or held out: the next step is planned now and queued behind it, so the arm
        # that has handed its part over sets off instead of waiting for the other (not
        # when the person placed a part of their own, the one held out refused)
        placed_under_way = command.placed == self._after_step(s) and s.ahead_for is None and \
            self._all_picked(s) and s.part not in s.held
        declined_for = s.declined[0] if s.declined is not None else None
        if (homeward or placed_under_way) and command.placed not in (s.handled, declined_for) and \
                isinstance(command.outcome, Assistance):
            s = self._plan(s, command.outcome, t, context)
            s = replace(s, handled=command.placed, location=command.outcome.location)
        elif self._fetch_ahead and self._all_picked(s) and command.placed == s.handled and \
                command.ahead is not None and s.ahead_for is None and command.placed != declined_for:
            s = self._plan(s, command.ahead, t, context)
            s = replace(s, ahead_for=command.expected, ahead=command.ahead)
        s = self._advance(s, t, context)
        rate = self._rate(s, context)
        s = self._protective_stop(s, t, rate, context)
        state.get_mutable_abstract_state(self._state).set_value(
            replace(s, rate=0.0 if s.stopped is not None else rate))

    def _watch_palms(self, s: ControllerState, t: float, context) -> ControllerState:
        """Since when the person's palms have stood still (within PALM_STILL): both, and
        each."""
        if not self._poses.HasValue(context):
            return s
        poses = self._poses.Eval(context)
        palms = np.array([poses[h].translation() for h in self._hand_bodies])
        s = replace(s, palm_still=tuple(
            seen if seen and np.linalg.norm(palm - seen[0]) < PALM_STILL else (palm, t)
            for palm, seen in zip(palms, s.palm_still or ((), ()))))
        if s.palms_still and float(np.max(np.linalg.norm(palms - s.palms_still[0], axis=1))) < PALM_STILL:
            return s
        return replace(s, palms_still=(palms, t))

    @staticmethod
    def _still_declined(declined, placed, holds):
        """The person left what was held out for the placed-state ``declined[0]``: it
        is not held out again for it until they have held something (a part or fastener
        of their own, or the fastener of a part already down) and let go of it again."""
        state, held_since = declined
        if placed != state or (held_since and all(h is None for h in holds)):
            return None
        return state, held_since or any(h is not None for h in holds)

    def _not_taken(self, s: ControllerState, t: float, context) -> tuple[str, ...]:
        """The objects held out that the person has left for DECLINED_AFTER_S with a hand
        free and both hands still (a person who wants it takes it within OFFER_STILL_S
        of its standing still; one busy with the step before is moving)."""
        if not s.palms_still or all(o is None for o in s.offers) or \
                all(h is not None for h in self._human.Eval(context)):
            return ()
        still_since = s.palms_still[1]
        return tuple(offer.object_id for offer in s.offers if offer is not None
                     and offer.since is None and t - max(offer.at, still_since) >= DECLINED_AFTER_S)

    def _protective_stop(self, s: ControllerState, t: float, rate: float, context
                         ) -> ControllerState:
        """Start, keep or end the stop of both motions for what the person holds (see
        STOP_DISTANCE); ``rate``: how fast they would be played back otherwise."""
        near = self._closing_on(s, rate * STOP_AHEAD, context)
        if near is not None and s.stopped is None:
            return replace(s, stopped=(t, near))
        if near is None and s.stopped is not None:
            since, what = s.stopped
            return replace(s, stopped=None, stops=s.stops + ((since, what, round(t - since, 3)),))
        return s

    def _closing_on(self, s: ControllerState, ahead: float, context) -> str | None:
        """The person's palm, or the object in the person's hands, that a moving arm is
        closing on within STOP_DISTANCE (as the motions have it ``ahead`` seconds further
        on), if any. An object an arm holds itself (being handed over) does not count."""
        if self._clearance is None or not self._poses.HasValue(context) or \
                all(lane.motion is None for lane in s.lanes):
            return None
        holds = [o for o in self._human.Eval(context) if o is not None and o not in s.held]
        self._clearance.observe(self._poses.Eval(context))
        progress = tuple(lane.progress for lane in s.lanes)
        later = tuple(p + ahead if lane.motion is not None else p
                      for p, lane in zip(progress, s.lanes))

        def distance_at(at):
            q, _ = self._reference(s, at)
            for k in range(2):
                q[self._finger_q[k]] = s.fingers[k]
            return self._clearance.robot_to(q, holds, s.held, within=STOP_DISTANCE)
        then = distance_at(later)
        if then.signed >= STOP_DISTANCE:     # the usual case: one query, not two
            return None
        return then.what if then.signed < distance_at(progress).signed else None

    def _plan(self, s: ControllerState, assistance: Assistance, t: float, context) -> ControllerState:
        """``assistance`` planned from where the arms are going and queued after what each
        lane still has to do; its lanes' times at the speed limits kept (``fastest``). An
        arm tucked back to make room for the person (after they left what it held out)
        first goes back to its ready pose."""
        start = self._lane_ends(s)
        for k, arm in enumerate(ARMS):
            untuck = self.delivery_planner.untucking(start, arm) \
                if s.made_room and self.delivery_planner.at_sync(start, arm) else None
            if untuck is not None:
                s = self._set_lane(s, k, replace(s.lanes[k], steps=s.lanes[k].steps + (untuck,)))
                start = self._lane_ends(s)
        s = replace(s, made_room=False)
        planned = self.delivery_planner.plan_assistance(assistance, start, t, self._observe(context))
        fastest = (t, assistance.location) + tuple(
            self._lane_time(start, k, lane) for k, lane in enumerate(planned.lanes))
        s = replace(s, fastest=s.fastest + (fastest,), part=assistance.part.object_id,
                    tool=assistance.tool.object_id, before=(s.part, s.tool))
        planned = planned._replace(notes=planned.notes + PlanNotes(
            steps=((t, assistance.location, self._how(s, planned, assistance.part.object_id)),)))
        return self._run(s, planned)

    def _how(self, s: ControllerState, planned: Planned, part: str) -> str:
        """How ``planned`` goes (``Planned.how``), and what holds back the arm that brings
        the part (which the person wants first) when planned from ``s``."""
        how = planned.how
        arm = next((arm for _, o, arm, _ in planned.notes.plans if o == part), None)
        if arm is None:
            return how
        k = ARMS.index(arm)
        busy = s.held[k] or (s.offers[k].object_id if s.offers[k] is not None else None)
        if busy:
            how += f"; the {arm} arm, which brings the part, still had {busy} to hand over"
        if self._waits_for_the_other(s, planned)[k]:
            how += (f"; the {arm} arm fetches the part from the {ARMS[1 - k]} arm's half, once "
                    f"that arm is done handing over")
        return how

    @staticmethod
    def _after_step(s: ControllerState) -> tuple[int, ...] | None:
        """The placed-state once the step under way is placed."""
        return None if s.handled is None or s.location is None else s.handled + (s.location,)

    @staticmethod
    def _placed_elsewhere(s: ControllerState, placed: tuple[int, ...]) -> bool:
        """The person has placed the step's part, handed over, on another cell than
        predicted: the fastener fits it all the same, so it still comes (put back, the
        person would wait PATIENCE_S for it and fetch it themselves)."""
        if s.handled is None or s.location is None or s.part is None or s.ahead_for is not None \
                or placed[:-1] != s.handled or len(placed) != len(s.handled) + 1 \
                or placed[-1] == s.location:
            return False
        still_ours = s.part in s.held or any(o is not None and o.object_id == s.part for o in s.offers)
        return not still_ours and not any(step.kind == "grasp" and step.object_id == s.part
                                          for lane in s.lanes for step in lane.steps[lane.index:])

    @staticmethod
    def _all_picked(s: ControllerState) -> bool:
        """Both objects of the delivery under way are off the stack (held, held out or
        with the person) and none is being put back."""
        return not s.returning and not any(step.kind == "grasp" for lane in s.lanes
                                           for step in lane.steps[lane.index:])

    @staticmethod
    def _homeward(s: ControllerState) -> bool:
        """Nothing left to do but moves (home): both objects are with the person, and no
        object is being put back."""
        return not s.returning and s.offers == (None, None) and s.held == (None, None) and \
            all(step.kind == "move" for lane in s.lanes for step in lane.steps[lane.index:])

    def _lane_ends(self, s: ControllerState) -> np.ndarray:
        """Where each arm will be when its lane is done."""
        q = s.q.copy()
        for k, lane in enumerate(s.lanes):
            moves = [step for step in lane.steps[lane.index:] if step.kind == "move"]
            if moves:
                q[self._arm_q[k]] = moves[-1].q[self._arm_q[k]]
        return q

    def _run(self, s: ControllerState, planned: Planned) -> ControllerState:
        """``planned`` after what each lane still has to do (its moves home, or nothing)."""
        # what is left, its waits for the other lane counted from where that lane is now
        rest = [tuple(replace(step, until=max(0, step.until - s.lanes[1 - k].index))
                      if step.kind == "after" else step for step in lane.steps[lane.index:])
                for k, lane in enumerate(s.lanes)]
        gate = self._waits_for_the_other(s, planned)
        lanes = []
        for k, lane in enumerate(s.lanes):
            offset = len(rest[1 - k]) + gate[1 - k]
            shifted = tuple(replace(step, until=step.until + offset)
                            if step.kind == "after" else step for step in planned.lanes[k])
            wait = (Step("after", ARMS[k], until=len(rest[1 - k])),) if gate[k] else ()
            lanes.append(replace(lane, steps=rest[k] + wait + shifted, index=0))
        return replace(s, lanes=tuple(lanes), notes=s.notes + planned.notes)

    def _waits_for_the_other(self, s: ControllerState, planned: Planned) -> list[bool]:
        """For each arm, whether ``planned`` waits until the other arm's lane is done. An
        arm whose next object lies on the other arm's half waits so while that one still
        hands an object over: planned with the other arm at the end of its lane, it would
        meet it on its way there (each then waited for the other for ever, one with a
        part in its gripper, deep in the stack)."""
        return [any(step.kind != "move" for step in s.lanes[1 - k].steps[s.lanes[1 - k].index:])
                and self._crosses_over(planned.lanes[k], k) for k in range(2)]

    def _crosses_over(self, steps, k: int) -> bool:
        """Arm k grasps something in ``steps`` on the other arm's half of the stack."""
        side = 1.0 if ARMS[k] == "left" else -1.0
        return any(step.kind == "grasp" and
                   side * self._planner.tcp_pose(step.q, ARMS[k]).translation()[1] < -0.01
                   for step in steps)

    def _abort(self, s: ControllerState, t: float, person_holds=(),
               out_of_the_way: bool = False) -> ControllerState:
        """The observed state moved on during a delivery (the person did something else):
        from where the arms are now, one after the other (first the ones moving), each
        puts back what it holds (what the person has already taken it lets go of), rises
        clear of the stack and goes home; then it plans afresh. ``out_of_the_way``: the
        person will fetch from the stack, so every arm (one that has not set off too) goes
        home tucked back clear of it, not to its ready pose over the stack's back rows."""
        q, _ = self._reference(s, tuple(lane.progress for lane in s.lanes))
        order = sorted(range(2), key=lambda k: s.lanes[k].motion is None)
        offers, arms = list(s.offers), []
        for k in order:
            arm, lane, held = ARMS[k], s.lanes[k], s.held[k]
            back = _back_for(lane, arm, held)
            letting_go = None
            if offers[k] is not None and offers[k].since is not None:    # the person has it
                held, letting_go = None, offers[k].object_id
            elif offers[k] is not None:
                offers[k], back = None, offers[k].back
            still = lane.motion is None and (self.delivery_planner.at_ready(q, arm) or not any(
                step.kind == "move" for step in lane.steps[: lane.index]))    # has not set off
            if held is None and letting_go is None and still and (
                    not out_of_the_way or self.delivery_planner.at_sync(q, arm)):
                continue
            arms.append((arm, held, back, letting_go))
        planned = self.delivery_planner.plan_return(q, arms, person_holds, t, out_of_the_way)
        targets = tuple(target if held is not None or offer is not None else None
                        for target, held, offer in zip(s.targets, s.held, offers))
        return replace(self._run(replace(s, q=q, lanes=(Lane(), Lane())), planned), returning=True,
                       offers=tuple(offers), targets=targets)

    def _let_go(self, s: ControllerState, t: float, context) -> ControllerState:
        """An arm holding an object out opens LET_GO_DELAY after the tracker first sees the
        person holding it."""
        if not any(s.offers):
            return s
        holds = self._human.Eval(context)
        for k, offer in enumerate(s.offers):
            if offer is None:
                continue
            if offer.since is None:
                if offer.object_id in holds:
                    s = replace(s, offers=_with(s.offers, k, replace(offer, since=t)))
            elif t >= offer.since + LET_GO_DELAY:
                s = replace(s, offers=_with(s.offers, k, None), held=_with(s.held, k, None),
                            fingers=_with(s.fingers, k, FINGERS_OPEN),
                            targets=_with(s.targets, k, None))
        return s

    def _advance(self, s: ControllerState, t: float, context) -> ControllerState:
        s = self._let_go(s, t, context)
        holds = tuple(self._human.Eval(context)) if s.part is not None else ()
        poses = self._poses.Eval(context) if context is not None and self._poses.HasValue(context) \
            else None
        while True:        # until neither lane can go on (an "after" may free the other)
            before = tuple(lane.index for lane in s.lanes) + \
                tuple(lane.motion is not None for lane in s.lanes)
            for k in range(2):
                s = self._advance_lane(s, k, t, holds, poses)
            missed = [(t, lane.step.object_id, arm, offset) for arm, lane in zip(ARMS, s.lanes)
                      if lane.step is not None and lane.step.kind == "grasp"
                      and (offset := self._off_fingers(lane.step, poses)) is not None]
            if missed and not s.returning:
                s = self._abort(s, t, self._observe(context))
                s = replace(s, notes=s.notes + PlanNotes(missed=tuple(missed)))
            elif before == tuple(lane.index for lane in s.lanes) + \
                    tuple(lane.motion is not None for lane in s.lanes):
                return s

    def _off_fingers(self, step: Step, poses) -> float | None:
        """How far the object of the grasp ``step`` lies from between the fingers of the
        arm at the step's pose (m; None: it is there, or its pose is not known)."""
        if poses is None or self._clearance is None:
            return None
        tcp = self._planner.tcp_pose(step.q, step.arm).translation()
        off = self._clearance.position(poses, step.object_id) - tcp
        if np.hypot(off[0], off[1]) <= GRASP_REACH and -GRASP_DEPTH <= off[2] <= 0.0:
            return None
        return float(np.linalg.norm(off))

    def _advance_lane(self, s: ControllerState, k: int, t: float, holds=(),
                      poses=None) -> ControllerState:
        """Arm k's lane as far as it can go at t; ``holds``: what the tracker sees in the
        person's hands; ``poses``: the station's body poses (a grasp waits for an object
        that is not between the fingers: ``_advance`` aborts)."""
        arm = ARMS[k]
        while not s.lanes[k].done:
            lane = s.lanes[k]
            step = lane.step
            if step.kind == "after":
                if s.lanes[1 - k].index < step.until:
                    return s
                lane = replace(lane, index=lane.index + 1)
            elif step.kind == "move" and lane.motion is None and self._taken_early(lane, holds):
                lane = replace(lane, index=lane.index + 1)
            elif step.kind == "move":
                if lane.motion is None:
                    other = s.lanes[1 - k]
                    situation = (other.index, other.motion is not None, s.held)
                    if lane.retry and (t < lane.retry[0] or (
                            other.motion is None and lane.retry[1] == situation)):
                        return s          # refused, and nothing has changed since
                    if self._in_the_way_of_assembling(s, lane, holds) or \
                            self._hand_not_ready(s, lane, t, holds):
                        return s
                    motion = self._motion(s.q, k, step)
                    if not self._apart(s, k, motion, step):
                        s = self._set_lane(s, k, replace(
                            lane, blocked_since=t if lane.blocked_since is None else lane.blocked_since,
                            retry=(t + ARMS_RETRY, situation)))
                        return self._tuck_other(s, k)
                    if lane.blocked_since is not None:
                        s = replace(s, waits=s.waits + ((lane.blocked_since, arm,
                                                         round(t - lane.blocked_since, 3)),))
                    if step.starts:
                        s = replace(s, targets=_with(s.targets, k, step.starts),
                                    notes=s.notes + PlanNotes(started=((t, step.starts, arm),)))
                    s = replace(s, fingers=_with(s.fingers, k, step.fingers))
                    lane = replace(lane, motion=motion, progress=0.0, blocked_since=None, retry=())
                if lane.progress < lane.motion.duration:
                    return self._set_lane(s, k, lane)
                q = s.q.copy()
                q[self._arm_q[k]] = step.q[self._arm_q[k]]
                s = replace(s, q=q)
                lane = replace(lane, motion=None, index=lane.index + 1)
            elif step.kind == "grasp":
                if self._off_fingers(step, poses) is not None:
                    return s
                s = replace(s, held=_with(s.held, k, step.object_id),
                            fingers=_with(s.fingers, k, step.fingers))
                lane = replace(lane, index=lane.index + 1)
            elif step.kind == "offer":
                s = replace(s, offers=_with(s.offers, k, Offer(step.object_id, step.back, at=t)))
                lane = replace(lane, index=lane.index + 1)
            elif step.kind == "wait_released":
                if s.offers[k] is not None:
                    return s
                lane = replace(lane, index=lane.index + 1)
            elif step.kind == "release":
                s = replace(s, held=_with(s.held, k, None), fingers=_with(s.fingers, k, FINGERS_OPEN),
                            targets=_with(s.targets, k, None))
                lane = replace(lane, index=lane.index + 1)
            s = self._set_lane(s, k, lane)
        return s

    @staticmethod
    def _in_the_way_of_assembling(s: ControllerState, lane: Lane, holds) -> bool:
        """The lane's next move takes the step's part or fastener into its handover pose
        while an object of a step before is still to be put on: held out by the other arm
        or in the person's hand. The arm waits where it is, at the staging pose, until the
        person has let go of it: held out, it stood where the hand putting that object on
        passed, and the person, having waited for it to go, went through it (Table III
        runs: the forearm 5 mm into the fastener on its way to the cell behind the handover
        pose; with the step fetched ahead, 1.3 mm into the fastener of the step under way,
        carried from that pose to its part). The part waits for anything else in the hands
        or grippers (a fastener whose part was just placed, which this step was planned
        on); the fastener only for the part and fastener planned before it: the tracker
        also sees a fastener already on its part as held while a still palm is near it."""
        following = lane.offer_next
        if following is None or following.object_id not in (s.part, s.tool):
            return False
        to_go_on = [o for o in holds + s.held if o is not None and o not in (s.part, s.tool)]
        if following.object_id == s.part:
            return bool(to_go_on)
        return any(o in s.before for o in to_go_on)

    @staticmethod
    def _taken_early(lane: Lane, holds) -> bool:
        """The lane's next move takes an object into its handover pose that the person
        already holds: taken from the staging pose, where the arm waited. The arm does not
        move into the pose, where the hand is; it lets go where it is."""
        following = lane.offer_next
        return following is not None and following.object_id in holds

    def _hand_not_ready(self, s: ControllerState, lane: Lane, t: float, holds) -> bool:
        """The lane's next move takes an object into its handover pose while the hand that
        is to take it, empty, is not back at rest (within HAND_AT_REST of where it rests,
        still for HAND_SETTLED_S). The arm waits where it is, at the staging pose: with the
        step fetched ahead, the hand, going home from a cell next to the handover pose,
        paused over the cell while the other hand went home, then went through the forearm
        (a Table III run: 10 mm into it). A hand holding something places it first and
        looks for the arms before it does; waiting for it at the staging pose, the arm
        stood in its way and each waited for the other."""
        following = lane.offer_next
        if following is None or not following.hand or not s.palm_still:
            return False
        k = ("left", "right").index(following.hand)
        if len(holds) == 2 and holds[k] is not None:
            return False
        palm, since = s.palm_still[k]
        away = self._hand_rests is not None and \
            float(np.linalg.norm(palm - self._hand_rests[k])) > HAND_AT_REST
        return away or t - since < HAND_SETTLED_S

    def _tuck_other(self, s: ControllerState, k: int) -> ControllerState:
        """Arm k's move is held back by the other arm, which stands where it is, empty, and
        will not go on before arm k does (its lane done, waiting for arm k's, or its own
        next move held back by arm k): that would never end, so the other arm tucks back
        into the synchronisation pose, fingers closed, and returns to where it stood
        before its lane goes on. (Each arm's plan sees the other where it stood when the
        plan was made: both arms leave the synchronisation pose for their ready poses,
        over the stack's outer columns, and an arm picking from the other's side would
        then wait for ever.)"""
        j, other = 1 - k, s.lanes[1 - k]
        waiting = other.done or other.step.kind == "after" or (
            other.step.kind == "move" and other.blocked_since is not None)
        q = s.q.copy()
        tucked = self._planner.with_arm_at_sync(q, ARMS[j])
        if other.motion is not None or not waiting or s.held[j] is not None or \
                s.offers[j] is not None or np.allclose(tucked[self._arm_q[j]], q[self._arm_q[j]],
                                                       atol=0.02):
            return s
        tuck = Step("move", ARMS[j], tucked, fingers=FINGERS_CLOSED)
        back = () if other.done else (Step("move", ARMS[j], q, fingers=FINGERS_OPEN),)
        at = other.index
        if other.done or other.step.kind == "after":      # tuck, wait there, come back
            steps = other.steps[:at] + (tuck,) + other.steps[at:at + 1] + back + other.steps[at + 1:]
        else:                                            # tuck, come back when clear
            steps = other.steps[:at] + (tuck,) + back + other.steps[at:]
        # the other lane's waits for this one count its steps: shift those past the insertion
        mine = tuple(replace(step, until=step.until + 1 + len(back))
                     if step.kind == "after" and step.until > at else step
                     for step in s.lanes[k].steps)
        s = self._set_lane(s, j, replace(other, steps=steps, blocked_since=None, retry=()))
        return self._set_lane(s, k, replace(s.lanes[k], steps=mine))

    @staticmethod
    def _set_lane(s: ControllerState, k: int, lane: Lane) -> ControllerState:
        return replace(s, lanes=_with(s.lanes, k, lane))

    def _motion(self, q: np.ndarray, k: int, step: Step) -> ArmMotion:
        """Arm k's move of ``step`` from q. Only its own joints are to be read from it: the
        others stand at zero, as its timing does not depend on them, so that the Retimer
        times each move of an arm once however the other arm and the fingers stand."""
        mine = self._arm_q[k]

        def own(target):
            out = np.zeros_like(q)
            out[mine] = target[mine]
            return out
        return self._retimer.motion(own(q), own(step.q), via=tuple(own(p) for p in step.via),
                                    smooth=step.line)

    def _apart(self, s: ControllerState, k: int, motion: ArmMotion, step: Step) -> bool:
        """Arm k's ``motion`` keeps MIN_CLEARANCE from the other arm at every instant,
        with the other arm where its own motion (if any) has it at the same instants."""
        if self._clearance is None:
            return True
        other = s.lanes[1 - k]
        instants = np.append(np.arange(0.0, motion.duration, ARMS_CHECK_STEP), motion.duration)
        end = max(motion.duration, other.motion.duration - other.progress if other.motion else 0.0)
        if other.motion is not None and end > motion.duration:
            instants = np.append(instants, np.arange(motion.duration, end, ARMS_CHECK_STEP))
        qs = []
        for tau in instants:
            q = s.q.copy()
            q[self._arm_q[k]] = motion.sample_at(tau)[0][self._arm_q[k]]
            if other.motion is not None:
                q[self._arm_q[1 - k]] = other.motion.sample_at(other.progress + tau)[0][self._arm_q[1 - k]]
            q[self._finger_q[k]] = step.fingers
            q[self._finger_q[1 - k]] = s.fingers[1 - k]
            qs.append(q)
        return self._clearance.arms_apart(qs, s.held).distance >= MIN_CLEARANCE
