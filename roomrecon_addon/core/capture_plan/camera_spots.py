"""Where a camera may stand: inside the room clear of its walls, and in its corners."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..layout import Layout
from ..layout_geometry import distance_to_outline, point_in_polygon


class Room:
    """Where a camera may stand: inside the outline, clear of the walls."""

    def __init__(self, outline: np.ndarray, clearance: float, step: float = 0.1):
        self.outline, self.clearance, self.step = outline, clearance, step
        self._allowed_grid: np.ndarray | None = None
        self._edges = [(float(a[0]), float(a[1]), float(b[0]), float(b[1]))
                       for a, b in zip(outline, np.roll(outline, -1, axis=0))]

    def allows(self, point: np.ndarray) -> bool:
        """Inside the outline and at least `clearance` from every edge.

        Plain Python over the few edges: far quicker than numpy for one point, and the
        divide step asks this for every candidate X*.
        """
        x, y = float(point[0]), float(point[1])
        inside = False
        for ax, ay, bx, by in self._edges:
            if (ay > y) != (by > y) and x < (bx - ax) * (y - ay) / (by - ay) + ax:
                inside = not inside
            dx, dy = bx - ax, by - ay
            t = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
            if math.hypot(x - ax - t * dx, y - ay - t * dy) < self.clearance:
                return False
        return inside

    def allowed_grid(self) -> np.ndarray:
        """Allowed standing points on a grid of `step` metres (computed once)."""
        if self._allowed_grid is None:
            low, high = self.outline.min(axis=0), self.outline.max(axis=0)
            xs, ys = np.meshgrid(np.arange(low[0], high[0] + self.step, self.step),
                                 np.arange(low[1], high[1] + self.step, self.step))
            grid = np.column_stack([xs.ravel(), ys.ravel()])
            allowed = point_in_polygon(grid, self.outline) & (
                distance_to_outline(grid, self.outline) >= self.clearance)
            self._allowed_grid = grid[allowed]
        return self._allowed_grid

    def nearest_allowed(self, point: np.ndarray) -> np.ndarray | None:
        """`point` if allowed, else the allowed grid point nearest to it (same height)."""
        if self.allows(point):
            return np.asarray(point, float).copy()
        candidates = self.allowed_grid()
        if not len(candidates):
            return None
        best = candidates[np.argmin(np.linalg.norm(candidates - point[:2], axis=1))]
        return np.array([best[0], best[1], point[2]])


@dataclass(frozen=True)
class RoomCorners:
    """The convex corners of the outline where two walls meet, each with its diagonal: the
    bisector, scaled so that point + d * diagonal is d metres from both walls."""

    points: np.ndarray
    diagonals: np.ndarray

    @classmethod
    def of(cls, layout: Layout, outline: np.ndarray) -> "RoomCorners":
        """The corners of a clockwise outline (reflex corners skipped: their walls face away,
        and so are open sides of an open room, which have one wall or none)."""
        ends = np.array([end for wall in layout.walls for end in (wall.start, wall.end)])
        points, diagonals = [], []
        for previous, corner, following in zip(np.roll(outline, 1, axis=0), outline,
                                               np.roll(outline, -1, axis=0)):
            back, ahead = previous - corner, following - corner
            back, ahead = back / np.linalg.norm(back), ahead / np.linalg.norm(ahead)
            walls_meeting = np.sum(np.linalg.norm(ends - corner, axis=1) < 1e-6)
            if back[0] * ahead[1] - back[1] * ahead[0] <= 1e-9 or walls_meeting < 2:
                continue
            bisector = (back + ahead) / np.linalg.norm(back + ahead)
            half_angle = np.arccos(np.clip(back @ ahead, -1.0, 1.0)) / 2
            points.append(corner)
            diagonals.append(bisector / np.sin(half_angle))
        return cls(np.array(points).reshape(-1, 2), np.array(diagonals).reshape(-1, 2))

    def spots(self, offset: float) -> np.ndarray:
        """(N, 2) points `offset` metres from both walls of each corner."""
        return self.points + offset * self.diagonals
