"""Reference frames for a photo: frames with depth that together see what the photo sees.

References are picked greedily to cover the photo's footprint on the layout (each part twice
if possible); only the picked ones are registered to the planes and read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...camera import depth_agrees, pixels_in_front, sample_depth_map, world_rays
from ...scan import Frame
from .images import grey_image, to_scaled
from .planes import LayoutPlanes
from .registration import Registration
from .result import PoseRefinement
from .settings import PoseRefinementSettings


@dataclass(frozen=True)
class Candidate:
    """A frame with depth that may serve as a reference: its tracked pose and depth map (m)."""

    tracked: Frame
    depth: np.ndarray


@dataclass(frozen=True)
class Reference:
    """A reference frame registered to the planes, with its image in grey at the matching
    scale (photos are matched at that scale, so more detail would not be used)."""

    tracked: Frame
    #: The depth map in metres (0 = none).
    depth: np.ndarray
    #: The registration to the planes (its frame carries the registered pose).
    refinement: PoseRefinement
    #: 6x6 information (inverse covariance) of the registered rotation and translation.
    information: np.ndarray
    grey: np.ndarray
    #: The map from full-resolution pixels to those of `grey`.
    from_full: np.ndarray

    @classmethod
    def of(cls, candidate: Candidate, settings: PoseRefinementSettings,
           registration: Registration) -> "Reference":
        """The candidate with its registration to the planes, and its grey image read."""
        registered, _, information = registration
        grey, scale = grey_image(candidate.tracked, settings.feature_long_side_px)
        return cls(candidate.tracked, candidate.depth, registered, information, grey,
                   to_scaled(scale))

    @property
    def frame(self) -> Frame:
        return self.refinement.frame


def inside_depth_map_and_agreeing(frame: Frame, points: np.ndarray, tolerance_m: float,
                                  depth: np.ndarray) -> np.ndarray:
    """World points (N, 3) that land inside the frame's depth map, in front of the camera,
    where the map has no depth or agrees with theirs (within tolerance_m + 1 % of it); points
    outside the map count as disagreeing."""
    measured, expected, inside = sample_depth_map(frame.depth_camera(), frame.camera_to_world,
                                                  depth, np.nan_to_num(points))
    return (expected > 0) & inside & depth_agrees(measured, expected, tolerance_m, 0.01)


def choose_references(photo: Frame, candidates: list[Candidate], planes: LayoutPlanes,
                      settings: PoseRefinementSettings) -> list[int]:
    """Candidates that together see what the photo sees, each part twice if possible: picked
    greedily by the footprint points they add least covered so far (indices)."""
    footprint = _footprint(photo, planes, settings.footprint_samples)
    others = [i for i, c in enumerate(candidates) if c.tracked.image_path != photo.image_path]
    if not len(footprint) or not others:
        return []
    seen = np.array([_sees(candidates[i], footprint, planes, settings) for i in others])
    coverage, chosen = np.zeros(len(footprint)), []
    for _ in range(settings.max_references):
        gain = (seen * (0.5 ** coverage)).sum(axis=1)
        gain[chosen] = 0
        best = int(np.argmax(gain))
        if gain[best] < settings.min_reference_overlap * len(footprint):
            break
        chosen.append(best)
        coverage += seen[best]
    return [others[i] for i in chosen]


def _footprint(photo: Frame, planes: LayoutPlanes, samples: int = 12) -> np.ndarray:
    """Layout points (N, 3) the photo sees on a grid of its pixels (from its current pose)."""
    k = photo.intrinsics
    columns, rows = np.meshgrid(np.linspace(0, k.width - 1, samples),
                                np.linspace(0, k.height - 1, samples))
    pixels = np.column_stack([columns.ravel(), rows.ravel()])
    points, _ = planes.first_hit(photo.camera_center,
                                 world_rays(k, photo.camera_to_world, pixels))
    return points[np.all(np.isfinite(points), axis=1)]


def _sees(candidate: Candidate, points: np.ndarray, planes: LayoutPlanes,
          settings: PoseRefinementSettings) -> np.ndarray:
    """Which layout points (N, 3) the reference sees from its tracked pose: in its image, in
    range, not behind another plane, and not hidden by furniture in its depth."""
    reference = candidate.tracked
    pixels = pixels_in_front(reference.intrinsics, reference.camera_to_world, points)
    k = reference.intrinsics
    seen = (pixels[:, 0] >= 0) & (pixels[:, 0] < k.width) & (pixels[:, 1] >= 0) & \
        (pixels[:, 1] < k.height)
    seen &= np.linalg.norm(points - reference.camera_center, axis=1) < settings.max_range_m
    if not seen.any():
        return seen
    hits, _ = planes.first_hit(reference.camera_center, points[seen] - reference.camera_center)
    seen[seen] = np.linalg.norm(np.nan_to_num(hits, nan=1e9) - points[seen], axis=1) < 0.02
    if seen.any():
        seen[seen] = inside_depth_map_and_agreeing(reference, points[seen],
                                                   settings.depth_agreement_m, candidate.depth)
    return seen
