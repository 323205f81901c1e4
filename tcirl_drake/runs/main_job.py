"""The main job: one scenario from teaching to the collaboration's report.

``run_scenario`` runs it in simulation (teaching, learning from the written logs,
extension, collaboration, each in Drake) or scripted (no physics, seconds), and writes the
demonstration logs, the plots and, with Meshcat, the replay into the output folder.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tcirl_drake.learning.constraints import ConstraintError
from tcirl_drake.learning.demo_log import DemoLogError, read_demonstration_logs
from tcirl_drake.learning.maxent_irl import IrlError
from tcirl_drake.learning.mdp import MdpTooLarge
from tcirl_drake.learning.maxent_irl import IrlSettings
from tcirl_drake.learning.model import (ExtendedTaskModel, LearningSettings, TaskModel,
                                        extend_task_model, learn_task_model)
from tcirl_drake.runs.plots import plot_plan, plot_timeline
from tcirl_drake.task.grid import GridError
from tcirl_drake.task.rules import RuleError
from tcirl_drake.task.stock import StockError
from tcirl_drake.task.style import StyleError
from tcirl_drake.workcell.scenario import Scenario, ScenarioError

# The mistakes a user can make (a bad scenario or log, an impossible grid, demonstrations
# that teach nothing): each ends a run in one sentence, never a traceback.
USER_ERRORS = (ScenarioError, DemoLogError, ConstraintError, IrlError, GridError, MdpTooLarge,
               StyleError, RuleError, StockError)


def broke_off(reason: str | None) -> bool:
    """The simulation itself failed or stalled (not a clean end such as an empty stock)."""
    return bool(reason) and reason.startswith(("the simulation failed", "the simulation stalled"))
from tcirl_drake.runs.scripted_run import CollaborationRecord


@dataclass
class RunResult:
    model: TaskModel
    extended: ExtendedTaskModel
    record: CollaborationRecord
    log_paths: list[Path]
    timing: dict[str, Any]
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)    # what the arms could not do, in words
    safety: list | None = None    # the safety monitor's violations (None: not simulated)


def run_scenario(scenario: Scenario, out: Path, scripted: bool = False,
                 meshcat: bool = True, plots: bool = True, client=None) -> RunResult:
    """One run; ``plots=False`` leaves out plan.png (a sweep of a thousand scripted runs
    would spend most of its time drawing them). With a Dask ``client`` the simulated
    demonstrations and the person alone run as tasks on its cluster: the demonstrations
    side by side, the person alone beside the collaboration on a cluster elsewhere and
    after it on one of this machine (LocalCluster); without one, one after the other in
    this process (as in a sweep's worker, whose cluster is busy with other runs)."""
    out.mkdir(parents=True, exist_ok=True)
    if scripted:
        result = RunResult(*_run_scripted(scenario, out))
    else:
        result = RunResult(*_run_simulated(scenario, out, meshcat, client))
    if plots and result.record.initial:
        result.files.insert(0, plot_plan(result.extended, list(result.record.initial),
                                         out / "plan.png"))
    return result


def learning_settings(scenario: Scenario) -> LearningSettings:
    le = scenario.learning
    return LearningSettings(le.p_he, le.gamma, le.planner,
                            IrlSettings(le.irl_l2, le.irl_tolerance, le.irl_max_iterations),
                            le.learn_online)


def scripted_run(scenario: Scenario, out: Path | None):
    """The scenario's whole loop without physics (logs written to ``out`` unless None)."""
    from tcirl_drake.learning.scripted import ScriptedPerson
    from tcirl_drake.runs.scripted_run import TrackerFaults, run_scripted

    teacher, worker = scenario.teaching.human, scenario.collaboration_human
    person = ScriptedPerson(teacher.style(), teacher.attribute_rules(), teacher.tool_hand,
                            error_rate=teacher.error_rate)
    collaborator = ScriptedPerson(worker.style(), worker.attribute_rules(), worker.tool_hand,
                                  deviation_rate=worker.deviation_rate)
    sensor = scenario.sensor
    tracker = TrackerFaults(sensor.rate_hz, sensor.dropout_rate, sensor.misidentification_rate)
    workcell = scenario.workcell
    catalogue = workcell.catalogue()
    return run_scripted(person, scenario.teaching.grid.grid(), scenario.collaboration.grid.grid(),
                        catalogue, workcell.stack_placement().stock(catalogue), workcell.arm_homes(),
                        scenario.teaching.demonstrations, learning_settings(scenario),
                        scenario.collaboration.human_first_placements, out, tracker,
                        scenario.random_seed, collaborator)


def _run_scripted(scenario: Scenario, out: Path):
    print("Teaching phase: scripted demonstrations (no physics) with the scenario's tracker faults")
    started = time.perf_counter()
    run = scripted_run(scenario, out)
    for path in run.log_paths:
        print(f"  wrote {path}")
    timing = {"scripted run": f"{time.perf_counter() - started:.3f} s wall"}
    return run.model, run.extended, run.record, run.log_paths, timing, []


class _InThisProcess:
    """A simulation run in this process when its result is first asked for: what a Dask
    future is for the run without a client."""

    def __init__(self, function, *args):
        self._call = (function, args)
        self._result = None

    def result(self):
        if self._call is not None:
            function, args = self._call
            self._result, self._call = function(*args), None
        return self._result


def _start(client, function, *args, priority: int = 0):
    if client is None:
        return _InThisProcess(function, *args)
    return client.submit(function, *args, pure=False, priority=priority)


def _report(done, say, timing):
    """A simulation that came back (simulated_run.Simulated): its progress lines printed,
    its time added to the phase's ``timing``."""
    for line in done.lines:
        say(line)
    timing.add(done.timing)
    return done


def _write_demonstrations(demonstrations, out: Path, say) -> tuple[list[Path], object]:
    """Each demonstration's log written to ``out`` as its simulation comes back, with its
    progress lines; (the paths, their PhaseTiming). A demonstration that ended in a user's
    mistake is raised once the others' logs are written."""
    from tcirl_drake.learning.demo_log import write_demonstration_log
    from tcirl_drake.runs.simulated_run import PhaseTiming

    timing, paths, problem = PhaseTiming(), [], None
    for k, demonstration in enumerate(demonstrations):
        try:
            done = demonstration.result()
        except USER_ERRORS as e:
            problem = problem or e
            continue
        _report(done, say, timing)
        log = done.value
        paths.append(write_demonstration_log(log, out / f"demonstration_{k + 1}.jsonl"))
        say(f"demonstration {k + 1}: {len(log.placements)} placements "
            f"({', '.join(map(str, log.placement_sequence))}), {len(log.samples)} "
            f"tracker frames -> {paths[-1]}")
    if problem is not None:
        raise problem
    return paths, timing


def _run_simulated(scenario: Scenario, out: Path, with_meshcat: bool, client=None):
    from tcirl_drake.runs.simulated_run import (PhaseTiming, simulate_alone, simulate_collaboration,
                                                simulate_demonstration)

    catalogue = scenario.workcell.catalogue()
    meshcat = None
    if with_meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams
        from tcirl_drake.workcell.station import frame_workcell
        meshcat = Meshcat(MeshcatParams(host="localhost"))
        frame_workcell(meshcat)
        print(f"Meshcat (collaboration phase, live): {meshcat.web_url()}")
    say = lambda text: print(text, flush=True)  # noqa: E731
    n = scenario.teaching.demonstrations
    say(f"Teaching phase (simulated, {n} demonstration(s) "
        f"{'one after the other' if client is None else 'on the Dask cluster'}):")
    demonstrations = [_start(client, simulate_demonstration, scenario, k, priority=1)
                      for k in range(n)]
    # On a cluster of this machine the person alone waits for the collaboration: beside it,
    # each simulation ran a quarter slower on the two cores, and the collaboration is the
    # one being watched. A cluster elsewhere runs it beside the collaboration.
    beside = client is not None and client.cluster is None
    compare = scenario.collaboration.compare_alone
    alone = _start(client, simulate_alone, scenario) if compare and beside else None
    paths, teaching = _write_demonstrations(demonstrations, out, say)
    started = time.perf_counter()
    logs = read_demonstration_logs(paths)   # learn from the files, as a user's logs would be
    model = learn_task_model(logs, learning_settings(scenario), catalogue.part_kinds)
    extended = extend_task_model(model, scenario.collaboration.grid.grid())
    learn_s = time.perf_counter() - started
    say(f"Learned and extended in {learn_s * 1e3:.0f} ms")
    say("Collaboration phase (simulated):")
    collaboration = PhaseTiming()
    record, workcell = simulate_collaboration(scenario, extended, say, collaboration, meshcat)
    if compare and alone is None:
        alone = _start(client, simulate_alone, scenario)
    where_alone = None if client is None else \
        f"on the Dask cluster, {'beside' if beside else 'after'} the collaboration"
    if alone is not None:
        say("The same person alone (simulated, no robot" + (f", {where_alone}" if where_alone else "") + "):")
        alone_timing = PhaseTiming()
        record.alone = _report(alone.result(), say, alone_timing).value
    notes = [f"could not deliver {object_id}: {reason}"
             for object_id, arm, reason in workcell.arm_notes().failures]
    notes.append(arm_paths_text(workcell.arm_notes(), workcell.arm_waits(), workcell.arm_aheads(),
                                workcell.arm_stops(), workcell.arm_declines()))  # printed with the report
    files = [_timeline(workcell, out / "timeline.png", f"collaboration on {extended.grid}",
                       record.fluency.waiting if record.fluency else ())]
    if meshcat is not None:
        replay = out / scenario.visualization.replay_file
        replay.write_text(meshcat.StaticHtml())
        files.append(replay)
    where = {} if client is None else {
        "teaching": f" (the {n} simulations' own, side by side on the Dask cluster)",
        "alone": f" ({where_alone})"}
    timing = {phase: f"{t.wall_s:.1f} s wall, {t.simulated_s:.1f} s simulated, real-time factor "
                     f"{t.real_time_factor:.2f}{where.get(phase, '')}"
              for phase, t in (("teaching", teaching), ("collaboration", collaboration))
              + ((("alone", alone_timing),) if alone is not None else ())}
    timing["learning"] = f"{learn_s * 1e3:.0f} ms"
    return model, extended, record, paths, timing, files, notes, list(workcell.violations())


def arm_paths_text(notes, waits=(), aheads=(), stops=(), declines=()) -> str:
    """What the path check did in words (moves re-routed, and any it could not clear), how
    long the arms held moves back to keep apart, the steps fetched ahead, the stops for
    what the person held, the objects held out that the person did not take, and the
    grasps given up because the object had moved since the plan."""
    from tcirl_drake.systems.planning_model import MIN_CLEARANCE
    held = sum(1 for *_, ok in aheads if ok)
    text = (f"arm paths: {len(notes.detours)} moves re-routed to keep "
            f"{MIN_CLEARANCE * 1e3:.0f} mm from objects and the other arm; "
            f"{len(waits)} moves held back {sum(w for _, _, w in waits):.1f} s in all to keep "
            f"the arms apart while both moved; {len(aheads)} steps fetched ahead, "
            f"{held} as predicted, {len(aheads) - held} not; {len(stops)} stops "
            f"{sum(w for *_, w in stops):.1f} s in all for the person's hands and what they held; "
            f"{len(declines)} objects held out and not taken, put back"
            + "".join(f" ({object_id} at {t:.1f} s)" for t, object_id in declines))
    for t, object_id, arm, offset in notes.missed:
        text += (f"; at {t:.1f} s {object_id} was not between the {arm} gripper's fingers "
                 f"({offset * 1e3:.0f} mm from them: moved since the plan), the arms put "
                 "back what they held and planned afresh")
    for t, arm, doing, near, distance, start, end in notes.tight:
        text += (f"; at {t:.1f} s the {arm} arm {doing} from {_xyz(start)} to {_xyz(end)} m "
                 f"passes {distance * 1e3:.0f} mm from {near} (no clear way found)")
    return text


def _xyz(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in p) + ")"


def _timeline(workcell, path: Path, title: str, waiting=()) -> Path:
    estimator = workcell.estimator
    placements = estimator.GetOutputPort("placements").Eval(estimator.GetMyContextFromRoot(workcell.context))
    return plot_timeline(workcell.tracker_samples(), placements, workcell.arm_notes().started,
                         workcell.handovers, path, title, waiting)
