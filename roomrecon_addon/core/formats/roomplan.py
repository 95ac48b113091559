"""Apple RoomPlan layouts: CapturedRoom JSON (versions 1 and 2) and parametric USDZ.

JSON surfaces (walls, doors, windows, openings) carry `dimensions` [width, height, depth]
and a column-major `transform` in ARKit's world (+y up) whose x axis runs along the wall.
Version 2 adds `story`, `floors` (with `polygonCorners` in the floor's own frame) and
`sections`. A USDZ holds the same walls as thin scaled boxes named Wall*, read through
Blender's USD importer (see roomrecon_addon.blender.usd_roomplan) into `UsdMesh` records.
A RoomPlan file alone imports as a layout-only scan with 0 frames.
"""

from __future__ import annotations

import functools
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import conventions
from ..errors import MissingDependencyError, ScanFormatError
from ..layout import Layout, LayoutObject
from ..scan import Scan
from .jsondoc import load_json, malformed_as_format_error, require
from .layout_assembly import MAX_WALLS, OpeningBox, WallSegment, assemble_layout

NAME = "roomplan"
SURFACE_KINDS = {"doors": "door", "windows": "window", "openings": "opening"}


@dataclass
class UsdMesh:
    """One mesh object of an imported USDZ: its name, group names and world vertices."""

    name: str
    groups: tuple[str, ...]
    vertices: np.ndarray


#: Index files of the scan formats, never taken for a RoomPlan layout.
OTHER_FORMATS_FILES = ("scan.json", "transforms.json", "metadata.json", "layout.json")


def _looks_like_roomplan_json(path: Path) -> bool:
    """A CapturedRoom document: a `walls` list whose surfaces carry a transform."""
    try:
        document = parsed_json(path)
    except (OSError, ScanFormatError):
        return False
    walls = document.get("walls") if isinstance(document, dict) else None
    return isinstance(walls, list) and all(isinstance(w, dict) and "transform" in w
                                           for w in walls)


def parsed_json(path: Path) -> Any:
    """The JSON document of a file, parsed once for detecting the format and reading it
    (a RoomPlan file may be megabytes); parsed again when the file changes."""
    status = path.stat()
    return _parsed_json(path.resolve(), status.st_mtime_ns, status.st_size)


@functools.lru_cache(maxsize=1)
def _parsed_json(path: Path, modified_ns: int, size: int) -> Any:
    return load_json(path)


def find_roomplan_file(folder: Path) -> Path | None:
    """A RoomPlan JSON (preferred) or USDZ file directly inside `folder`."""
    for candidate in sorted(folder.glob("*.json")):
        if candidate.name not in OTHER_FORMATS_FILES and _looks_like_roomplan_json(candidate):
            return candidate
    return next(iter(sorted(folder.glob("*.usdz"))), None)


def detect(path: Path) -> str | None:
    """This format for a RoomPlan .json/.usdz file, or a folder holding only such a file."""
    if path.is_file():
        if path.suffix.lower() == ".usdz" or (path.suffix.lower() == ".json"
                                               and _looks_like_roomplan_json(path)):
            return NAME
        return None
    return NAME if path.is_dir() and find_roomplan_file(path) is not None else None


def read(path: Path, options) -> Scan:
    """A layout-only scan (0 frames) from a RoomPlan file or a folder holding one."""
    layout_file = path if path.is_file() else find_roomplan_file(path)
    layout, warnings = read_layout(layout_file, options)
    return Scan(root=path if path.is_dir() else path.parent, format=NAME, layout=layout,
                warnings=warnings)


def read_layout(path: Path, options) -> tuple[Layout, list[str]]:
    """The layout of a RoomPlan .json or .usdz file, with warnings about what was merged."""
    if path.suffix.lower() == ".usdz":
        if options.usdz_reader is None:
            raise MissingDependencyError(f"{path}: reading USDZ needs Blender's USD importer; "
                                         "run inside Blender or with the bpy module")
        check_usdz_archive(path)
        return layout_from_usd_meshes(options.usdz_reader(path), path)
    if not path.is_file():
        raise ScanFormatError(path, "file is missing")
    document = parsed_json(path)
    with malformed_as_format_error(path, "RoomPlan CapturedRoom"):
        return layout_from_captured_room(document, path, options.story)


def check_usdz_archive(path: Path) -> None:
    """ScanFormatError unless the file is a whole USDZ: an uncompressed zip archive whose first
    entry is a USD layer and whose entries pass their checksums. USD's own reader would print
    several lines of C++ errors for an empty, cut or foreign file."""
    try:
        with zipfile.ZipFile(path) as archive:
            entries = archive.infolist()
            if not entries or Path(entries[0].filename).suffix.lower() not in USD_LAYERS:
                raise ScanFormatError(path, "USDZ archive does not begin with a USD layer")
            if any(entry.compress_type != zipfile.ZIP_STORED for entry in entries):
                raise ScanFormatError(path, "USDZ archive has compressed entries (USDZ "
                                            "stores them uncompressed)")
            damaged = archive.testzip()
    except (zipfile.BadZipFile, EOFError, ValueError) as error:
        raise ScanFormatError(path, "not a whole USDZ archive (empty, cut short or another "
                                    f"kind of file: {error})") from error
    if damaged is not None:
        raise ScanFormatError(path, f"USDZ archive is damaged ({damaged} fails its checksum)")


#: The file types of a USD layer, the first entry of a USDZ archive.
USD_LAYERS = (".usda", ".usdc", ".usd")


def _surface_frame(surface, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A surface's transform in Blender's world, and its dimensions."""
    values = require(surface, "transform", path, list)
    if len(values) != 16:
        raise ScanFormatError(path, f"a transform needs 16 floats, got {len(values)}")
    matrix = conventions.arkit_transform_to_blender(conventions.column_major_to_matrix(values))
    dimensions = np.asarray(require(surface, "dimensions", path, list), dtype=float)
    if dimensions.shape != (3,) or not np.all(np.isfinite(dimensions)) \
            or not np.all(np.isfinite(matrix)):
        raise ScanFormatError(path, "a surface has malformed dimensions or transform")
    return matrix, dimensions


def _story_of(item) -> int:
    return int(item.get("story", 0) or 0)


def _category(item) -> str:
    category = item.get("category", "object")
    if isinstance(category, dict) and category:
        return str(next(iter(category)))
    return str(category)


def layout_from_captured_room(document, path: Path, story: int | None) -> tuple[Layout, list[str]]:
    """Walls, openings, objects and the floor of one story of a CapturedRoom document."""
    walls = require(document, "walls", path, list)
    if len(walls) > MAX_WALLS:  # before any per-wall work
        raise ScanFormatError(path, f"holds {len(walls)} walls; a room has at most "
                                    f"{MAX_WALLS} (is it one room?)")
    stories = sorted({_story_of(w) for w in walls})
    if not stories:
        raise ScanFormatError(path, "a room needs at least 3 walls, found 0")
    chosen = stories[0] if story is None else story
    if chosen not in stories:
        raise ScanFormatError(path, f"story {chosen} not found; stories: {stories}")
    warnings = [f"{path}: several stories {stories}; imported story {chosen}"] \
        if len(stories) > 1 else []
    segments = [_wall_segment(w, path) for w in walls if _story_of(w) == chosen]
    openings = [_opening_box(item, kind, path)
                for key, kind in SURFACE_KINDS.items()
                for item in document.get(key, []) if _story_of(item) == chosen]
    objects = [LayoutObject(_category(o), *_surface_frame(o, path))
               for o in document.get("objects", []) if _story_of(o) == chosen]
    floor_height, polygon = _floor(document, path, chosen)
    layout, assembly_warnings = assemble_layout(segments, openings, path, objects,
                                                floor_height=floor_height,
                                                floor_polygon=polygon)
    layout.source = str(path)
    return layout, warnings + [f"{path}: {w}" for w in assembly_warnings]


def _wall_segment(wall, path: Path) -> WallSegment:
    matrix, (width, height, _) = _surface_frame(wall, path)
    centre, along = matrix[:3, 3], matrix[:3, 0]
    along = along / max(np.linalg.norm(along[:2]), 1e-12)
    half = along[:2] * width / 2
    return WallSegment(centre[:2] - half, centre[:2] + half, float(centre[2] - height / 2),
                       float(centre[2] + height / 2), str(wall.get("identifier", "")))


def _opening_box(item, kind: str, path: Path) -> OpeningBox:
    matrix, (width, height, _) = _surface_frame(item, path)
    return OpeningBox(kind, matrix[:3, 3].copy(), float(width), float(height),
                      str(item.get("parentIdentifier") or ""))


def _floor(document, path: Path, story: int) -> tuple[float | None, np.ndarray | None]:
    """Height and world polygon of the story's floor, when the document has one."""
    for floor in document.get("floors", []) or []:
        if _story_of(floor) != story:
            continue
        matrix, _ = _surface_frame(floor, path)
        corners = np.asarray(floor.get("polygonCorners") or np.zeros((0, 3)), dtype=float)
        polygon = None
        if corners.ndim == 2 and corners.shape[1] == 3 and len(corners) >= 3:
            polygon = (corners @ matrix[:3, :3].T + matrix[:3, 3])[:, :2]
        return float(matrix[2, 3]), polygon
    return None, None


def layout_from_usd_meshes(meshes: list[UsdMesh], path: Path) -> tuple[Layout, list[str]]:
    """Walls, openings and floor height from the meshes of an imported RoomPlan USDZ."""
    def kind_of(mesh: UsdMesh) -> str:
        return mesh.name.rstrip("0123456789_.").lower()

    segments = [_segment_from_vertices(m.vertices, m.name) for m in meshes if kind_of(m) == "wall"]
    if len(segments) < 3:
        raise ScanFormatError(path, f"a room needs at least 3 walls (meshes named Wall*), "
                                    f"found {len(segments)}")
    openings = [_opening_from_vertices(m.vertices, kind_of(m)) for m in meshes
                if kind_of(m) in SURFACE_KINDS.values()]
    floors = [m for m in meshes if kind_of(m) == "floor"]
    floor_height = float(np.median([f.vertices[:, 2].mean() for f in floors])) if floors else None
    objects = [_object_from_vertices(m.vertices, kind_of(m)) for m in meshes
               if "Object_grp" in m.groups]
    layout, warnings = assemble_layout(segments, openings, path, objects,
                                       floor_height=floor_height)
    layout.source = str(path)
    return layout, [f"{path}: {w}" for w in warnings]


def _principal_axes(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre, long axis and short axis of the vertices' footprint in the floor plane."""
    xy = vertices[:, :2]
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
    _, _, axes = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)
    return centre, axes[0], np.array([-axes[0][1], axes[0][0]])


def _segment_from_vertices(vertices: np.ndarray, name: str) -> WallSegment:
    """A wall's centre line from a thin box: its long extent, at mid-thickness."""
    _, long_axis, short_axis = _principal_axes(vertices)
    along = vertices[:, :2] @ long_axis
    across = vertices[:, :2] @ short_axis
    offset = (across.min() + across.max()) / 2 * short_axis
    return WallSegment(along.min() * long_axis + offset, along.max() * long_axis + offset,
                       float(vertices[:, 2].min()), float(vertices[:, 2].max()), name,
                       thickness=float(np.ptp(across)))


def _opening_from_vertices(vertices: np.ndarray, kind: str) -> OpeningBox:
    _, long_axis, _ = _principal_axes(vertices)
    along = vertices[:, :2] @ long_axis
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    return OpeningBox(kind, centre, float(np.ptp(along)), float(np.ptp(vertices[:, 2])))


def _object_from_vertices(vertices: np.ndarray, category: str) -> LayoutObject:
    """An upright oriented box around an object's vertices."""
    _, long_axis, short_axis = _principal_axes(vertices)
    rotation = np.eye(3)
    rotation[:2, 0], rotation[:2, 1] = long_axis, short_axis
    if np.linalg.det(rotation) < 0:
        rotation[:, 1] *= -1
    local = vertices @ rotation
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = rotation @ ((local.min(axis=0) + local.max(axis=0)) / 2)
    return LayoutObject(category, matrix, np.ptp(local, axis=0))
