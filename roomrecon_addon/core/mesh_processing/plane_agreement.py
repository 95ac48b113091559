"""How well a reconstructed mesh agrees with the layout: per plane, the median distance from
the plane to the mesh surface near it."""

from __future__ import annotations

import numpy as np

from ..layout import Layout
from ..layout_geometry import distance_to_outline, point_in_polygon
from ..plane_frames import wall_plane_name
from ..triangle_mesh import TriangleMesh
from .filtering import plane_distances
from .loop_check import check_loop


def plane_agreement(mesh: TriangleMesh, layout: Layout, band: float = 0.5,
                    max_angle_deg: float = 25.0) -> dict[str, dict]:
    """For each plane, over the mesh faces within `band` of it and roughly parallel to it
    (weighted by area; faces inside the outline or within `band` of it): the median offset (m, positive into the room), the median and 90th
    percentile of the absolute distance, and the face count."""
    centroids, normals, areas = mesh.face_centroids(), mesh.face_normals(), mesh.face_areas()
    outline = check_loop(layout).outline
    inside = point_in_polygon(centroids[:, :2], outline) | (
        distance_to_outline(centroids[:, :2], outline) <= band)
    distances, plane_normals = plane_distances(layout, inside, centroids, 0.0)
    names = [wall_plane_name(i) for i in range(len(layout.walls))] + ["floor", "ceiling"]
    aligned = np.abs(normals @ plane_normals.T) >= np.cos(np.radians(max_angle_deg))
    report = {}
    for index, name in enumerate(names):
        near = (np.abs(distances[:, index]) <= band) & aligned[:, index]
        if not near.any():
            report[name] = {"faces": 0, "offset_m": None, "median_m": None, "p90_m": None}
            continue
        signed = distances[near, index]
        report[name] = {"faces": int(near.sum()),
                        "offset_m": _weighted_quantile(signed, areas[near], 0.5),
                        "median_m": _weighted_quantile(np.abs(signed), areas[near], 0.5),
                        "p90_m": _weighted_quantile(np.abs(signed), areas[near], 0.9)}
    return report


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, quantile: float) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, quantile * cumulative[-1])])
