"""Photos and reference frames in grey at the matching scale (decoded reduced when possible)."""

from __future__ import annotations

import numpy as np

from ...errors import ScanFormatError
from ...pipeline.lazy_import import lazy_module
from ...scan import Frame
from ...formats.images import is_jpeg, read_image

cv2 = lazy_module("cv2", "opencv-python-headless")


def grey_image(frame: Frame, long_side: int, rgb: np.ndarray | None = None
               ) -> tuple[np.ndarray, float]:
    """The frame's image in grey (H, W uint8), scaled down to at most `long_side` pixels, and
    the scale; from `rgb` (8-bit or 0..1 float, already decoded) when given, else read from
    its file. A JPEG is read again all the same: its luma decoded directly (and reduced in
    the decoder) is the camera's own grey, where grey from the decoded RGB is rounded and
    clipped on the way. The sample room's plain photos (JPEG quality 90, 95, 97) refined to
    1.4-2.2 mm off (median) instead of 3.0-3.4 mm; on the L-shaped room's plaster walls it
    made no clear difference (2.8 and 3.9 mm against 3.0 and 2.7 mm)."""
    reduction = 1
    if rgb is not None and not is_jpeg(frame.image_path):
        image = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if image.dtype != np.uint8:
            image = cv2.convertScaleAbs(image, alpha=255)
    else:
        reduction = _decode_reduction(max(frame.image_size), long_side)
        image = read_image(frame.image_path, _REDUCED_GREY[reduction])
    if image is None:
        raise ScanFormatError(frame.image_path, "image is missing or unreadable")
    scale = min(1.0, long_side / max(frame.image_size))
    if scale * reduction < 1.0:
        image = cv2.resize(image, None, fx=scale * reduction, fy=scale * reduction,
                           interpolation=cv2.INTER_AREA)
    return image, scale


#: OpenCV's grey decoding at 1/1, 1/2, 1/4 and 1/8 size (JPEGs are decoded at that size,
#: several times faster; other files are decoded whole and scaled).
_REDUCED_GREY = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2,
                 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def _decode_reduction(size: int, long_side: int) -> int:
    """The largest decoding reduction that keeps at least `long_side` pixels of `size`."""
    return max(r for r in _REDUCED_GREY if size // r >= long_side or r == 1)


def to_scaled(scale: float) -> np.ndarray:
    """3x3 map from full-resolution pixels to those of the image scaled by `scale` (pixel
    centres at integers in both)."""
    shift = (scale - 1) / 2
    return np.array([[scale, 0, shift], [0, scale, shift], [0, 0, 1]])
