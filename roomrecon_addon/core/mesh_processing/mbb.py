"""The 2-D minimum bounding box of a room's walls in the floor plane (rotating calipers).

Its outputs are the paper's MBB_width, MBB_height, MBB_center and MBB_align. Here the width
is the longer side, and MBB_align, the unit vector along it, points to +x (or +y when the
width edge runs along y), so one room always gives the same frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout import Layout
from ..layout_geometry import convex_hull


@dataclass(frozen=True)
class MinimumBoundingBox:
    """An oriented rectangle: centre (x, y), width along `align`, height across it."""

    center: np.ndarray
    width: float
    height: float
    align: np.ndarray

    @property
    def across(self) -> np.ndarray:
        """The unit vector along the height edge, +90 degrees from `align`."""
        return np.array([-self.align[1], self.align[0]])

    def corners(self) -> np.ndarray:
        """The four corners, counter-clockwise."""
        half_w, half_h = self.align * self.width / 2, self.across * self.height / 2
        c = self.center
        return np.array([c - half_w - half_h, c + half_w - half_h, c + half_w + half_h,
                         c - half_w + half_h])


def minimum_bounding_box(points: np.ndarray) -> MinimumBoundingBox:
    """The smallest-area rectangle around 2-D points; one of its sides lies on a hull edge."""
    hull = convex_hull(np.asarray(points, dtype=float))
    if len(hull) < 3:
        raise ValueError("a bounding box needs points that span an area")
    edges = np.roll(hull, -1, axis=0) - hull
    directions = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    best = None
    for direction in directions:
        normal = np.array([-direction[1], direction[0]])
        along, across = hull @ direction, hull @ normal
        area = np.ptp(along) * np.ptp(across)
        if best is None or area < best[0] - 1e-12:
            best = (area, direction, normal, along, across)
    _, direction, normal, along, across = best
    center = direction * (along.min() + along.max()) / 2 + normal * (across.min() + across.max()) / 2
    length, breadth = float(np.ptp(along)), float(np.ptp(across))
    if breadth > length:
        direction, length, breadth = normal, breadth, length
    return MinimumBoundingBox(center, length, breadth, _canonical_direction(direction))


def _canonical_direction(direction: np.ndarray) -> np.ndarray:
    """The same axis, pointing to +x, or to +y when it is (nearly) parallel to y."""
    if abs(direction[0]) > 1e-9:
        return direction * np.sign(direction[0])
    return direction * np.sign(direction[1])


def layout_bounding_box(layout: Layout) -> MinimumBoundingBox:
    """The MBB of all wall corners of a layout."""
    return minimum_bounding_box(np.array([p for w in layout.walls for p in (w.start, w.end)]))
