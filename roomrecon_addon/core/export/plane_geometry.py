"""The layout planes reverted to light geometry with UVs for their plane images (paper 3.7).

Each wall goes back to its two-triangle quad, with UVs from its four corners; the floor and
the ceiling become their outline polygon, with UVs from the MBB plane frame. UVs follow the
Plane2Image convention exactly: the centre of image pixel (c, r) of a W x H image sits at
UV ((c + 0.5) / W, 1 - (r + 0.5) / H) (Blender's UV v runs up, image rows run down), which
is where `PlaneFrame.pixel_to_world(c, r)` puts it. When the plane's size in pixels
(w * p) is not a whole number the image ends up to a pixel short of the far edges, and
those UVs reach just past 1 (or below 0): the texture is clamped there, not stretched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout import Layout
from ..layout_geometry import floor_outline, point_in_polygon
from ..mesh_processing.mbb import MinimumBoundingBox, layout_bounding_box
from ..mesh_processing.remeshing import Triangulate
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame, layout_plane_frames

#: The two triangles of a wall quad (bottom-first, bottom-second, top-second, top-first),
#: counter-clockwise seen from inside, so they face into the room.
WALL_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])


@dataclass(frozen=True)
class PlaneGeometry:
    """One reverted plane: world vertices (V, 3), triangles (T, 3) facing into the room,
    and a UV (V, 2) per vertex for its image of `image_size` (columns, rows)."""

    frame: PlaneFrame
    vertices: np.ndarray
    triangles: np.ndarray
    uvs: np.ndarray
    image_size: tuple[int, int]
    pixels_per_metre: float

    @property
    def name(self) -> str:
        return self.frame.name


def plane_uvs(frame: PlaneFrame, points: np.ndarray, image_size: tuple[int, int],
              pixels_per_metre: float) -> np.ndarray:
    """UVs (N, 2) of world points on a plane, for its image of `image_size` pixels."""
    columns, rows = frame.world_to_pixel(points, pixels_per_metre)
    width, height = image_size
    return np.column_stack([(columns + 0.5) / width, 1.0 - (rows + 0.5) / height])


def uv_to_world(frame: PlaneFrame, uvs: np.ndarray, image_size: tuple[int, int],
                pixels_per_metre: float) -> np.ndarray:
    """World points (N, 3) that UVs show, the inverse of `plane_uvs`."""
    uvs = np.asarray(uvs, dtype=float)
    width, height = image_size
    return frame.pixel_to_world(uvs[:, 0] * width - 0.5, (1.0 - uvs[:, 1]) * height - 0.5,
                                pixels_per_metre)


def wall_quad(layout: Layout, index: int) -> tuple[np.ndarray, np.ndarray]:
    """A wall's four corners (bottom-first, bottom-second, top-second, top-first) and its
    two triangles facing into the room."""
    return layout.walls[index].corners_3d(), WALL_TRIANGLES.copy()


def horizontal_polygon(layout: Layout, ceiling: bool, triangulate: Triangulate
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The floor (facing up) or ceiling (facing down) outline, triangulated inside its edges
    (an L-shaped room is concave)."""
    outline = floor_outline(layout)
    count = len(outline)
    edges = np.column_stack([np.arange(count), (np.arange(count) + 1) % count])
    points, triangles = triangulate(outline, edges)
    triangles = _wound(np.asarray(triangles, dtype=np.int64).reshape(-1, 3), points,
                       counter_clockwise=not ceiling)
    height = layout.ceiling_height if ceiling else layout.floor_height
    return np.column_stack([points, np.full(len(points), height)]), triangles


def _wound(triangles: np.ndarray, points: np.ndarray, counter_clockwise: bool) -> np.ndarray:
    """Triangles reordered to turn counter-clockwise (facing +Z) or clockwise seen from +Z."""
    a, b, c = (points[triangles[:, i]] for i in range(3))
    turns_left = np.cross(b - a, c - a) > 0
    flip = turns_left != counter_clockwise
    return np.where(flip[:, None], triangles[:, ::-1], triangles)


def layout_plane_geometry(layout: Layout, triangulate: Triangulate,
                          mbb: MinimumBoundingBox | None = None,
                          image_sizes: dict[str, tuple[int, int]] | None = None,
                          pixels_per_metre: dict[str, float] | None = None
                          ) -> list[PlaneGeometry]:
    """Every wall quad, then the floor and ceiling polygons, with UVs for their images.

    Resolutions default to Plane2Image's 500 px/m, and sizes to the plane's image size at
    its resolution.
    """
    image_sizes, pixels_per_metre = image_sizes or {}, pixels_per_metre or {}
    frames = layout_plane_frames(layout, mbb or layout_bounding_box(layout))
    shapes = [wall_quad(layout, i) for i in range(len(layout.walls))]
    shapes += [horizontal_polygon(layout, False, triangulate),
               horizontal_polygon(layout, True, triangulate)]
    planes = []
    for frame, (vertices, triangles) in zip(frames, shapes):
        density = pixels_per_metre.get(frame.name, PIXELS_PER_METRE)
        size = tuple(image_sizes.get(frame.name, frame.image_size(density)))
        planes.append(PlaneGeometry(frame, vertices, triangles,
                                    plane_uvs(frame, vertices, size, density), size, density))
    return planes


def room_plane_name(room: int, plane: str) -> str:
    """A plane's name inside a multi-room export: room_00/wall_00, room_01/floor ..."""
    return f"room_{room:02d}/{plane}"


def overlapping_rooms(layouts: list[Layout], samples: int = 40,
                      threshold: float = 0.05) -> list[tuple[int, int]]:
    """Pairs of rooms whose floor outlines overlap by more than `threshold` of the smaller
    one: rooms scanned in one world frame (paper A.3) sit side by side, so an overlap means
    a scan is not in the shared frame."""
    outlines = [floor_outline(layout) for layout in layouts]
    interiors = [_interior_samples(outline, samples) for outline in outlines]
    pairs = []
    for i in range(len(layouts)):
        for j in range(i + 1, len(layouts)):
            inside_j = point_in_polygon(interiors[i], outlines[j]).mean()
            inside_i = point_in_polygon(interiors[j], outlines[i]).mean()
            if max(inside_i, inside_j) > threshold:
                pairs.append((i, j))
    return pairs


def _interior_samples(outline: np.ndarray, samples: int) -> np.ndarray:
    """Points of a regular grid over the outline's bounding box that lie inside it."""
    low, high = outline.min(axis=0), outline.max(axis=0)
    steps = (np.arange(samples) + 0.5) / samples
    grid = np.array([low + (high - low) * (a, b) for a in steps for b in steps])
    return grid[point_in_polygon(grid, outline)]
