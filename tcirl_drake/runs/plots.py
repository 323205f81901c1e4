"""Pictures of a run, written next to its report (matplotlib, PNG).

- ``plot_plan``: the learned value over the collaboration grid from the state after the
  person's first placements: each free cell coloured by Q(s, a) = R(s, a) + gamma V(s')
  (eqs. 17, 22), i.e. how much the learned reward likes filling it next, and numbered in
  the order the planner would fill the grid, with the location constraint it must meet.
- ``plot_timeline``: what each of the person's hands held (from the hand tracker) and what
  each arm did (from setting off on a delivery to its handover; a delivery put back
  before one is a short red mark), over simulated time, with the placements marked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")  # files only: no display on a server or in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tcirl_drake.learning.demo_log import HandSample, Placement  # noqa: E402
from tcirl_drake.learning.model import ExtendedTaskModel  # noqa: E402


def plot_plan(extended: ExtendedTaskModel, placed: Sequence[int], path: Path) -> Path:
    grid = extended.grid
    q = extended.planner.q_values(placed)
    plan = extended.planner.rollout(placed)
    order = {a: k + 1 for k, a in enumerate(plan)}
    image = np.full((grid.rows, grid.cols), np.nan)
    for a, value in q.items():
        image[a // grid.cols, a % grid.cols] = value
    fig, ax = plt.subplots(figsize=(1.3 * grid.cols + 2.2, 1.1 * grid.rows + 1.2))
    shown = ax.imshow(image, cmap="viridis")
    fig.colorbar(shown, ax=ax, label="Q(s, a) of filling the cell next")
    for loc in range(grid.n):
        row, col = divmod(loc, grid.cols)
        if loc in placed:
            text = f"placed\n{placed.index(loc) + 1}."
        else:
            text = f"#{order[loc]}" if loc in order else ""
        text += f"\n{loc} {grid.label(loc).split(' ', 1)[1]}\n{extended.c_loc.describe(loc)}"
        ax.text(col, row, text, ha="center", va="center", fontsize=7,
                color="black" if loc in placed else "white")
        if loc in placed:
            ax.add_patch(plt.Rectangle((col - 0.5, row - 0.5), 1, 1, color="0.85"))
    ax.set_xticks(range(grid.cols), [f"col {c}" for c in range(1, grid.cols + 1)])
    ax.set_yticks(range(grid.rows), [f"row {r}" for r in range(1, grid.rows + 1)])
    ax.set_title(f"{grid} task after {', '.join(map(str, placed))}: plan order (#) and "
                 f"value\n{extended.planner_description}", fontsize=8)
    ax.set_xlabel("row H is nearest the person")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _intervals(samples: Sequence[HandSample], hand: str):
    """(start, end, object) of each stretch a hand held the same object."""
    out, current, start, last_t = [], None, 0.0, 0.0
    for s in samples:
        held = getattr(s, hand)
        if held != current:
            if current is not None:
                out.append((start, s.t, current))
            current, start = held, s.t
        last_t = s.t
    if current is not None:
        out.append((start, last_t, current))
    return out


def delivery_bars(deliveries: Sequence[tuple[float, str, str]],
                  handovers: Sequence[tuple[float, str, str]]) -> list[tuple[float, float | None, str, str]]:
    """(set off, handed over or None, object, arm) for each delivery in ``deliveries``
    ((t the arm sets off, object, arm)): its handover is the object's first in
    ``handovers`` ((t, object, grasper)) from its setting off until the object's next
    delivery; none when it went back to the stack in between (left held out, or fetched
    for a prediction that failed) and was delivered again."""
    starts: dict[str, list[float]] = {}
    for t0, obj, _ in deliveries:
        starts.setdefault(obj, []).append(t0)
    bars = []
    for t0, obj, arm in sorted(deliveries):
        later = [t for t in starts[obj] if t > t0]
        until = min(later) if later else float("inf")
        taken = [t for t, o, _ in handovers if o == obj and t0 <= t < until]
        bars.append((t0, min(taken) if taken else None, obj, arm))
    return bars


def plot_timeline(samples: Sequence[HandSample], placements: Sequence[Placement],
                  deliveries: Sequence[tuple[float, str, str]],
                  handovers: Sequence[tuple[float, str, str]], path: Path, title: str,
                  waiting: Sequence[tuple[float, float]] = ()) -> Path:
    """``deliveries``: (t the arm sets off, object, arm); ``handovers``: (t, object, grasper);
    ``waiting``: (start, end) of each time the person waited for the robot (hatched)."""
    lanes = ["person left hand", "person right hand", "robot left arm", "robot right arm"]
    fig, ax = plt.subplots(figsize=(11, 3.2))
    colours = {"part": "tab:orange", "fastener": "tab:blue"}
    for t0, t1 in waiting:
        ax.barh(0.5, t1 - t0, left=t0, height=1.6, color="none", edgecolor="0.5", hatch="////",
                lw=0)
    for k, hand in enumerate(("left", "right")):
        for t0, t1, obj in _intervals(samples, hand):
            ax.barh(k, t1 - t0, left=t0, height=0.6, color=colours[obj.split("_")[0]], alpha=0.8)
    times = [t for t, *_ in deliveries] + [t for t, *_ in handovers] + [p.t for p in placements]
    per_char = max(times, default=1.0) / 150       # seconds a fontsize-6 character spans here
    label_end = {2: -1.0, 3: -1.0}                 # where each lane's last label ends
    shift = {2: 0.0, 3: 0.0}
    for t0, t1, obj, arm in delivery_bars(deliveries, handovers):
        lane = 2 if arm == "left" else 3
        if t1 is None:
            ax.barh(lane, 1.0, left=t0, height=0.6, color="tab:red")   # not handed over
        else:
            ax.barh(lane, t1 - t0, left=t0, height=0.6, color=colours[obj.split("_")[0]], alpha=0.8)
        label = obj.replace("fastener_", "").replace("part_", "")
        # A label that would run into the previous one in its lane moves up or down.
        shift[lane] = (0.18 if shift[lane] <= 0 else -0.18) if t0 < label_end[lane] else 0.0
        ax.text(t0 + 0.2, lane + shift[lane], label, va="center", fontsize=6)
        label_end[lane] = t0 + 0.2 + len(label) * per_char
    for p in placements:
        ax.axvline(p.t, color="0.3", lw=0.8, ls="--")
        ax.text(p.t, len(lanes) - 0.45, str(p.location), fontsize=7, ha="center")
    ax.set_yticks(range(len(lanes)), lanes)
    ax.set_ylim(-0.5, len(lanes) - 0.2)
    ax.invert_yaxis()
    ax.set_xlabel("simulated time (s); dashed: a placement (location)")
    ax.set_title(title + "  (orange: part, blue: fastener; an arm's bar runs from setting off "
                 "to the handover; red: not handed over; hatched: the person waits for the "
                 "robot)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
