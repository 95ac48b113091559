"""Estimate the floor height of a scan from its depth maps.

Some layouts (ARKit corner annotations) store the ceiling but not the floor. The floor is the
dominant horizontal plane below the cameras: back-project the depth maps, keep points whose
surface normal is vertical and which lie well below every camera, and take the densest height.
"""

from __future__ import annotations

import numpy as np

from ..camera import unproject
from ..errors import ScanFormatError
from ..scan import Frame

#: Points must lie this far below the lowest camera to count as floor candidates (m).
BELOW_CAMERAS = 0.5
#: A surface is horizontal when its normal is within this angle of vertical.
HORIZONTAL_DEG = 15.0
HISTOGRAM_BIN = 0.01
MAX_DEPTH = 5.0


def horizontal_points_below(frames: list[Frame], stride: int = 2) -> np.ndarray:
    """World-space (N, 3) points on horizontal surfaces well below all cameras."""
    lowest_camera = min(f.camera_center[2] for f in frames)
    gathered = []
    for frame in frames:
        if frame.depth is None:
            continue
        points, normals = _world_points_and_normals(frame, stride)
        keep = ((np.abs(normals[:, 2]) >= np.cos(np.radians(HORIZONTAL_DEG)))
                & (points[:, 2] < lowest_camera - BELOW_CAMERAS))
        gathered.append(points[keep])
    return np.concatenate(gathered) if gathered else np.zeros((0, 3))


def _world_points_and_normals(frame: Frame, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a depth map to world points with normals from neighbouring pixels."""
    full = frame.load_depth()
    depth = full[::stride, ::stride]
    camera = frame.depth_camera()
    rows, cols = np.mgrid[0:full.shape[0]:stride, 0:full.shape[1]:stride]
    grid = unproject(camera, np.stack([cols, rows], axis=-1), depth)
    normals = np.cross(grid[1:, :-1] - grid[:-1, :-1], grid[:-1, 1:] - grid[:-1, :-1])
    points = grid[:-1, :-1]
    valid = ((depth[:-1, :-1] > 0.1) & (depth[:-1, :-1] < MAX_DEPTH)
             & (depth[1:, :-1] > 0) & (depth[:-1, 1:] > 0))
    lengths = np.linalg.norm(normals, axis=-1)
    valid &= lengths > 1e-12
    rotation, origin = frame.camera_to_world[:3, :3], frame.camera_to_world[:3, 3]
    world_points = points[valid] @ rotation.T + origin
    world_normals = (normals[valid] / lengths[valid, None]) @ rotation.T
    return world_points, world_normals


def estimate_floor_height(frames: list[Frame], source: str = "scan") -> float:
    """World z of the dominant horizontal plane below the cameras, from the depth maps."""
    heights = horizontal_points_below(frames)[:, 2]
    if heights.size < 100:
        raise ScanFormatError(source, "cannot estimate the floor height: the depth maps show "
                                      "no horizontal surface below the cameras")
    edges = np.arange(heights.min(), heights.max() + 2 * HISTOGRAM_BIN, HISTOGRAM_BIN)
    counts, edges = np.histogram(heights, bins=edges)
    peak = (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1]) / 2
    near_peak = heights[np.abs(heights - peak) <= 3 * HISTOGRAM_BIN]
    return float(np.median(near_peak))
