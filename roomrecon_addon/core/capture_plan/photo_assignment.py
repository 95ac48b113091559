"""C_recaptured: one photo per sub-plane of the capture plan, from the user's photos or, when
there are none, from the scan's own frames; and the coverage report per plane."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import NEAR_M, project_points
from ..scan import Frame
from .plan import CapturePlan, SubPlane, grid_points


@dataclass(frozen=True)
class AssignmentSettings:
    """How close a photo's pose must be to a sub-plane's camera to count as its photo."""

    max_offset_m: float = 1.0
    max_angle_deg: float = 30.0
    #: The nearest-frame fallback weighs one degree of view-direction difference like this
    #: many metres of position difference.
    metres_per_degree: float = 0.02
    candidates: int = 8


@dataclass
class Assignment:
    """The photo chosen for one sub-plane, or None, with how it relates to the target."""

    subplane: int
    frame: int | None
    offset_m: float | None = None
    angle_deg: float | None = None
    blur: float | None = None


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cosine = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def visible_share(frame: Frame, points: np.ndarray) -> float:
    """The share of points ((N, 3) or (3,)) in front of the camera and inside its image."""
    pixels, depth = project_points(frame, np.atleast_2d(points))
    k = frame.intrinsics
    inside = ((depth > NEAR_M) & (pixels[:, 0] >= -0.5) & (pixels[:, 0] <= k.width - 0.5)
              & (pixels[:, 1] >= -0.5) & (pixels[:, 1] <= k.height - 0.5))
    return float(inside.mean())


def sees_centre(frame: Frame, subplane: SubPlane) -> bool:
    """Whether the sub-plane's centre lies in front of the camera and inside its image."""
    return visible_share(frame, subplane.center) == 1.0


def assign_photos(plan: CapturePlan, frames: list[Frame], blurriness: list[float],
                  settings: AssignmentSettings = AssignmentSettings()) -> list[Assignment]:
    """Give each sub-plane the sharpest photo taken close to its planned camera."""
    assignments = []
    for number, subplane in enumerate(plan.subplanes):
        matches = []
        for index, frame in enumerate(frames):
            offset = float(np.linalg.norm(frame.camera_center - subplane.position))
            angle = _angle_deg(frame.view_direction, subplane.view_direction)
            if offset <= settings.max_offset_m and angle <= settings.max_angle_deg \
                    and sees_centre(frame, subplane):
                matches.append((blurriness[index], offset, angle, index))
        if matches:
            blur, offset, angle, index = min(matches)
            assignments.append(Assignment(number, index, offset, angle, blur))
        else:
            assignments.append(Assignment(number, None))
    return assignments


def nearest_frames(plan: CapturePlan, frames: list[Frame], blurriness: list[float],
                   settings: AssignmentSettings = AssignmentSettings()) -> list[Assignment]:
    """Without new photos: among the scan frames nearest each X* (in position and view
    direction) that see the sub-plane's centre, the sharpest. When no frame sees its centre,
    the frames that see most of it compete instead (for a sample photo, most of the plane)."""
    assignments = []
    for number, subplane in enumerate(plan.subplanes):
        scored = []
        points = grid_points(subplane.corners)
        shares = [visible_share(frame, points) for frame in frames]
        if max(shares, default=0) == 0 and subplane.region is not None:
            points = grid_points(subplane.region, 10)
            shares = [visible_share(frame, points) for frame in frames]
        needed = 1.0 if any(sees_centre(f, subplane) for f in frames) else max(shares, default=0)
        for index, frame in enumerate(frames):
            seen = sees_centre(frame, subplane) if needed == 1.0 else shares[index] >= needed
            if not seen or needed == 0:
                continue
            offset = float(np.linalg.norm(frame.camera_center - subplane.position))
            angle = _angle_deg(frame.view_direction, subplane.view_direction)
            scored.append((offset + settings.metres_per_degree * angle, offset, angle, index))
        if not scored:
            assignments.append(Assignment(number, None))
            continue
        nearest = sorted(scored)[:settings.candidates]
        _, offset, angle, index = min(nearest, key=lambda s: blurriness[s[3]])
        assignments.append(Assignment(number, index, offset, angle, blurriness[index]))
    return assignments


def coverage_report(plan: CapturePlan, assignments: list[Assignment], frames: list[Frame]) -> dict:
    """Per plane: its sub-planes, which have a photo, at what distance, angle and blur."""
    report: dict[str, dict] = {}
    for assignment in assignments:
        subplane = plan.subplanes[assignment.subplane]
        entry = report.setdefault(subplane.plane, {"subplanes": [], "covered": 0, "total": 0})
        entry["total"] += 1
        row = {"index": assignment.subplane, "flags": list(subplane.flags), "photo": None}
        if assignment.frame is not None:
            frame = frames[assignment.frame]
            entry["covered"] += 1
            row.update(photo=frame.name,
                       distance_m=float(np.linalg.norm(subplane.center - frame.camera_center)),
                       offset_m=assignment.offset_m, angle_deg=assignment.angle_deg,
                       blur=assignment.blur)
        entry["subplanes"].append(row)
    return report
