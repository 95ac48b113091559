"""Robust fits of planes to a mesh's faces, shared by layout fitting and layout estimation:
the area-weighted mode of the faces' distances picks one surface among several at other
depths (a wall behind furniture), and a weighted line fit places it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..triangle_mesh import TriangleMesh

#: Histogram bin for the distance mode, and the band around a surface that is fitted.
BIN_M = 0.02
INLIER_BAND_M = 0.03


@dataclass(frozen=True)
class MeshFaces:
    """A mesh's faces as centroids (F, 3), unit normals (F, 3) and areas (F,)."""

    centroids: np.ndarray
    normals: np.ndarray
    areas: np.ndarray

    @classmethod
    def of(cls, mesh: TriangleMesh) -> "MeshFaces":
        """The faces of `mesh`."""
        return cls(mesh.face_centroids(), mesh.face_normals(), mesh.face_areas())

    def subset(self, keep: np.ndarray) -> "MeshFaces":
        """The faces that `keep` (a mask or indices) selects."""
        return MeshFaces(self.centroids[keep], self.normals[keep], self.areas[keep])


def dominant_surface(distances: np.ndarray, areas: np.ndarray, candidates: np.ndarray,
                     window: float) -> float | None:
    """The distance (m) of the largest surface among the candidate faces: the area-weighted
    mode of their distances within +-`window`, smoothed over three bins; None without
    candidates."""
    if not candidates.any():
        return None
    edges = np.arange(-window, window + BIN_M, BIN_M)
    histogram, _ = np.histogram(distances[candidates], bins=edges, weights=areas[candidates])
    smoothed = np.convolve(histogram, np.ones(3), mode="same")
    peak = int(np.argmax(smoothed))
    return float((edges[peak] + edges[peak + 1]) / 2)


def weighted_line(points: np.ndarray, weights: np.ndarray, reference: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The area-weighted total-least-squares line through (N, 2) points: a point on it and
    its unit direction, signed to agree with `reference`."""
    centre = (points * weights[:, None]).sum(axis=0) / weights.sum()
    spread = points - centre
    scatter = (spread * weights[:, None]).T @ spread
    _, vectors = np.linalg.eigh(scatter)
    direction = vectors[:, 1]
    return centre, direction if direction @ reference >= 0 else -direction
