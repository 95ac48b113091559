"""The pose refinement's parameters, in one dataclass."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PoseRefinementSettings:
    """How far poses may be off, how features are matched and when a pose is trusted."""

    #: Registration of reference frames to the planes by their depth maps, on about this
    #: many of their pixels (a regular subsample: every other pixel of a 256x192 LiDAR map;
    #: twice as many as every third pixel made the photos' pose errors about 40 % smaller).
    depth_points: int = 12000
    icp_iterations: int = 7
    icp_start_distance_m: float = 0.10
    icp_final_distance_m: float = 0.03
    #: Depth noise: sigma = depth_sigma_m + depth_sigma_per_m2 * depth^2 (phone LiDAR-like).
    depth_sigma_m: float = 0.005
    depth_sigma_per_m2: float = 0.002
    #: How much more the posterior spread is trusted to be than the independent-noise one.
    spread_inflation: float = 3.0
    #: The tracked poses' expected error: the prior that holds unconstrained directions.
    prior_translation_m: float = 0.02
    prior_rotation_deg: float = 0.5
    #: A reference is anchored when its pose's posterior spread is below these.
    anchored_translation_m: float = 0.008
    anchored_rotation_deg: float = 0.15
    #: Photos are matched at most this many pixels on their long side.
    feature_long_side_px: int = 960
    #: Corners of the photo (Shi-Tomasi) tracked into plane-warped references (Lucas-Kanade).
    max_corners: int = 3000
    corner_tiles: int = 6
    corner_quality: float = 0.01
    corner_spacing_px: float = 8.0
    #: Corners are detected on the photo smoothed by a Gaussian of this sigma (tracked on the
    #: sharp one): corners of the scene's texture, not of pixel noise or JPEG's 8x8 blocks
    #: (on a small scan's frontal photo, 11 -> 7 mm from JPEG photos, 6 -> 4 mm from PNG).
    corner_smoothing_px: float = 1.2
    track_window_px: int = 21
    #: Pyramid levels above the image: the plane warps leave a few pixels to find (with 3
    #: levels a third fewer tracks survived on the sample room).
    track_levels: int = 2
    track_consistency_px: float = 1.0
    #: Lucas-Kanade gives up on a window whose gradients' smaller eigenvalue (OpenCV's
    #: measure: divided by the window's pixels) is below this. OpenCV's 1e-4 loses most of
    #: a plain wall's faint paint: photos of the L-shaped room's plaster walls kept 64-139
    #: tracks and refined from their true poses to 6.6-7.3 mm; with 1e-5, 465-1128 tracks
    #: and 1.6-4.5 mm.
    track_min_eigenvalue: float = 1e-5
    #: Corners are tracked again (at most `rounds` times in all) when a solve moved the photo's
    #: view by more than `retrack_px` at the matching scale: the plane warps were that far off.
    rounds: int = 2
    retrack_px: float = 1.0
    #: References per photo (8 were as accurate as 12 on the sample room; 6 were not).
    max_references: int = 8
    footprint_samples: int = 16
    min_reference_overlap: float = 0.03
    max_range_m: float = 5.0
    depth_agreement_m: float = 0.04
    robust_px: float = 1.0
    min_matches: int = 25
    #: A photo whose own depth registration has a posterior spread below these (a floor
    #: sample in a corner: three planes that meet) keeps it and is not tracked: on the
    #: simulated rooms such registrations were within 0.9 mm, and the few matches of
    #: references that see its spot at grazing angles only added noise.
    pinned_translation_m: float = 0.002
    pinned_rotation_deg: float = 0.06
    #: A solve whose median reprojection error is above this is not trusted (wrong matches).
    max_median_residual_px: float = 1.4
    #: The photos' expected pose error: a weak prior that keeps the joint solve well posed.
    photo_prior_translation_m: float = 0.05
    photo_prior_rotation_deg: float = 2.0
    solve_iterations: int = 5
    #: Photos of one camera (the same `Frame.camera_id`) whose focal lengths were solved are
    #: refined again with one focal length, theirs pooled: a photo alone confounds its focal
    #: length with its distance to the wall it faces.
    share_focal_length: bool = True
    #: A change larger than this is refused (the matches are more likely wrong than the pose).
    max_translation_m: float = 0.15
    max_rotation_deg: float = 3.0
