"""A wall divided into sub-planes until one photo covers each (Algorithm 3), and the
rectangle geometry that floor and ceiling share."""

from __future__ import annotations

import numpy as np

from ..plane_frames import PlaneFrame
from ..scan import Intrinsics
from .camera_spots import Room
from .targets import LineOfSight, PlanSettings, SubPlane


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


def rectangle(frame: PlaneFrame, extent: tuple[float, float, float, float]) -> np.ndarray:
    """World corners (4, 3) (bottom-left, bottom-right, top-right, top-left) of a plane
    rectangle."""
    s0, s1, t0, t1 = extent
    origin = frame.center - frame.right * frame.width / 2 - frame.up * frame.height / 2
    return np.array([origin + frame.right * s + frame.up * t
                     for s, t in ((s0, t0), (s1, t0), (s1, t1), (s0, t1))])


def grid_points(corners: np.ndarray, count: int = 5) -> np.ndarray:
    """count x count points spread evenly inside a rectangle given by its four corners."""
    a, b, _, d = corners
    steps = (np.arange(count) + 0.5) / count
    return np.array([a + (b - a) * u + (d - a) * v for u in steps for v in steps])


def divide_wall(frame: PlaneFrame, room: Room, fov_deg: tuple[float, float],
                settings: PlanSettings, line_of_sight: LineOfSight | None = None,
                extent: tuple[float, float, float, float] | None = None) -> list[SubPlane]:
    """Algorithm 3 for one wall: recurse until every sub-plane has a feasible X*."""
    extent = extent or (0.0, frame.width, 0.0, frame.height)
    s0, s1, t0, t1 = extent
    width, height = s1 - s0, t1 - t0
    corners = rectangle(frame, extent)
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
    return [fallback(frame.name, extent, corners, position, frame.up, fov_deg, room, blocked,
                     distance, settings)]


def fallback(plane: str, extent: tuple[float, float, float, float], corners: np.ndarray,
             ideal: np.ndarray, up: np.ndarray, fov_deg: tuple[float, float], room: Room,
             blocked: float, distance: float, settings: PlanSettings) -> SubPlane:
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
