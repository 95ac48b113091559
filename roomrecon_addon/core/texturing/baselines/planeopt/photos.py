"""The photos as planeopt holds them (pose, RGB, depth), their pixels and bilinear samples."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ....camera import NEAR_M, camera_pixels
from ....errors import RoomReconError
from ....pipeline.lazy_import import lazy_module
from ....pipeline.parallel import parallel_map
from ....scan import Frame, Intrinsics
from ...views import load_rgb

cv2 = lazy_module("cv2", "opencv-python-headless")

#: RGB to grey, as OpenCV weighs the channels.
GREY = np.array([0.299, 0.587, 0.114], np.float32)


@dataclass(frozen=True)
class Photo:
    """A photo's frame, current pose (4x4), RGB image (H, W, 3 float32 0..1) and depth map
    (H', W' metres; None without depth)."""

    frame: Frame
    pose: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray | None


def loaded_photos(photos: list[Frame]) -> list[Photo]:
    """The photos with a finite pose, their images and depth maps loaded."""
    posed = [frame for frame in photos if np.all(np.isfinite(frame.camera_to_world))]
    if not posed:
        raise RoomReconError(f"PlaneOpt needs photos with finite camera poses, but none of "
                             f"the {len(photos)} photos given has one")
    images = parallel_map(load_rgb, posed)
    return [Photo(frame, np.array(frame.camera_to_world, float), image,
                  frame.load_depth() if frame.depth is not None else None)
            for frame, image in zip(posed, images)]


def clamped_pixels(k: Intrinsics, camera: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) of camera coordinates (..., 3), their depth clamped to NEAR_M."""
    return camera_pixels(k, camera, np.maximum(camera[..., 2], NEAR_M))


def sampled(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear values (N, C) of an (H, W, C) float32 image at pixels (u, v), edges clamped;
    OpenCV's remap does it, the points laid out as rows of an image."""
    width = 512
    count = len(u)
    rows = max(1, -(-count // width))
    maps = [np.pad(np.asarray(p, np.float32), (0, rows * width - count)).reshape(rows, width)
            for p in (u, v)]
    values = cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(rows * width, -1)[:count]
