"""The room layout: vertical walls, a floor and a ceiling, with openings on the walls.

Walls are ordered clockwise seen from above (+Z up); each normal points into the room and,
seen from inside, a wall's first corner is on the left. A loop of walls is a closed room;
otherwise the room is open and its convex hull stands in for the loop (later steps).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import LayoutError

#: Walls shorter than this are degenerate (zero-area) and rejected.
MIN_WALL_LENGTH = 1e-3
#: Endpoints of consecutive walls closer than this close a loop.
LOOP_TOLERANCE = 0.02
OPENING_KINDS = ("door", "window", "opening")


@dataclass(frozen=True)
class Opening:
    """A door, window or opening: a rectangle on its wall.

    `u0`..`u1` is the span along the wall in metres from its first corner; `z0`..`z1` are
    world heights.
    """

    kind: str
    u0: float
    u1: float
    z0: float
    z1: float


@dataclass
class Wall:
    """One vertical wall between two bottom corners (x, y), from floor to ceiling height."""

    start: np.ndarray
    end: np.ndarray
    floor_height: float
    ceiling_height: float
    openings: list[Opening] = field(default_factory=list)

    @property
    def length(self) -> float:
        """Horizontal length in metres."""
        return float(np.linalg.norm(self.end - self.start))

    @property
    def height(self) -> float:
        """Vertical extent in metres."""
        return self.ceiling_height - self.floor_height

    @property
    def direction(self) -> np.ndarray:
        """Unit vector (x, y) from the first corner to the second."""
        return (self.end - self.start) / self.length

    @property
    def normal(self) -> np.ndarray:
        """Unit 3-D normal pointing into the room (to the right of a clockwise walk)."""
        dx, dy = self.direction
        return np.array([dy, -dx, 0.0])

    @property
    def center(self) -> np.ndarray:
        """3-D centre of the wall rectangle."""
        mid = (self.start + self.end) / 2.0
        return np.array([mid[0], mid[1], (self.floor_height + self.ceiling_height) / 2.0])

    def corners_3d(self) -> np.ndarray:
        """The four 3-D corners: bottom-first, bottom-second, top-second, top-first."""
        f, c = self.floor_height, self.ceiling_height
        return np.array([[*self.start, f], [*self.end, f], [*self.end, c], [*self.start, c]])


@dataclass(frozen=True)
class LayoutObject:
    """A piece of furniture from the layout source, as an oriented box in world coordinates."""

    category: str
    transform: np.ndarray
    size: np.ndarray


@dataclass
class Layout:
    """Walls in clockwise order plus floor and ceiling heights (world z, metres)."""

    walls: list[Wall]
    floor_height: float
    ceiling_height: float
    objects: list[LayoutObject] = field(default_factory=list)
    floor_polygon: np.ndarray | None = None
    source: str = ""

    @property
    def closed(self) -> bool:
        """True when the walls chain end to start into one loop."""
        return walls_form_loop(self.walls)

    def corners(self) -> np.ndarray:
        """(N, 2) first corners of the walls, in order."""
        return np.array([w.start for w in self.walls])

    def openings(self) -> list[tuple[int, Opening]]:
        """Every opening with the index of its wall."""
        return [(i, o) for i, w in enumerate(self.walls) for o in w.openings]


def walls_form_loop(walls: list[Wall], tolerance: float = LOOP_TOLERANCE) -> bool:
    """Whether each wall ends where the next one starts, the last closing on the first."""
    if len(walls) < 3:
        return False
    return all(np.linalg.norm(walls[i].end - walls[(i + 1) % len(walls)].start) <= tolerance
               for i in range(len(walls)))


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a 2-D polygon: positive when counter-clockwise seen from +Z."""
    x, y = np.asarray(polygon, dtype=float).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def layout_from_corners(corners, floor_height: float, ceiling_height: float,
                        source: str | Path = "layout", closed: bool = True) -> Layout:
    """Build a layout from ordered floor corners (x, y), in either winding order.

    With `closed`, the last corner connects back to the first. Counter-clockwise loops are
    reversed so the walls come out clockwise.
    """
    corners = _as_corner_array(corners, source)
    if closed and signed_area(corners) > 0:
        corners = corners[::-1]
    count = len(corners) if closed else len(corners) - 1
    walls = [Wall(corners[i].copy(), corners[(i + 1) % len(corners)].copy(),
                  float(floor_height), float(ceiling_height)) for i in range(count)]
    if not closed:
        walls = orient_open_walls(walls)
    layout = Layout(walls, float(floor_height), float(ceiling_height), source=str(source))
    validate_layout(layout, source)
    return layout


def orient_open_walls(walls: list[Wall]) -> list[Wall]:
    """Order an open chain so that its normals face the centroid of its corners."""
    points = np.array([p for w in walls for p in (w.start, w.end)])
    centroid = points.mean(axis=0)
    facing = sum(np.dot(w.normal[:2], centroid - (w.start + w.end) / 2) for w in walls)
    if facing >= 0:
        return walls
    return [_reversed_wall(w) for w in reversed(walls)]


def _reversed_wall(wall: Wall) -> Wall:
    """The same wall walked the other way, its openings re-measured from the new start."""
    length = wall.length
    openings = [Opening(o.kind, length - o.u1, length - o.u0, o.z0, o.z1) for o in wall.openings]
    return Wall(wall.end.copy(), wall.start.copy(), wall.floor_height, wall.ceiling_height,
                openings)


def _as_corner_array(corners, source) -> np.ndarray:
    try:
        array = np.asarray(corners, dtype=float)
    except (TypeError, ValueError):
        raise LayoutError(source, "corners must be a list of (x, y) pairs") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise LayoutError(source, f"corners must be (x, y) pairs, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise LayoutError(source, "corners hold non-finite values")
    return array


def validate_layout(layout: Layout, source: str | Path) -> None:
    """Raise LayoutError unless the layout has at least 3 walls, none of zero area."""
    if len(layout.walls) < 3:
        raise LayoutError(source, f"a room needs at least 3 walls, found {len(layout.walls)}")
    if not np.isfinite(layout.floor_height) or not np.isfinite(layout.ceiling_height):
        raise LayoutError(source, "floor or ceiling height is not finite")
    if layout.ceiling_height - layout.floor_height < MIN_WALL_LENGTH:
        raise LayoutError(source, f"ceiling ({layout.ceiling_height:.3f} m) is not above the "
                                  f"floor ({layout.floor_height:.3f} m)")
    for i, wall in enumerate(layout.walls):
        if not (np.all(np.isfinite(wall.start)) and np.all(np.isfinite(wall.end))
                and np.isfinite(wall.floor_height) and np.isfinite(wall.ceiling_height)):
            raise LayoutError(source, f"wall {i} holds non-finite coordinates")
        if wall.length < MIN_WALL_LENGTH:
            raise LayoutError(source, f"wall {i} has zero length ({wall.length:.2g} m)")
        if wall.height < MIN_WALL_LENGTH:
            raise LayoutError(source, f"wall {i} has zero height ({wall.height:.2g} m)")
