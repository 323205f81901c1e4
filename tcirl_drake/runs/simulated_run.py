"""The main job in simulation: teach, learn, extend, collaborate.

1. Teaching: for each demonstration a fresh workcell; the simulated person fills the small
   grid in their style while the robot stands by; the hand-tracking sensor's samples and
   the estimator's placements become a demonstration log, which the main job writes to
   the output folder.
2. Learning from those logs only (never from the scenario's ground truth), and extension
   to the collaboration grid without retraining.
3. Collaboration: a fresh workcell with the policy; the person makes their first
   placements, then the robot assists step by step until the grid is full, the stock
   cannot serve the next step, or the time limit is reached.
4. The same person alone on the collaboration's task, to measure the assistance against.

The demonstrations and the person alone depend on nothing but the scenario, so each can
run in a process of its own (``Simulated`` is what comes back); the collaboration runs in
the caller's process, which holds Meshcat.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from tcirl_drake.learning.assistance import Assistance, NoAssistance
from tcirl_drake.learning.demo_log import DemonstrationLog
from tcirl_drake.learning.model import END, ExtendedTaskModel
from tcirl_drake.learning.online import belief_changes
from tcirl_drake.runs.fluency import Fluency, StepFluency, lower_bound_s, measure_fluency
from tcirl_drake.systems.delivery_planner import handover_point
from tcirl_drake.learning.scripted import same_shape_tool
from tcirl_drake.viewer.prediction_marker import PredictionMarker
from tcirl_drake.workcell.scenario import Scenario
from tcirl_drake.runs.scripted_run import AssistStep, CollaborationRecord
from tcirl_drake.workcell.simulation import Workcell, build_workcell, run

SECONDS_PER_PLACEMENT = 45.0      # simulated-time budget per placement before giving up
STALL_S = 20.0                    # person and arms both idle this long, nothing placed: stop
NO_PROGRESS_S = 90.0              # no placement this long, whatever they do: stop (the longest
                                  # gap between placements in the Table III runs is 42 s)


@dataclass
class PhaseTiming:
    wall_s: float = 0.0
    simulated_s: float = 0.0

    def add(self, timing: dict) -> None:
        self.wall_s += timing["wall_s"]
        self.simulated_s += timing["simulated_s"]

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s else float("nan")


def _human_done(workcell: Workcell, n: int) -> bool:
    context = workcell.human.GetMyContextFromRoot(workcell.context)
    return len(workcell.task_state().placed) >= n and workcell.human.idle(context)


@dataclass
class Simulated:
    """What one simulation sends back from the process it ran in (a Dask worker or this
    one): its result, its timing (``run``'s wall_s and simulated_s) and the progress
    lines it would have printed, for the caller to print."""
    value: object
    timing: dict
    lines: list[str] = field(default_factory=list)


def simulate_demonstration(scenario: Scenario, k: int) -> Simulated:
    """Demonstration ``k`` (from 0) on a fresh workcell: the simulated person fills the
    teaching grid while the robot stands by; the value is its DemonstrationLog (what the
    tracker and the estimator saw, kept up to the failure if the simulation failed)."""
    grid = scenario.teaching.grid.grid()
    label = f"demonstration {k + 1}"
    lines: list[str] = []
    workcell = build_workcell(scenario, grid, scenario.teaching.human, fetch_all=True, variety=k)
    result = run(workcell, lambda w: _human_done(w, grid.n), grid.n * SECONDS_PER_PLACEMENT,
                 progress=_placement_progress(lines.append, label, grid.n))
    if result["failed"]:
        lines.append(f"{label}: {result['failed']}; its log keeps what was recorded until then")
    placements = list(workcell.estimator.GetOutputPort("placements").Eval(
        workcell.estimator.GetMyContextFromRoot(workcell.context)))
    log = DemonstrationLog(grid, scenario.sensor.rate_hz, scenario.workcell.catalogue(),
                           workcell.tracker_samples(), placements,
                           source=f"simulated demonstration {k + 1}")
    return Simulated(log, result, lines)


def _placement_progress(progress, label: str, total: int):
    seen = {"placed": -1}

    def report(workcell: Workcell) -> None:
        placed = len(workcell.task_state().placed)
        if placed != seen["placed"]:
            seen["placed"] = placed
            progress(f"  {label}: t = {workcell.context.get_time():6.1f} s simulated, "
                     f"placement {placed} of {total}")
    return report


@dataclass
class _Observer:
    """Builds Table I rows while the collaboration runs: one row per state the robot
    assisted from, closed when the person's next placement is observed. A row's assistance
    is the policy's until the arms take it up: the person may set a step's part down while
    the arms still deliver its fastener, and the policy's choice for the new state can
    change before the arms are free (the stock, the hands seen), so the first one is not
    necessarily what was delivered."""

    workcell: Workcell
    record: CollaborationRecord
    marker: PredictionMarker | None = None
    open_step: AssistStep | None = None
    commands: dict = field(default_factory=dict)

    def __call__(self, workcell: Workcell) -> None:
        policy = workcell.policy
        command = policy.GetOutputPort("command").Eval(policy.GetMyContextFromRoot(workcell.context))
        placed = workcell.task_state().placed
        t = workcell.context.get_time()
        if self.open_step is not None and len(placed) > len(self.open_step.placed_before):
            self._close(placed)
            if self.marker is not None:
                self.marker.hide(t)
        step = self.open_step
        if step is not None and command.placed == step.placed_before == placed and \
                command.prediction == step.predicted and not self._taken_up(workcell, placed):
            step.outcome = command.outcome
        if command.prediction is not None and command.placed == placed and \
                placed not in self.commands:
            self.commands[placed] = command
            if command.prediction != END:
                self.open_step = AssistStep(placed, command.prediction, None, command.outcome,
                                            predicted_at_s=t)
                self.record.steps.append(self.open_step)
                if self.marker is not None:
                    self.marker.show(command.prediction, t)
            if isinstance(command.outcome, NoAssistance):
                self.record.stopped_reason = command.outcome.reason + self._strays(workcell)

    @staticmethod
    def _taken_up(workcell: Workcell, placed) -> bool:
        controller = workcell.controller
        return controller.planned_for(controller.GetMyContextFromRoot(workcell.context)) == placed

    @staticmethod
    def _strays(workcell: Workcell) -> str:
        policy = workcell.policy
        poses = policy.GetInputPort("body_poses").Eval(policy.GetMyContextFromRoot(workcell.context))
        strays = policy.strays(poses, workcell.task_state(), {o for _, o in workcell.held})
        if not strays:
            return ""
        return " (off the stack but neither placed nor held: " + ", ".join(
            f"{o} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m" for o, p in strays) + ")"

    def _close(self, placed) -> None:
        step = self.open_step
        step.wanted = placed[len(step.placed_before)]
        self._score(step)
        self.open_step = None

    def score_again(self) -> None:
        """Score every closed step with all the handovers of the run: a step closes when
        its part is placed, and the person may take its fastener after that."""
        for step in self.record.steps:
            if step.wanted is not None:
                self._score(step)

    def _score(self, step: AssistStep) -> None:
        parts = dict(self.workcell.task_state().parts)
        if isinstance(step.outcome, Assistance):
            offered = step.outcome
            handed = {o: g for _, o, g in self.workcell.handovers}
            person = self.workcell.human
            part_taken = offered.part.object_id in handed
            step.part_correct = part_taken and parts.get(step.wanted) == offered.part.object_id
            step.tool_correct = offered.tool.object_id in handed and same_shape_tool(
                offered.part.kind, offered.tool.kind)
            step.part_hand_correct = handed.get(offered.part.object_id) == f"human_{person.part_hand}"
            step.tool_hand_correct = handed.get(offered.tool.object_id) == f"human_{person.tool_hand}"


@dataclass
class _StallWatch:
    placed: tuple = ()              # what was placed, and since when
    placed_since: float = 0.0
    key: tuple | None = None        # (placed, everyone idle), and since when
    since: float = 0.0
    stalled: bool = False


def _watch_for_stall(w: Workcell, record: CollaborationRecord, mark: _StallWatch) -> None:
    """Person and arms idle for STALL_S with nothing new placed is a dead end (e.g. a part
    the person put down that the assembly state does not count), and so is no placement
    for NO_PROGRESS_S whatever they are doing (e.g. an object held out that the person
    never takes): say so and stop, rather than wait for the time limit."""
    t = w.context.get_time()
    person = w.human.GetMyContextFromRoot(w.context)
    arms = w.controller.GetMyContextFromRoot(w.context)
    idle = w.human.idle(person) and w.controller.idle(arms)
    placed = w.task_state().placed
    if placed != mark.placed:
        mark.placed, mark.placed_since = placed, t
    elif t - mark.placed_since >= NO_PROGRESS_S and record.stopped_reason is None:
        record.stopped_reason = (
            f"the simulation stalled: no placement for {NO_PROGRESS_S:.0f} s simulated with "
            f"{len(placed)} of {record.grid.n} placed ({w.controller.doing(arms)}; "
            f"{w.human.doing(person)})")
        mark.stalled = True
        return
    key = (placed, idle)
    if key != mark.key or not idle:
        mark.key, mark.since = key, t
        return
    if t - mark.since < STALL_S or record.stopped_reason is not None:
        return
    grid = record.grid
    unseen = [k for k in w.human.placed_by_me(person) if k not in placed]
    record.stopped_reason = (
        f"the simulation stalled: nothing happened for {STALL_S:.0f} s simulated with "
        f"{len(placed)} of {grid.n} placed"
        + (f": the person placed at {', '.join(grid.label(k) for k in unseen)} but the assembly "
           f"state does not count it (the part is not resting in its cell)" if unseen else ""))


def simulate_alone(scenario: Scenario) -> Simulated:
    """The collaboration's person doing the collaboration's task alone (fetching every
    part and fastener from the stack, no robot), measured like the assisted steps: from
    the person's ``human_first_placements``-th placement on. The value is that Fluency,
    None when it did not get there."""
    grid = scenario.collaboration.grid.grid()
    first = scenario.collaboration.human_first_placements
    workcell = build_workcell(scenario, grid, scenario.collaboration_human, fetch_all=True)
    activity: list[tuple[float, bool]] = []
    lines: list[str] = []

    def watch(w: Workcell) -> None:
        report(w)
        activity.append((w.context.get_time(), w.human.active(w.human.GetMyContextFromRoot(w.context))))
    report = _placement_progress(lines.append, "alone", grid.n)
    result = run(workcell, lambda w: _human_done(w, grid.n), grid.n * SECONDS_PER_PLACEMENT,
                 chunk=0.05, progress=watch)
    if result["failed"]:
        lines.append(f"alone: {result['failed']}")
    return Simulated(_fluency(workcell, [(t, person, False) for t, person in activity], first),
                     result, lines)


def _fluency(workcell: Workcell, activity: list[tuple[float, bool, bool]],
             first: int) -> Fluency | None:
    """Fluency of the steps after the person's ``first`` placements, from (t, person
    active, robot active) samples; None when the run did not get that far."""
    events = workcell.estimator.GetOutputPort("placements").Eval(
        workcell.estimator.GetMyContextFromRoot(workcell.context))
    if len(events) < max(first, 1) or not activity:
        return None
    times, person, robot = zip(*activity)
    fluency = measure_fluency(times, person, robot, [(e.t, e.location) for e in events[first:]],
                              events[first - 1].t if first else 0.0)
    return fluency.with_bounds([_step_bound(workcell, k) for k in fluency.steps],
                               [_step_delivery(workcell, k) for k in fluency.steps])


def _step_delivery(workcell: Workcell, step: StepFluency) -> str | None:
    """How the robot brought the step's objects: the last assistance planned for its
    location before the placement (None when none was)."""
    how = [words for t, location, words in workcell.arm_notes().steps
           if location == step.location and t < step.end_s]
    return how[-1] if how else None


def _step_bound(workcell: Workcell, step: StepFluency) -> float:
    """The step's lower bound (fluency.lower_bound_s): the person taking the part and
    fastener placed at the step's location from the handover poses and assembling them,
    beside each arm's lane of the last assistance planned for that location before the
    placement (none when the person fetched their own), less what of it fell before the
    step began (a plan made while the person was still at the step before)."""
    task = workcell.task_state()
    tool = dict(task.tools).get(step.location)
    part = dict(task.parts).get(step.location)
    human = workcell.human
    by = {o: arm for t, o, arm, _ in workcell.arm_notes().plans if t < step.end_s}
    person = human.take_and_assemble_s(step.location, part, tool, {
        human.part_hand: handover_point(human.part_hand, by.get(part)),
        human.tool_hand: handover_point(human.tool_hand, by.get(tool))}) if part and tool else 0.0
    planned = [(t, lanes) for t, location, *lanes in workcell.arm_fastest()
               if location == step.location and t < step.end_s]
    if not planned:
        return lower_bound_s(person)
    t, lanes = planned[-1]
    return lower_bound_s(person, lanes, early_s=max(0.0, step.start_s - t))


def simulate_collaboration(scenario: Scenario, extended: ExtendedTaskModel,
                           progress: Callable[[str], None], timing: PhaseTiming,
                           meshcat=None) -> tuple[CollaborationRecord, Workcell]:
    grid = extended.grid
    first = scenario.collaboration.human_first_placements
    workcell = build_workcell(scenario, grid, scenario.collaboration_human, model=extended,
                              human_first=first, meshcat=meshcat)
    record = CollaborationRecord(grid, ())
    marker = None
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=True)
        marker = PredictionMarker(meshcat, scenario.workcell.grid_placement(), grid)
    observer = _Observer(workcell, record, marker)
    report = _placement_progress(progress, "collaboration", grid.n)

    progress_mark = _StallWatch()

    activity: list[tuple[float, bool, bool]] = []    # (t, person active, robot active)

    def watch(w: Workcell) -> None:
        observer(w)
        report(w)
        _watch_for_stall(w, record, progress_mark)
        activity.append((w.context.get_time(), w.human.active(w.human.GetMyContextFromRoot(w.context)),
                         w.controller.active(w.controller.GetMyContextFromRoot(w.context))))

    def finished(w: Workcell) -> bool:
        return _human_done(w, grid.n) or progress_mark.stalled or \
            record.stopped_reason is not None and w.human.idle(
            w.human.GetMyContextFromRoot(w.context))

    result = run(workcell, finished, grid.n * SECONDS_PER_PLACEMENT, chunk=0.05, progress=watch)
    timing.add(result)
    observer.score_again()
    if result["failed"]:
        record.stopped_reason = result["failed"]
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    placed = workcell.task_state().placed
    record.initial = tuple(placed[:first])
    record.final_placed = tuple(placed)
    record.final_parts = dict(workcell.task_state().parts)
    objects = {item.id: item.info for item in workcell.station.stock}
    record.fluency = _fluency(workcell, activity, first)
    record.observations = workcell.policy.observations(workcell.task_state()) \
        if workcell.policy is not None else []
    record.belief_changes = extended.c_loc.tie_decisions(
        list(placed), {k: objects[o].kind for k, o in record.final_parts.items()}) + \
        belief_changes(extended.learner, record.observations)
    if len(placed) < grid.n and record.stopped_reason is None:
        record.stopped_reason = (f"the time limit of {grid.n * SECONDS_PER_PLACEMENT:.0f} s "
                                 f"simulated was reached with {len(placed)} of {grid.n} placed")
    return record, workcell
