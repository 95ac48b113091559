"""Which photos cover which sub-plane of the capture plan, and the coverage report per plane.

The user's photos are all texturing candidates, wherever they were taken: the plan only
reports which of its sub-planes they cover and which are still to be taken. Without photos,
C_recaptured is the sharp scan frame nearest each sub-plane's planned camera."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import NEAR_M, project_points
from ..scan import Frame
from .plan import CapturePlan, SubPlane, grid_points


@dataclass(frozen=True)
class AssignmentSettings:
    """When a photo covers a sub-plane, and how the nearest-frame fallback scores frames."""

    #: A photo covers a sub-plane when it sees this share of it...
    cover_share: float = 0.5
    #: ...looking at it within this angle of the planned view direction.
    cover_angle_deg: float = 60.0
    #: The nearest-frame fallback weighs one degree of view-direction difference like this
    #: many metres of position difference.
    metres_per_degree: float = 0.02
    candidates: int = 8


@dataclass
class Assignment:
    """One sub-plane's photo (the sharpest that covers it, or None), how it relates to the
    planned camera, and every photo that covers the sub-plane (sharpest first)."""

    subplane: int
    frame: int | None
    offset_m: float | None = None
    angle_deg: float | None = None
    blur: float | None = None
    covering: list[int] = field(default_factory=list)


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
    """Per sub-plane, the photos that cover it (they see `cover_share` of it, looking at it
    within `cover_angle_deg` of the planned view; for a floor or ceiling sample, anywhere on
    the plane will do), sharpest first. It decides nothing about texturing: every photo is
    a candidate for every face it sees."""
    assignments = []
    for number, subplane in enumerate(plan.subplanes):
        sample = subplane.region is not None
        points = grid_points(subplane.region, 10) if sample else grid_points(subplane.corners)
        needed = 1.0 / len(points) if sample else settings.cover_share
        covering = []
        for index, frame in enumerate(frames):
            angle = _angle_deg(frame.view_direction, subplane.view_direction)
            if angle <= settings.cover_angle_deg and visible_share(frame, points) >= needed:
                covering.append(index)
        covering.sort(key=lambda index: blurriness[index])
        if not covering:
            assignments.append(Assignment(number, None))
            continue
        best = frames[covering[0]]
        assignments.append(Assignment(
            number, covering[0], float(np.linalg.norm(best.camera_center - subplane.position)),
            _angle_deg(best.view_direction, subplane.view_direction), blurriness[covering[0]],
            covering))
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
        assignments.append(Assignment(number, index, offset, angle, blurriness[index], [index]))
    return assignments


def coverage_report(plan: CapturePlan, assignments: list[Assignment], frames: list[Frame]) -> dict:
    """Per plane: its sub-planes, the photos that cover each (the sharpest with its distance,
    angle and blur), and the sub-planes no photo covers, still to be taken."""
    report: dict[str, dict] = {}
    for assignment in assignments:
        subplane = plan.subplanes[assignment.subplane]
        entry = report.setdefault(subplane.plane, {"subplanes": [], "covered": 0, "total": 0,
                                                   "uncovered": []})
        entry["total"] += 1
        row = {"index": assignment.subplane, "flags": list(subplane.flags), "photo": None,
               "photos": [frames[i].name for i in assignment.covering]}
        if assignment.frame is None:
            entry["uncovered"].append(assignment.subplane)
        else:
            frame = frames[assignment.frame]
            entry["covered"] += 1
            row.update(photo=frame.name,
                       distance_m=float(np.linalg.norm(subplane.center - frame.camera_center)),
                       offset_m=assignment.offset_m, angle_deg=assignment.angle_deg,
                       blur=assignment.blur)
        entry["subplanes"].append(row)
    return report


def uncovered_lines(coverage: dict) -> list[str]:
    """One line per plane with sub-planes no photo covers, for the UI: still to be taken."""
    return [f"{plane}: sub-plane{'s' if len(entry['uncovered']) > 1 else ''} "
            f"{', '.join(str(i) for i in entry['uncovered'])} still to take"
            for plane, entry in coverage.items() if entry.get("uncovered")]
