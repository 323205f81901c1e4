"""TcirlPolicy: the learned, extended model as a system.

Inputs ``task_state`` (from the AssemblyStateEstimator), ``body_poses`` (which objects
still lie on their stack slots, i.e. the stock) and, optionally, ``robot_grasp`` (what the
robot's grippers hold: still the robot's to give, so stock, where they came from; not a
fastener held out for a part the person has already set down). Output ``command`` (abstract
PolicyCommand): for the observed state, the predicted next location (eq. 23) and the
assistance for it (Sec. IV-B: part and its arm, fastener and its arm, the hand for each),
or why there is none, from what the robot believes after the placements it has observed
(``learning.online``). It is recomputed whenever the observed state or the stock changes,
so it follows a person who did something else than predicted. Until the person has made
their first placements the command is to wait.

With an assistance the command also says what the robot would bring after it (``ahead``):
the assistance for the state the prediction leads to, the person having placed the part
and fastener offered (taken out of the stock), so the arms can fetch the next step while
the person is still assembling this one. Once the person has placed exactly that, the
command for the new state is that assistance (the objects fetched ahead may be in the
person's hands by the time the estimator sees the placement). What was given as ``ahead``
for each state is the system's abstract state (``Promises``), kept at ``rate_hz``: the
DualArmController's rate, so the promise kept at an update is the one the controller
read at it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from tcirl_drake.learning.assistance import Assistance, NoAssistance
from tcirl_drake.learning.model import END, ExtendedTaskModel
from tcirl_drake.learning.online import Observation
from tcirl_drake.systems.assembly_state import TaskState
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.task.stock import Stock, StockItem

ON_SLOT_M = 0.015   # an object this close to its stack slot (and on the desk) is in stock
ON_DESK_M = 0.04    # its centre at most this high: resting it is 11-16 mm up, and one
                    # lifted straight up from its slot is no longer in stock


@dataclass(frozen=True)
class PolicyCommand(Immutable):
    placed: tuple[int, ...]
    prediction: int | None                         # None: wait; END (-1): the task is done
    outcome: Assistance | NoAssistance | None = None
    # the assistance after ``outcome``, if the person does as predicted (see the module)
    ahead: Assistance | None = None

    @property
    def expected(self) -> tuple[int, ...] | None:
        """The placed-state ``ahead`` is for: this one and the predicted location."""
        return self.placed + (self.outcome.location,) if self.ahead is not None else None


@dataclass(frozen=True)
class Promises(Immutable):
    """The ``ahead`` given for each state so far, in the order given: (placed, parts) ->
    ((tools, ahead), ...), never changed in place. The step under way may be offered with
    another fastener for a while (its own is in the person's hand, off the stock), and
    what the arms fetched ahead is what was given first, for the fastener the person then
    puts on."""
    given: dict = field(default_factory=dict)

    def fitting(self, task: TaskState) -> tuple[int, Assistance] | None:
        """(which of the promises for ``task``'s placed cells and parts, the ``ahead``) for
        the first one given whose fasteners are the ones seen. A fastener not seen in its
        cell yet (now or when it was promised) does not break a promise: the person sets a
        part down before taking its fastener, and the estimator counts the placement from
        the part."""
        for k, (tools, ahead) in enumerate(self.given.get((task.placed, task.parts), ())):
            if all(None in (seen, promised) or seen == promised
                   for (_, seen), (_, promised) in zip(task.tools, tools)):
                return k, ahead
        return None

    def keeping(self, task: TaskState, k: int | None, ahead: Assistance) -> Promises:
        """These promises with ``ahead`` for ``task``'s state: in place of promise k (whose
        objects left the stock), or after those given before."""
        key = (task.placed, task.parts)
        promises = list(self.given.get(key, ()))
        if k is None:
            promises.append((task.tools, ahead))
        else:
            promises[k] = (task.tools, ahead)
        return Promises({**self.given, key: tuple(promises)})


class TcirlPolicy(LeafSystem):
    def __init__(self, model: ExtendedTaskModel, scene: SceneIndex,
                 arm_homes: Mapping[str, tuple], human_first: int = 2, prefer=None,
                 rate_hz: float = 50.0):
        """``prefer``: given the fastener of the last step placed (a stock item, or
        None), the part and fastener pairs the robot delivers faster, best first (see
        ``generate_assistance``); None: the paper's choice. ``rate_hz``: how often the
        promises are kept (see the module)."""
        super().__init__()
        self._model, self._scene, self._homes, self._first = model, scene, dict(arm_homes), human_first
        self._prefer = prefer
        self._ids = list(scene.object_bodies)
        self._object_bodies = [scene.object_bodies[o] for o in self._ids]
        self._slots = np.array([scene.slots[o] for o in self._ids], float)
        self._items = [StockItem(scene.objects[o], tuple(scene.slots[o])) for o in self._ids]
        self._memo: dict = {}
        # the last call's inputs, promises and (command, promises) (a pure cache)
        self._last: tuple = ((), None, None)
        self._promises = self.DeclareAbstractState(AbstractValue.Make(Promises()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._keep_promises)
        self._task = self.DeclareAbstractInputPort("task_state", AbstractValue.Make(TaskState()))
        self._poses = self.DeclareAbstractInputPort("body_poses",
                                                    AbstractValue.Make([RigidTransform()]))
        self._robot = self.DeclareAbstractInputPort("robot_grasp", AbstractValue.Make((None, None)))
        # (command, promises with its ``ahead``), worked out once for each new set of inputs
        # and promises, for the command port and the update that keeps the promises alike
        self._now = self.DeclareCacheEntry(
            description="command and promises", value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make((None, None)), calc=self._calc_now),
            prerequisites_of_calc={self._task.ticket(), self._poses.ticket(), self._robot.ticket(),
                                   self.abstract_state_ticket(self._promises)})
        self.DeclareAbstractOutputPort("command", lambda: AbstractValue.Make(PolicyCommand((), None)),
                                       self._calc, prerequisites_of_calc={self._now.ticket()})

    def _on_slots(self, poses) -> np.ndarray:
        """For each object (scene order), whether it lies on its stack slot."""
        p = np.array([poses[b].translation() for b in self._object_bodies])
        off = p - self._slots
        return (np.hypot(off[:, 0], off[:, 1]) < ON_SLOT_M) & (off[:, 2] < ON_DESK_M)

    def stock(self, poses, robot_holds=(), committed=(), on_slots=None) -> Stock:
        """The objects on their stack slots (``on_slots``, if already known), and those a
        robot gripper holds, less the ``committed`` ones (a gripper holds them for a step
        under way, on their slot still the moment it has closed on them)."""
        on = self._on_slots(poses) if on_slots is None else on_slots
        return Stock([item for o, item, here in zip(self._ids, self._items, on)
                      if o not in committed and (o in robot_holds or here)])

    def strays(self, poses, task: TaskState, held: set[str]) -> list[tuple[str, np.ndarray]]:
        """Objects off their stack slots that are neither placed in the grid nor held: for
        instance knocked off by an arm. They no longer count as stock."""
        settled = {o for _, o in task.parts} | {o for _, o in task.tools if o} | held
        return [(o, poses[body].translation()) for o, body, here in
                zip(self._ids, self._object_bodies, self._on_slots(poses))
                if o not in settled and not here]

    def observations(self, task: TaskState) -> list[Observation]:
        """The placements so far as the learner takes them: where, which part and which
        fastener, and the hands that held them when the tracker saw both."""
        parts, tools = dict(task.parts), dict(task.tools)
        hands = {k: (p, t) for k, p, t in task.hands if p is not None and t is not None}

        def kind(object_id):
            return self._scene.objects[object_id].kind if object_id is not None else None
        return [Observation(k, kind(parts.get(k)), kind(tools.get(k)), hands.get(k))
                for k in task.placed]

    def command_for(self, task: TaskState, stock: Stock,
                    promises: Promises = Promises()) -> PolicyCommand:
        return self._command_and_promises(task, stock, promises)[0]

    def _command_and_promises(self, task: TaskState, stock: Stock, promises: Promises
                              ) -> tuple[PolicyCommand, Promises]:
        """The command for ``task`` with ``stock``, and ``promises`` with its ``ahead``."""
        found = promises.fitting(task)
        promised = found[1] if found is not None else None
        used = {o for _, o in task.parts} | {o for _, o in task.tools}
        if promised is not None and used.isdisjoint({promised.part.object_id,
                                                    promised.tool.object_id}):
            prediction, outcome = promised.location, promised
        else:
            prediction, outcome = self._decide(task, stock)
        if not isinstance(outcome, Assistance):
            return PolicyCommand(task.placed, prediction, outcome), promises
        offered = (outcome.part.object_id, outcome.tool.object_id)
        after = replace(task, placed=task.placed + (outcome.location,),
                        parts=task.parts + ((outcome.location, offered[0]),),
                        tools=task.tools + ((outcome.location, offered[1]),),
                        hands=task.hands + ((outcome.location, outcome.part.hand,
                                             outcome.tool.hand),))
        found = promises.fitting(after)
        k, ahead = found if found is not None else (None, None)
        if ahead is None or ahead.part.object_id not in stock or ahead.tool.object_id not in stock:
            _, ahead = self._decide(after, Stock([i for i in stock if i.id not in offered]))
            if not isinstance(ahead, Assistance):
                return PolicyCommand(task.placed, prediction, outcome), promises
            promises = promises.keeping(after, k, ahead)
        return PolicyCommand(task.placed, prediction, outcome, ahead), promises

    def _decide(self, task: TaskState, stock: Stock):
        """(prediction, outcome) for ``task`` with ``stock``: wait (None, None) before the
        person's first placements, else eq. 23 and Sec. IV-B from the belief."""
        key = (task.placed, task.parts, task.tools, task.hands, tuple(item.id for item in stock))
        if key not in self._memo:
            if len(task.placed) < self._first:
                self._memo[key] = (None, None)
            else:
                belief = self._model.believe(self.observations(task))
                prediction = belief.predict(list(task.placed))
                prefer = self._prefer and self._prefer(self._last_fastener(task))
                self._memo[key] = (prediction, None if prediction == END else
                                   belief.assist(prediction, stock, self._homes, prefer))
        return self._memo[key]

    def _last_fastener(self, task: TaskState) -> StockItem | None:
        """The fastener of the last location placed, where it lay on the stack (None
        before one is on it). For the step after the one under way it is the fastener
        offered, in the state ``ahead`` is for."""
        tool = dict(task.tools).get(task.placed[-1]) if task.placed else None
        return self._items[self._ids.index(tool)] if tool is not None else None

    def _calc(self, context, output):
        output.set_value(self._now.Eval(context)[0])

    def _keep_promises(self, context, state):
        promises = self._now.Eval(context)[1]
        if promises is not context.get_abstract_state(self._promises).get_value():
            state.get_mutable_abstract_state(self._promises).set_value(promises)

    def _calc_now(self, context, value):
        """The command for the inputs and promises in ``context``, and the promises with
        its ``ahead``."""
        holds = tuple(self._robot.Eval(context)) if self._robot.HasValue(context) else ()
        task = self._task.Eval(context)
        poses = self._poses.Eval(context)
        on_slots = self._on_slots(poses)
        committed = self._committed(task, holds)
        promises = context.get_abstract_state(self._promises).get_value()
        # the same inputs and promises as the last call give its command: skip rebuilding
        # the stock
        inputs = (task, holds, frozenset(committed), on_slots.tobytes())
        if self._last[0] != inputs or self._last[1] is not promises:
            self._last = (inputs, promises, self._command_and_promises(
                task, self.stock(poses, holds, committed, on_slots), promises))
        value.set_value(self._last[2])

    def _committed(self, task: TaskState, robot_holds) -> set[str]:
        """The fasteners in the grippers still to go on parts already placed (the person
        sets a part down before taking its fastener): one per placed part without one."""
        missing = sum(tool is None for _, tool in task.tools)
        tools = [o for o in robot_holds if o is not None and self._scene.objects[o].is_tool]
        return set(tools[:missing])
