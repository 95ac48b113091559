"""Remeshing the layout (paper section 3.4): grids triangulated by constrained Delaunay.

Each wall becomes a grid of 5 points per metre inside constraint edges around the wall.
The floor and ceiling come from a 15 x 15 grid over the minimum bounding box plus points
along the outline's edges, triangulated inside the outline (the wall loop, or the hull of an
open room). All planes sample shared edges alike, so welding makes the layout watertight.
The triangulation itself is passed in (Blender's mathutils.geometry.delaunay_2d_cdt).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..layout import Layout
from ..layout_geometry import distance_to_outline, point_in_polygon
from ..triangle_mesh import TriangleMesh, concatenate, weld
from .loop_check import LoopCheck
from .mbb import MinimumBoundingBox

#: (points (N, 2), constraint edges (E, 2)) -> (vertices (M, 2), triangles (T, 3)), keeping
#: only the triangles inside the constraint edges.
Triangulate = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

#: Grid points closer to the outline than this share of the grid spacing are dropped,
#: so that no sliver triangles form along the edges.
EDGE_CLEARANCE = 0.3


@dataclass(frozen=True)
class RemeshSettings:
    """The paper's remeshing densities."""

    wall_points_per_metre: float = 5.0
    floor_grid: int = 15


def edge_parameters(length: float, points_per_metre: float) -> np.ndarray:
    """Evenly spaced parameters 0..1 along an edge, at most 1/points_per_metre apart."""
    segments = max(1, int(np.ceil(length * points_per_metre - 1e-9)))
    return np.linspace(0.0, 1.0, segments + 1)


def _loop_edges(count: int) -> np.ndarray:
    return np.column_stack([np.arange(count), (np.arange(count) + 1) % count])


def _oriented(triangles: np.ndarray, vertices3: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Triangles wound so that their normals point along `normal`."""
    corners = vertices3[triangles]
    facing = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]) @ normal
    return np.where((facing < 0)[:, None], triangles[:, ::-1], triangles)


def remesh_wall(layout: Layout, index: int, settings: RemeshSettings,
                triangulate: Triangulate) -> TriangleMesh:
    """A wall as a triangulated grid in its (u along the wall, z) plane, facing the room."""
    wall = layout.walls[index]
    us = edge_parameters(wall.length, settings.wall_points_per_metre) * wall.length
    zs = wall.floor_height + edge_parameters(wall.height, settings.wall_points_per_metre) * wall.height
    grid = np.array([(u, z) for z in zs for u in us])
    columns, rows = len(us), len(zs)
    perimeter = (list(range(columns))
                 + [r * columns + columns - 1 for r in range(1, rows)]
                 + [(rows - 1) * columns + c for c in range(columns - 2, -1, -1)]
                 + [r * columns for r in range(rows - 2, 0, -1)])
    edges = np.column_stack([perimeter, np.roll(perimeter, -1)])
    vertices2, triangles = triangulate(grid, edges)
    vertices3 = np.column_stack([wall.start[0] + wall.direction[0] * vertices2[:, 0],
                                 wall.start[1] + wall.direction[1] * vertices2[:, 0],
                                 vertices2[:, 1]])
    triangles = _oriented(np.asarray(triangles), vertices3, wall.normal)
    return TriangleMesh(vertices3, triangles, np.full(len(triangles), index))


def outline_samples(loop: LoopCheck, settings: RemeshSettings) -> np.ndarray:
    """Points along the outline's edges, spaced as the walls space their own edge points."""
    points = []
    outline = loop.outline
    for start, end in zip(outline, np.roll(outline, -1, axis=0)):
        params = edge_parameters(float(np.linalg.norm(end - start)), settings.wall_points_per_metre)
        points += [start + (end - start) * t for t in params[:-1]]
    return np.array(points)


def floor_triangulation(layout: Layout, loop: LoopCheck, mbb: MinimumBoundingBox,
                        settings: RemeshSettings, triangulate: Triangulate
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The 2-D triangulation shared by floor and ceiling: (vertices (M, 2), triangles)."""
    boundary = outline_samples(loop, settings)
    steps = np.linspace(-0.5, 0.5, settings.floor_grid)
    grid = np.array([mbb.center + mbb.align * mbb.width * a + mbb.across * mbb.height * b
                     for a in steps for b in steps])
    spacing = min(mbb.width, mbb.height) / max(1, settings.floor_grid - 1)
    inside = point_in_polygon(grid, loop.outline) & (
        distance_to_outline(grid, loop.outline) > EDGE_CLEARANCE * spacing)
    points = np.vstack([boundary, grid[inside]])
    return triangulate(points, _loop_edges(len(boundary)))


def horizontal_meshes(layout: Layout, loop: LoopCheck, mbb: MinimumBoundingBox,
                      settings: RemeshSettings, triangulate: Triangulate
                      ) -> tuple[TriangleMesh, TriangleMesh]:
    """Floor (facing up, label N) and ceiling (facing down, label N + 1)."""
    vertices2, triangles = floor_triangulation(layout, loop, mbb, settings, triangulate)
    count = len(layout.walls)
    meshes = []
    for height, normal, label in ((layout.floor_height, (0, 0, 1.0), count),
                                  (layout.ceiling_height, (0, 0, -1.0), count + 1)):
        vertices3 = np.column_stack([vertices2, np.full(len(vertices2), height)])
        oriented = _oriented(np.asarray(triangles), vertices3, np.array(normal))
        meshes.append(TriangleMesh(vertices3, oriented, np.full(len(oriented), label)))
    return meshes[0], meshes[1]


def remesh_walls(layout: Layout, settings: RemeshSettings, triangulate: Triangulate) -> TriangleMesh:
    """Every wall's grid mesh, labelled 0..N-1."""
    return concatenate([remesh_wall(layout, i, settings, triangulate)
                        for i in range(len(layout.walls))])


def layout_mesh(walls: TriangleMesh, floor: TriangleMesh, ceiling: TriangleMesh) -> TriangleMesh:
    """The remeshed layout as one welded mesh: shared seams become shared vertices."""
    return weld(concatenate([walls, floor, ceiling]))
