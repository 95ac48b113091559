"""Filtering M_original against the layout (paper section 3.4), giving M_filtered.

Three tests remove the faces that belong to the layout's planes, keeping the objects:
- loop-based: faces outside the wall loop (the hull for open rooms), or outside the
  floor-to-ceiling range;
- distance-based: faces 0-5 cm from a plane, within that plane's extent;
- normal-based: faces 5-10 cm from a plane whose normal is within 10 degrees of the
  plane's (either orientation, as reconstructed normals may be flipped).
The core computes masks from face arrays; applying them is a plain array selection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout import Layout
from ..layout_geometry import point_in_polygon
from ..triangle_mesh import TriangleMesh
from .loop_check import LoopCheck

REMOVED_OUTSIDE, REMOVED_DISTANCE, REMOVED_NORMAL = 1, 2, 3


@dataclass(frozen=True)
class FilterSettings:
    """The paper's thresholds (every one a setting)."""

    distance: float = 0.05
    normal_band: float = 0.10
    normal_angle_deg: float = 10.0
    loop_based: bool = True
    extent_margin: float = 0.05


@dataclass
class FilterResult:
    """Per face: 0 kept, else the test that removed it."""

    reasons: np.ndarray

    @property
    def keep(self) -> np.ndarray:
        return self.reasons == 0

    def counts(self) -> dict:
        """How many faces each test removed, and how many stayed."""
        return {"kept": int(np.count_nonzero(self.reasons == 0)),
                "outside_loop": int(np.count_nonzero(self.reasons == REMOVED_OUTSIDE)),
                "by_distance": int(np.count_nonzero(self.reasons == REMOVED_DISTANCE)),
                "by_normal": int(np.count_nonzero(self.reasons == REMOVED_NORMAL))}


def plane_distances(layout: Layout, inside: np.ndarray, centroids: np.ndarray,
                    margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, P) distances of face centroids in front of each plane (inf outside its extent),
    and the (P, 3) plane normals into the room. `inside`: centroids within the outline."""
    distances, normals = [], []
    for wall in layout.walls:
        offset = centroids[:, :2] - wall.start
        u = offset @ wall.direction
        z = centroids[:, 2]
        within = ((u >= -margin) & (u <= wall.length + margin)
                  & (z >= wall.floor_height - margin) & (z <= wall.ceiling_height + margin))
        distances.append(np.where(within, offset @ wall.normal[:2], np.inf))
        normals.append(wall.normal)
    distances.append(np.where(inside, centroids[:, 2] - layout.floor_height, np.inf))
    distances.append(np.where(inside, layout.ceiling_height - centroids[:, 2], np.inf))
    normals += [np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])]
    return np.column_stack(distances), np.array(normals)


def filter_mesh(mesh: TriangleMesh, layout: Layout, loop: LoopCheck,
                settings: FilterSettings = FilterSettings()) -> FilterResult:
    """Classify every face of M_original: kept, or removed by which test."""
    centroids, normals = mesh.face_centroids(), mesh.face_normals()
    reasons = np.zeros(mesh.face_count, dtype=np.int8)
    inside = point_in_polygon(centroids[:, :2], loop.outline)
    if settings.loop_based:
        in_height = ((centroids[:, 2] >= layout.floor_height - settings.distance)
                     & (centroids[:, 2] <= layout.ceiling_height + settings.distance))
        reasons[~(inside & in_height)] = REMOVED_OUTSIDE
    distances, plane_normals = plane_distances(layout, inside, centroids, settings.extent_margin)
    near = np.abs(distances)
    close = (near <= settings.distance).any(axis=1)
    reasons[(reasons == 0) & close] = REMOVED_DISTANCE
    alignment = np.abs(normals @ plane_normals.T) >= np.cos(np.radians(settings.normal_angle_deg))
    banded = ((near > settings.distance) & (near <= settings.normal_band) & alignment).any(axis=1)
    reasons[(reasons == 0) & banded] = REMOVED_NORMAL
    return FilterResult(reasons)
