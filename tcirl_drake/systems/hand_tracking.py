"""HandTrackingSensor: the paper's motion capture (Sec. V-A).

Input ``body_poses`` (the plant's body poses). At ``rate_hz`` it measures each hand's
position (plus Gaussian noise) and decides from geometry which object each hand holds:
the nearest object whose centre is within ``grasp_radius`` of the palm and that is lifted
clear of the desk (a held object moves with the hand; one lying on the desk does not).
Faults as the scenario sets them: a frame is dropped with probability ``dropout``; a held
object is reported as another object with probability ``misidentification``.

Outputs ``hand_positions`` (6: left xyz, right xyz, of the last frame) and ``held_objects``
(abstract: (left id or None, right id or None)). Every frame that was not dropped is also
recorded as a HandSample of the demonstration log (``samples``), the exact format of
``tcirl_drake.learning.demo_log``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from tcirl_drake.learning.demo_log import HandSample
from tcirl_drake.systems.scene import SceneIndex

GRASP_RADIUS = 0.10          # palm centre to held object centre (m); a hand holds at 8 cm
LIFT_CLEARANCE = 0.01        # an object this far above its resting height is off the desk


class HandTrackingSensor(LeafSystem):
    def __init__(self, scene: SceneIndex, rate_hz: float = 100.0, position_noise_m: float = 0.0,
                 dropout: float = 0.0, misidentification: float = 0.0, seed: int = 0,
                 resting_heights: dict[str, float] | None = None):
        super().__init__()
        self._scene = scene
        self._noise, self._dropout, self._misid = position_noise_m, dropout, misidentification
        self._rng = np.random.default_rng(seed)
        self._rest = resting_heights or {k: 0.0 for k in scene.object_bodies}
        self._ids = sorted(scene.object_bodies)
        self.samples: list[HandSample] = []
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareDiscreteState(6)
        self._held = self.DeclareAbstractState(AbstractValue.Make((None, None)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._frame)
        self.DeclareVectorOutputPort("hand_positions", BasicVector(6), self._output_positions)
        self.DeclareAbstractOutputPort("held_objects", lambda: AbstractValue.Make((None, None)),
                                       self._output_held)

    def held_by_geometry(self, poses) -> tuple[str | None, str | None]:
        """The object each hand holds, decided from the poses alone (no noise)."""
        out = []
        for side in ("left", "right"):
            palm = poses[self._scene.hand_bodies[side]].translation()
            best, best_d = None, GRASP_RADIUS
            for object_id, body in self._scene.object_bodies.items():
                p = poses[body].translation()
                d = float(np.linalg.norm(p - palm))
                if d < best_d and p[2] > self._rest[object_id] + LIFT_CLEARANCE:
                    best, best_d = object_id, d
            out.append(best)
        return out[0], out[1]

    def _frame(self, context, state):
        if self._dropout and self._rng.random() < self._dropout:
            return                                   # the tracker lost this frame
        poses = self._poses.Eval(context)
        positions = np.concatenate([poses[self._scene.hand_bodies[s]].translation()
                                    for s in ("left", "right")])
        if self._noise:
            positions = positions + self._rng.normal(0.0, self._noise, 6)
        held = list(self.held_by_geometry(poses))
        for k, object_id in enumerate(held):
            if object_id is not None and self._misid and self._rng.random() < self._misid:
                held[k] = self._ids[self._rng.integers(len(self._ids))]
        state.get_mutable_discrete_state().set_value(positions)
        state.get_mutable_abstract_state(self._held).set_value(tuple(held))
        self.samples.append(HandSample(round(context.get_time(), 6), held[0], held[1],
                                       tuple(map(float, positions[:3])), tuple(map(float, positions[3:]))))

    def _output_positions(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value())

    def _output_held(self, context, output):
        output.set_value(context.get_abstract_state(self._held).get_value())
