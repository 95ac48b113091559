"""The simulated room as ray-castable primitives: wall rectangles, floor and ceiling
polygons, and furniture boxes. Casting is exact and vectorised in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout_geometry import floor_outline, point_in_polygon
from .room import Room

NO_HIT = -1


@dataclass(frozen=True)
class Box:
    """An upright box: centre (x, y, z), half extents along its own axes, yaw about +Z."""

    center: np.ndarray
    half: np.ndarray
    yaw: float
    furniture: int

    @property
    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def corners(self) -> np.ndarray:
        """The eight corners in world coordinates."""
        signs = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)])
        return (signs * self.half) @ self.rotation.T + self.center


@dataclass
class RoomGeometry:
    """Everything a ray can hit. Primitive ids: walls, then floor, ceiling, then boxes."""

    room: Room
    wall_starts: np.ndarray
    wall_ends: np.ndarray
    outline: np.ndarray
    boxes: list[Box]

    @property
    def plane_names(self) -> list[str]:
        """Names of the layout planes, in primitive-id order."""
        return [f"wall_{i:02d}" for i in range(len(self.wall_starts))] + ["floor", "ceiling"]

    @property
    def first_box_id(self) -> int:
        return len(self.wall_starts) + 2

    def cast(self, origins: np.ndarray, directions: np.ndarray, planes: bool = True,
             boxes: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit distance along each ray (inf if none) and the primitive id (or -1)."""
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        directions = np.asarray(directions, dtype=float).reshape(-1, 3)
        best = np.full(len(origins), np.inf)
        ids = np.full(len(origins), NO_HIT)
        candidates = []
        if planes:
            candidates += [(i, self._hit_wall(i, origins, directions))
                           for i in range(len(self.wall_starts))]
            candidates += [(len(self.wall_starts), self._hit_horizontal(
                self.room.floor_height, origins, directions)),
                (len(self.wall_starts) + 1, self._hit_horizontal(
                    self.room.ceiling_height, origins, directions))]
        if boxes:
            candidates += [(self.first_box_id + k, hit_box(box, origins, directions))
                           for k, box in enumerate(self.boxes)]
        for primitive, t in candidates:
            closer = t < best
            best[closer], ids[closer] = t[closer], primitive
        return best, ids

    def _hit_wall(self, index: int, origins, directions) -> np.ndarray:
        a, b = self.wall_starts[index], self.wall_ends[index]
        along = (b - a) / np.linalg.norm(b - a)
        normal = np.array([along[1], -along[0], 0.0])
        denominator = directions @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.array([*a, 0.0]) - origins) @ normal) / denominator
            points = origins + t[:, None] * directions
        u = (points[:, :2] - a) @ along
        z = points[:, 2]
        inside = ((u >= 0) & (u <= np.linalg.norm(b - a)) & (z >= self.room.floor_height)
                  & (z <= self.room.ceiling_height) & (t > 1e-9))
        return np.where(inside, t, np.inf)

    def _hit_horizontal(self, height: float, origins, directions) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (height - origins[:, 2]) / directions[:, 2]
            points = origins[:, :2] + t[:, None] * directions[:, :2]
        inside = point_in_polygon(points, self.outline) & (t > 1e-9)
        return np.where(inside, t, np.inf)


def hit_box(box: Box, origins, directions) -> np.ndarray:
    """Slab test in the box's own frame; a ray starting inside hits at distance 0."""
    rotation = box.rotation
    local_origins = (origins - box.center) @ rotation
    local_directions = directions @ rotation
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-box.half - local_origins) / local_directions
        t2 = (box.half - local_origins) / local_directions
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = t_far >= np.maximum(t_near, 1e-9)
    return np.where(hit, np.maximum(t_near, 0.0), np.inf)


def furniture_boxes(room: Room) -> list[Box]:
    """Each furniture piece as boxes standing on the floor (a table: a top and four legs)."""
    boxes = []
    for index, piece in enumerate(room.furniture):
        yaw = np.radians(piece.yaw_deg)
        sx, sy, sz = piece.size
        base = np.array([*piece.center, room.floor_height])
        if piece.kind == "box":
            boxes.append(Box(base + [0, 0, sz / 2], np.array([sx, sy, sz]) / 2, yaw, index))
            continue
        top, leg = 0.04, 0.05
        boxes.append(Box(base + [0, 0, sz - top / 2], np.array([sx, sy, top]) / 2, yaw, index))
        c, s = np.cos(yaw), np.sin(yaw)
        for dx in (-1, 1):
            for dy in (-1, 1):
                local = np.array([dx * (sx / 2 - leg), dy * (sy / 2 - leg)])
                offset = np.array([c * local[0] - s * local[1], s * local[0] + c * local[1], 0])
                boxes.append(Box(base + offset + [0, 0, (sz - top) / 2],
                                 np.array([leg, leg, sz - top]) / 2, yaw, index))
    return boxes


def room_geometry(room: Room) -> RoomGeometry:
    """The ray-castable geometry of a room."""
    layout = room.layout()
    return RoomGeometry(room, np.array([w.start for w in layout.walls]),
                        np.array([w.end for w in layout.walls]), floor_outline(layout),
                        furniture_boxes(room))
