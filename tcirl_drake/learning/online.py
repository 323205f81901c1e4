"""Learning from the person during the collaboration (beyond the paper).

The teaching demonstrations are what the robot knows first; every placement the person
makes in the collaboration is newer evidence about the same person. An ``Observation``
is one placement as the robot saw it: where, which part and fastener, and (when the
sensor says) which hand held each. ``OnlineLearner.belief(observations)`` is what the
robot believes after them, a pure function of what it saw, so a policy can ask again
from any state and gets the same answer:

- **Order.** MaxEnt IRL re-fitted on the teaching demonstrations (eq. 19, exact on the
  demonstration grid's MDP) plus this task's decisions so far, each scored as a MaxEnt
  choice among the locations free at that moment (``maxent_irl.TaskDecisions``: eq. 18
  with a one-step horizon, because the partition function over every way of finishing a
  large task is what cannot be built). Each decision of this task weighs
  ``ONLINE_DECISION_WEIGHT`` teaching decisions: 6, two 2 x 2 demonstrations' worth, so
  a person who works differently today is followed within their first line, and one who
  keeps the taught style only confirms it. The re-fit is followed once it has foreseen the person's
  last 5 placements better than the taught weights (``_refit_explains_better``; 5 and the
  two tests in it were chosen on ``benchmarks/online.py`` and the deviation rows of
  ``docs/robustness.md``). The new weights are planned with the receding-horizon
  planner (exact once few locations are free, 11 on 4 x 3 and 4 x 4), or by exact value
  iteration when the learning settings ask for ``exact``.
- **C_loc, C_obj, C_hand.** The collaboration so far counts as one more demonstration:
  eq. 13 is applied over N_D + 1 votes, the collaboration's vote being the value most of
  its observations show (the newest on a tie). Where a constraint the teaching set no
  longer passes, the collaboration's value takes its place: what the person does today.
  With three demonstrations and p_he = 0.2 one disagreeing collaboration is enough
  (3/4 = 0.75 is not above 0.8); with p_he = 0.4 it is not (0.75 > 0.6), as eq. 13 says.
  C_loc is voted per demonstrated location (the cluster of eq. 21), by the placements in
  the cells nearest to it; a cell whose tied clusters disagree decides its tie instead
  (``LocationConstraints.decided_by``). C_hand is a person's handedness, one vote per
  demonstration for all pairs, as in ``learn_hand_constraints``.

A refused offer is evidence through what the person placed instead: refused where it was
offered, the person's own part there votes against it; refused because the person went
elsewhere, it says nothing about the place it was offered for.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Hashable, Mapping, Sequence

import numpy as np

from tcirl_drake.learning.assistance import Assistance, NoAssistance, generate_assistance
from tcirl_drake.learning.constraints import (HandConstraints, LocationConstraints,
                                              ObjectConstraints)
from tcirl_drake.learning.extension import extend_location_constraints, nearest_clusters
from tcirl_drake.learning.features import FEATURE_NAMES
from tcirl_drake.learning.maxent_irl import TaskDecisions, TrainingSet
from tcirl_drake.learning.planning import value_iteration
from tcirl_drake.learning.receding_horizon import RecedingHorizonPlanner
from tcirl_drake.task.objects import PartKind, ToolKind
from tcirl_drake.task.stock import Stock

if TYPE_CHECKING:
    from tcirl_drake.learning.model import ExtendedTaskModel

ONLINE_DECISION_WEIGHT = 6.0
ORDER_WINDOW = 5   # how many of the person's latest placements judge the two orders
TOOL_LEFT = 1      # the C_hand sign of "fastener in the left hand, part in the right"


@dataclass(frozen=True)
class Observation:
    """One placement of the collaboration as the robot observed it."""

    location: int
    part: PartKind | None = None
    tool: ToolKind | None = None
    hands: tuple[str, str] | None = None    # (hand that held the part, the fastener)


def today_vote(values: Sequence[Hashable]) -> Hashable | None:
    """The value most of ``values`` (oldest first) show; the newest of them on a tie."""
    if not values:
        return None
    best = max(values.count(v) for v in values)
    return next(v for v in reversed(values) if values.count(v) == best)


def eq13_with_today(teaching: Sequence[Hashable], today: Hashable | None,
                    taught: Hashable | None, p_he: float) -> Hashable | None:
    """Eq. 13 over the teaching's votes and today's: a value more than 1 - p_he of them
    show; else, where the teaching had set a value, today's replaces it; else none."""
    if today is None:
        return taught
    votes = [*teaching, today]
    passing = [v for v in dict.fromkeys(votes) if votes.count(v) / len(votes) > 1.0 - p_he]
    if passing:
        return passing[0]          # at most one: p_he < 0.5
    return today if taught is not None else None


@dataclass
class Belief:
    """What the robot believes after the observations: the constraints and the plan."""

    c_loc: LocationConstraints          # on the task's grid, tied cells decided
    c_obj: ObjectConstraints
    c_hand: HandConstraints
    planner: object                     # ValueFunction or RecedingHorizonPlanner
    weights: np.ndarray
    # topic -> one sentence on how this belief differs from the taught one
    changes: dict[tuple, str] = field(default_factory=dict)
    taught_prediction: int | None = None     # the next location by the taught weights
    refitted_prediction: int | None = None   # ... by the weights re-fitted to this task
    refit_weights: np.ndarray | None = None  # those weights (None before two placements)

    def predict(self, placed: Sequence[int]) -> int:
        return self.planner.choose_after(placed)

    def assist(self, location: int, stock: Stock, arm_homes: Mapping[str, tuple],
               prefer=None) -> Assistance | NoAssistance:
        """Sec. IV-B for ``location`` (``prefer``: see ``generate_assistance``)."""
        return generate_assistance(location, self.c_loc, self.c_obj, self.c_hand, stock,
                                   arm_homes, prefer)


class OnlineLearner:
    def __init__(self, extended: "ExtendedTaskModel",
                 decision_weight: float = ONLINE_DECISION_WEIGHT):
        self._x = extended
        self._weight = decision_weight
        model = extended.model
        self._training = None
        # which demonstrated locations a placement in each cell votes for: its nearest
        # ones (a tied cell's clusters agree on every attribute unless it is ambiguous,
        # and then it decides its tie instead of voting)
        self._clusters = [[] if k in extended.c_loc.ambiguous else [int(c) for c in nearest]
                          for k, nearest in enumerate(nearest_clusters(model.c_loc.grid,
                                                                       extended.grid))]
        self._memo: dict[tuple, Belief] = {}

    def belief(self, observations: Sequence[Observation]) -> Belief:
        key = tuple(observations)
        if key not in self._memo:
            self._memo[key] = self._believe(key)
        return self._memo[key]

    def _believe(self, observations: tuple[Observation, ...]) -> Belief:
        x, model = self._x, self._x.model
        p_he = model.settings.p_he
        changes: dict[tuple, str] = {}
        c_obj, new_pairs = self._objects(observations, p_he, changes)
        c_hand = self._hands(observations, c_obj, new_pairs, p_he, changes)
        c_loc = self._locations(observations, p_he, changes)
        placed = [o.location for o in observations]
        planner, weights = x.planner, model.irl.weights
        full = len(placed) == x.grid.n
        taught = refitted = None if full or not placed else x.planner.choose_after(placed)
        refit_weights = None
        if model.settings.learn_online and len(placed) >= 2:
            refit_planner, refit_weights = self._order(placed)
            refitted = None if full else refit_planner.choose_after(placed)
            if self._refit_explains_better(observations):
                planner, weights = refit_planner, refit_weights
                if refitted != taught:
                    moved = np.argsort(-np.abs(weights - model.irl.weights))[:2]
                    label = x.grid.label
                    changes[("order",)] = (
                        f"the robot follows the order of this task's placements: next "
                        f"{label(refitted)} where the taught order says {label(taught)} "
                        "(weights " + ", ".join(
                            f"{FEATURE_NAMES[k]} {weights[k] - model.irl.weights[k]:+.1f}"
                            for k in moved) + ")")
        parts = {o.location: o.part for o in observations if o.part is not None}
        return Belief(c_loc.decided_by(parts) if parts else c_loc, c_obj, c_hand, planner,
                      weights, changes, taught, refitted, refit_weights)

    def _refit_explains_better(self, observations: tuple[Observation, ...]) -> bool:
        """Whether the re-fitted weights have foreseen the person's last ``ORDER_WINDOW``
        placements better than the taught ones: each placement judged by the weights
        re-fitted before it was made (prequential), by its one-step MaxEnt likelihood
        (the sum of the log-likelihoods is higher) and by the prediction (at least as many
        right). A person who works differently today is followed after one or two
        placements; one who strays at random is not, since a re-fit that took a stray
        step to heart makes the next steps less likely."""
        placed = [o.location for o in observations]
        recent = range(max(2, len(placed) - ORDER_WINDOW), len(placed))
        decisions = TaskDecisions(self._x.grid, placed)
        taught_ll = decisions.decision_log_likelihoods(self._x.model.irl.weights)
        score = hits = 0.0
        for k in recent:                       # decision k - 1 chose placed[k]
            before = self.belief(observations[:k])
            score += decisions.decision_log_likelihoods(before.refit_weights)[k - 1] - \
                taught_ll[k - 1]
            hits += (before.refitted_prediction == placed[k]) - (before.taught_prediction == placed[k])
        return score > 0 and hits >= 0

    def _order(self, placed: list[int]):
        x, model = self._x, self._x.model
        if self._training is None:
            self._training = TrainingSet(model.demo_grid, model.trajectories, model.settings.irl)
        fit = self._training.fit(TaskDecisions(x.grid, placed), self._weight,
                                 start=model.irl.weights)
        if model.settings.planner == "exact":
            return value_iteration(x.mdp, fit.weights, model.settings.gamma), fit.weights
        return RecedingHorizonPlanner(x.grid, fit.weights, model.settings.gamma), fit.weights

    def _objects(self, observations, p_he, changes) -> tuple[ObjectConstraints, list[PartKind]]:
        """C_obj, and the part kinds whose fastener this task changed."""
        c_obj = self._x.model.c_obj
        if not self._x.model.settings.learn_online:
            return c_obj, []
        used: dict[PartKind, list[ToolKind]] = {}
        for o in observations:
            if o.part is not None and o.tool is not None:
                used.setdefault(o.part, []).append(o.tool)
        inferred, unknown, changed = dict(c_obj.inferred), list(c_obj.unknown), []
        for kind, tools in used.items():
            taught = c_obj.tool_for(kind)
            now = eq13_with_today(c_obj.demonstration_tools.get(kind, []), today_vote(tools),
                                  taught, p_he)
            if now is not None and now != taught:
                inferred[kind] = (now, "the person's placements in this task")
                unknown = [k for k in unknown if k != kind]
                changed.append(kind)
                changes[("tool", kind)] = (f"{kind.name} goes with {now.name}, as the person "
                                           f"fastens it (taught: "
                                           f"{taught.name if taught else 'none known'})")
        if not changed:
            return c_obj, []
        return replace(c_obj, inferred=inferred, unknown=unknown), changed

    def _hands(self, observations, c_obj, new_pairs, p_he, changes) -> HandConstraints:
        c_hand = self._x.model.c_hand
        if not self._x.model.settings.learn_online:
            return c_hand
        signs = [TOOL_LEFT if o.hands[1] == "left" else -TOOL_LEFT
                 for o in observations if o.hands is not None and o.hands[0] != o.hands[1]]
        taught = c_hand.usual
        now = eq13_with_today([s for s in c_hand.demonstration_hands if s], today_vote(signs),
                              taught or None, p_he)
        matrix = c_hand.matrix.copy()
        if now is not None and taught and now != taught:
            matrix = -matrix
            part, tool = ("right", "left") if now == TOOL_LEFT else ("left", "right")
            changes[("hands",)] = (f"parts go to the {part} hand and fasteners to the {tool}, "
                                   f"as the person takes them (taught: the opposite)")
        sign = now or taught
        for kind in new_pairs:                       # pairs only this task has shown
            tool = c_obj.tool_for(kind)
            if tool in c_hand.tool_kinds and kind in c_hand.part_kinds and sign:
                i, j = c_hand.tool_kinds.index(tool), c_hand.part_kinds.index(kind)
                matrix[i, j] = matrix[i, j] or sign
        if np.array_equal(matrix, c_hand.matrix):
            return c_hand
        return replace(c_hand, matrix=matrix)

    def _locations(self, observations, p_he, changes) -> LocationConstraints:
        x, model = self._x, self._x.model
        if not model.settings.learn_online:
            return x.c_loc
        demo = model.c_loc
        shown: dict[int, list[PartKind]] = {}
        for o in observations:
            for cluster in self._clusters[o.location] if o.part is not None else ():
                shown.setdefault(cluster, []).append(o.part)
        required = [dict(r) for r in demo.required]
        n_d = model.n_demonstrations
        for cluster, kinds in shown.items():
            attributes = {a for k in kinds for a, _ in k.attributes} | set(required[cluster])
            for attribute in sorted(attributes):
                per_value = demo.probability[cluster].get(attribute, {}) if demo.probability else {}
                teaching = [v for v, p in per_value.items() for _ in range(round(p * n_d))]
                taught = required[cluster].get(attribute)
                now = eq13_with_today(teaching, today_vote([k.get(attribute) for k in kinds]),
                                      taught, p_he)
                if now == taught:
                    continue
                if now is None:
                    required[cluster].pop(attribute)
                else:
                    required[cluster][attribute] = now
                changes[("location", cluster, attribute)] = (
                    f"the cells nearest demonstrated location {demo.grid.label(cluster)}: "
                    f"{attribute} {now or 'any'}, from the person's parts there (taught: "
                    f"{taught or 'any'})")
        if required == demo.required:
            return x.c_loc
        return extend_location_constraints(replace(demo, required=required), x.grid)


def belief_changes(learner: OnlineLearner, observations: Sequence[Observation]) -> list[str]:
    """In words, when the robot's belief changed and why, replaying the observations in
    order: "after placement 5: ..." for each topic the first time it appears or when what
    it says changes (the order's topic only the first time: its prediction moves on)."""
    out, said = [], {}
    for k in range(1, len(observations) + 1):
        for topic, sentence in learner.belief(observations[:k]).changes.items():
            if topic not in said or (topic != ("order",) and said[topic] != sentence):
                out.append(f"after placement {k}: {sentence}")
            said[topic] = sentence
    return out
