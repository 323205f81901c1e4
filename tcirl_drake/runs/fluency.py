"""Objective fluency of the collaboration (Hoffman, "Evaluating Fluency in Human-Robot
Collaboration", IEEE THMS 2019), measured from who was active when.

The run samples, at a fixed interval, whether the person is active (their hands carry out
a motion: reaching, carrying, placing, going home) and whether the robot is (an arm
moving or grasping; an arm holding an object out for the person is waiting, not
working). From those samples and the placement times, per step (from one placement to
the next) and in total:

- cycle time: the time of the step (per placement);
- person idle (H-IDLE): time the person is not active;
- robot idle (R-IDLE): time the robot is not active;
- concurrent activity (C-ACT): time both are active at once;
- functional delay (F-DEL): time the person is idle while the robot is active, i.e. the
  person, ready for the next move, waits for the robot.

Each is in seconds and as a share of the step's time.

Beside them, each step's lower bound (``lower_bound_s``): the longest of the person's own
take-and-assemble time (from the person's timing model, both objects already held out at
the handover poses) and each arm's planned lane for that step, retimed at the speed
limits with nothing waited for. Fetching ahead and both arms moving at once can hide
everything else, so the ratio of the cycle time to the sum of the bounds says how much
time is lost beyond what the step physically needs. And how the robot brought the step's
part and fastener (``delivery``): with both arms at once, or one after the other and why,
and what held back the arm that brings the part (the person wants it first), for instance
the last step's fastener, which the person takes only after setting its part down.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class StepFluency:
    location: int              # the placement that ends the step
    start_s: float
    end_s: float
    person_idle_s: float
    robot_idle_s: float
    concurrent_s: float
    functional_delay_s: float
    bound_s: float | None = None   # the step's lower bound (see ``lower_bound_s``)
    delivery: str | None = None    # how the robot brought its objects (see the module)

    @property
    def cycle_s(self) -> float:
        return self.end_s - self.start_s

    def shares(self) -> dict[str, float]:
        c = self.cycle_s or 1.0
        return {"person_idle": self.person_idle_s / c, "robot_idle": self.robot_idle_s / c,
                "concurrent": self.concurrent_s / c,
                "functional_delay": self.functional_delay_s / c}


@dataclass(frozen=True)
class Fluency:
    steps: tuple[StepFluency, ...]
    waiting: tuple[tuple[float, float], ...] = ()   # (start, end) of each functional delay

    @property
    def total(self) -> StepFluency | None:
        if not self.steps:
            return None
        s = self.steps
        bounds = [k.bound_s for k in s]
        return StepFluency(-1, s[0].start_s, s[-1].end_s,
                           sum(k.person_idle_s for k in s), sum(k.robot_idle_s for k in s),
                           sum(k.concurrent_s for k in s), sum(k.functional_delay_s for k in s),
                           None if None in bounds else sum(bounds))

    def with_bounds(self, bounds: Sequence[float],
                    deliveries: Sequence[str | None] | None = None) -> "Fluency":
        """The same figures with each step's lower bound and how it was delivered (in
        step order)."""
        deliveries = deliveries or [None] * len(self.steps)
        return Fluency(tuple(replace(k, bound_s=b, delivery=d)
                             for k, b, d in zip(self.steps, bounds, deliveries)), self.waiting)

    @property
    def per_placement_s(self) -> float | None:
        """The mean cycle time (None without a step)."""
        return self.total.cycle_s / len(self.steps) if self.steps else None

    def text(self) -> list[str]:
        total = self.total
        if total is None:
            return ["Fluency: no assisted step was completed"]
        n = len(self.steps)
        share = total.shares()
        lines = [f"Fluency (Hoffman) over the {n} assisted step(s): {total.cycle_s / n:.1f} s a "
                 f"placement; person idle {100 * share['person_idle']:.0f} %, robot idle "
                 f"{100 * share['robot_idle']:.0f} %, both active "
                 f"{100 * share['concurrent']:.0f} %, the person waiting for the robot "
                 f"{100 * share['functional_delay']:.0f} % ({total.functional_delay_s / n:.1f} s "
                 f"a placement)"]
        lines.append("  per step (placement: cycle / person idle / robot idle / both active / "
                     "person waiting, s): " + "; ".join(
                         f"{k.location}: {k.cycle_s:.1f} / {k.person_idle_s:.1f} / "
                         f"{k.robot_idle_s:.1f} / {k.concurrent_s:.1f} / "
                         f"{k.functional_delay_s:.1f}" for k in self.steps))
        if total.bound_s:
            lines.append(
                f"  lower bound (per step the longest of the person taking both objects from the "
                f"handover poses and assembling, and each arm's plan up to its last handover at "
                f"the speed limits, both arms at once): {total.bound_s / n:.1f} s a placement; "
                f"cycle / bound = "
                f"{total.cycle_s / total.bound_s:.2f} (per step: " + "; ".join(
                    f"{k.location}: {k.bound_s:.1f}" for k in self.steps) + ")")
        delivered = [k for k in self.steps if k.delivery]
        if delivered:
            lines.append("  delivery (per step: how the robot brought the part and fastener): "
                         + "; ".join(f"{k.location}: {k.delivery}" for k in delivered))
        return lines

    def as_json(self) -> dict:
        def one(k: StepFluency) -> dict:
            return {"location": k.location, "start_s": round(k.start_s, 3),
                    "cycle_s": round(k.cycle_s, 3), "person_idle_s": round(k.person_idle_s, 3),
                    "robot_idle_s": round(k.robot_idle_s, 3),
                    "concurrent_s": round(k.concurrent_s, 3),
                    "functional_delay_s": round(k.functional_delay_s, 3),
                    "bound_s": None if k.bound_s is None else round(k.bound_s, 3),
                    "delivery": k.delivery}
        total = self.total
        return {"steps": [one(k) for k in self.steps],
                "total": None if total is None else {**one(total), "location": None,
                                                     "placements": len(self.steps)}}


def lower_bound_s(person_s: float, lane_s: Sequence[float] = (), early_s: float = 0.0) -> float:
    """A step's lower bound: the person's take-and-assemble time or the longest arm lane,
    whichever is longer (the arms work in parallel, and beside the person). Lanes planned
    ``early_s`` before the step began (while the person was at the step before) count
    only what is left of them when it begins."""
    return max([person_s, *(max(0.0, lane - early_s) for lane in lane_s)])


def measure_fluency(times: Sequence[float], person_active: Sequence[bool],
                    robot_active: Sequence[bool], placements: Sequence[tuple[float, int]],
                    start_s: float) -> Fluency:
    """Fluency of the steps that end in ``placements`` ((time, location), in order) after
    ``start_s``, from activity sampled at ``times`` (each sample stands for the time up to
    the next one)."""
    t = np.asarray(times, dtype=float)
    if len(t) < 2:
        return Fluency(())
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    person = np.asarray(person_active, dtype=bool)
    robot = np.asarray(robot_active, dtype=bool)
    steps, begin = [], start_s
    for end, location in placements:
        if end <= begin:
            continue
        inside = (t >= begin) & (t < end)
        w = dt * inside
        steps.append(StepFluency(location, begin, end, float(w[~person].sum()),
                                 float(w[~robot].sum()), float(w[person & robot].sum()),
                                 float(w[~person & robot].sum())))
        begin = end
    delayed = ~person & robot & (t >= start_s) & (t < begin)
    edges = np.flatnonzero(np.diff(np.r_[0, delayed.astype(int), 0]))
    waiting = tuple((float(t[a]), float(t[b - 1] + dt[b - 1])) for a, b in zip(edges[::2], edges[1::2]))
    return Fluency(tuple(steps), waiting)
