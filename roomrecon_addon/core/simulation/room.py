"""The room description: a JSON file, and the three built-in rooms.

    {"name": "sample",
     "corners": [[0, 0], [0, 4], [5, 4], [5, 0]],   # clockwise seen from above (+Z up)
     "closed": true,                                 # false: the corners form an open chain
     "floor_height": 0.0, "ceiling_height": 2.6,
     "textures": {"walls": TEXTURE, "floor": TEXTURE, "ceiling": TEXTURE, "wall_01": TEXTURE},
     "items": [{"kind": "picture" | "door" | "window", "wall": 1, "u": 1.2, "z": 1.0,
                "width": 1.0, "height": 0.8, "texture": TEXTURE}],
     "furniture": [{"kind": "box" | "table", "center": [x, y], "size": [sx, sy, sz],
                    "yaw_deg": 0.0, "texture": TEXTURE}],
     "lights": [{"position": [x, y, z], "intensity": 0.6}], "ambient": 0.6}

Wall i runs from corner i to corner i + 1. An item's `u` is the distance of its left edge
from that wall's first corner and `z` its bottom edge above the floor. TEXTURE is described
in textures.py: a procedural pattern or an image file.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from ..formats.jsondoc import load_json, malformed_as_format_error, require
from ..layout import Layout, Opening, layout_from_corners, signed_area

ITEM_KINDS = ("picture", "door", "window")
FURNITURE_KINDS = ("box", "table")


@dataclass
class WallItem:
    """A picture, door or window: a textured rectangle on a wall."""

    kind: str
    wall: int
    u: float
    z: float
    width: float
    height: float
    texture: dict


@dataclass
class Furniture:
    """A box (or a table: a top on four legs) standing on the floor."""

    kind: str
    center: np.ndarray
    size: np.ndarray
    yaw_deg: float
    texture: dict


@dataclass
class Light:
    """A ceiling lamp; `intensity` is the irradiance it gives 1 m straight below it."""

    position: np.ndarray
    intensity: float


@dataclass
class Room:
    """A room to simulate, in Blender's world (metres, +Z up)."""

    name: str
    corners: np.ndarray
    closed: bool
    floor_height: float
    ceiling_height: float
    textures: dict
    items: list[WallItem] = field(default_factory=list)
    furniture: list[Furniture] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    ambient: float = 0.6
    source_dir: Path | None = None

    def layout(self) -> Layout:
        """The room's exact layout, doors and windows as openings."""
        layout = layout_from_corners(self.corners, self.floor_height, self.ceiling_height,
                                     source=self.name, closed=self.closed)
        for item in self.items:
            if item.kind in ("door", "window"):
                bottom = self.floor_height + item.z
                layout.walls[item.wall].openings.append(
                    Opening(item.kind, item.u, item.u + item.width, bottom, bottom + item.height))
        return layout

    def texture_for(self, plane: str) -> dict:
        """The texture of a plane: its own entry, else the walls' entry for a wall."""
        if plane in self.textures:
            return self.textures[plane]
        return self.textures["walls"] if plane.startswith("wall_") else self.textures[plane]


def room_from_document(document: dict, source: str | Path = "room") -> Room:
    """Validate a room document and build the Room."""
    with malformed_as_format_error(Path(source), "room"):
        corners = np.asarray(require(document, "corners", source, list), dtype=float)
        closed = bool(document.get("closed", True))
        if corners.ndim != 2 or corners.shape[1] != 2 or len(corners) < (3 if closed else 4):
            raise ScanFormatError(source, "corners must be at least 3 (x, y) pairs (4 if open)")
        if closed and signed_area(corners) > 0:
            raise ScanFormatError(source, "corners must run clockwise seen from above (+Z up)")
        textures = require(document, "textures", source, dict)
        for key in ("walls", "floor", "ceiling"):
            require(textures, key, source, dict)
        room = Room(
            name=str(document.get("name", Path(str(source)).stem)), corners=corners,
            closed=closed, floor_height=float(require(document, "floor_height", source, float)),
            ceiling_height=float(require(document, "ceiling_height", source, float)),
            textures=textures,
            items=[_item(entry, source) for entry in document.get("items", [])],
            furniture=[_furniture(entry, source) for entry in document.get("furniture", [])],
            lights=[Light(np.asarray(require(e, "position", source, list), dtype=float),
                          float(e.get("intensity", 0.6))) for e in document.get("lights", [])],
            ambient=float(document.get("ambient", 0.6)),
            source_dir=Path(source).parent if isinstance(source, Path) else None)
        layout = room.layout()
        if not np.allclose(layout.walls[0].start, corners[0]):
            raise ScanFormatError(source, "an open chain of corners must run clockwise seen "
                                          "from above, the room on its right")
        for item in room.items:
            _check_item(item, layout, source)
    return room


def _item(entry, source) -> WallItem:
    kind = require(entry, "kind", source, str)
    if kind not in ITEM_KINDS:
        raise ScanFormatError(source, f"item kind must be one of {ITEM_KINDS}, got {kind!r}")
    return WallItem(kind, int(require(entry, "wall", source, int)),
                    *(float(require(entry, k, source, float)) for k in ("u", "z", "width", "height")),
                    texture=require(entry, "texture", source, dict))


def _check_item(item: WallItem, layout: Layout, source) -> None:
    if not 0 <= item.wall < len(layout.walls):
        raise ScanFormatError(source, f"{item.kind} on wall {item.wall}; the room has "
                                      f"{len(layout.walls)} walls")
    wall = layout.walls[item.wall]
    if item.u < 0 or item.u + item.width > wall.length + 1e-9 or item.z < 0 \
            or item.z + item.height > wall.height + 1e-9 or item.width <= 0 or item.height <= 0:
        raise ScanFormatError(source, f"{item.kind} on wall {item.wall} does not fit on it")


def _furniture(entry, source) -> Furniture:
    kind = entry.get("kind", "box")
    if kind not in FURNITURE_KINDS:
        raise ScanFormatError(source, f"furniture kind must be one of {FURNITURE_KINDS}")
    size = np.asarray(require(entry, "size", source, list), dtype=float)
    center = np.asarray(require(entry, "center", source, list), dtype=float)
    if size.shape != (3,) or center.shape != (2,) or np.any(size <= 0):
        raise ScanFormatError(source, "furniture needs center [x, y] and a positive size [sx, sy, sz]")
    return Furniture(kind, center, size, float(entry.get("yaw_deg", 0.0)),
                     require(entry, "texture", source, dict))


def load_room(name_or_path: str | Path) -> Room:
    """A built-in room by name (sample, lshape, open), or a room JSON file."""
    if str(name_or_path) in BUILTIN_ROOMS:
        return room_from_document(copy.deepcopy(BUILTIN_ROOMS[str(name_or_path)]),
                                  str(name_or_path))
    path = Path(name_or_path)
    if not path.is_file():
        raise ScanFormatError(path, f"no such room file; built-in rooms: {sorted(BUILTIN_ROOMS)}")
    return room_from_document(load_json(path), path)


_WALL_PAINT = {"pattern": "paint", "color": [0.86, 0.83, 0.76], "seed": 1}
_CEILING = {"pattern": "tiles", "color": [0.93, 0.93, 0.9], "grout": [0.7, 0.7, 0.68],
            "tile_size": 0.6, "seed": 2}
_FLOOR = {"pattern": "planks", "color": [0.55, 0.38, 0.22], "plank_width": 0.2,
          "plank_length": 1.4, "seed": 3}
_LIGHTS = [{"position": [1.6, 1.4, 2.1], "intensity": 1.0},
           {"position": [3.4, 2.6, 2.1], "intensity": 1.0}]

BUILTIN_ROOMS: dict[str, dict] = {
    "sample": {
        "name": "sample", "corners": [[0, 0], [0, 4], [5, 4], [5, 0]], "closed": True,
        "floor_height": 0.0, "ceiling_height": 2.6,
        "textures": {"walls": _WALL_PAINT, "floor": _FLOOR, "ceiling": _CEILING,
                     "wall_01": {"pattern": "brick", "color": [0.72, 0.42, 0.32],
                                 "tile_size": 2.0, "seed": 4}},
        "items": [
            {"kind": "picture", "wall": 1, "u": 1.0, "z": 1.0, "width": 1.0, "height": 1.0,
             "texture": {"image": "skimage:astronaut"}},
            {"kind": "picture", "wall": 1, "u": 3.0, "z": 1.1, "width": 1.2, "height": 0.8,
             "texture": {"image": "skimage:coffee"}},
            {"kind": "picture", "wall": 2, "u": 1.4, "z": 1.0, "width": 1.2, "height": 0.8,
             "texture": {"image": "skimage:chelsea"}},
            {"kind": "door", "wall": 0, "u": 2.6, "z": 0.0, "width": 0.9, "height": 2.05,
             "texture": {"pattern": "planks", "color": [0.45, 0.3, 0.2], "plank_width": 0.15,
                         "plank_length": 2.05, "seed": 5}},
            {"kind": "window", "wall": 3, "u": 1.5, "z": 0.9, "width": 1.6, "height": 1.1,
             "texture": {"image": "skimage:rocket"}},
        ],
        "furniture": [
            {"kind": "box", "center": [2.2, 3.55], "size": [1.8, 0.8, 0.8], "yaw_deg": 0.0,
             "texture": {"pattern": "paint", "color": [0.25, 0.35, 0.55], "seed": 6}},
            {"kind": "table", "center": [2.6, 1.8], "size": [1.2, 0.8, 0.75], "yaw_deg": 15.0,
             "texture": {"pattern": "planks", "color": [0.6, 0.45, 0.3], "plank_width": 0.1,
                         "plank_length": 1.2, "seed": 7}},
            {"kind": "box", "center": [4.72, 0.6], "size": [0.5, 0.9, 1.2], "yaw_deg": 0.0,
             "texture": {"pattern": "paint", "color": [0.8, 0.78, 0.74], "seed": 8}},
        ],
        "lights": _LIGHTS, "ambient": 0.75,
    },
    "lshape": {
        "name": "lshape", "corners": [[0, 0], [0, 5], [3, 5], [3, 2.5], [6, 2.5], [6, 0]],
        "closed": True, "floor_height": 0.0, "ceiling_height": 2.5,
        "textures": {"walls": _WALL_PAINT, "floor": {"pattern": "tiles",
                                                     "color": [0.75, 0.72, 0.66],
                                                     "grout": [0.4, 0.4, 0.4],
                                                     "tile_size": 0.4, "seed": 9},
                     "ceiling": _CEILING,
                     "wall_03": {"pattern": "gravel", "color": [0.7, 0.66, 0.6],
                                 "tile_size": 0.8, "seed": 10}},
        "items": [
            {"kind": "picture", "wall": 0, "u": 1.5, "z": 1.0, "width": 1.0, "height": 1.0,
             "texture": {"image": "skimage:astronaut"}},
            {"kind": "picture", "wall": 4, "u": 1.0, "z": 1.0, "width": 1.2, "height": 0.8,
             "texture": {"image": "skimage:rocket"}},
            {"kind": "door", "wall": 5, "u": 2.0, "z": 0.0, "width": 0.9, "height": 2.05,
             "texture": {"pattern": "planks", "color": [0.45, 0.3, 0.2], "plank_width": 0.15,
                         "plank_length": 2.05, "seed": 11}},
        ],
        "furniture": [
            {"kind": "box", "center": [0.45, 3.8], "size": [0.8, 1.6, 0.9], "yaw_deg": 0.0,
             "texture": {"pattern": "paint", "color": [0.3, 0.5, 0.35], "seed": 12}},
            {"kind": "table", "center": [4.5, 1.2], "size": [1.0, 1.0, 0.75], "yaw_deg": 0.0,
             "texture": {"pattern": "planks", "color": [0.6, 0.45, 0.3], "plank_width": 0.1,
                         "plank_length": 1.0, "seed": 13}},
        ],
        "lights": [{"position": [1.5, 2.5, 2.0], "intensity": 1.0},
                   {"position": [4.5, 1.25, 2.0], "intensity": 1.0}],
        "ambient": 0.75,
    },
    "open": {
        "name": "open", "corners": [[0, 0], [0, 4], [5, 4], [5, 0]], "closed": False,
        "floor_height": 0.0, "ceiling_height": 2.6,
        "textures": {"walls": {"pattern": "paint", "color": [0.8, 0.84, 0.86], "seed": 14},
                     "floor": _FLOOR, "ceiling": _CEILING,
                     "wall_01": {"pattern": "grass", "color": [0.5, 0.7, 0.4],
                                 "tile_size": 0.7, "seed": 15}},
        "items": [
            {"kind": "picture", "wall": 1, "u": 2.0, "z": 1.0, "width": 1.2, "height": 0.8,
             "texture": {"image": "skimage:chelsea"}},
            {"kind": "window", "wall": 0, "u": 1.2, "z": 0.9, "width": 1.4, "height": 1.1,
             "texture": {"image": "skimage:coffee"}},
        ],
        "furniture": [
            {"kind": "box", "center": [4.6, 2.0], "size": [0.6, 1.4, 1.0], "yaw_deg": 0.0,
             "texture": {"pattern": "paint", "color": [0.55, 0.3, 0.3], "seed": 16}},
        ],
        "lights": _LIGHTS, "ambient": 0.75,
    },
}
