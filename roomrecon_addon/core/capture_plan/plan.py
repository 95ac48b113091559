"""The capture plan: divide and conquer (paper section 3.5, Algorithm 3), improved.

Each wall is divided until one portrait photo from X* = c_p + d* n_p covers each sub-plane,
with X* inside the room (the hull for open rooms) and d* <= 5 m. Unlike the paper's
pseudocode, every sub-plane is planned (not just the first); a sub-plane that stays
infeasible at the smallest size falls back to the nearest feasible position with a tilted
view and is flagged; and furniture between X* and the sub-plane (a line-of-sight test against
M_filtered) makes a position infeasible. Floor and ceiling are planned from a standing
height, looking straight down or up: one sample photo each (for SampleMode), or full cover.
A sample is taken in a corner where two walls meet, so that its photo's depth also sees the
walls and pose refinement can pin it to the layout. Targets are ordered so that the walk
between them is short.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..layout import Layout
from ..layout_geometry import distance_to_outline, point_in_polygon
from ..mesh_processing.loop_check import check_loop
from ..mesh_processing.mbb import layout_bounding_box
from ..plane_frames import PlaneFrame, layout_plane_frames
from ..scan import Intrinsics

#: (camera position (3,), target points (N, 3)) -> share of the sight lines that are blocked.
LineOfSight = Callable[[np.ndarray, np.ndarray], float]


@dataclass(frozen=True)
class PlanSettings:
    """Divide-and-conquer parameters; the paper's 5 m limit and mid-wall camera height."""

    margin: float = 0.1
    max_distance: float = 5.0
    min_subplane_m: float = 0.3
    wall_clearance_m: float = 0.2
    eye_height_m: float = 1.5
    full_floor_ceiling: bool = False
    max_blocked: float = 0.1


@dataclass
class SubPlane:
    """One target: a rectangle of a plane and the camera that photographs it."""

    plane: str
    extent: tuple[float, float, float, float]
    corners: np.ndarray
    position: np.ndarray
    view_direction: np.ndarray
    up: np.ndarray
    distance: float
    fov_deg: tuple[float, float]
    flags: list[str] = field(default_factory=list)
    #: For a sample photo: the whole plane's rectangle, anywhere in which it may be taken.
    region: np.ndarray | None = None

    @property
    def center(self) -> np.ndarray:
        return self.corners.mean(axis=0)

    @property
    def size(self) -> tuple[float, float]:
        s0, s1, t0, t1 = self.extent
        return s1 - s0, t1 - t0


@dataclass
class CapturePlan:
    """Sub-planes in walking order, and the portrait field of view they were planned with."""

    subplanes: list[SubPlane]
    fov_deg: tuple[float, float]
    walk_length_m: float = 0.0


def portrait_fov_deg(k: Intrinsics) -> tuple[float, float]:
    """(width, height) field of view of the phone held upright, from K_average."""
    horizontal = np.degrees(2 * np.arctan(k.width / 2 / k.fx))
    vertical = np.degrees(2 * np.arctan(k.height / 2 / k.fy))
    return (min(horizontal, vertical), max(horizontal, vertical))


def optimal_distance(width: float, height: float, fov_deg: tuple[float, float],
                     margin: float) -> float:
    """d*: the distance at which one photo covers a width x height rectangle, plus margin."""
    half_w, half_h = np.radians(fov_deg[0]) / 2, np.radians(fov_deg[1]) / 2
    return max(width / 2 / np.tan(half_w), height / 2 / np.tan(half_h)) * (1 + margin)


def _rectangle(frame: PlaneFrame, extent) -> np.ndarray:
    """World corners (bottom-left, bottom-right, top-right, top-left) of a plane rectangle."""
    s0, s1, t0, t1 = extent
    origin = frame.center - frame.right * frame.width / 2 - frame.up * frame.height / 2
    return np.array([origin + frame.right * s + frame.up * t
                     for s, t in ((s0, t0), (s1, t0), (s1, t1), (s0, t1))])


def grid_points(corners: np.ndarray, count: int = 5) -> np.ndarray:
    """count x count points spread evenly inside a rectangle given by its four corners."""
    a, b, _, d = corners
    steps = (np.arange(count) + 0.5) / count
    return np.array([a + (b - a) * u + (d - a) * v for u in steps for v in steps])


class _Room:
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


def divide_wall(frame: PlaneFrame, room: _Room, fov_deg, settings: PlanSettings,
                line_of_sight: LineOfSight | None = None,
                extent: tuple[float, float, float, float] | None = None) -> list[SubPlane]:
    """Algorithm 3 for one wall: recurse until every sub-plane has a feasible X*."""
    extent = extent or (0.0, frame.width, 0.0, frame.height)
    s0, s1, t0, t1 = extent
    width, height = s1 - s0, t1 - t0
    corners = _rectangle(frame, extent)
    centre = corners.mean(axis=0)
    distance = optimal_distance(width, height, fov_deg, settings.margin)
    position = centre + frame.normal * distance
    blocked = line_of_sight(position, grid_points(corners)) if line_of_sight else 0.0
    if room.allows(position) and distance <= settings.max_distance and blocked <= settings.max_blocked:
        return [SubPlane(frame.name, extent, corners, position, -frame.normal, frame.up,
                         distance, fov_deg)]
    if max(width, height) / 2 >= settings.min_subplane_m:
        if width >= height:
            middle = (s0 + s1) / 2
            halves = [(s0, middle, t0, t1), (middle, s1, t0, t1)]
        else:
            middle = (t0 + t1) / 2
            halves = [(s0, s1, t0, middle), (s0, s1, middle, t1)]
        parts = [sub for half in halves
                 for sub in divide_wall(frame, room, fov_deg, settings, line_of_sight, half)]
        if not all("fallback" in part.flags for part in parts):
            return parts
    return [_fallback(frame.name, extent, corners, position, frame.up, fov_deg, room, blocked,
                      distance, settings)]


def _fallback(plane, extent, corners, ideal, up, fov_deg, room: _Room, blocked, distance,
              settings: PlanSettings) -> SubPlane:
    """The nearest allowed position to X*, looking at the sub-plane's centre, flagged."""
    flags = ["fallback"]
    if distance > settings.max_distance:
        flags.append("too_far")
    if blocked > settings.max_blocked:
        flags.append("occluded")
    position = room.nearest_allowed(ideal)
    if position is None:
        flags.append("no_position")
        position = ideal
    centre = corners.mean(axis=0)
    direction = centre - position
    return SubPlane(plane, extent, corners, position, direction / np.linalg.norm(direction), up,
                    float(np.linalg.norm(direction)), fov_deg, flags)


def plan_horizontal(frame: PlaneFrame, room: _Room, corners: RoomCorners, fov_deg,
                    settings: PlanSettings, camera_height: float,
                    line_of_sight: LineOfSight | None = None) -> list[SubPlane]:
    """Floor or ceiling from a standing camera looking straight down or up: one sample photo
    at a corner (`corners`), or full cover."""
    distance = abs(camera_height - frame.center[2])
    footprint = (2 * distance * np.tan(np.radians(fov_deg[0]) / 2),
                 2 * distance * np.tan(np.radians(fov_deg[1]) / 2))
    if not settings.full_floor_ceiling:
        spot = _sample_spot(frame, room, corners, footprint, camera_height, line_of_sight,
                            settings)
        extent = _sample_extent(frame, spot, footprint)
        whole = _rectangle(frame, (0.0, frame.width, 0.0, frame.height))
        return [SubPlane(frame.name, extent, _rectangle(frame, extent), spot, -frame.normal,
                         frame.up, distance, fov_deg, ["sample"], whole)]
    return _cover_horizontal(frame, room, fov_deg, footprint, camera_height, distance,
                             (0.0, frame.width, 0.0, frame.height), line_of_sight, settings)


#: How far a sample photo's camera stands from the two walls of its corner, as a share of
#: the shorter side of what it covers: the walls show in the outer 15 % of that side.
SAMPLE_CORNER_SHARE = 0.35


def _sample_spot(frame: PlaneFrame, room: _Room, corners: RoomCorners, footprint,
                 camera_height: float, line_of_sight: LineOfSight | None,
                 settings: PlanSettings) -> np.ndarray:
    """Where a floor or ceiling sample is taken: near a corner of the room, so that the photo
    also shows the two walls there and its depth pins all six directions of its pose to the
    layout (nothing else sees the middle of a ceiling: scan frames look across the room).

    The corner where furniture blocks least of the view and of the floor under the camera
    (someone stands there) is taken; with none clear, the allowed spot nearest the centre.
    """
    offset = max(room.clearance, SAMPLE_CORNER_SHARE * min(footprint))
    floor_height = camera_height - settings.eye_height_m
    best, least_blocked = None, np.inf
    for spot in corners.spots(offset):
        position = np.array([*spot, camera_height])
        if not room.allows(position):
            continue
        if line_of_sight is None:
            return position
        seen = grid_points(_rectangle(frame, _sample_extent(frame, position, footprint)))
        blocked = line_of_sight(position, np.vstack([seen, [[*spot, floor_height + 0.05]]]))
        if blocked < least_blocked:
            best, least_blocked = position, blocked
    if best is not None and least_blocked <= settings.max_blocked:
        return best
    spot = room.nearest_allowed(np.array([*frame.center[:2], camera_height]))
    return spot if spot is not None else np.array([*frame.center[:2], camera_height])


def _sample_extent(frame: PlaneFrame, position: np.ndarray, footprint
                   ) -> tuple[float, float, float, float]:
    """The part of the plane that a photo from `position`, looking straight at it, covers."""
    s, t = _plane_coordinates(frame, position)
    return (max(0.0, s - footprint[0] / 2), min(frame.width, s + footprint[0] / 2),
            max(0.0, t - footprint[1] / 2), min(frame.height, t + footprint[1] / 2))


def _plane_coordinates(frame: PlaneFrame, point: np.ndarray) -> tuple[float, float]:
    offset = point - frame.center
    return (float(offset @ frame.right + frame.width / 2),
            float(offset @ frame.up + frame.height / 2))


def _cover_horizontal(frame, room: _Room, fov_deg, footprint, camera_height, distance, extent,
                      line_of_sight, settings: PlanSettings) -> list[SubPlane]:
    s0, s1, t0, t1 = extent
    corners = _rectangle(frame, extent)
    if not point_in_polygon(grid_points(corners)[:, :2], room.outline).any():
        return []
    if (s1 - s0 > footprint[0] or t1 - t0 > footprint[1]) and \
            max(s1 - s0, t1 - t0) / 2 >= settings.min_subplane_m:
        if (s1 - s0) / footprint[0] >= (t1 - t0) / footprint[1]:
            halves = [(s0, (s0 + s1) / 2, t0, t1), ((s0 + s1) / 2, s1, t0, t1)]
        else:
            halves = [(s0, s1, t0, (t0 + t1) / 2), (s0, s1, (t0 + t1) / 2, t1)]
        return [sub for half in halves for sub in _cover_horizontal(
            frame, room, fov_deg, footprint, camera_height, distance, half, line_of_sight,
            settings)]
    position = np.array([*corners.mean(axis=0)[:2], camera_height])
    if room.allows(position):
        return [SubPlane(frame.name, extent, corners, position, -frame.normal, frame.up,
                         distance, fov_deg)]
    return [_fallback(frame.name, extent, corners, position, frame.up, fov_deg, room, 0.0,
                      distance, settings)]


def walking_order(positions: np.ndarray, start: np.ndarray | None = None) -> list[int]:
    """A short tour through the positions: nearest neighbour, then 2-opt improvements."""
    count = len(positions)
    if count <= 2:
        return list(range(count))
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    current = int(np.argmin(np.linalg.norm(positions - start, axis=1))) if start is not None else 0
    order, left = [current], np.ones(count, bool)
    left[current] = False
    while left.any():
        candidates = np.where(left, distance[order[-1]], np.inf)
        current = int(np.argmin(candidates))
        order.append(current)
        left[current] = False
    improved = True
    while improved:
        improved = False
        for i in range(1, count - 1):
            for j in range(i + 1, count):
                a, b, c = order[i - 1], order[i], order[j]
                d = order[j + 1] if j + 1 < count else None
                before = distance[a, b] + (distance[c, d] if d is not None else 0.0)
                after = distance[a, c] + (distance[b, d] if d is not None else 0.0)
                if after < before - 1e-9:
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return order


def walk_length(positions: np.ndarray) -> float:
    """Length of the path through positions in order."""
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()) if len(positions) > 1 else 0.0


def divide_room(layout: Layout, k_average: Intrinsics, settings: PlanSettings = PlanSettings(),
                line_of_sight: LineOfSight | None = None) -> list[SubPlane]:
    """The divide step: sub-planes for every wall, the floor and the ceiling."""
    fov = portrait_fov_deg(k_average)
    loop = check_loop(layout)
    room = _Room(loop.outline, settings.wall_clearance_m)
    corners = RoomCorners.of(layout, loop.outline)
    frames = layout_plane_frames(layout, layout_bounding_box(layout))
    eye = layout.floor_height + settings.eye_height_m
    subplanes = []
    for frame in frames:
        if frame.name == "floor" or frame.name == "ceiling":
            subplanes += plan_horizontal(frame, room, corners, fov, settings, eye,
                                         line_of_sight)
        else:
            subs = divide_wall(frame, room, fov, settings, line_of_sight)
            if frame.width < settings.min_subplane_m:
                for sub in subs:
                    sub.flags.append("narrow_wall")
            subplanes += subs
    return subplanes


def plan_capture(layout: Layout, k_average: Intrinsics, settings: PlanSettings = PlanSettings(),
                 line_of_sight: LineOfSight | None = None,
                 start: np.ndarray | None = None) -> CapturePlan:
    """The divided sub-planes in walking order."""
    subplanes = divide_room(layout, k_average, settings, line_of_sight)
    positions = np.array([s.position for s in subplanes])
    order = walking_order(positions, start)
    ordered = [subplanes[i] for i in order]
    return CapturePlan(ordered, portrait_fov_deg(k_average), walk_length(positions[order]))


def plan_document(plan: CapturePlan) -> dict:
    """capture_plan.json: the sub-planes in walking order (Blender world, metres)."""
    return {"format": "roomrecon-capture-plan", "version": 1, "fov_deg": list(plan.fov_deg),
            "walk_length_m": plan.walk_length_m,
            "subplanes": [{"index": number, "plane": s.plane, "extent_m": list(s.extent),
                           "rectangle": s.corners.tolist(), "position": s.position.tolist(),
                           "view_direction": s.view_direction.tolist(), "up": s.up.tolist(),
                           "distance_m": s.distance, "fov_deg": list(s.fov_deg),
                           "flags": list(s.flags),
                           "region": None if s.region is None else s.region.tolist()}
                          for number, s in enumerate(plan.subplanes)]}


def write_plan(plan: CapturePlan, path: Path) -> None:
    """Write capture_plan.json."""
    path.write_text(json.dumps(plan_document(plan), indent=1))


def read_plan(path: Path) -> CapturePlan:
    """Read a capture_plan.json written by write_plan."""
    from ..formats.jsondoc import load_json, malformed_as_format_error, require

    document = load_json(path)
    with malformed_as_format_error(path, "capture plan"):
        subplanes = [SubPlane(e["plane"], tuple(e["extent_m"]), np.array(e["rectangle"], float),
                              np.array(e["position"], float), np.array(e["view_direction"], float),
                              np.array(e["up"], float), float(e["distance_m"]),
                              tuple(e["fov_deg"]), list(e.get("flags", [])),
                              None if e.get("region") is None else np.array(e["region"], float))
                     for e in require(document, "subplanes", path, list)]
        return CapturePlan(subplanes, tuple(document.get("fov_deg", (0.0, 0.0))),
                           float(document.get("walk_length_m", 0.0)))
