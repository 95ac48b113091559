"""Pose refinement of texture photos against the layout, before texturing (issue 5/7, part 6).

A centimetre of pose error erases the advantage of sharp photos, so every photo's pose is
refined (6-DoF, small) against what the exact layout planes predict:

1. Reference frames with depth (the scan's frames) are registered to the layout planes by a
   robust point-to-plane ICP (furniture and clutter rejected by distance, noise weighted by
   the depth the plane predicts). Directions the seen planes leave free (along a wall when no
   second wall is seen) stay at the tracked pose through a prior; the result is a pose and its
   information matrix. A photo with depth is registered the same way first; when that pins
   every direction (a floor sample in a corner sees three planes that meet), it is the result.
2. A photo's corners (Shi-Tomasi, per tile) are tracked by Lucas-Kanade into references that
   are warped into the photo's view by the homography each layout plane induces, so only the
   small pose error is left to find, at any viewing angle and on repetitive tiles or planks.
   References are picked greedily to cover what the photo sees (only the picked ones are
   registered and read); tracks must pass a backward check, and reference points whose depth
   disagrees with the plane (furniture) are dropped.
3. One Gauss-Newton over the photo's pose and its references' poses (each held by its
   registration's information) minimises the reprojection of the references' plane points
   in the photo, with Huber weights. When the solve moved the photo's view by more than a
   pixel, the warps were that far off: the corners are tracked again from the new pose and
   solved once more.

The refinement never mutates its inputs; each result says how far the pose moved and why a pose
was kept (too few matches, matches that disagree, or an implausibly large change).

Modules: registration (1), references and tracking (2), joint_solve (3), refine (the whole);
planes, images, settings and result serve them. The camera maths is core/camera.py's.
"""

from ...camera import pose_change
from .refine import refine_poses
from .registration import PlaneRegistrations, register_frames, register_to_planes
from .result import KEPT, REFINED, PoseRefinement
from .settings import PoseRefinementSettings

__all__ = ["KEPT", "REFINED", "PlaneRegistrations", "PoseRefinement", "PoseRefinementSettings",
           "pose_change", "refine_poses", "register_frames", "register_to_planes"]
