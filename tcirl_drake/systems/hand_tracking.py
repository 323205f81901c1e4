"""HandTrackingSensor: the paper's motion capture (Sec. V-A).

Input ``body_poses`` (the plant's body poses). At ``rate_hz`` it measures each hand's
position (plus Gaussian noise) and decides from geometry which object each hand holds:
the nearest object whose centre is within ``GRIP_RADIUS`` of where the hand holds one (in
front of its fingers, ``HAND_HOLD_OFFSET`` from the palm), that is lifted clear of the
desk, and that moved with the hand over the last ``CO_MOTION_S`` (a hand passing an
object the robot holds out is not holding it, nor one that stopped beside it).
Faults as the scenario sets them: a frame is dropped with probability ``dropout``; a held
object is reported as another object with probability ``misidentification``.

Outputs ``hand_positions`` (6: left xyz, right xyz, of the last frame) and ``held_objects``
(abstract: (left id or None, right id or None)). Every frame that was not dropped is also
recorded in the context as a HandSample of the demonstration log (``samples(context)``),
the exact format of ``tcirl_drake.learning.demo_log``. The faults of a frame are drawn
from the seed and the frame's number, so a run replays identically from any context.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from tcirl_drake.learning.demo_log import HandSample
from tcirl_drake.systems.immutable import Immutable
from tcirl_drake.systems.scene import SceneIndex
from tcirl_drake.systems.simulated_human import HAND_HOLD_OFFSET

GRIP_RADIUS = 0.03           # held object centre to the hand's grip point (m). Within 10 cm
                             # of the palm's centre, a palm that had stopped 10 cm from an
                             # object held out was taken for holding it, and the gripper let go
LIFT_CLEARANCE = 0.01        # an object this far above its resting height is off the desk
CO_MOTION_S = 0.2            # window over which a held object must move with the hand
CO_MOTION_M = 0.01           # how far their displacements may differ over that window


@dataclass(frozen=True)
class Recorded(Immutable):
    """The frames recorded so far, newest first, each link holding one: adding a frame
    copies nothing (a tuple of all frames would be copied at every frame)."""

    sample: HandSample | None = None
    earlier: "Recorded | None" = None

    def samples(self) -> list[HandSample]:
        out, link = [], self
        while link is not None and link.sample is not None:
            out.append(link.sample)
            link = link.earlier
        return out[::-1]


class HandTrackingSensor(LeafSystem):
    def __init__(self, scene: SceneIndex, rate_hz: float = 100.0, position_noise_m: float = 0.0,
                 dropout: float = 0.0, misidentification: float = 0.0, seed: int = 0,
                 resting_heights: dict[str, float] | None = None):
        super().__init__()
        self._scene = scene
        self._noise, self._dropout, self._misid = position_noise_m, dropout, misidentification
        self._seed, self._rate = seed, rate_hz
        self._rest = resting_heights or {k: 0.0 for k in scene.object_bodies}
        self._ids = sorted(scene.object_bodies)
        self._recorded = self.DeclareAbstractState(AbstractValue.Make(Recorded()))
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareDiscreteState(6)
        self._held = self.DeclareAbstractState(AbstractValue.Make((None, None)))
        self._window = max(1, int(round(CO_MOTION_S * rate_hz)))
        # Positions of the hands and objects over the window, oldest first, as one vector
        # (a discrete state is copied cheaply; Python objects in abstract state are not).
        self._names = ["left", "right"] + sorted(scene.object_bodies)
        self._bodies = np.array([scene.hand_bodies["left"], scene.hand_bodies["right"]]
                                + [scene.object_bodies[k] for k in self._names[2:]])
        # an object above this is off the desk (or off whatever it rests on)
        self._lifted_z = np.array([self._rest[k] + LIFT_CLEARANCE for k in self._names[2:]])
        self._history = self.DeclareDiscreteState(np.full((self._window + 1) * len(self._names) * 3,
                                                          np.nan))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._frame)
        self.DeclareVectorOutputPort("hand_positions", BasicVector(6), self._output_positions)
        self.DeclareAbstractOutputPort("held_objects", lambda: AbstractValue.Make((None, None)),
                                       self._output_held)

    def held_by_geometry(self, frame: np.ndarray, before: np.ndarray | None = None
                         ) -> tuple[str | None, str | None]:
        """The object each hand holds, from positions alone (no noise; ``frame`` is [body,
        xyz] in the order of ``_names``): the nearest object to the hand's grip point
        that is lifted and (given the positions ``before``) moving with the hand."""
        palms, objects = frame[:2], frame[2:]
        grips = palms - HAND_HOLD_OFFSET
        distance = np.linalg.norm(objects[None, :, :] - grips[:, None, :], axis=2)   # [hand, object]
        held = (distance < GRIP_RADIUS) & (objects[:, 2] > self._lifted_z)[None, :]
        if before is not None:
            drift = (objects - before[2:])[None, :, :] - (palms - before[:2])[:, None, :]
            held &= np.linalg.norm(drift, axis=2) <= CO_MOTION_M
        out = [self._names[2 + int(np.argmin(np.where(held[h], distance[h], np.inf)))]
               if held[h].any() else None for h in range(2)]
        return out[0], out[1]

    def _frame(self, context, state):
        poses = self._poses.Eval(context)
        frame = np.array([poses[b].translation() for b in self._bodies])       # [body, xyz]
        history = context.get_discrete_state(self._history).value().reshape(
            self._window + 1, len(self._names), 3)
        history = np.concatenate([history[1:], frame[None]])
        state.get_mutable_discrete_state(self._history).set_value(history.ravel())
        rng = np.random.default_rng([self._seed, int(round(context.get_time() * self._rate))]) \
            if self._dropout or self._noise or self._misid else None   # 30 us a frame
        if self._dropout and rng.random() < self._dropout:
            return                                   # the tracker lost this frame
        positions = frame[:2].ravel()          # the left hand's, then the right's (names[:2])
        if self._noise:
            positions = positions + rng.normal(0.0, self._noise, 6)
        # Until a whole window has been seen, nothing can be shown to move with a hand.
        held = [None, None] if not np.all(np.isfinite(history[0])) else \
            list(self.held_by_geometry(frame, history[0]))
        for k, object_id in enumerate(held):
            if object_id is not None and self._misid and rng.random() < self._misid:
                held[k] = self._ids[rng.integers(len(self._ids))]
        state.get_mutable_discrete_state(0).set_value(positions)
        state.get_mutable_abstract_state(self._held).set_value(tuple(held))
        sample = HandSample(round(context.get_time(), 6), held[0], held[1],
                            tuple(map(float, positions[:3])), tuple(map(float, positions[3:])))
        earlier = context.get_abstract_state(self._recorded).get_value()
        state.get_mutable_abstract_state(self._recorded).set_value(Recorded(sample, earlier))

    def samples(self, context) -> list[HandSample]:
        """The frames recorded in ``context`` (this system's), oldest first."""
        return context.get_abstract_state(self._recorded).get_value().samples()

    def _output_positions(self, context, output):
        output.SetFromVector(context.get_discrete_state(0).value())

    def _output_held(self, context, output):
        output.set_value(context.get_abstract_state(self._held).get_value())
