"""Scenario files: one YAML file describes a whole run.

The schema is a tree of dataclasses loaded with Drake's ``yaml_load_typed`` (the idiom of
Drake's ``examples/hardware_sim``). Before Drake loads it, the YAML is checked against
the same dataclasses so a mistake is reported as one sentence naming the file and the
field (``scenarios/x.yaml: field teaching.human.order: ...``); afterwards the values are
checked for meaning (a grid that does not fit the assembly zone, a stock that cannot fill
the task). Every field is documented in ``scenarios/README.md``.

(No ``from __future__ import annotations`` here: Drake's YAML loader reads the real
annotation objects of the schema, not strings.)
"""


import dataclasses
import functools
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from tcirl_drake.learning.model import PLANNERS
from tcirl_drake.models.package import resolve_model_url
from tcirl_drake.task.grid import AssemblyGrid, GridError
from tcirl_drake.task.layout import (ARM_REACH, BODY_ASSIST, DEFAULT_ARM_HOMES, DESK_SIZE,
                                     PERSON_POSITION, STACK_ZONE, GridPlacement, StackPlacement,
                                     shoulders)
from tcirl_drake.task.objects import (PAPER_FASTENERS_PER_TYPE, PAPER_PARTS_PER_KIND,
                                      ObjectCatalogue, paper_catalogue)
from tcirl_drake.task.rules import AttributeRule, AttributeRules, RuleError
from tcirl_drake.task.style import StyleError, WorkingStyle

MAX_GRID_LOCATIONS = 100  # 10 x 10, the largest size benchmarks/scale.py measures
PLAIN_NAME = re.compile(r"[A-Za-z0-9_.-]+")   # a scenario's name names its output folder


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file and the field."""


@dataclass
class GridConfig:
    rows: int = 2
    cols: int = 2

    def grid(self) -> AssemblyGrid:
        return AssemblyGrid(self.rows, self.cols)


@dataclass
class RuleConfig:
    attributes: dict[str, str] = field(default_factory=dict)
    region: str = "all"
    rows: list[int] = field(default_factory=list)
    cols: list[int] = field(default_factory=list)


@dataclass
class HumanConfig:
    order: str = "rows"
    line_order: str = "near_to_far"
    direction: str = "right_to_left"
    snake: bool = False
    tool_hand: str = "left"
    rules: list[RuleConfig] = field(default_factory=list)
    error_rate: float = 0.0
    deviation_rate: float = 0.0

    def style(self) -> WorkingStyle:
        return WorkingStyle(self.order, self.line_order, self.direction, self.snake)

    def attribute_rules(self) -> AttributeRules:
        return AttributeRules(tuple(
            AttributeRule(dict(r.attributes), r.region, tuple(r.rows), tuple(r.cols))
            for r in self.rules))


@dataclass
class TeachingConfig:
    grid: GridConfig = field(default_factory=GridConfig)
    demonstrations: int = 3
    human: HumanConfig = field(default_factory=HumanConfig)


@dataclass
class LearningConfig:
    p_he: float = 0.2
    gamma: float = 0.9
    planner: str = "auto"
    irl_l2: float = 0.1
    irl_tolerance: float = 1e-6
    irl_max_iterations: int = 500
    learn_online: bool = True    # learn from the person's placements in the collaboration


@dataclass
class CollaborationConfig:
    grid: GridConfig = field(default_factory=lambda: GridConfig(4, 3))
    human_first_placements: int = 2
    human: typing.Optional[HumanConfig] = None   # None: the person who taught
    # simulated runs: also time the same person doing the same task alone (no robot)
    compare_alone: bool = True
    # fetch the step after the predicted one while the person assembles (off: the arms
    # then move while the person's hands do, and the plans leave the person out)
    fetch_ahead: bool = False
    # among the part and fastener pairs that fit, take the nearest one both arms can fetch at
    # once, if there is one, the part first from the arm that did not bring the last
    # fastener (off: the paper's nearest part and nearest fastener)
    pair_for_both_arms: bool = True


@dataclass
class SensorConfig:
    rate_hz: float = 100.0
    position_noise_m: float = 0.0
    dropout_rate: float = 0.0
    misidentification_rate: float = 0.0


@dataclass
class WorkcellConfig:
    # Defaults come from tcirl_drake.task.layout, so the numbers live in one place.
    grid_centre: list[float] = field(default_factory=lambda: list(GridPlacement().centre))
    cell_size: float = GridPlacement().cell_size
    assembly_zone_size: list[float] = field(default_factory=lambda: [0.30, 0.40])  # x, y (m)
    stack_origin: list[float] = field(default_factory=lambda: list(StackPlacement().origin))
    stack_row_step: list[float] = field(default_factory=lambda: list(StackPlacement().row_step))
    stack_col_step: list[float] = field(default_factory=lambda: list(StackPlacement().col_step))
    stack_slots_per_row: int = StackPlacement().slots_per_row
    stack_zone: list[float] = field(default_factory=lambda: list(STACK_ZONE))  # x0, x1, y0, y1
    parts_per_kind: int = PAPER_PARTS_PER_KIND
    fasteners_per_type: int = PAPER_FASTENERS_PER_TYPE
    # where the person stands (x, y), past the desk's +x edge
    person_position: list[float] = field(default_factory=lambda: list(PERSON_POSITION))
    arm_home_left: list[float] = field(default_factory=lambda: list(DEFAULT_ARM_HOMES["left"]))
    arm_home_right: list[float] = field(default_factory=lambda: list(DEFAULT_ARM_HOMES["right"]))
    robot_model: str = "package://tcirl_drake_models/yumi/yumi.urdf"

    def grid_placement(self) -> GridPlacement:
        return GridPlacement(tuple(self.grid_centre), self.cell_size)

    def stack_placement(self) -> StackPlacement:
        return StackPlacement(tuple(self.stack_origin), tuple(self.stack_row_step),
                              tuple(self.stack_col_step), self.stack_slots_per_row)

    def catalogue(self) -> ObjectCatalogue:
        return paper_catalogue(self.parts_per_kind, self.fasteners_per_type)

    def arm_homes(self) -> dict[str, tuple[float, float, float]]:
        return {"left": tuple(self.arm_home_left), "right": tuple(self.arm_home_right)}


@dataclass
class SimulationConfig:
    time_step: float = 0.01      # s; every system's period at its default rate (sensor 10 ms,
                                 # sleep check and controller 20 ms) is a multiple of it
    discrete_contact_approximation: str = "sap"
    sleep_resting_objects: bool = True   # lock the free joint of an object at rest that
                                         # nothing comes near (workcell/resting.py)


@dataclass
class VisualizationConfig:
    meshcat: bool = True
    replay_file: str = "replay.html"


@dataclass
class Scenario:
    name: str = ""
    random_seed: int = 0
    workcell: WorkcellConfig = field(default_factory=WorkcellConfig)
    teaching: TeachingConfig = field(default_factory=TeachingConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)
    collaboration: CollaborationConfig = field(default_factory=CollaborationConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)
    source: str = field(default="<memory>", metadata={"internal": True})
    # where relative paths in the file (robot_model) are taken from; "" is source's folder
    relative_to: str = field(default="", metadata={"internal": True})

    @property
    def folder(self) -> Path:
        return Path(self.relative_to) if self.relative_to else Path(self.source).parent

    @property
    def collaboration_human(self) -> HumanConfig:
        return self.collaboration.human or self.teaching.human


# ---------------------------------------------------------------- structural check

_TYPE_WORDS = {int: "a whole number", float: "a number", str: "text", bool: "true or false"}


def _check_shape(value, schema, path: str) -> str | None:
    """The first mismatch between parsed YAML and the schema type, as 'field: problem'."""
    origin = typing.get_origin(schema)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(schema) if a is not type(None)]
        return None if value is None else _check_shape(value, options[0], path)
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            return (f"field {path}: must be a mapping of fields, not {value!r}" if path
                    else f"the file must be a mapping of fields, not {value!r}")
        hints = typing.get_type_hints(schema)
        known = {f.name for f in dataclasses.fields(schema) if not f.metadata.get("internal")}
        for key in value:
            if key not in known:
                where = f"{path}.{key}" if path else str(key)
                close = sorted(known, key=lambda k: _distance(str(key), k))[0]
                return f"field {where}: unknown field (did you mean {close!r}?)"
        for key, item in value.items():
            problem = _check_shape(item, hints[key], f"{path}.{key}" if path else key)
            if problem:
                return problem
        return None
    if origin is list:
        if not isinstance(value, list):
            return f"field {path}: must be a list, not {value!r}"
        (item_type,) = typing.get_args(schema)
        for k, item in enumerate(value):
            problem = _check_shape(item, item_type, f"{path}[{k}]")
            if problem:
                return problem
        return None
    if origin is dict:
        if not isinstance(value, dict):
            return f"field {path}: must be a mapping, not {value!r}"
        _, item_type = typing.get_args(schema)
        for key, item in value.items():
            problem = _check_shape(item, item_type, f"{path}.{key}")
            if problem:
                return problem
        return None
    ok = (isinstance(value, bool) if schema is bool else
          isinstance(value, (int, float)) and not isinstance(value, bool) if schema is float else
          isinstance(value, int) and not isinstance(value, bool) if schema is int else
          isinstance(value, str) if schema is str else True)
    if not ok:
        return f"field {path}: must be {_TYPE_WORDS.get(schema, schema)}, not {value!r}"
    return None


def _distance(a: str, b: str) -> int:
    """Edit distance, to suggest the field a misspelt one was meant to be."""
    row = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        prev, row[0] = row[0], i
        for j, cb in enumerate(b, 1):
            prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
    return row[-1]


# ---------------------------------------------------------------- loading

class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key given twice in one mapping is an error
    (PyYAML keeps the last silently, so a second ``name:`` would win unnoticed)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:          # an unhashable key: the base class says so
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"the key {key!r} is given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def parse_yaml(text: str, what: str):
    """``text`` as plain YAML data; any way the parser fails is one ScenarioError that
    names ``what`` (the file) and, where the parser knows it, the line."""
    try:
        return yaml.load(text, Loader=_StrictLoader)   # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark else ""
        problem = getattr(e, "problem", None) or "is not valid YAML"
        raise ScenarioError(f"{what}:{where} {problem}") from None
    except RecursionError:
        raise ScenarioError(f"{what}: is nested too deeply to be read as YAML") from None
    except Exception as e:  # noqa: BLE001  (whatever else PyYAML raises on hostile input)
        raise ScenarioError(f"{what}: cannot be read as YAML ({type(e).__name__}: "
                            f"{str(e).splitlines()[0] if str(e) else 'no detail'})") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read, check and return a scenario; any problem raises ScenarioError."""
    path = Path(path)
    text, raw = read_scenario_file(path)
    return scenario_from_data(raw, str(path), text=text)


def read_scenario_file(path: Path, what: str = "scenario") -> tuple[str, object]:
    """The text of a scenario (or sweep) file and its YAML data, or ScenarioError."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{what} {path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{what} {path}: is a folder, not a {what} file") from None
    except OSError as e:
        raise ScenarioError(f"{what} {path}: cannot be read ({e.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise ScenarioError(f"{what} {path}: line {line} is not UTF-8 text") from None
    raw = parse_yaml(text, f"{what} {path}")
    if raw is None:
        raise ScenarioError(f"{what} {path}: the file is empty")
    return text, raw


def scenario_from_data(raw, source: str, relative_to: Path | None = None,
                       text: str | None = None) -> Scenario:
    """A checked Scenario from YAML data (``text``, when given, is that data as written);
    errors read "scenario SOURCE: ...". Relative paths are taken from ``relative_to``
    (default: the folder of ``source``)."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        problem = _check_shape(raw, Scenario, "")
    except RecursionError:     # a YAML alias that contains itself
        problem = "an alias refers to itself"
    if problem:
        raise ScenarioError(f"scenario {source}: {problem}")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text if text is not None else
                                   yaml.safe_dump(raw, sort_keys=False))
    except Exception as e:  # the structural check should have caught it; say it plainly
        raise ScenarioError(f"scenario {source}: {str(e).splitlines()[0]}") from None
    scenario.source = source
    scenario.relative_to = str(relative_to) if relative_to is not None else ""
    check_scenario(scenario)
    return scenario


def _fail(scenario: Scenario, field_name: str, message: str) -> ScenarioError:
    return ScenarioError(f"scenario {scenario.source}: field {field_name}: {message}")


def check_scenario(s: Scenario) -> None:
    """The checks of meaning; raises ScenarioError naming the field."""
    if s.name and (not PLAIN_NAME.fullmatch(s.name) or set(s.name) == {"."}):
        raise _fail(s, "name", f"must be a plain name (letters, digits, '-', '_', '.'), "
                               f"since it names the output folder, not {s.name!r}")
    if not 0 <= s.random_seed < 2**32:
        raise _fail(s, "random_seed", f"must be a whole number from 0 to 2^32 - 1, "
                                      f"not {s.random_seed}")
    for name, grid_config in (("teaching.grid", s.teaching.grid),
                              ("collaboration.grid", s.collaboration.grid)):
        try:
            grid = grid_config.grid()
        except GridError as e:
            raise _fail(s, name, str(e)) from None
        if grid.n > MAX_GRID_LOCATIONS:
            raise _fail(s, name, f"a {grid} grid has {grid.n} locations, more than the "
                                 f"{MAX_GRID_LOCATIONS} this tool plans for")
        depth, width = s.workcell.grid_placement().extent(grid)
        zone_x, zone_y = s.workcell.assembly_zone_size
        if depth > zone_x + 1e-9 or width > zone_y + 1e-9:
            raise _fail(s, name, f"a {grid} grid of {s.workcell.cell_size * 100:.0f} cm cells "
                                 f"needs {depth:.2f} m x {width:.2f} m, larger than the "
                                 f"{zone_x:.2f} m x {zone_y:.2f} m assembly zone")
    if s.teaching.demonstrations < 1:
        raise _fail(s, "teaching.demonstrations", "at least one demonstration is needed")
    if s.teaching.grid.grid().n < 2:
        raise _fail(s, "teaching.grid", "a demonstration needs at least two locations to "
                                        "show an order")
    first = s.collaboration.human_first_placements
    if not 1 <= first < s.collaboration.grid.grid().n:
        raise _fail(s, "collaboration.human_first_placements",
                    f"must be at least 1 and below the {s.collaboration.grid.grid().n} "
                    f"locations of the grid, not {first}")
    collaborator = "collaboration.human" if s.collaboration.human else "teaching.human"
    for name, human, grid in (
            ("teaching.human", s.teaching.human, s.teaching.grid.grid()),
            (collaborator, s.collaboration_human, s.collaboration.grid.grid())):
        try:
            human.style()
            rules = human.attribute_rules()
        except (StyleError, RuleError) as e:
            raise _fail(s, name, str(e)) from None
        if human.tool_hand not in ("left", "right"):
            raise _fail(s, f"{name}.tool_hand", f"must be left or right, not {human.tool_hand!r}")
        for rate in ("error_rate", "deviation_rate"):
            if not 0.0 <= getattr(human, rate) <= 1.0:
                raise _fail(s, f"{name}.{rate}", f"must be between 0 and 1, not {getattr(human, rate)}")
        _check_stock_fills(s, name, rules, grid)
    _check_learning(s)
    _check_sensor(s)
    try:
        model_file = resolve_model_url(s.workcell.robot_model, s.folder)
    except FileNotFoundError as e:
        raise _fail(s, "workcell.robot_model", str(e)) from None
    problem = _robot_model_problem(model_file, model_file.stat().st_mtime_ns)
    if problem:
        raise _fail(s, "workcell.robot_model", f"{s.workcell.robot_model}: {problem}")
    _check_stack_fits(s)
    _check_person_reaches(s)
    if s.simulation.time_step <= 0:
        raise _fail(s, "simulation.time_step", f"must be positive, not {s.simulation.time_step}")


@functools.lru_cache(maxsize=16)
def _robot_model_problem(path: Path, mtime_ns: int) -> str | None:
    """Why Drake's parser cannot load ``path`` as the YuMi the station drives, or None.
    (Cached by file and modification time: a sweep checks the same file many times.)"""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from tcirl_drake.models.package import add_model_package
    from tcirl_drake.models.yumi import ARM_JOINTS, ARM_SIDE

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_model_package(parser)
    try:
        parser.AddModels(str(path))
    except Exception as e:  # noqa: BLE001  (Drake's parser raises RuntimeError and others)
        first = next((line for line in str(e).splitlines() if line.strip()), type(e).__name__)
        return f"not a model Drake can load ({first[:200]})"
    needed = [f"yumi_joint_{n}_{side}" for side in ARM_SIDE.values() for n in ARM_JOINTS] + \
             [f"gripper_{side}_{j}" for side in ARM_SIDE.values() for j in ("joint", "joint_m")]
    missing = [name for name in needed if not plant.HasJointNamed(name)]
    if missing:
        return (f"not a YuMi model: it has no joint {missing[0]}"
                + (f" (nor {len(missing) - 1} more of the YuMi's)" if len(missing) > 1 else ""))
    return None


def _check_stack_fits(s: Scenario) -> None:
    """Every object's slot lies in the stack zone, which lies on the desk and clear of the
    assembly zone: slots that ran on across the desk would put stock in grid cells, and
    the estimator would count them as placed."""
    w = s.workcell
    x0, x1, y0, y1 = w.stack_zone
    if not (x0 < x1 and y0 < y1):
        raise _fail(s, "workcell.stack_zone", f"must be [x_min, x_max, y_min, y_max] with "
                                              f"each minimum below its maximum, not {w.stack_zone}")
    dx, dy = DESK_SIZE[0] / 2, DESK_SIZE[1] / 2
    if x0 < -dx or x1 > dx or y0 < -dy or y1 > dy:
        raise _fail(s, "workcell.stack_zone", f"{w.stack_zone} reaches beyond the desk "
                                              f"(x and y within +-{dx:.2f} m and +-{dy:.2f} m)")
    (ax, ay, _), (zx, zy) = w.grid_centre, w.assembly_zone_size
    if x0 < ax + zx / 2 and ax - zx / 2 < x1 and y0 < ay + zy / 2 and ay - zy / 2 < y1:
        raise _fail(s, "workcell.stack_zone", f"{w.stack_zone} overlaps the assembly zone "
                                              f"(x {ax - zx / 2:.2f} to {ax + zx / 2:.2f} m, "
                                              f"y {ay - zy / 2:.2f} to {ay + zy / 2:.2f} m)")
    if w.stack_slots_per_row < 1:
        raise _fail(s, "workcell.stack_slots_per_row", f"must be at least 1, not "
                                                       f"{w.stack_slots_per_row}")
    placement, needed = w.stack_placement(), len(w.catalogue())
    inside = lambda k: x0 <= placement.slot(k)[0] <= x1 and y0 <= placement.slot(k)[1] <= y1  # noqa: E731
    fitting = next((k for k in range(needed) if not inside(k)), needed)
    if fitting < needed:
        raise _fail(s, "workcell.parts_per_kind",
                    f"{w.parts_per_kind} parts per kind and {w.fasteners_per_type} fasteners "
                    f"per type need {needed} stack slots, but only the first {fitting} of the "
                    f"slot pattern (rows of {w.stack_slots_per_row}) lie in the stack zone "
                    f"{w.stack_zone}")


def _check_person_reaches(s: Scenario) -> None:
    """The person stands past the desk's edge and reaches every stack object and every
    cell with a hand, leaning or stepping at most BODY_ASSIST beyond ARM_REACH (what MTM-1
    times as a reach; a walk it times otherwise, and the simulated person does not walk)."""
    w = s.workcell
    if len(w.person_position) != 2:
        raise _fail(s, "workcell.person_position", f"must be [x, y] (m), not {w.person_position}")
    x, y = w.person_position
    if x < DESK_SIZE[0] / 2 or abs(y) > DESK_SIZE[1] / 2:
        raise _fail(s, "workcell.person_position",
                    f"{w.person_position} is not beside the desk's far edge (x at least "
                    f"{DESK_SIZE[0] / 2:.2f} m, y within +-{DESK_SIZE[1] / 2:.2f} m)")
    sides = [np.array(p) for p in shoulders((x, y)).values()]
    limit = ARM_REACH + BODY_ASSIST
    placement = w.grid_placement()
    cells = [(f"cell {g.label(k)} of the {name} grid", placement.cell_centre(g, k))
             for name, g in (("teaching", s.teaching.grid.grid()),
                             ("collaboration", s.collaboration.grid.grid())) for k in range(g.n)]
    stock = [(f"the stack's {item.id}", item.position)
             for item in w.stack_placement().stock(w.catalogue())]
    for what, p in cells + stock:
        reach = min(float(np.linalg.norm(np.asarray(p, float) - q)) for q in sides)
        if reach > limit:
            raise _fail(s, "workcell.person_position",
                        f"{what} is {reach:.2f} m from the nearer shoulder of the person "
                        f"standing at {w.person_position}, more than the {limit:.2f} m a hand "
                        f"reaches with the body leaning or stepping under {BODY_ASSIST * 100:.0f} "
                        f"cm (MTM-1 would time a walk, which the simulated person does not make)")


def _check_stock_fills(s: Scenario, name: str, rules: AttributeRules, grid: AssemblyGrid) -> None:
    """Every demonstration and the collaboration start on a full stock: each needs, per
    location, a part kind that the rules allow and a fastener of that part's type, and
    enough of both. Parts are chosen greedily, preferring types with fasteners to spare."""
    catalogue = s.workcell.catalogue()
    fasteners_left: dict[str, int] = {}
    for tool in catalogue.tools:
        fasteners_left[tool.kind.type] = fasteners_left.get(tool.kind.type, 0) + 1
    used: set[str] = set()
    for location in range(grid.n):
        try:
            allowed = [o for o in catalogue.parts if rules.allows(grid, location, o.kind)]
        except RuleError as e:
            raise _fail(s, f"{name}.rules", str(e)) from None
        free = [o for o in allowed if o.id not in used]
        need = rules.required(grid, location)
        what = ", ".join(f"{a} {v}" for a, v in need.items()) or "any"
        if not free:
            raise _fail(s, f"{name}.rules",
                        f"the stock cannot fill the {grid} task: location {grid.label(location)} "
                        f"needs a part with {what} and "
                        + ("none is left" if allowed else "the stock has no such part"))
        fastened = [o for o in free if fasteners_left.get(o.kind.get("shape"), 0) > 0]
        if not fastened:
            shapes = sorted({o.kind.get("shape") for o in free})
            raise _fail(s, f"{name}.rules",
                        f"the stock cannot fill the {grid} task: location {grid.label(location)} "
                        f"needs a part with {what}, and the fasteners its parts take "
                        f"({', '.join(shapes)}) are used up by the locations before it "
                        f"(workcell.fasteners_per_type is {s.workcell.fasteners_per_type})")
        part = max(fastened, key=lambda o: fasteners_left[o.kind.get("shape")])
        used.add(part.id)
        fasteners_left[part.kind.get("shape")] -= 1


def _check_learning(s: Scenario) -> None:
    le = s.learning
    if not 0.0 <= le.p_he < 0.5:
        raise _fail(s, "learning.p_he", f"must be at least 0 and below 0.5, not {le.p_he}")
    if not 0.0 <= le.gamma < 1.0:
        raise _fail(s, "learning.gamma", f"must be at least 0 and below 1, not {le.gamma}")
    if le.planner not in PLANNERS:
        raise _fail(s, "learning.planner", f"must be one of {', '.join(PLANNERS)}, not {le.planner!r}")
    if le.irl_l2 <= 0:
        raise _fail(s, "learning.irl_l2", f"must be positive, not {le.irl_l2}")
    if le.irl_max_iterations < 1:
        raise _fail(s, "learning.irl_max_iterations", "must be at least 1")


def _check_sensor(s: Scenario) -> None:
    se = s.sensor
    if not 1.0 <= se.rate_hz <= 1000.0:
        raise _fail(s, "sensor.rate_hz", f"must be between 1 and 1000 Hz, not {se.rate_hz}")
    for name in ("dropout_rate", "misidentification_rate"):
        value = getattr(se, name)
        if not 0.0 <= value < 1.0:
            raise _fail(s, f"sensor.{name}", f"must be at least 0 and below 1, not {value}")
    if not 0.0 <= se.position_noise_m <= 0.1:
        raise _fail(s, "sensor.position_noise_m", f"must be between 0 and 0.1 m, "
                                                  f"not {se.position_noise_m}")
