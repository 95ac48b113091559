"""Derived 2-D geometry of a layout: the room outline and the convex hull of open rooms."""

from __future__ import annotations

import numpy as np

from .layout import Layout


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Clockwise convex hull (seen from +Z) of 2-D points, by Andrew's monotone chain."""
    unique = np.unique(np.asarray(points, dtype=float), axis=0)
    if len(unique) < 3:
        return unique

    def half(sequence) -> list:
        chain: list = []
        for p in sequence:
            while len(chain) >= 2 and np.cross(chain[-1] - chain[-2], p - chain[-2]) >= 0:
                chain.pop()
            chain.append(p)
        return chain

    upper = half(unique)
    lower = half(unique[::-1])
    return np.array(upper[:-1] + lower[:-1])


def floor_outline(layout: Layout) -> np.ndarray:
    """The clockwise 2-D outline of floor and ceiling: the wall loop, or the hull if open."""
    if layout.closed:
        return layout.corners()
    ends = np.array([p for w in layout.walls for p in (w.start, w.end)])
    return convex_hull(ends)


def point_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of (N, 2) points against a polygon (M, 2)."""
    x, y = points[:, 0:1], points[:, 1:2]
    ax, ay = polygon[:, 0], polygon[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        crosses = ((ay > y) != (by > y)) & (x < (bx - ax) * (y - ay) / (by - ay) + ax)
    return np.count_nonzero(crosses, axis=1) % 2 == 1


def distance_to_outline(points: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Distance from each 2-D point to the nearest edge of a closed outline."""
    a, b = outline, np.roll(outline, -1, axis=0)
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)
