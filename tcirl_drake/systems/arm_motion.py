"""The robot's joint-space motions, timed by Drake's Toppra.

An ``ArmMotion`` goes from q0 to q1, straight or through ``via`` waypoints (the polyline in
joint space that the path check cleared), or, ``smooth``, along one cubic spline through
them (points of one Cartesian line, so the arm need not stop at each). Each straight piece
(or the spline) is retimed by ``Toppra``:
time-optimal under the joint velocity limits (the YuMi's, from its model), a joint
acceleration limit (ACCELERATION_LIMIT) and the TCP speed limit (TCP_SPEED_LIMIT, the
YuMi's maximum), starting and ending at rest, so the arm stops at each waypoint and
never jumps in velocity. ``sample_at(tau)`` gives (q, v) ``tau`` seconds into the motion
for a desired-state port.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.optimization import CalcGridPointsOptions, Toppra
from pydrake.trajectories import PathParameterizedTrajectory, PiecewisePolynomial

from tcirl_drake.systems.immutable import Immutable

# rad/s^2 for every arm joint. The YuMi's data give no joint acceleration limits, only 11
# m/s^2 at the TCP, which at its 0.3-0.5 m from the shoulders is 20-35 rad/s^2. At 10 rad/s^2
# (3-5 m/s^2 at the TCP) the stiff joint PD keeps the TCP within 1.5 mm of the reference of
# one plant step before in 99 % of the updates (6.6 mm at most) over paper_4x3.
ACCELERATION_LIMIT = 10.0
TCP_SPEED_LIMIT = 1.5       # m/s, the YuMi's maximum TCP speed
GRID_SEGMENT = 0.05         # Toppra's grid: a point at least every this much of the path


@dataclass(frozen=True)
class ArmMotion(Immutable):
    q0: np.ndarray
    q1: np.ndarray
    pieces: tuple = ()              # one Toppra-timed trajectory per straight piece
    starts: tuple = (0.0,)          # when each piece begins (s into the motion)
    duration: float = 0.0

    def sample_at(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) ``tau`` seconds into the motion (before it: q0; after it: q1, at rest)."""
        if not self.pieces or tau >= self.duration:
            return self.q1.copy(), np.zeros_like(self.q1)
        tau = max(tau, 0.0)
        k = int(np.searchsorted(self.starts, tau, side="right")) - 1
        piece = self.pieces[k]
        local = min(tau - self.starts[k], piece.end_time())
        return piece.value(local).ravel(), piece.EvalDerivative(local, 1).ravel()


class Retimer:
    """Makes ArmMotions for one plant (the planner's: the YuMi's 18 positions)."""

    def __init__(self, plant, tcp_frames, velocity_limits: np.ndarray,
                 acceleration_limit: float = ACCELERATION_LIMIT,
                 tcp_speed_limit: float = TCP_SPEED_LIMIT):
        self._plant = plant
        self._tcp_frames = list(tcp_frames)
        self._velocity = np.asarray(velocity_limits, float)
        self._acceleration = np.full(plant.num_positions(), acceleration_limit)
        self._tcp_speed = tcp_speed_limit
        self._made: dict = {}      # the motions made so far, by their points: a memo of a
                                   # pure function (ArmMotions are never changed)

    def motion(self, q0, q1, via=(), smooth: bool = False) -> ArmMotion:
        points = tuple(np.asarray(p, float) for p in (q0, *via, q1))
        key = (tuple(p.tobytes() for p in points), smooth)
        if key not in self._made:      # an arm makes the same moves again and again
            self._made[key] = self._motion(points, smooth)
        return self._made[key]

    def _motion(self, points, smooth: bool) -> ArmMotion:
        points = [p for k, p in enumerate(points) if k == 0 or np.max(np.abs(p - points[k - 1])) >= 1e-9]
        if smooth and len(points) > 2:
            piece = self._retimed(*points)
            return ArmMotion(points[0], points[-1], (piece,), (0.0,), piece.end_time())
        pieces, starts, t = [], [], 0.0
        for a, b in zip(points, points[1:]):
            if np.max(np.abs(b - a)) < 1e-9:
                continue
            piece = self._retimed(a, b)
            pieces.append(piece)
            starts.append(t)
            t += piece.end_time()
        return ArmMotion(points[0], points[-1], tuple(pieces), tuple(starts) or (0.0,), t)

    def _retimed(self, *points: np.ndarray) -> PathParameterizedTrajectory:
        """The time-optimal trajectory along the straight line between two points, or along
        the cubic spline through more (at rest at both ends)."""
        if len(points) == 2:
            path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack(points))
        else:
            lengths = np.cumsum([0.0] + [np.linalg.norm(b - a) for a, b in zip(points, points[1:])])
            zero = np.zeros(len(points[0]))
            path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
                lengths / lengths[-1], np.column_stack(points), zero, zero)
        options = CalcGridPointsOptions()
        options.max_seg_length = GRID_SEGMENT
        options.min_points = 10 * (len(points) - 1)
        toppra = Toppra(path, self._plant, Toppra.CalcGridPoints(path, options))
        toppra.AddJointVelocityLimit(-self._velocity, self._velocity)
        toppra.AddJointAccelerationLimit(-self._acceleration, self._acceleration)
        for frame in self._tcp_frames:
            toppra.AddFrameTranslationalSpeedLimit(frame, self._tcp_speed)
        s = toppra.SolvePathParameterization()
        if s is None:     # Toppra found no parameterization: the move at the slowest limit
            duration = sum(float(np.max(np.abs(b - a) / (0.5 * self._velocity)))
                           for a, b in zip(points, points[1:])) * 1.5
            s = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
                [0.0, duration], np.array([[0.0, 1.0]]), np.zeros(1), np.zeros(1))
        return PathParameterizedTrajectory(path, s)
