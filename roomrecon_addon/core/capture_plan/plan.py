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

import numpy as np

from ..layout import Layout
from ..mesh_processing.loop_check import check_loop
from ..mesh_processing.mbb import layout_bounding_box
from ..plane_frames import layout_plane_frames
from ..scan import Intrinsics
from .camera_spots import Room, RoomCorners
from .floor_ceiling import plan_horizontal
from .plan_file import write_plan
from .subplanes import divide_wall, grid_points, portrait_fov_deg
from .targets import CapturePlan, LineOfSight, PlanSettings, SubPlane
from .walk import walk_length, walking_order

#: The names defined here, and those kept importable from here for the modules importing them.
__all__ = ["CapturePlan", "LineOfSight", "PlanSettings", "SubPlane", "divide_room",
           "grid_points", "plan_capture", "write_plan"]


def divide_room(layout: Layout, k_average: Intrinsics, settings: PlanSettings = PlanSettings(),
                line_of_sight: LineOfSight | None = None) -> list[SubPlane]:
    """The divide step: sub-planes for every wall, the floor and the ceiling."""
    fov = portrait_fov_deg(k_average)
    loop = check_loop(layout)
    room = Room(loop.outline, settings.wall_clearance_m)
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
