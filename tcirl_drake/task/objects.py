"""Parts, tools (fasteners) and the catalogue of physical objects.

The paper's sets Pt (eq. 3) and Ts (eq. 2) are sets of *kinds*: two red square parts are
interchangeable for the task, so the constraint matrices C_obj and C_hand (eqs. 8, 14)
have one column per part kind and one row per tool kind. Each physical object has its
own id (``part_red_square_1``) and a kind.
"""

from __future__ import annotations

from dataclasses import dataclass, field

PAPER_SHAPES = ("square", "hex", "crisscross")
PAPER_COLOURS = ("red", "yellow", "blue")
PAPER_PARTS_PER_KIND = 2
PAPER_FASTENERS_PER_TYPE = 5

_ABBREVIATION = {"red": "R", "yellow": "Y", "blue": "B", "white": "W",
                 "square": "S", "hex": "H", "crisscross": "C"}


def _abbreviate(value: str) -> str:
    return _ABBREVIATION.get(value, value[:1].upper())


@dataclass(frozen=True, order=True)
class PartKind:
    """A kind of part, given by its attribute values (the paper's Ar, eqs. 4-5).

    ``attributes`` is a sorted tuple of (attribute, value) pairs so the kind is hashable
    and orders deterministically; the paper's parts have ``shape`` and ``colour``.
    """

    attributes: tuple[tuple[str, str], ...]

    @staticmethod
    def of(**attributes: str) -> "PartKind":
        return PartKind(tuple(sorted(attributes.items())))

    def get(self, attribute: str) -> str | None:
        return dict(self.attributes).get(attribute)

    @property
    def name(self) -> str:
        """Colour first, then shape, then any other attribute: ``red/square``."""
        d = dict(self.attributes)
        keys = [k for k in ("colour", "shape") if k in d] + sorted(
            k for k in d if k not in ("colour", "shape"))
        return "/".join(d[k] for k in keys)

    @property
    def short(self) -> str:
        """Table I's notation, e.g. ``R/S`` for a red square part."""
        return "/".join(_abbreviate(v) for v in self.name.split("/"))

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True, order=True)
class ToolKind:
    """A kind of tool or fastener: its type (the paper's fasteners are square, hex and
    crisscross, all white)."""

    type: str
    colour: str = "white"

    @property
    def name(self) -> str:
        return f"{self.colour}/{self.type}"

    @property
    def short(self) -> str:
        """Table I's notation, e.g. ``W/H`` for a white hex fastener."""
        return f"{_abbreviate(self.colour)}/{_abbreviate(self.type)}"

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class ObjectInfo:
    """One physical object: its id and its kind (a PartKind or a ToolKind)."""

    id: str
    kind: PartKind | ToolKind

    @property
    def is_part(self) -> bool:
        return isinstance(self.kind, PartKind)

    @property
    def is_tool(self) -> bool:
        return isinstance(self.kind, ToolKind)


@dataclass
class ObjectCatalogue:
    """All the physical objects of a workcell, by id, in a fixed order."""

    objects: dict[str, ObjectInfo] = field(default_factory=dict)

    def add(self, info: ObjectInfo) -> None:
        if info.id in self.objects:
            raise ValueError(f"object id {info.id!r} is used twice")
        self.objects[info.id] = info

    def __getitem__(self, object_id: str) -> ObjectInfo:
        return self.objects[object_id]

    def __contains__(self, object_id: object) -> bool:
        return object_id in self.objects

    def __iter__(self):
        return iter(self.objects.values())

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def parts(self) -> list[ObjectInfo]:
        return [o for o in self if o.is_part]

    @property
    def tools(self) -> list[ObjectInfo]:
        return [o for o in self if o.is_tool]

    @property
    def part_kinds(self) -> list[PartKind]:
        return sorted({o.kind for o in self.parts})

    @property
    def tool_kinds(self) -> list[ToolKind]:
        return sorted({o.kind for o in self.tools})


def paper_part_id(kind: PartKind, number: int) -> str:
    return f"part_{kind.get('colour')}_{kind.get('shape')}_{number}"


def paper_tool_id(kind: ToolKind, number: int) -> str:
    return f"fastener_{kind.type}_{number}"


def paper_catalogue(parts_per_kind: int = PAPER_PARTS_PER_KIND,
                    fasteners_per_type: int = PAPER_FASTENERS_PER_TYPE) -> ObjectCatalogue:
    """The paper's objects (Sec. V-A): 18 parts (3 shapes x 3 colours, two of each kind)
    and 15 white fasteners (3 types, five of each)."""
    catalogue = ObjectCatalogue()
    for colour in PAPER_COLOURS:
        for shape in PAPER_SHAPES:
            kind = PartKind.of(shape=shape, colour=colour)
            for number in range(1, parts_per_kind + 1):
                catalogue.add(ObjectInfo(paper_part_id(kind, number), kind))
    for shape in PAPER_SHAPES:
        kind = ToolKind(shape)
        for number in range(1, fasteners_per_type + 1):
            catalogue.add(ObjectInfo(paper_tool_id(kind, number), kind))
    return catalogue
