"""How far the learned model can be trusted when the input is bad: one scripted run of the
paper's case under given faults, judged against what the person really meant.

Used by ``benchmarks/robustness.py`` (the tables of docs/robustness.md) and by the tests,
so both judge a run the same way. Scripted runs model the tracker's faults on the frames
it reports (dropped frames, a wrong object in a hand); position noise does not reach the
learning layer, which reads only what each hand holds, and is exercised by the Drake
sensor's own tests.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from tcirl_drake.learning.model import LearningSettings, extend_task_model
from tcirl_drake.learning.scripted import ScriptedPerson
from tcirl_drake.runs.scripted_run import ScriptedRun, TrackerFaults, run_scripted
from tcirl_drake.task import AssemblyGrid, WorkingStyle, paper_catalogue
from tcirl_drake.task.layout import DEFAULT_ARM_HOMES, StackPlacement
from tcirl_drake.task.rules import paper_rules

PAPER_PERSON = ScriptedPerson(WorkingStyle("rows", "near_to_far", "right_to_left"), paper_rules(),
                              tool_hand="left")
TABLE_1_PLAN = [9, 8, 7, 6, 5, 4, 3, 2, 1, 0]   # Table I's predictions after 11, 10


@dataclass
class Verdict:
    c_obj: bool          # every part kind -> the fastener of its shape
    c_loc: bool          # red in the upper half, blue in the lower, nothing else required
    c_hand: bool         # part to the right hand, fastener to the left, for every kind
    order: bool          # the plan after 11, 10 is Table I's
    uncertain: int       # constraints the run reported as uncertain / unknown
    correct: int         # Table III: correct predictions + picks + handovers ...
    total: int           # ... out of

    @property
    def constraints(self) -> bool:
        return self.c_obj and self.c_loc and self.c_hand

    @property
    def accuracy(self) -> float:
        return self.correct / self.total if self.total else float("nan")


def paper_run(seed: int, dropout: float = 0.0, misidentification: float = 0.0,
              error_rate: float = 0.0, p_he: float = 0.2, deviation_rate: float = 0.0,
              collab_grid: AssemblyGrid = AssemblyGrid(4, 3)) -> ScriptedRun:
    catalogue = paper_catalogue()
    person = replace(PAPER_PERSON, error_rate=error_rate)
    worker = replace(PAPER_PERSON, deviation_rate=deviation_rate)
    return run_scripted(person, AssemblyGrid(2, 2), collab_grid, catalogue,
                        StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES,
                        settings=LearningSettings(p_he=p_he),
                        tracker=TrackerFaults(100.0, dropout, misidentification), seed=seed,
                        collaborator=worker)


def judge(run: ScriptedRun) -> Verdict:
    """The paper's case judged against what its person meant (Sec. V-B)."""
    return judge_model(run.model, PAPER_PERSON, AssemblyGrid(4, 3), 2, run.record.counts())


def judge_model(model, person: ScriptedPerson, grid: AssemblyGrid, first: int,
                counts: dict[str, tuple[int, int]]) -> Verdict:
    """A learned model against the intent of the ``person`` who taught it: every part kind
    gets the fastener that fits it, each demonstrated location the attributes the person's
    rules require there, every pair the person's hands, and on ``grid``, after the
    person's own ``first`` placements, the plan is the rest of the person's order."""
    c_obj = not model.c_obj.unknown and all(
        (tool := model.c_obj.tool_for(kind)) is not None and person.fits(kind, tool)
        for kind in model.c_obj.part_kinds)
    demo = model.demo_grid
    c_loc = model.c_loc.required == [person.rules.required(demo, k) for k in range(demo.n)]
    c_hand = all(model.c_hand.hands_for(kind, model.c_obj.tool_for(kind))
                 == (person.part_hand, person.tool_hand)
                 for kind in model.c_obj.part_kinds if model.c_obj.tool_for(kind) is not None)
    order = person.style.placement_order(grid)
    plan = extend_task_model(model, grid).planner.rollout(order[:first])
    return Verdict(c_obj, c_loc, c_hand, plan == order[first:],
                   len(model.c_loc.uncertain) + len(model.c_obj.unknown) + len(model.c_hand.uncertain),
                   sum(c for c, _ in counts.values()), sum(t for _, t in counts.values()))
