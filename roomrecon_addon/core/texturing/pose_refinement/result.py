"""What the refinement of one frame's pose gives: the new pose, the change and why."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ...camera import pose_change
from ...scan import Frame

REFINED = "refined"
KEPT = "kept"


@dataclass
class PoseRefinement:
    """One frame's refined pose: a copy of the frame, the change applied and how it went."""

    frame: Frame
    #: The change applied: how far the camera centre moved and how much it turned.
    translation_m: float
    rotation_deg: float
    #: REFINED (a new pose) or KEPT (the original pose, see `reason`).
    status: str
    #: Matches that agreed with the solution (or depth points, for a registration alone).
    inliers: int = 0
    #: Median reprojection error of those matches in the photo (px).
    residual_px: float = float("nan")
    #: The reference frames matched (or the planes seen, for a registration alone).
    references: list[str] = field(default_factory=list)
    reason: str = ""
    #: The refined focal length's posterior relative sigma, for a photo whose focal length
    #: was solved (0 otherwise).
    focal_sigma: float = 0.0

    @property
    def moved(self) -> bool:
        """Whether a new pose was applied (False when the original was kept)."""
        return self.status == REFINED


def refinement(frame: Frame, pose: np.ndarray, status: str, **details) -> PoseRefinement:
    """A refinement result: the frame copied with `pose` (4x4), and the change from its old
    pose."""
    return PoseRefinement(replace(frame, camera_to_world=pose.copy()),
                          *pose_change(frame.camera_to_world, pose), status, **details)


def kept(frame: Frame, reason: str, **details) -> PoseRefinement:
    """The original pose kept, with the reason."""
    return refinement(frame, frame.camera_to_world, KEPT, reason=reason, **details)
