"""The layout planes as arrays, and where camera rays meet them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...camera import world_rays
from ...layout import Layout
from ...plane_frames import layout_plane_frames
from ...scan import Frame


@dataclass(frozen=True)
class LayoutPlanes:
    """The layout planes as arrays: normals into the room (P, 3), offsets (P,) and rectangles
    (centres, right and up axes (P, 3), half sizes (P, 2))."""

    names: list[str]
    normals: np.ndarray
    offsets: np.ndarray
    centers: np.ndarray
    rights: np.ndarray
    ups: np.ndarray
    half_sizes: np.ndarray

    @classmethod
    def of(cls, layout: Layout) -> "LayoutPlanes":
        frames = layout_plane_frames(layout)
        normals = np.array([f.normal for f in frames])
        centers = np.array([f.center for f in frames])
        return cls([f.name for f in frames], normals, np.einsum("ij,ij->i", normals, centers),
                   centers, np.array([f.right for f in frames]), np.array([f.up for f in frames]),
                   np.array([[f.width / 2, f.height / 2] for f in frames]))

    def inside(self, points: np.ndarray, margin: float) -> np.ndarray:
        """(N, planes): whether each point lies within each plane's rectangle (plus margin)."""
        along = np.abs(points @ self.rights.T - np.einsum("pk,pk->p", self.centers, self.rights))
        across = np.abs(points @ self.ups.T - np.einsum("pk,pk->p", self.centers, self.ups))
        half = self.half_sizes + margin
        return (along <= half[:, 0]) & (across <= half[:, 1])

    def nearest(self, points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest plane of each point (within its rectangle) and the distance."""
        distance = np.abs(points @ self.normals.T - self.offsets)
        distance = np.where(self.inside(points, margin), distance, np.inf)
        index = distance.argmin(axis=1)
        return index, distance[np.arange(len(points)), index]

    def first_hit(self, origin: np.ndarray, directions: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Where rays from inside the room first meet a plane's front: points and plane index."""
        facing = directions @ self.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.offsets - self.normals @ origin) / facing
        t = np.where((facing < -1e-6) & (t > 0), t, np.inf)
        points = origin + t[..., None] * directions[:, None, :]
        flat = points.reshape(-1, 3)
        inside = self.inside(np.nan_to_num(flat, posinf=1e9, neginf=-1e9), 0.02)
        inside = inside.reshape(len(directions), len(self.names), len(self.names))
        on_own = inside[:, np.arange(len(self.names)), np.arange(len(self.names))]
        t = np.where(on_own, t, np.inf)
        index = t.argmin(axis=1)
        nearest = t[np.arange(len(directions)), index]
        hit = origin + nearest[:, None] * directions
        return np.where(np.isfinite(nearest)[:, None], hit, np.nan), index


def on_planes(frame: Frame, pose: np.ndarray, pixels: np.ndarray, normals: np.ndarray,
              offsets: np.ndarray) -> np.ndarray:
    """Where the rays through `pixels` (N, 2) of a frame at `pose` meet the given planes
    (normals (N, 3), offsets (N,)): world points (N, 3)."""
    rays = world_rays(frame.intrinsics, pose, pixels)
    depth = (offsets - normals @ pose[:3, 3]) / np.einsum("ij,ij->i", normals, rays)
    return pose[:3, 3] + depth[:, None] * rays
