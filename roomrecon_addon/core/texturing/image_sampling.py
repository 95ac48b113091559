"""Bilinear image sampling at fractional pixel coordinates (pixel centres at integers)."""

from __future__ import annotations

import numpy as np


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray,
                    wrap: bool = False) -> np.ndarray:
    """Values of an (H, W, C) image at columns `x` and rows `y`; edges clamp or wrap."""
    height, width = image.shape[:2]
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]

    def at(ix, iy):
        if wrap:
            return image[iy % height, ix % width]
        return image[np.clip(iy, 0, height - 1), np.clip(ix, 0, width - 1)]

    top = at(x0, y0) * (1 - fx) + at(x0 + 1, y0) * fx
    bottom = at(x0, y0 + 1) * (1 - fx) + at(x0 + 1, y0 + 1) * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)
