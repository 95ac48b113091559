"""Blurriness per frame and C_sampled, the baseline's frame selection (paper section 4.1).

Blurriness is Crete et al.'s metric (metrics.crete_blur, as skimage.measure.blur_effect
defines it) on a grey image downscaled to at most DOWNSCALED_WIDTH pixels across, for speed. C_sampled keeps the
sharpest frame of every 4 consecutive ones, plus any of the other three whose pose differs
significantly from the kept frame's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ScanFormatError
from ..evaluation.metrics import crete_blur
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..scan import Frame
from ..formats.images import read_image

cv2 = lazy_module("cv2", "opencv-python-headless")

DOWNSCALED_WIDTH = 320


@dataclass(frozen=True)
class SamplingSettings:
    """C_sampled: window size and what counts as a significantly different pose."""

    window: int = 4
    min_translation_m: float = 0.3
    min_rotation_deg: float = 20.0


def frame_blurriness(frame: Frame, width: int = DOWNSCALED_WIDTH) -> float:
    """Crete blur (0 sharp .. 1 blurry) of a frame's image, on a downscaled grey copy."""
    image = read_image(frame.image_path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ScanFormatError(frame.image_path, "image is missing or unreadable")
    if image.shape[1] > width:
        height = int(round(image.shape[0] * width / image.shape[1]))
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return crete_blur(image)


def frames_blurriness(frames: list[Frame],
                      on_done: Callable[[int, Frame], None] | None = None) -> list[float]:
    """frame_blurriness of every frame, in order, decoded and measured in parallel threads
    (OpenCV releases the GIL); `on_done(count, frame)` hears of each one finished."""
    return parallel_map(frame_blurriness, frames, on_done)


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two camera orientations."""
    cosine = (np.trace(a[:3, :3] @ b[:3, :3].T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def sample_sharp_frames(frames: list[Frame], blurriness: list[float],
                        settings: SamplingSettings = SamplingSettings()) -> list[int]:
    """Indices of C_sampled: the sharpest of each window, and window-mates far from it."""
    chosen = []
    for start in range(0, len(frames), settings.window):
        window = list(range(start, min(start + settings.window, len(frames))))
        best = min(window, key=lambda i: blurriness[i])
        chosen.append(best)
        reference = frames[best].camera_to_world
        for other in window:
            if other == best:
                continue
            moved = np.linalg.norm(frames[other].camera_center - reference[:3, 3])
            turned = rotation_angle_deg(frames[other].camera_to_world, reference)
            if moved > settings.min_translation_m or turned > settings.min_rotation_deg:
                chosen.append(other)
    return sorted(chosen)
