"""Joint-space motions for the systems that drive the plant's PD targets.

A ``Motion`` goes from q0 to q1 along a smooth-step profile s(t) = 3t^2 - 2t^3, whose
peak speed is 1.5 times the average; its duration is chosen so that no joint exceeds
``speed_fraction`` of its velocity limit. Sampling gives (q, v) for a desired-state port.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcirl_drake.systems.immutable import Immutable


@dataclass(frozen=True)
class Motion(Immutable):
    q0: np.ndarray
    q1: np.ndarray
    t0: float
    duration: float

    @staticmethod
    def timed(q0, q1, t0: float, velocity_limits, speed_fraction: float = 0.5,
              min_duration: float = 0.2) -> "Motion":
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        limits = speed_fraction * np.asarray(velocity_limits, float)
        duration = max(min_duration, 1.5 * float(np.max(np.abs(q1 - q0) / limits)))
        return Motion(q0, q1, t0, duration)

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        s = 3 * tau ** 2 - 2 * tau ** 3
        ds = 6 * tau * (1 - tau) / self.duration
        return self.q0 + (self.q1 - self.q0) * s, (self.q1 - self.q0) * ds

