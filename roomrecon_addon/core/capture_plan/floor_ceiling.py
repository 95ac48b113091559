"""Floor and ceiling from a standing camera looking straight down or up: a sample photo in a
corner of the room, or full cover."""

from __future__ import annotations

import numpy as np

from ..layout_geometry import point_in_polygon
from ..plane_frames import PlaneFrame
from .camera_spots import Room, RoomCorners
from .subplanes import fallback, grid_points, rectangle
from .targets import LineOfSight, PlanSettings, SubPlane

#: How far a sample photo's camera stands from the two walls of its corner, as a share of
#: the shorter side of what it covers: the walls show in the outer 15 % of that side.
SAMPLE_CORNER_SHARE = 0.35


def plan_horizontal(frame: PlaneFrame, room: Room, corners: RoomCorners,
                    fov_deg: tuple[float, float], settings: PlanSettings, camera_height: float,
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
        whole = rectangle(frame, (0.0, frame.width, 0.0, frame.height))
        return [SubPlane(frame.name, extent, rectangle(frame, extent), spot, -frame.normal,
                         frame.up, distance, fov_deg, ["sample"], whole)]
    return _cover_horizontal(frame, room, fov_deg, footprint, camera_height, distance,
                             (0.0, frame.width, 0.0, frame.height), line_of_sight, settings)


def _sample_spot(frame: PlaneFrame, room: Room, corners: RoomCorners, footprint,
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
        seen = grid_points(rectangle(frame, _sample_extent(frame, position, footprint)))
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
    """(s, t): a point's coordinates on the plane, metres from its bottom-left corner."""
    offset = point - frame.center
    return (float(offset @ frame.right + frame.width / 2),
            float(offset @ frame.up + frame.height / 2))


def _cover_horizontal(frame, room: Room, fov_deg, footprint, camera_height, distance, extent,
                      line_of_sight, settings: PlanSettings) -> list[SubPlane]:
    """Sub-planes of `extent`, halved until one photo's footprint covers each (or they reach
    the smallest size); parts wholly outside the room are left out."""
    s0, s1, t0, t1 = extent
    corners = rectangle(frame, extent)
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
    return [fallback(frame.name, extent, corners, position, frame.up, fov_deg, room, 0.0,
                     distance, settings)]
