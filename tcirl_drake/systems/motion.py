"""Smooth-step joint-space motions: the simulated person's hands (the robot's arms move
along Toppra-timed ArmMotions, see arm_motion.py).

A ``Motion`` goes from q0 to q1, straight or through ``via`` waypoints (a polyline in
joint space), along one smooth-step profile s(t) = 3t^2 - 2t^3, whose peak speed is 1.5
times the average; its duration is chosen so that no joint exceeds ``speed_fraction`` of
its velocity limit. The waypoints of a path that had to bend around something are passed
through without stopping. Sampling gives (q, v) for a desired-state port.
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
    via: tuple = ()                  # joint-space waypoints between q0 and q1
    breaks: tuple = (0.0, 1.0)       # where along s each piece of the polyline begins

    @staticmethod
    def timed(q0, q1, t0: float, velocity_limits, speed_fraction: float = 0.5,
              min_duration: float = 0.2, via=()) -> "Motion":
        points = [np.asarray(p, float) for p in (q0, *via, q1)]
        limits = speed_fraction * np.asarray(velocity_limits, float)
        # each piece takes the time its slowest joint needs at the limit
        pieces = [float(np.max(np.abs(b - a) / limits)) for a, b in zip(points, points[1:])]
        total = sum(pieces)
        breaks = tuple(np.cumsum([0.0] + pieces) / total) if total > 0 else \
            tuple(np.linspace(0.0, 1.0, len(points)))
        return Motion(points[0], points[-1], t0, max(min_duration, 1.5 * total),
                      tuple(points[1:-1]), breaks)

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        s = 3 * tau ** 2 - 2 * tau ** 3
        ds = 6 * tau * (1 - tau) / self.duration
        points = (self.q0, *self.via, self.q1)
        k = min(int(np.searchsorted(self.breaks, s, side="right")) - 1, len(points) - 2)
        width = self.breaks[k + 1] - self.breaks[k]
        if width <= 0:
            return points[k + 1].copy(), np.zeros_like(self.q0)
        u = (s - self.breaks[k]) / width
        step = points[k + 1] - points[k]
        return points[k] + u * step, step * ds / width
