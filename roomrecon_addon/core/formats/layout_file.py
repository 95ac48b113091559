"""RoomRecon's own layout file (`layout.json`), and finding a layout beside a scan.

layout.json, in Blender's world (metres, +Z up):
    {"format": "roomrecon-layout", "version": 1,
     "floor_height": z, "ceiling_height": z, "closed": true,
     "corners": [[x, y], ...],              # in loop order; either winding
     "openings": [{"wall": i, "kind": "door", "u": [u0, u1], "z": [z0, z1]}]}
For an open room ("closed": false) the corners form a chain of len(corners) - 1 walls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import LayoutError, ScanFormatError
from ..layout import OPENING_KINDS, Layout, Opening, layout_from_corners, signed_area
from .jsondoc import load_json, malformed_as_format_error, require
from .layout_assembly import MAX_WALLS, check_room_extent
from .jsondoc import write_json

LAYOUT_FILE = "layout.json"


def read_layout_file(path: Path) -> Layout:
    """Read a layout.json into a Layout (walls clockwise, normals into the room)."""
    return layout_from_document(load_json(path), path)


def layout_from_document(document, path: Path) -> Layout:
    """A Layout from a layout.json document read from `path` (named in errors)."""
    with malformed_as_format_error(path, "layout"):
        if require(document, "format", path, str) != "roomrecon-layout":
            raise ScanFormatError(path, "not a roomrecon-layout document")
        closed = bool(document.get("closed", True))
        floor = float(require(document, "floor_height", path, float))
        ceiling = float(require(document, "ceiling_height", path, float))
        corners = require(document, "corners", path, list)
        if len(corners) > MAX_WALLS + 1:
            raise LayoutError(path, f"holds {len(corners)} corners; a room has at most "
                                    f"{MAX_WALLS} walls (is it one room?)")
        layout = layout_from_corners(corners, floor, ceiling, source=path, closed=closed)
        check_room_extent(np.array([wall.start for wall in layout.walls]), path)
        reversed_loop = closed and signed_area(np.asarray(corners, dtype=float)) > 0
        for entry in document.get("openings", []):
            _add_opening(layout, entry, path, reversed_loop, len(corners))
    return layout


def _add_opening(layout: Layout, entry, path: Path, reversed_loop: bool, count: int) -> None:
    kind = require(entry, "kind", path, str)
    if kind not in OPENING_KINDS:
        raise LayoutError(path, f"opening kind must be one of {OPENING_KINDS}, got {kind!r}")
    index = int(require(entry, "wall", path, int))
    if not 0 <= index < len(layout.walls):
        raise LayoutError(path, f"opening on wall {index}, but there are {len(layout.walls)}")
    u0, u1 = (float(v) for v in require(entry, "u", path, list))
    z0, z1 = (float(v) for v in require(entry, "z", path, list))
    if reversed_loop:
        # Reversing the loop turns the wall from corner i to i+1 into wall count-2-i,
        # walked the other way.
        index = (count - 2 - index) % count
        wall = layout.walls[index]
        u0, u1 = wall.length - u1, wall.length - u0
    layout.walls[index].openings.append(Opening(kind, u0, u1, z0, z1))


def layout_to_document(layout: Layout) -> dict:
    """The layout.json document of a layout (walls already clockwise)."""
    corners = [w.start.tolist() for w in layout.walls]
    if not layout.closed:
        corners.append(layout.walls[-1].end.tolist())
    return {
        "format": "roomrecon-layout", "version": 1,
        "floor_height": layout.floor_height, "ceiling_height": layout.ceiling_height,
        "closed": layout.closed, "corners": corners,
        "openings": [{"wall": i, "kind": o.kind, "u": [o.u0, o.u1], "z": [o.z0, o.z1]}
                     for i, o in layout.openings()],
    }


def write_layout_file(layout: Layout, path: Path) -> None:
    """Write a layout as layout.json."""
    write_json(path, layout_to_document(layout))


def find_layout(folder: Path, options) -> tuple[Layout | None, list[str]]:
    """The layout stored beside a scan: layout.json, else a RoomPlan .json or .usdz file."""
    from . import roomplan

    own = folder / LAYOUT_FILE
    if own.is_file():
        return read_layout_file(own), []
    roomplan_file = roomplan.find_roomplan_file(folder)
    if roomplan_file is None:
        return None, []
    return roomplan.read_layout(roomplan_file, options)
