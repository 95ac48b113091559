"""Where each layout plane sits and how its image is laid out (the Plane2Image convention).

Pixel (c, r) of a w x h m plane at p px/m shows
    centre + right * ((c + 0.5) / p - w / 2) + up * (h / 2 - (r + 0.5) / p),
with right = forward x up and forward = -normal (the camera looks at the plane from inside).
Walls: up = +Z, right runs from the wall's first corner to its second. Floor: seen from
above, up = -MBB_align. Ceiling: seen from below, up = +MBB_align. So the floor and ceiling
images are MBB_width tall (along the align vector) and MBB_height wide. Images are
floor(w * p) x floor(h * p) pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import Layout
from .mesh_processing.mbb import MinimumBoundingBox, layout_bounding_box

#: The paper's Plane2Image resolution.
PIXELS_PER_METRE = 500.0


@dataclass(frozen=True)
class PlaneFrame:
    """One plane of the layout with its image axes."""

    name: str
    center: np.ndarray
    right: np.ndarray
    up: np.ndarray
    normal: np.ndarray
    width: float
    height: float

    def image_size(self, pixels_per_metre: float = PIXELS_PER_METRE) -> tuple[int, int]:
        """(columns, rows) of this plane's image: at least one of each, however narrow the
        plane (a wall a few millimetres long still gets its image)."""
        return (max(1, int(np.floor(self.width * pixels_per_metre + 1e-6))),
                max(1, int(np.floor(self.height * pixels_per_metre + 1e-6))))

    def pixel_to_world(self, columns, rows, pixels_per_metre: float = PIXELS_PER_METRE
                       ) -> np.ndarray:
        """World points (..., 3) shown at (possibly fractional) pixel coordinates."""
        columns, rows = np.asarray(columns, dtype=float), np.asarray(rows, dtype=float)
        x = (columns + 0.5) / pixels_per_metre - self.width / 2
        y = self.height / 2 - (rows + 0.5) / pixels_per_metre
        return self.center + x[..., None] * self.right + y[..., None] * self.up

    def world_to_pixel(self, points, pixels_per_metre: float = PIXELS_PER_METRE
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (columns, rows) of world points projected onto the plane."""
        offset = np.asarray(points, dtype=float) - self.center
        columns = (offset @ self.right + self.width / 2) * pixels_per_metre - 0.5
        rows = (self.height / 2 - offset @ self.up) * pixels_per_metre - 0.5
        return columns, rows

    def pixel_grid(self, pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
        """World points (rows, columns, 3) of every pixel centre."""
        width, height = self.image_size(pixels_per_metre)
        rows, columns = np.mgrid[0:height, 0:width]
        return self.pixel_to_world(columns, rows, pixels_per_metre)


def _frame(name: str, center, normal, up, width: float, height: float) -> PlaneFrame:
    normal, up = np.asarray(normal, float), np.asarray(up, float)
    right = np.cross(-normal, up)
    return PlaneFrame(name, np.asarray(center, float), right, up, normal, float(width),
                      float(height))


def wall_plane_name(index: int) -> str:
    """The name of wall `index` in plane images and objects."""
    return f"wall_{index:02d}"


def layout_plane_frames(layout: Layout, mbb: MinimumBoundingBox | None = None
                        ) -> list[PlaneFrame]:
    """The frames of every wall, then the floor and the ceiling (over the layout's MBB)."""
    mbb = mbb or layout_bounding_box(layout)
    frames = [_frame(wall_plane_name(i), w.center, w.normal, (0.0, 0.0, 1.0), w.length, w.height)
              for i, w in enumerate(layout.walls)]
    align = np.array([*mbb.align, 0.0])
    frames.append(_frame("floor", [*mbb.center, layout.floor_height], (0.0, 0.0, 1.0), -align,
                         mbb.height, mbb.width))
    frames.append(_frame("ceiling", [*mbb.center, layout.ceiling_height], (0.0, 0.0, -1.0),
                         align, mbb.height, mbb.width))
    return frames
