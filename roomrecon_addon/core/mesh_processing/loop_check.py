"""Layout parsing and the loop check of the paper's mesh processing step.

Parsing gathers each plane's normal, centre and corners; the loop check decides whether the
walls form a closed loop (each wall ends where the next begins, consistently oriented) and
otherwise lets the convex hull stand in for the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LayoutError
from ..layout import LOOP_TOLERANCE, Layout, signed_area
from ..layout_geometry import convex_hull


@dataclass(frozen=True)
class LoopCheck:
    """The room's outline (clockwise, seen from above) and whether the walls close it."""

    closed: bool
    outline: np.ndarray


def check_loop(layout: Layout, tolerance: float = LOOP_TOLERANCE) -> LoopCheck:
    """Closed when the walls chain end to start, clockwise, without crossing themselves."""
    walls = layout.walls
    chained = len(walls) >= 3 and all(
        np.linalg.norm(walls[i].end - walls[(i + 1) % len(walls)].start) <= tolerance
        for i in range(len(walls)))
    if chained:
        outline = layout.corners()
        if signed_area(outline) > 0:
            raise LayoutError(layout.source, "the wall loop runs counter-clockwise: its normals "
                                             "would point out of the room")
        crossing = self_intersection(outline)
        if crossing is not None:
            raise LayoutError(layout.source, f"the wall loop crosses itself (walls {crossing[0]} "
                                             f"and {crossing[1]})")
        return LoopCheck(True, outline)
    ends = np.array([p for w in walls for p in (w.start, w.end)])
    return LoopCheck(False, convex_hull(ends))


def self_intersection(polygon: np.ndarray) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges of a closed polygon that cross, if any."""
    count = len(polygon)
    for i in range(count):
        a, b = polygon[i], polygon[(i + 1) % count]
        for j in range(i + 2, count):
            if i == 0 and j == count - 1:
                continue
            c, d = polygon[j], polygon[(j + 1) % count]
            if _segments_cross(a, b, c, d):
                return i, j
    return None


def _segments_cross(a, b, c, d) -> bool:
    def side(p, q, r) -> float:
        return float(np.cross(q - p, r - p))

    return (side(a, b, c) * side(a, b, d) < 0) and (side(c, d, a) * side(c, d, b) < 0)
