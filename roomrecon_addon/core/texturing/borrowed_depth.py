"""Depth for photos that have none, reprojected from the scan frames that see what they see.

A camera app's photo has no depth map, so view selection could not tell a table top the fused
mesh lacks from the wall behind it: the photo painted the table onto the wall. The scan's LiDAR
saw the table. The depth maps of the scan frames that overlap the photo most are reprojected
into the photo's camera (nearest surface wins) at a fraction of its resolution, and that depth
serves the same depth test a photo with its own depth map gets.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..camera import NEAR_M, depth_map_points, project, to_world, unproject
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..scan import DepthSource, Frame

cv2 = lazy_module("cv2", "opencv-python-headless")

#: The borrowed depth map is this many times smaller than the photo.
REDUCTION = 8
#: A photo's own depth map is filled from the scan's where more than this share of it has
#: no depth.
HOLE_SHARE = 0.1
#: The scan frames (most overlapping) whose depth is reprojected.
SOURCES = 24
#: The nearest surface spreads over this many cells each way (odd): a surface a frame saw
#: at a grazing angle (a table top) lands sparse where the photo sees it steeply, and the
#: wall another frame saw behind it must not show through the gaps.
SPREAD = 3
#: A cell's depth is the mean of its points within this of the nearest surface around it
#: (m, and a share of the depth): the nearest of many noisy LiDAR samples lies centimetres
#: short.
SURFACE_M = 0.1
SURFACE_RATIO = 0.03
#: A scan frame's depth is sampled on this grid to score its overlap with the photo.
OVERLAP_GRID = (16, 12)


@dataclass(frozen=True)
class HeldDepth(DepthSource):
    """A depth map held in memory (metres, 0 where none), not read from a file."""

    values: np.ndarray = field(default=None, compare=False, repr=False)

    def load(self) -> np.ndarray:
        """The held depth map."""
        return self.values


def with_borrowed_depth(photos: list[Frame], scan_frames: list[Frame]) -> list[Frame]:
    """The photos, each without a depth map given one borrowed from the scan frames (a photo
    whose view no scan frame shares keeps none), and each whose depth map misses more than
    HOLE_SHARE of its pixels (a far wall beyond the sensor's range, with a box in front of
    it) those pixels filled from the scan frames."""
    sources = [frame for frame in scan_frames if frame.depth is not None]
    own = parallel_map(lambda photo: None if photo.depth is None else photo.load_depth(), photos)
    wanted = [depth is None or np.mean(depth <= 0) > HOLE_SHARE for depth in own]
    if not sources or not any(wanted):
        return list(photos)
    depths = dict(zip(map(id, sources), parallel_map(Frame.load_depth, sources)))

    def given_depth(number: int) -> Frame:
        photo = photos[number]
        if not wanted[number]:
            return photo
        if own[number] is None:
            return _borrowing(photo, sources, depths)
        return _with_holes_filled(photo, own[number], sources, depths)

    return parallel_map(given_depth, range(len(photos)))


def _with_holes_filled(photo: Frame, depth: np.ndarray, sources: list[Frame],
                       depths: dict[int, np.ndarray]) -> Frame:
    """The photo with its depth map's holes filled by the scan's reprojected depth (on the
    depth map's own grid, when its camera is the photo's rescaled)."""
    if not photo.has_rescaled_depth_camera():
        return photo
    height, width = depth.shape
    filled = np.where(depth > 0, depth, borrowed_depth(photo, sources, depths, width, height))
    held = HeldDepth(photo.image_path, "held", width, height, 1.0, filled.astype(np.float32))
    return replace(photo, depth=held, depth_intrinsics=None)


def _borrowing(photo: Frame, sources: list[Frame], depths: dict[int, np.ndarray]) -> Frame:
    width = max(1, photo.intrinsics.width // REDUCTION)
    height = max(1, photo.intrinsics.height // REDUCTION)
    values = borrowed_depth(photo, sources, depths, width, height)
    if not values.any():
        return photo
    held = HeldDepth(photo.image_path, "held", width, height, 1.0, values)
    return replace(photo, depth=held, depth_intrinsics=None)


def borrowed_depth(photo: Frame, sources: list[Frame], depths: dict[int, np.ndarray],
                   width: int, height: int) -> np.ndarray:
    """The reprojected scan depth of the nearest surface (H, W metres along the photo's +z;
    0 where no chosen frame saw) on a `width` x `height` grid of the photo's camera."""
    camera = photo.intrinsics.scaled_to(width, height)
    chosen = sorted(sources, key=lambda frame: -_overlap(photo, frame, depths[id(frame)]))
    cells, z = _projected(photo, chosen[:SOURCES], depths, camera)
    front = np.full(height * width, np.inf, np.float32)
    np.minimum.at(front, cells, z)
    nearest = cv2.erode(front.reshape(height, width), np.ones((SPREAD, SPREAD), np.uint8))
    nearest = nearest.ravel()
    near = z <= nearest[cells] + SURFACE_M + SURFACE_RATIO * nearest[cells]
    total = np.bincount(cells[near], z[near], height * width)
    count = np.bincount(cells[near], minlength=height * width)
    surface = np.where(count > 0, total / np.maximum(count, 1),
                       np.where(np.isfinite(nearest), nearest, 0.0))
    return surface.reshape(height, width)


def _projected(photo: Frame, frames: list[Frame], depths: dict[int, np.ndarray], camera
               ) -> tuple[np.ndarray, np.ndarray]:
    """The frames' depth points in the photo's grid: cell index and depth, for those in
    front of it and inside."""
    cells, depth = [], []
    for frame in frames:
        pixels, z = project(camera, photo.camera_to_world, _world_points(frame, depths[id(frame)]))
        front = z > NEAR_M
        column, row = np.rint(pixels[front]).astype(int).T
        inside = (column >= 0) & (column < camera.width) & (row >= 0) & (row < camera.height)
        cells.append(row[inside] * camera.width + column[inside])
        depth.append(z[front][inside])
    return np.concatenate(cells), np.concatenate(depth).astype(np.float32)


def _overlap(photo: Frame, frame: Frame, depth: np.ndarray) -> int:
    """How many of a coarse grid of the frame's depth points the photo sees in its image."""
    columns, rows = OVERLAP_GRID
    height, width = depth.shape
    grid = np.stack(np.meshgrid(np.linspace(0, width - 1, columns),
                                np.linspace(0, height - 1, rows)), axis=-1).reshape(-1, 2)
    samples = depth[np.rint(grid[:, 1]).astype(int), np.rint(grid[:, 0]).astype(int)]
    points = _points(frame, grid[samples > 0], samples[samples > 0])
    pixels, z = project(photo.intrinsics, photo.camera_to_world, points)
    k = photo.intrinsics
    return int(np.sum((z > NEAR_M) & (pixels[:, 0] >= 0) & (pixels[:, 0] < k.width)
                      & (pixels[:, 1] >= 0) & (pixels[:, 1] < k.height)))


def _world_points(frame: Frame, depth: np.ndarray) -> np.ndarray:
    """Every depth pixel of the frame with depth, in world coordinates."""
    return to_world(frame.camera_to_world, depth_map_points(frame.depth_camera(), depth, 1))


def _points(frame: Frame, depth_pixels: np.ndarray, z: np.ndarray) -> np.ndarray:
    return to_world(frame.camera_to_world, unproject(frame.depth_camera(), depth_pixels, z))
