"""Assemble a layout from unordered wall segments, as RoomPlan reports them.

RoomPlan lists walls in no particular order, sometimes twice (two overlapping walls around
one opening) and with stubs of a few centimetres. This module merges duplicates, drops
stubs that hang off the loop, chains the rest end to start and orders them clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LayoutError
from ..layout import (Layout, LayoutObject, Opening, Wall, layout_from_corners, orient_open_walls,
                      validate_layout)

#: Endpoints closer than this, plus the thicker wall's thickness, are one corner.
JOIN_TOLERANCE = 0.10
#: A wall lying within this distance of a longer one, end to end, duplicates it.
DUPLICATE_TOLERANCE = 0.05
#: Below this angle between neighbours, a corner is the mean of the endpoints, not the
#: intersection of the two wall lines.
MIN_CORNER_ANGLE_DEG = 10.0
#: Limits no real room reaches: a layout beyond them is refused before any work on it
#: (merging duplicates is quadratic in the walls).
MAX_WALLS = 500
MAX_EXTENT_M = 500.0


@dataclass
class WallSegment:
    """One wall as a source reports it: a 2-D segment with heights and an identifier."""

    start: np.ndarray
    end: np.ndarray
    floor_height: float
    ceiling_height: float
    identifier: str = ""
    thickness: float = 0.0

    @property
    def length(self) -> float:
        """Horizontal length in metres."""
        return float(np.linalg.norm(self.end - self.start))


@dataclass
class OpeningBox:
    """A door, window or opening in world coordinates, attached to a wall by id or proximity."""

    kind: str
    center: np.ndarray
    width: float
    height: float
    parent: str = ""


def assemble_layout(segments: list[WallSegment], openings: list[OpeningBox],
                    source: str | Path, objects: list[LayoutObject] | None = None,
                    floor_height: float | None = None, ceiling_height: float | None = None,
                    floor_polygon: np.ndarray | None = None) -> tuple[Layout, list[str]]:
    """Turn wall segments into an ordered layout; return it with warnings about what changed.

    Floor and ceiling default to the median bottom and top of the walls.
    """
    warnings: list[str] = []
    segments = [s for s in segments if s.length >= 1e-3]
    if len(segments) < 3:
        raise LayoutError(source, f"a room needs at least 3 walls, found {len(segments)}")
    check_room_limits(segments, source)
    floor = float(np.median([s.floor_height for s in segments])) if floor_height is None \
        else float(floor_height)
    ceiling = float(np.median([s.ceiling_height for s in segments])) if ceiling_height is None \
        else float(ceiling_height)
    kept = _drop_duplicates(segments, warnings)
    kept = _drop_short(kept, warnings)
    loop = _find_loop(kept, warnings)
    if loop is not None:
        layout = layout_from_corners(loop, floor, ceiling, source=source, closed=True)
        # The source order is arbitrary: start at the longest wall so that every file of
        # one room (JSON, USDZ) numbers its walls alike.
        first = int(np.argmax([w.length for w in layout.walls]))
        layout.walls = layout.walls[first:] + layout.walls[:first]
    else:
        layout = Layout(_open_chain(kept, floor, ceiling), floor, ceiling, source=str(source))
        warnings.append("the walls do not form a closed loop: the room is open")
    layout.objects = list(objects or [])
    layout.floor_polygon = floor_polygon
    _attach_openings(layout, openings, warnings)
    validate_layout(layout, source)
    return layout, warnings


def check_room_limits(segments: list[WallSegment], source: str | Path) -> None:
    """LayoutError when the walls are more, or reach farther, than any real room's."""
    if len(segments) > MAX_WALLS:
        raise LayoutError(source, f"holds {len(segments)} walls; a room has at most "
                                  f"{MAX_WALLS} (is it one room?)")
    check_room_extent(np.array([p for s in segments for p in (s.start, s.end)]), source)


def check_room_extent(points: np.ndarray, source: str | Path) -> None:
    """LayoutError when a wall's end (x, y) lies farther from the origin than any room's."""
    reach = float(np.abs(points).max()) if len(points) else 0.0
    if not np.isfinite(reach) or reach > MAX_EXTENT_M:
        raise LayoutError(source, f"a wall reaches {reach:g} m from the origin; a room lies "
                                  f"within {MAX_EXTENT_M:g} m (wrong units?)")


def _point_segment_distances(point: np.ndarray, starts: np.ndarray,
                             ends: np.ndarray) -> np.ndarray:
    """Distance from one point to each of the segments starts[i]-ends[i]."""
    along = ends - starts
    t = np.clip(np.einsum("ij,ij->i", point - starts, along)
                / np.maximum(np.einsum("ij,ij->i", along, along), 1e-12), 0.0, 1.0)
    return np.linalg.norm(point - (starts + t[:, None] * along), axis=1)


def _drop_duplicates(segments: list[WallSegment], warnings: list[str]) -> list[WallSegment]:
    """Remove each wall whose both ends lie on a longer wall (each wall against all kept ones
    at once: 500 walls in milliseconds, where a loop over pairs took 4 s)."""
    order = sorted(range(len(segments)), key=lambda i: -segments[i].length)
    kept: list[WallSegment] = []
    starts = np.empty((len(segments), 2))
    ends = np.empty((len(segments), 2))
    for i in order:
        seg = segments[i]
        count = len(kept)
        off = np.maximum(_point_segment_distances(seg.start, starts[:count], ends[:count]),
                         _point_segment_distances(seg.end, starts[:count], ends[:count]))
        hosts = np.flatnonzero(off <= DUPLICATE_TOLERANCE)
        if hosts.size == 0:
            starts[count], ends[count] = seg.start, seg.end
            kept.append(seg)
        else:
            warnings.append(f"wall {seg.identifier or i} ({seg.length:.2f} m) duplicates wall "
                            f"{kept[hosts[0]].identifier}: merged")
    return kept


def _drop_short(segments: list[WallSegment], warnings: list[str]) -> list[WallSegment]:
    """Remove walls shorter than the join tolerance: they are corners, not walls."""
    kept = []
    for seg in segments:
        if seg.length < JOIN_TOLERANCE:
            warnings.append(f"wall {seg.identifier} is only {seg.length * 100:.1f} cm long and "
                            "lies within one corner: dropped")
        else:
            kept.append(seg)
    return kept


def _cluster_endpoints(segments: list[WallSegment]) -> tuple[np.ndarray, np.ndarray]:
    """Group the 2N endpoints into corners; return each endpoint's corner and the endpoints.

    Two endpoints of different walls join when each is the other's nearest and they lie
    within the join tolerance plus the thicker wall's thickness. Mutual nearness keeps a
    short jog in a thick wall from collapsing into one corner.
    """
    points = np.array([p for s in segments for p in (s.start, s.end)])
    reach = np.repeat([s.thickness for s in segments], 2)
    owner = np.repeat(np.arange(len(segments)), 2)
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    distances[owner[:, None] == owner[None]] = np.inf
    nearest = np.argmin(distances, axis=1)
    parent = list(range(len(points)))
    for i, j in enumerate(nearest):
        limit = JOIN_TOLERANCE + max(reach[i], reach[j])
        if nearest[j] == i and distances[i, j] <= limit:
            parent[max(i, j)] = min(i, j)
    roots = [parent[i] for i in range(len(points))]
    labels = {r: n for n, r in enumerate(dict.fromkeys(roots))}
    corner_of = np.array([labels[r] for r in roots]).reshape(-1, 2)
    return corner_of, points


def _find_loop(segments: list[WallSegment], warnings: list[str]) -> np.ndarray | None:
    """Ordered loop corners if the walls (less stubs hanging off it) form one cycle."""
    corner_of, points = _cluster_endpoints(segments)
    edges = {i: tuple(corner_of[i]) for i in range(len(segments)) if corner_of[i][0] != corner_of[i][1]}
    pruned = dict(edges)
    while True:
        degree = np.bincount(np.array(list(pruned.values()), dtype=int).ravel(),
                             minlength=corner_of.max() + 1) if pruned else np.zeros(1, int)
        stubs = [i for i, (a, b) in pruned.items() if degree[a] == 1 or degree[b] == 1]
        if not stubs:
            break
        for i in stubs:
            del pruned[i]
    if len(pruned) < 3 or any(d not in (0, 2) for d in degree):
        return None
    if len(pruned) < len(edges):
        dropped = [segments[i].identifier for i in edges if i not in pruned]
        warnings.append(f"walls {', '.join(dropped)} hang off the wall loop: dropped")
    chain = _walk_cycle(pruned)
    if chain is None:
        return None
    walls_at: dict[int, list[int]] = {}
    for wall, ends in pruned.items():
        for corner in dict.fromkeys(ends):
            walls_at.setdefault(int(corner), []).append(wall)
    return np.array([_corner_position(segments, corner_of, points, walls_at[c], c)
                     for c in chain])


def _walk_cycle(edges: dict[int, tuple[int, int]]) -> list[int] | None:
    """Corners in walking order along a single cycle, or None when there are several."""
    neighbours: dict[int, list[int]] = {}
    for a, b in edges.values():
        neighbours.setdefault(a, []).append(b)
        neighbours.setdefault(b, []).append(a)
    start = next(iter(neighbours))
    chain, previous, current = [start], None, start
    while True:
        options = [n for n in neighbours[current] if n != previous] or neighbours[current]
        nxt = options[0]
        if nxt == start:
            break
        chain.append(nxt)
        previous, current = current, nxt
        if len(chain) > len(neighbours):
            return None
    return chain if len(chain) == len(neighbours) else None


def _corner_position(segments, corner_of, points, members: list[int],
                     corner: int) -> np.ndarray:
    """A corner where two walls (`members`) meet: their lines' intersection, or their
    endpoints' mean."""
    endpoints = np.array([points[2 * i + k] for i in members for k in (0, 1)
                          if corner_of[i][k] == corner])
    if len(members) != 2:
        return endpoints.mean(axis=0)
    s1, s2 = segments[members[0]], segments[members[1]]
    d1 = (s1.end - s1.start) / s1.length
    d2 = (s2.end - s2.start) / s2.length
    cross = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(cross) < np.sin(np.radians(MIN_CORNER_ANGLE_DEG)):
        return endpoints.mean(axis=0)
    t = ((s2.start - s1.start)[0] * d2[1] - (s2.start - s1.start)[1] * d2[0]) / cross
    return s1.start + t * d1


def _open_chain(segments: list[WallSegment], floor: float, ceiling: float) -> list[Wall]:
    """Order walls that form no loop: along their chains, chains by angle about the centre."""
    centre = np.mean([p for s in segments for p in (s.start, s.end)], axis=0)

    def angle(seg: WallSegment) -> float:
        mid = (seg.start + seg.end) / 2 - centre
        return -float(np.arctan2(mid[1], mid[0]))

    walls = []
    for seg in sorted(segments, key=angle):
        start, end = seg.start, seg.end
        cross = np.cross(end - start, centre - start)
        if cross > 0:
            start, end = end, start
        walls.append(Wall(start.copy(), end.copy(), floor, ceiling))
    return orient_open_walls(walls)


def _attach_openings(layout: Layout, openings: list[OpeningBox], warnings: list[str]) -> None:
    """Put each opening on the wall it lies on, measured from that wall's first corner."""
    starts = np.array([wall.start for wall in layout.walls]).reshape(-1, 2)
    ends = np.array([wall.end for wall in layout.walls]).reshape(-1, 2)
    for box in openings:
        centre = box.center[:2]
        distances = _point_segment_distances(centre, starts, ends)
        index = int(np.argmin(distances))
        if distances[index] > JOIN_TOLERANCE * 3:
            warnings.append(f"{box.kind} at {np.round(box.center, 2).tolist()} lies on no wall: "
                            "dropped")
            continue
        wall = layout.walls[index]
        u = float(np.dot(centre - wall.start, wall.direction))
        opening = Opening(box.kind, max(0.0, u - box.width / 2), min(wall.length, u + box.width / 2),
                          float(box.center[2] - box.height / 2), float(box.center[2] + box.height / 2))
        if any(_same_opening(opening, other) for other in wall.openings):
            continue
        wall.openings.append(opening)


def _same_opening(a: Opening, b: Opening) -> bool:
    """Two records of one opening: the same kind overlapping by more than half along the wall."""
    overlap = min(a.u1, b.u1) - max(a.u0, b.u0)
    return a.kind == b.kind and overlap > 0.5 * min(a.u1 - a.u0, b.u1 - b.u0)
