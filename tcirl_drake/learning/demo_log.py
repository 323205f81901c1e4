"""The demonstration log: one demonstration as a file.

This is the format the teaching phase of the simulation writes and the format a user
with real motion-capture data would produce. It is JSON Lines (one JSON object per line,
UTF-8), so a malformed entry can be reported by line and field.

Line 1, the header::

    {"format": "tcirl-demonstration", "version": 1,
     "grid": {"rows": 2, "cols": 2}, "rate_hz": 100.0,
     "objects": {"part_red_square_1": {"type": "part", "shape": "square", "colour": "red"},
                 "fastener_square_1": {"type": "tool", "tool_type": "square"}, ...}}

``objects`` declares every object of the workcell (at least every object the log
names): ``type`` is ``part`` or ``tool``; a
part's other keys are its attributes (any names, string values); a tool has
``tool_type`` and optionally ``colour`` (default white).

Every further line is either a hand-state sample s_h(t) = [obj_L(t), obj_R(t)] (eq. 9),
one per tracker frame (frames the tracker dropped are simply absent)::

    {"t": 0.53, "left": "fastener_square_1", "right": null,
     "left_pos": [0.41, 0.12, 0.80], "right_pos": [0.40, -0.10, 0.81]}

(``left``/``right``: the id of the object in that hand or null for an empty hand;
``left_pos``/``right_pos``: optional hand positions in metres), or a placement event,
written when a part and its fastener come to rest at a grid location::

    {"t": 2.10, "place": 3, "part": "part_red_square_1", "tool": "fastener_square_1"}

(``place``: the location index (row - 1) * W + (col - 1); ``tool`` may be null.)
Times are in seconds and never decrease; a location is placed at most once.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from tcirl_drake.task.grid import AssemblyGrid, GridError
from tcirl_drake.task.objects import ObjectCatalogue, ObjectInfo, PartKind, ToolKind

FORMAT_NAME = "tcirl-demonstration"
FORMAT_VERSION = 1


class DemoLogError(ValueError):
    """A demonstration log that cannot be used; the message names file, line and field."""


@dataclass(frozen=True)
class HandSample:
    t: float
    left: str | None
    right: str | None
    left_pos: tuple[float, float, float] | None = None
    right_pos: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Placement:
    t: float
    location: int
    part: str
    tool: str | None


@dataclass
class DemonstrationLog:
    grid: AssemblyGrid
    rate_hz: float
    objects: ObjectCatalogue
    samples: list[HandSample] = field(default_factory=list)
    placements: list[Placement] = field(default_factory=list)
    source: str = "<memory>"

    @property
    def placement_sequence(self) -> list[int]:
        return [p.location for p in self.placements]

    def kind_of(self, object_id: str | None):
        return None if object_id is None else self.objects[object_id].kind


# ---------------------------------------------------------------- writing

def _object_entry(info: ObjectInfo) -> dict[str, str]:
    if isinstance(info.kind, PartKind):
        return {"type": "part", **dict(info.kind.attributes)}
    return {"type": "tool", "tool_type": info.kind.type, "colour": info.kind.colour}


def _rounded(position):
    return None if position is None else [round(float(x), 6) for x in position]


def write_demonstration_log(log: DemonstrationLog, path: str | Path) -> Path:
    """Write ``log`` to ``path`` (parent folders are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION,
        "grid": {"rows": log.grid.rows, "cols": log.grid.cols},
        "rate_hz": log.rate_hz,
        # every object of the workcell, used or not: a kind nobody used is still one the
        # learner must give a fastener to (by the attribute that decides it)
        "objects": {o.id: _object_entry(o) for o in log.objects},
    }
    events: list[tuple[float, int, dict[str, Any]]] = []
    for s in log.samples:
        entry: dict[str, Any] = {"t": round(s.t, 6), "left": s.left, "right": s.right}
        if s.left_pos is not None:
            entry["left_pos"] = _rounded(s.left_pos)
        if s.right_pos is not None:
            entry["right_pos"] = _rounded(s.right_pos)
        events.append((s.t, 0, entry))
    for p in log.placements:
        events.append((p.t, 1, {"t": round(p.t, 6), "place": p.location,
                                "part": p.part, "tool": p.tool}))
    events.sort(key=lambda e: (e[0], e[1]))
    with path.open("w", encoding="utf-8") as f:
        f.write(json.dumps(header) + "\n")
        for _, _, entry in events:
            f.write(json.dumps(entry) + "\n")
    return path


# ---------------------------------------------------------------- reading

class _Reader:
    def __init__(self, source: str):
        self.source = source
        self.line = 0

    def fail(self, message: str, field_name: str | None = None) -> DemoLogError:
        where = f"{self.source}:{self.line}"
        what = f" field {field_name!r}:" if field_name else ""
        return DemoLogError(f"demonstration log {where}:{what} {message}")

    def get(self, entry: dict, name: str, required: bool = True):
        if name not in entry:
            if required:
                raise self.fail("is missing", name)
            return None
        return entry[name]

    def number(self, entry: dict, name: str, required: bool = True) -> float | None:
        value = self.get(entry, name, required)
        if value is None and not required:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(f"must be a finite number, not {value!r}", name)
        return float(value)

    def integer(self, entry: dict, name: str) -> int:
        value = self.get(entry, name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"must be a whole number, not {value!r}", name)
        return value

    def position(self, entry: dict, name: str):
        value = self.get(entry, name, required=False)
        if value is None:
            return None
        if (not isinstance(value, list) or len(value) != 3 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                for x in value)):
            raise self.fail(f"must be a list of three finite numbers (metres), not {value!r}", name)
        return tuple(float(x) for x in value)

    def object_id(self, entry: dict, name: str, objects: ObjectCatalogue, want: str | None,
                  nullable: bool = True):
        value = self.get(entry, name)
        if value is None:
            if nullable:
                return None
            raise self.fail("must name an object, not null", name)
        if not isinstance(value, str):
            raise self.fail(f"must be an object id (a string) or null, not {value!r}", name)
        if value not in objects:
            raise self.fail(f"names object {value!r}, which the header does not declare", name)
        info = objects[value]
        if want == "part" and not info.is_part:
            raise self.fail(f"must name a part, but {value!r} is a tool", name)
        if want == "tool" and not info.is_tool:
            raise self.fail(f"must name a tool, but {value!r} is a part", name)
        return value


def _parse_objects(reader: _Reader, raw) -> ObjectCatalogue:
    if not isinstance(raw, dict) or not raw:
        raise reader.fail("must be a non-empty mapping of object id to its description", "objects")
    catalogue = ObjectCatalogue()
    for object_id, desc in raw.items():
        field_name = f"objects.{object_id}"
        if not isinstance(desc, dict):
            raise reader.fail(f"must be a mapping, not {desc!r}", field_name)
        kind_type = desc.get("type")
        bad = [k for k, v in desc.items() if not isinstance(v, str) or not v]
        if bad:
            raise reader.fail(f"attribute {bad[0]!r} must be a non-empty string", field_name)
        if kind_type == "part":
            attributes = {k: v for k, v in desc.items() if k != "type"}
            if not attributes:
                raise reader.fail("a part needs at least one attribute (e.g. shape, colour)",
                                  field_name)
            kind = PartKind.of(**attributes)
        elif kind_type == "tool":
            unknown = set(desc) - {"type", "tool_type", "colour"}
            if unknown:
                raise reader.fail(f"a tool has only tool_type and colour, not {sorted(unknown)}",
                                  field_name)
            if "tool_type" not in desc:
                raise reader.fail("a tool needs tool_type", field_name)
            kind = ToolKind(desc["tool_type"], desc.get("colour", "white"))
        else:
            raise reader.fail(f"type must be 'part' or 'tool', not {kind_type!r}", field_name)
        catalogue.add(ObjectInfo(object_id, kind))
    return catalogue


def _parse_header(reader: _Reader, header) -> tuple[AssemblyGrid, float, ObjectCatalogue]:
    if not isinstance(header, dict):
        raise reader.fail("the first line must be the header object")
    if header.get("format") != FORMAT_NAME:
        raise reader.fail(f"must be {FORMAT_NAME!r}; is this a demonstration log?", "format")
    if header.get("version") != FORMAT_VERSION:
        raise reader.fail(f"version {header.get('version')!r} is not supported "
                          f"(this reader knows version {FORMAT_VERSION})", "version")
    unknown = set(header) - {"format", "version", "grid", "rate_hz", "objects"}
    if unknown:
        raise reader.fail(f"unknown header fields {sorted(unknown)}")
    grid_raw = reader.get(header, "grid")
    if not isinstance(grid_raw, dict) or set(grid_raw) != {"rows", "cols"}:
        raise reader.fail("must be {\"rows\": H, \"cols\": W}", "grid")
    try:
        grid = AssemblyGrid(grid_raw["rows"], grid_raw["cols"])
    except GridError as e:
        raise reader.fail(str(e), "grid") from None
    if grid.n > 64:
        raise reader.fail(f"a {grid} demonstration grid is larger than any teaching task "
                          f"(at most 64 locations)", "grid")
    rate = reader.number(header, "rate_hz")
    if rate <= 0:
        raise reader.fail(f"must be positive, not {rate}", "rate_hz")
    return grid, rate, _parse_objects(reader, reader.get(header, "objects"))


def read_demonstration_log(path: str | Path) -> DemonstrationLog:
    """Read and validate one log; any problem raises DemoLogError naming file, line, field."""
    path = Path(path)
    reader = _Reader(str(path))
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DemoLogError(f"demonstration log {path}: no such file") from None
    except OSError as e:
        raise DemoLogError(f"demonstration log {path}: cannot be read ({e.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        reader.line = data[:e.start].count(b"\n") + 1
        raise reader.fail("is not UTF-8 text") from None
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise DemoLogError(f"demonstration log {path}: the file is empty")
    log = None
    last_t = -math.inf
    placed: set[int] = set()
    for number, line in enumerate(lines, start=1):
        reader.line = number
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as e:
            raise reader.fail(f"is not valid JSON ({e.msg}, column {e.colno})") from None
        except RecursionError:
            raise reader.fail("is nested too deeply to be read as JSON") from None
        except ValueError as e:     # e.g. an integer of more digits than Python converts
            raise reader.fail(f"is not usable JSON ({str(e).split(':')[0]})") from None
        if log is None:
            grid, rate, objects = _parse_header(reader, entry)
            log = DemonstrationLog(grid, rate, objects, source=str(path))
            continue
        if not isinstance(entry, dict):
            raise reader.fail("must be a JSON object (a sample or a placement)")
        t = reader.number(entry, "t")
        if t < last_t:
            raise reader.fail(f"time {t} is earlier than the line before ({last_t})", "t")
        last_t = t
        if "place" in entry:
            unknown = set(entry) - {"t", "place", "part", "tool"}
            if unknown:
                raise reader.fail(f"unknown placement fields {sorted(unknown)}")
            location = reader.integer(entry, "place")
            if not 0 <= location < log.grid.n:
                raise reader.fail(f"location {location} is outside the {log.grid} grid "
                                  f"(0..{log.grid.n - 1})", "place")
            if location in placed:
                raise reader.fail(f"location {location} is placed a second time", "place")
            placed.add(location)
            part = reader.object_id(entry, "part", log.objects, "part", nullable=False)
            tool = reader.object_id(entry, "tool", log.objects, "tool") if "tool" in entry else None
            log.placements.append(Placement(t, location, part, tool))
        else:
            unknown = set(entry) - {"t", "left", "right", "left_pos", "right_pos"}
            if unknown:
                raise reader.fail(f"unknown sample fields {sorted(unknown)}")
            log.samples.append(HandSample(
                t, reader.object_id(entry, "left", log.objects, None),
                reader.object_id(entry, "right", log.objects, None),
                reader.position(entry, "left_pos"), reader.position(entry, "right_pos")))
    if not log.samples:
        raise DemoLogError(f"demonstration log {path}: it has no hand-state samples, so no "
                           f"object or hand constraint can be learned from it")
    if not log.placements:
        raise DemoLogError(f"demonstration log {path}: it has no placement events, so no "
                           f"location constraint or order can be learned from it")
    return log


def read_demonstration_logs(paths: Iterable[str | Path]) -> list[DemonstrationLog]:
    logs = [read_demonstration_log(p) for p in paths]
    if not logs:
        raise DemoLogError("no demonstration logs were given")
    return logs
