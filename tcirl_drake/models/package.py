"""Our own models, resolved offline: ``package://tcirl_drake_models/...`` maps to
``models/`` through its ``package.xml``."""

from __future__ import annotations

from pathlib import Path

from tcirl_drake.task.objects import ObjectInfo, PartKind

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
PACKAGE_NAME = "tcirl_drake_models"
YUMI_URL = f"package://{PACKAGE_NAME}/yumi/yumi.urdf"
WORKSPACE = f"package://{PACKAGE_NAME}/workspace"
PLANNING_FOLDER = "planning"   # workspace/planning: the objects as the planner sees them


def add_model_package(parser) -> None:
    """Make ``package://tcirl_drake_models`` resolvable for a pydrake Parser."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(MODELS_DIR / "package.xml"))


def resolve_model_url(url: str, relative_to: Path | None = None) -> Path:
    """The file behind a model URL: ``package://tcirl_drake_models/...``, ``file://...``
    or a path (relative paths are taken from ``relative_to``, e.g. the scenario's folder).
    Raises FileNotFoundError naming the URL when there is no such file."""
    prefix = f"package://{PACKAGE_NAME}/"
    if url.startswith(prefix):
        path = MODELS_DIR / url[len(prefix):]
    elif url.startswith("package://"):
        raise FileNotFoundError(f"{url} names a package other than {PACKAGE_NAME}, which "
                                f"cannot be resolved offline")
    else:
        path = Path(url[len("file://"):] if url.startswith("file://") else url)
        if not path.is_absolute() and relative_to is not None:
            path = relative_to / path
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {url} ({path})")
    return path.resolve()


def model_file_url(url: str, relative_to: Path | None = None) -> str:
    """A URL the Drake parser can load: our package URLs as they are, files as file://."""
    if url.startswith(f"package://{PACKAGE_NAME}/"):
        return url
    return resolve_model_url(url, relative_to).as_uri()


def object_model_file(info: ObjectInfo) -> str:
    if isinstance(info.kind, PartKind):
        return f"{WORKSPACE}/part_{info.kind.get('colour')}_{info.kind.get('shape')}.sdf"
    return f"{WORKSPACE}/fastener_{info.kind.type}.sdf"


def planning_model_url(url: str) -> str:
    """The model the robot's planner loads for ``url``: an object's in workspace/planning
    (the same model without the feet it stands on in the physics; see make_workspace.py),
    anything else as it is."""
    name = url.rsplit("/", 1)[-1]
    if url == f"{WORKSPACE}/{name}" and (MODELS_DIR / "workspace" / PLANNING_FOLDER / name).is_file():
        return f"{WORKSPACE}/{PLANNING_FOLDER}/{name}"
    return url


def object_body_name(info: ObjectInfo) -> str:
    if isinstance(info.kind, PartKind):
        return f"part_{info.kind.get('colour')}_{info.kind.get('shape')}"
    return f"fastener_{info.kind.type}"
