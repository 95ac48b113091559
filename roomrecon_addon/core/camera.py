"""Camera maths: world points to pixels and back, depth maps, and small pose updates.

The conventions are conventions.py's: camera_to_world 4x4 matrices of OpenCV cameras (+x
right, +y down, +z forward), pixel (u, v) centred at integer coordinates, depth along the
camera's +z, metres throughout.
"""

from __future__ import annotations

import numpy as np

from .pipeline.lazy_import import lazy_module
from .scan import Frame, Intrinsics

spatial_transform = lazy_module("scipy.spatial.transform", "scipy")

#: Points closer to a camera than this (metres along its axis) count as behind it.
NEAR_M = 0.05


def to_camera(camera_to_world: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Camera coordinates (..., 3) of world points (..., 3)."""
    # As (N, 3) rows, one BLAS product: a stacked (..., 3) @ (3, 3) is twice as slow.
    rows = (np.asarray(points) - camera_to_world[:3, 3]).reshape(-1, 3)
    return (rows @ camera_to_world[:3, :3]).reshape(np.shape(points))


def to_world(camera_to_world: np.ndarray, camera_points: np.ndarray) -> np.ndarray:
    """World points (..., 3) of camera coordinates (..., 3)."""
    return camera_points @ camera_to_world[:3, :3].T + camera_to_world[:3, 3]


def camera_pixels(intrinsics: Intrinsics, camera_points: np.ndarray,
                  depth: np.ndarray | None = None) -> np.ndarray:
    """Pixels (..., 2) of camera coordinates (..., 3), divided by `depth` (...) instead of
    their own z when given (a z clamped or replaced where it is too small)."""
    z = camera_points[..., 2] if depth is None else depth
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * camera_points[..., 0] / z + intrinsics.cx
        v = intrinsics.fy * camera_points[..., 1] / z + intrinsics.cy
    return np.stack([u, v], axis=-1)


def project(intrinsics: Intrinsics, camera_to_world: np.ndarray, points: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) of world points (..., 3) and their depths (...) along the camera's +z."""
    camera = to_camera(camera_to_world, points)
    return camera_pixels(intrinsics, camera), camera[..., 2]


def project_points(frame: Frame, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) and depths (...) of world points (..., 3) in a frame's colour image."""
    return project(frame.intrinsics, frame.camera_to_world, points)


def pixels_in_front(intrinsics: Intrinsics, camera_to_world: np.ndarray, points: np.ndarray
                    ) -> np.ndarray:
    """Pixels (..., 2) of world points (..., 3); NaN for those less than NEAR_M in front."""
    pixels, depth = project(intrinsics, camera_to_world, points)
    return np.where(depth[..., None] > NEAR_M, pixels, np.nan)


def camera_rays(intrinsics: Intrinsics, pixels: np.ndarray) -> np.ndarray:
    """Rays (..., 3) in camera coordinates, scaled to z = 1, through pixels (..., 2)."""
    return np.stack([(pixels[..., 0] - intrinsics.cx) / intrinsics.fx,
                     (pixels[..., 1] - intrinsics.cy) / intrinsics.fy,
                     np.ones(pixels.shape[:-1])], axis=-1)


def world_rays(intrinsics: Intrinsics, camera_to_world: np.ndarray, pixels: np.ndarray
               ) -> np.ndarray:
    """World directions (..., 3), not unit (z = 1 in the camera), through pixels (..., 2)."""
    return camera_rays(intrinsics, pixels) @ camera_to_world[:3, :3].T


def unproject(intrinsics: Intrinsics, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Camera coordinates (..., 3) of pixels (..., 2) at depths (...) along the camera's +z."""
    return camera_rays(intrinsics, pixels) * depth[..., None]


def depth_map_points(intrinsics: Intrinsics, depth: np.ndarray, step: int) -> np.ndarray:
    """Camera coordinates (N, 3) of every `step`-th pixel (each way, row by row) of a depth
    map (H, W, metres) that has depth (> 0)."""
    rows, columns = np.mgrid[0:depth.shape[0]:step, 0:depth.shape[1]:step]
    z = depth[rows, columns]
    valid = z > 0
    return unproject(intrinsics, np.stack([columns[valid], rows[valid]], axis=-1), z[valid])


def sample_depth_map(intrinsics: Intrinsics, camera_to_world: np.ndarray, depth: np.ndarray,
                     points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A depth map's (H, W) value at the pixel nearest each world point (N, 3) (0 where the
    point lands outside the map), the point's own depth (N,) and whether it lands inside (N,)."""
    pixels, expected = project(intrinsics, camera_to_world, points)
    u, v = np.round(pixels[:, 0]), np.round(pixels[:, 1])
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    measured = np.zeros(len(points))
    measured[inside] = depth[v[inside].astype(int), u[inside].astype(int)]
    return measured, expected, inside


def depth_agrees(measured: np.ndarray, expected: np.ndarray, tolerance_m: float,
                 tolerance_ratio: float) -> np.ndarray:
    """Where a depth map has no depth (measured <= 0) or matches the expected depth within
    tolerance_m + tolerance_ratio * expected (arrays of one shape, metres)."""
    return (measured <= 0) | (np.abs(measured - expected)
                              <= tolerance_m + tolerance_ratio * expected)


def stepped_pose(pose: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The 4x4 pose turned by step[:3] (rotation vector, world axes, about its centre) and
    moved by step[3:] (metres)."""
    moved = pose.copy()
    moved[:3, :3] = spatial_transform.Rotation.from_rotvec(step[:3]).as_matrix() @ pose[:3, :3]
    moved[:3, 3] = pose[:3, 3] + step[3:]
    return moved


def pose_change(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """How far a camera-to-world 4x4 pose moved: its centre (m) and its rotation (degrees)."""
    rotation = spatial_transform.Rotation.from_matrix(before[:3, :3].T @ after[:3, :3])
    return (float(np.linalg.norm(after[:3, 3] - before[:3, 3])),
            float(np.degrees(np.linalg.norm(rotation.as_rotvec()))))
