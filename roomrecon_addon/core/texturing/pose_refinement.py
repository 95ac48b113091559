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
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import ScanFormatError
from ..layout import Layout
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map, single_threaded_blas
from ..plane_frames import layout_plane_frames
from ..scan import Frame

cv2 = lazy_module("cv2", "opencv-python-headless")
spatial_transform = lazy_module("scipy.spatial.transform", "scipy")

Progress = Callable[[float, str], None]

REFINED = "refined"
KEPT = "kept"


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
    #: A change larger than this is refused (the matches are more likely wrong than the pose).
    max_translation_m: float = 0.15
    max_rotation_deg: float = 3.0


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

    @property
    def moved(self) -> bool:
        """Whether a new pose was applied (False when the original was kept)."""
        return self.status == REFINED


@dataclass(frozen=True)
class _Planes:
    """The layout planes as arrays: normals into the room, offsets and rectangle extents."""

    names: list[str]
    normals: np.ndarray
    offsets: np.ndarray
    centers: np.ndarray
    rights: np.ndarray
    ups: np.ndarray
    half_sizes: np.ndarray

    @classmethod
    def of(cls, layout: Layout) -> "_Planes":
        frames = layout_plane_frames(layout)
        normals = np.array([f.normal for f in frames])
        centers = np.array([f.center for f in frames])
        return cls([f.name for f in frames], normals, np.einsum("ij,ij->i", normals, centers),
                   centers, np.array([f.right for f in frames]), np.array([f.up for f in frames]),
                   np.array([[f.width / 2, f.height / 2] for f in frames]))

    def inside(self, points: np.ndarray, margin: float) -> np.ndarray:
        """(N, planes): whether each point lies within each plane's rectangle (plus margin)."""
        along = np.abs(points @ self.rights.T - np.einsum("pk,pk->p", self.centers, self.rights))
        across = np.abs(points @ self.ups.T - np.einsum("pk,pk->p", self.centers, self.ups))
        half = self.half_sizes + margin
        return (along <= half[:, 0]) & (across <= half[:, 1])

    def nearest(self, points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest plane of each point (within its rectangle) and the distance."""
        distance = np.abs(points @ self.normals.T - self.offsets)
        distance = np.where(self.inside(points, margin), distance, np.inf)
        index = distance.argmin(axis=1)
        return index, distance[np.arange(len(points)), index]

    def first_hit(self, origin: np.ndarray, directions: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Where rays from inside the room first meet a plane's front: points and plane index."""
        facing = directions @ self.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.offsets - self.normals @ origin) / facing
        t = np.where((facing < -1e-6) & (t > 0), t, np.inf)
        points = origin + t[..., None] * directions[:, None, :]
        flat = points.reshape(-1, 3)
        inside = self.inside(np.nan_to_num(flat, posinf=1e9, neginf=-1e9), 0.02)
        inside = inside.reshape(len(directions), len(self.names), len(self.names))
        on_own = inside[:, np.arange(len(self.names)), np.arange(len(self.names))]
        t = np.where(on_own, t, np.inf)
        index = t.argmin(axis=1)
        nearest = t[np.arange(len(directions)), index]
        hit = origin + nearest[:, None] * directions
        return np.where(np.isfinite(nearest)[:, None], hit, np.nan), index


@dataclass(frozen=True)
class _Candidate:
    """A frame with depth that may serve as a reference: its tracked pose and depth map (m)."""

    tracked: Frame
    depth: np.ndarray


@dataclass(frozen=True)
class _Reference:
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
    def of(cls, candidate: _Candidate, planes: "_Planes", settings: "PoseRefinementSettings",
           registration: "Registration | None" = None) -> "_Reference":
        """The candidate registered to the planes (unless `registration` is given: it was
        registered as a photo already), and its grey image read."""
        refinement, _, information = registration or _register(
            candidate.tracked, candidate.depth, planes, settings)
        grey, scale = _grey(candidate.tracked, settings.feature_long_side_px)
        return cls(candidate.tracked, candidate.depth, refinement, information, grey,
                   _to_scaled(scale))

    @property
    def frame(self) -> Frame:
        return self.refinement.frame


def _to_scaled(scale: float) -> np.ndarray:
    """3x3 map from full-resolution pixels to those of the image scaled by `scale` (pixel
    centres at integers in both)."""
    shift = (scale - 1) / 2
    return np.array([[scale, 0, shift], [0, scale, shift], [0, 0, 1]])


def pose_change(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """How far a camera-to-world pose moved: its centre (m) and its rotation (degrees)."""
    rotation = spatial_transform.Rotation.from_matrix(before[:3, :3].T @ after[:3, :3])
    return (float(np.linalg.norm(after[:3, 3] - before[:3, 3])),
            float(np.degrees(np.linalg.norm(rotation.as_rotvec()))))


def stepped_pose(pose: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The pose turned by step[:3] (rotation vector, world axes, about its centre) and moved
    by step[3:]."""
    moved = pose.copy()
    moved[:3, :3] = spatial_transform.Rotation.from_rotvec(step[:3]).as_matrix() @ pose[:3, :3]
    moved[:3, 3] = pose[:3, 3] + step[3:]
    return moved


def _result(frame: Frame, pose: np.ndarray, status: str, **details) -> PoseRefinement:
    """A refinement result: the frame copied with `pose`, and the change from its old pose."""
    return PoseRefinement(replace(frame, camera_to_world=pose.copy()),
                          *pose_change(frame.camera_to_world, pose), status, **details)


def _kept(frame: Frame, reason: str, **details) -> PoseRefinement:
    """The original pose kept, with the reason."""
    return _result(frame, frame.camera_to_world, KEPT, reason=reason, **details)


def _depth_points(frame: Frame, depth: np.ndarray, count: int) -> np.ndarray:
    """Camera-space points of a regular subsample of about `count` pixels of the frame's
    depth map (those that have depth)."""
    camera = frame.depth_camera()
    step = max(1, round(np.sqrt(depth.size / count)))
    rows, columns = np.mgrid[0:depth.shape[0]:step, 0:depth.shape[1]:step]
    z = depth[rows, columns]
    valid = z > 0
    z, rows, columns = z[valid], rows[valid], columns[valid]
    return np.column_stack([(columns - camera.cx) / camera.fx * z,
                            (rows - camera.cy) / camera.fy * z, z])


def _residual_sigma(local: np.ndarray, pose: np.ndarray, normals: np.ndarray,
                    offsets: np.ndarray, settings: PoseRefinementSettings) -> np.ndarray:
    """Expected spread of each point's distance to its plane (`normals`, `offsets` per point),
    from the depth noise model.

    The noise is evaluated at the depth the plane predicts, not the measured one: weighting
    by the measured depth would favour points whose noise brought them closer (a bias).
    """
    rays = (local / local[:, 2:]) @ pose[:3, :3].T
    along = np.einsum("ij,ij->i", rays, normals)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (offsets - normals @ pose[:3, 3]) / along
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, local[:, 2])
    sigma_z = settings.depth_sigma_m + settings.depth_sigma_per_m2 * depth ** 2
    return np.maximum(sigma_z * np.abs(along), 1e-4)


def register_to_planes(frame: Frame, layout: Layout,
                       settings: PoseRefinementSettings = PoseRefinementSettings()
                       ) -> tuple[PoseRefinement, bool]:
    """Robust point-to-plane ICP of a frame's depth map against the layout planes.

    Returns the refinement and whether the pose is anchored (every direction constrained).
    A Gaussian prior at the tracked pose holds directions the seen planes leave free.
    """
    refinement, anchored, _ = _register(frame, frame.load_depth(), _Planes.of(layout), settings)
    return refinement, anchored


def _prior(settings: PoseRefinementSettings) -> np.ndarray:
    """The information of a tracked pose: its expected rotation and translation error."""
    return np.diag([1 / np.radians(settings.prior_rotation_deg) ** 2] * 3
                   + [1 / settings.prior_translation_m ** 2] * 3)


Registration = tuple[PoseRefinement, bool, np.ndarray]


def _register(frame: Frame, depth: np.ndarray, planes: _Planes,
              settings: PoseRefinementSettings) -> Registration:
    """The ICP of register_to_planes on one frame. Each point's plane and noise are found at
    the first iteration and again halfway: after that the pose moves by millimetres only. The
    first half runs on every other point: it need only bring the pose near. Points are held
    as (3, N) rows and unused ones weighted 0 (not indexed out): twice as quick."""
    prior = _prior(settings)
    local = _depth_points(frame, depth, settings.depth_points)
    if len(local) < 100:
        return _kept(frame, "too little depth to register to the planes"), False, prior
    rows = np.ascontiguousarray(local.T)
    pose, offset = frame.camera_to_world.copy(), np.zeros(6)
    decay = (settings.icp_final_distance_m / settings.icp_start_distance_m) ** (
        1 / max(1, settings.icp_iterations - 1))
    half = settings.icp_iterations // 2
    for iteration in range(settings.icp_iterations):
        if iteration in (0, half):
            index, distance = planes.nearest(local @ pose[:3, :3].T + pose[:3, 3], 0.1)
            on_plane = _well_supported(index, np.isfinite(distance))
            normals = np.ascontiguousarray(planes.normals[index].T)
            plane_offsets = planes.offsets[index]
            sigma = _residual_sigma(local, pose, normals.T, plane_offsets, settings)
        take = slice(None, None, 2) if iteration < half else slice(None)
        turned = pose[:3, :3] @ rows[:, take]
        seen_normals = normals[:, take]
        residual = np.einsum("ij,ij->j", seen_normals, turned) + pose[:3, 3] @ seen_normals \
            - plane_offsets[take]
        threshold = settings.icp_start_distance_m * decay ** iteration
        seen_sigma = sigma[take]
        used = on_plane[take] & (np.abs(residual) < np.maximum(threshold, 2.5 * seen_sigma))
        if used.sum() < 100:
            return (_kept(frame, f"only {int(used.sum())} depth points near a layout plane"),
                    False, prior)
        weights = np.where(used, np.minimum(1.0, 1.5 * seen_sigma / np.maximum(
            np.abs(residual), 1e-12)) / seen_sigma ** 2, 0.0)
        jacobian = np.concatenate([_cross_rows(turned, seen_normals), seen_normals])
        weighted = jacobian * weights
        hessian = weighted @ jacobian.T + prior
        gradient = weighted @ residual + prior @ offset
        step = -np.linalg.solve(hessian, gradient)
        pose, offset = stepped_pose(pose, step), offset + step
    return _registered(frame, pose, hessian, index[used], planes, settings)


def _well_supported(index: np.ndarray, on_plane: np.ndarray, share: float = 0.02
                    ) -> np.ndarray:
    """`on_plane` without the points of planes that hold less than `share` of them: a sliver
    of a plane seen edge-on (or points misassigned near a corner) would claim a direction
    is constrained that is not."""
    counts = np.bincount(index[on_plane], minlength=index.max() + 1)
    return on_plane & (counts[index] >= share * on_plane.sum())


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of two (3, N) arrays."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _registered(frame: Frame, pose: np.ndarray, hessian: np.ndarray, seen: np.ndarray,
                planes: _Planes, settings: PoseRefinementSettings) -> Registration:
    """A registration's result from its last Gauss-Newton system: the pose's information,
    whether every direction is constrained, and the planes its points lay on."""
    prior = _prior(settings)
    information = (hessian - prior) / settings.spread_inflation ** 2 + prior
    spread_m, spread_deg = _spread(information)
    names = [planes.names[i] for i in np.unique(seen) if np.sum(seen == i) >= 0.02 * len(seen)]
    anchored = spread_m <= settings.anchored_translation_m and \
        spread_deg <= settings.anchored_rotation_deg
    result = _result(frame, pose, REFINED, inliers=len(seen), references=names,
                     reason="" if anchored else
                     f"registered to {', '.join(names)}; {spread_m * 1000:.1f} mm, "
                     f"{spread_deg:.3f} degrees unconstrained")
    if result.translation_m > settings.max_translation_m or \
            result.rotation_deg > settings.max_rotation_deg:
        return (_kept(frame, "registration to the planes moved the pose implausibly far"),
                False, prior)
    return result, anchored, information


def _spread(information: np.ndarray) -> tuple[float, float]:
    """The largest posterior spread of a pose with this information: translation (m) and
    rotation (degrees)."""
    covariance = np.linalg.inv(information)
    return (float(np.sqrt(np.linalg.eigvalsh(covariance[3:, 3:]).max())),
            float(np.degrees(np.sqrt(np.linalg.eigvalsh(covariance[:3, :3]).max()))))


def _grey(frame: Frame, long_side: int, rgb: np.ndarray | None = None
          ) -> tuple[np.ndarray, float]:
    """The frame's image in grey (uint8), scaled down to at most `long_side` pixels, and the
    scale; from `rgb` (8-bit or 0..1 float, already decoded) when given, else read from its
    file."""
    reduction = 1
    if rgb is not None:
        image = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if image.dtype != np.uint8:
            image = cv2.convertScaleAbs(image, alpha=255)
    else:
        reduction = _decode_reduction(max(frame.image_size), long_side)
        image = cv2.imread(str(frame.image_path), _REDUCED_GREY[reduction])
    if image is None:
        raise ScanFormatError(frame.image_path, "image is missing or unreadable")
    scale = min(1.0, long_side / max(frame.image_size))
    if scale * reduction < 1.0:
        image = cv2.resize(image, None, fx=scale * reduction, fy=scale * reduction,
                           interpolation=cv2.INTER_AREA)
    return image, scale


#: OpenCV's grey decoding at 1/1, 1/2, 1/4 and 1/8 size (JPEGs are decoded at that size,
#: several times faster; other files are decoded whole and scaled).
_REDUCED_GREY = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2,
                 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def _decode_reduction(size: int, long_side: int) -> int:
    """The largest decoding reduction that keeps at least `long_side` pixels of `size`."""
    return max(r for r in _REDUCED_GREY if size // r >= long_side or r == 1)


def _rays(frame: Frame, pixels: np.ndarray) -> np.ndarray:
    """World directions (not unit) of rays through pixels of a frame's colour image."""
    k = frame.intrinsics
    camera = np.column_stack([(pixels[:, 0] - k.cx) / k.fx, (pixels[:, 1] - k.cy) / k.fy,
                              np.ones(len(pixels))])
    return camera @ frame.camera_to_world[:3, :3].T


def _camera_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points in a camera's frame (OpenCV axes)."""
    return (points - pose[:3, 3]) @ pose[:3, :3]


def _project(frame: Frame, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixels of world points in a frame's colour image seen from `pose` (NaN behind it)."""
    camera = _camera_points(pose, points)
    k = frame.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        pixels = np.column_stack([k.fx * camera[:, 0] / camera[:, 2] + k.cx,
                                  k.fy * camera[:, 1] / camera[:, 2] + k.cy])
    return np.where(camera[:, 2:] > 0.05, pixels, np.nan)


def _agrees_with_depth(frame: Frame, points: np.ndarray, tolerance: float,
                       depth: np.ndarray) -> np.ndarray:
    """Points whose depth matches the frame's depth map (or where the map has none)."""
    camera = frame.depth_camera()
    local = _camera_points(frame.camera_to_world, np.nan_to_num(points))
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(camera.fx * local[:, 0] / local[:, 2] + camera.cx)
        v = np.round(camera.fy * local[:, 1] / local[:, 2] + camera.cy)
    inside = (local[:, 2] > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    measured = np.zeros(len(points))
    measured[inside] = depth[v[inside].astype(int), u[inside].astype(int)]
    return inside & ((measured <= 0) | (np.abs(measured - local[:, 2])
                                        <= tolerance + 0.01 * local[:, 2]))


def _footprint(photo: Frame, planes: _Planes, samples: int = 12) -> np.ndarray:
    """Layout points the photo sees on a grid of its pixels (from its current pose)."""
    k = photo.intrinsics
    columns, rows = np.meshgrid(np.linspace(0, k.width - 1, samples),
                                np.linspace(0, k.height - 1, samples))
    points, _ = planes.first_hit(photo.camera_center,
                                 _rays(photo, np.column_stack([columns.ravel(), rows.ravel()])))
    return points[np.all(np.isfinite(points), axis=1)]


def _sees(candidate: _Candidate, points: np.ndarray, planes: _Planes,
          settings: PoseRefinementSettings) -> np.ndarray:
    """Which layout points the reference sees from its tracked pose: in its image, in range,
    not behind another plane, and not hidden by furniture in its depth."""
    reference = candidate.tracked
    pixels = _project(reference, reference.camera_to_world, points)
    k = reference.intrinsics
    seen = (pixels[:, 0] >= 0) & (pixels[:, 0] < k.width) & (pixels[:, 1] >= 0) & \
        (pixels[:, 1] < k.height)
    seen &= np.linalg.norm(points - reference.camera_center, axis=1) < settings.max_range_m
    if not seen.any():
        return seen
    hits, _ = planes.first_hit(reference.camera_center, points[seen] - reference.camera_center)
    seen[seen] = np.linalg.norm(np.nan_to_num(hits, nan=1e9) - points[seen], axis=1) < 0.02
    if seen.any():
        seen[seen] = _agrees_with_depth(reference, points[seen], settings.depth_agreement_m,
                                        candidate.depth)
    return seen


def _choose_references(photo: Frame, candidates: list[_Candidate], planes: _Planes,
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


def _on_planes(frame: Frame, pose: np.ndarray, pixels: np.ndarray, normals: np.ndarray,
               offsets: np.ndarray) -> np.ndarray:
    """Where the rays through `pixels` of a frame at `pose` meet the given planes."""
    k = frame.intrinsics
    rays = np.column_stack([(pixels[:, 0] - k.cx) / k.fx, (pixels[:, 1] - k.cy) / k.fy,
                            np.ones(len(pixels))]) @ pose[:3, :3].T
    depth = (offsets - normals @ pose[:3, 3]) / np.einsum("ij,ij->i", normals, rays)
    return pose[:3, 3] + depth[:, None] * rays


@dataclass
class _Matches:
    """Guided matches of a photo with one reference: photo pixels, reference pixels, planes."""

    reference: _Reference
    photo_pixels: np.ndarray
    reference_pixels: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.photo_pixels)


@dataclass
class _StackedMatches:
    """The matches of a photo with all its references in one set of arrays, so the joint
    solve is vectorised over them: each match's reference index, its ray in that reference's
    camera and the plane it lies on."""

    owner: np.ndarray
    photo_pixels: np.ndarray
    camera_rays: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def of(cls, matches: list[_Matches]) -> "_StackedMatches":
        owner = np.repeat(np.arange(len(matches)), [len(m) for m in matches])
        pixels = np.concatenate([m.reference_pixels for m in matches])
        intrinsics = [m.reference.frame.intrinsics for m in matches]
        k = np.array([[i.fx, i.fy, i.cx, i.cy] for i in intrinsics])[owner]
        rays = np.column_stack([(pixels[:, 0] - k[:, 2]) / k[:, 0],
                                (pixels[:, 1] - k[:, 3]) / k[:, 1], np.ones(len(pixels))])
        return cls(owner, np.concatenate([m.photo_pixels for m in matches]), rays,
                   *(np.concatenate([getattr(m, name) for m in matches])
                     for name in ("normals", "offsets")))


def _solve_jointly(photo: Frame, matches: list[_Matches], photo_prior: np.ndarray,
                   settings: PoseRefinementSettings) -> tuple[np.ndarray, np.ndarray]:
    """The photo's pose and its references' poses that best explain the matches.

    Gauss-Newton over all of them: each reference keeps its registration to the planes as a
    Gaussian prior (its information matrix), so a reference pins the photo only in the
    directions its planes constrain, and the photo in turn corrects a reference along a
    direction its planes leave free. Matches are weighted by Huber IRLS, and those beyond 3
    robust widths are dropped after the first iteration. `photo_prior` is the information of
    the photo's starting pose. Returns the photo pose and every match's final reprojection
    error (px).
    """
    stacked = _StackedMatches.of(matches)
    count = len(matches)
    informations = np.array([m.reference.information for m in matches])
    pose = photo.camera_to_world
    references = np.array([m.reference.frame.camera_to_world for m in matches])
    offsets = np.zeros((1 + count, 6))
    rows = np.searchsorted(np.repeat(stacked.owner, 2), np.arange(count))
    for iteration in range(settings.solve_iterations):
        error, jacobian = _linearised(photo, pose, stacked, references)
        norm = np.linalg.norm(error.reshape(-1, 2), axis=1)
        weight = np.minimum(1.0, settings.robust_px / np.maximum(norm, 1e-12))
        if iteration:
            weight[norm > 3 * settings.robust_px] = 0.0
        weight = np.repeat(weight, 2) / settings.robust_px ** 2
        blocks = np.add.reduceat(jacobian[:, :, None] * (jacobian * weight[:, None])[:, None, :],
                                 rows, axis=0)
        sums = np.add.reduceat(jacobian * (weight * error)[:, None], rows, axis=0)
        hessian = np.zeros((6 * (1 + count),) * 2)
        gradient = np.zeros(6 * (1 + count))
        hessian[:6, :6] = photo_prior + blocks[:, :6, :6].sum(axis=0)
        gradient[:6] = photo_prior @ offsets[0] + sums[:, :6].sum(axis=0)
        for number in range(count):
            block = slice(6 + 6 * number, 12 + 6 * number)
            hessian[block, block] = blocks[number, 6:, 6:] + informations[number]
            hessian[block, :6] = blocks[number, 6:, :6]
            hessian[:6, block] = blocks[number, :6, 6:]
            gradient[block] = sums[number, 6:] + informations[number] @ offsets[1 + number]
        step = -np.linalg.solve(hessian, gradient).reshape(-1, 6)
        offsets += step
        pose = stepped_pose(pose, step[0])
        references = np.array([stepped_pose(r, d) for r, d in zip(references, step[1:])])
        if np.abs(step).max() < 1e-8:
            break
    error, _ = _linearised(photo, pose, stacked, references)
    return pose, np.linalg.norm(error.reshape(-1, 2), axis=1)


def _linearised(photo: Frame, pose: np.ndarray, matches: _StackedMatches,
                references: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection errors (flattened; 1e3 px where a point is behind the photo) and their
    analytic Jacobian (2N x 12) with respect to steps of the photo's pose and of each match's
    reference pose (rotation vector about the centre in world axes, then translation, as
    `stepped_pose` takes them)."""
    rotations, centres = references[matches.owner, :3, :3], references[matches.owner, :3, 3]
    rays = np.einsum("nij,nj->ni", rotations, matches.camera_rays)
    normals = matches.normals
    facing = np.einsum("ij,ij->i", normals, rays)
    depth = (matches.offsets - np.einsum("ij,ij->i", normals, centres)) / facing
    points = centres + depth[:, None] * rays
    camera = (points - pose[:3, 3]) @ pose[:3, :3]
    kp = photo.intrinsics
    z = camera[:, 2]
    valid = z > 0.05
    z = np.where(valid, z, 1.0)
    error = np.column_stack([kp.fx * camera[:, 0] / z + kp.cx,
                             kp.fy * camera[:, 1] / z + kp.cy]) - matches.photo_pixels
    # d(pixel)/d(camera point), (N, 2, 3)
    d_pixel = np.zeros((len(z), 2, 3))
    d_pixel[:, 0, 0], d_pixel[:, 0, 2] = kp.fx / z, -kp.fx * camera[:, 0] / z ** 2
    d_pixel[:, 1, 1], d_pixel[:, 1, 2] = kp.fy / z, -kp.fy * camera[:, 1] / z ** 2
    d_world = d_pixel @ pose[:3, :3].T
    relative = points - pose[:3, 3]
    photo_rotation = np.cross(d_world, relative[:, None, :], axis=2)
    # A reference step moves the point along the plane: P (t + lambda * omega x ray).
    slide = np.eye(3) - rays[:, :, None] * normals[:, None, :] / facing[:, None, None]
    d_point = d_world @ slide
    reference_rotation = depth[:, None, None] * np.cross(rays[:, None, :], d_point, axis=2)
    jacobian = np.concatenate([photo_rotation, -d_world, reference_rotation, d_point], axis=2)
    error = np.where(valid[:, None], error, 1e3)
    jacobian = np.where(valid[:, None, None], jacobian, 0.0)
    return error.ravel(), jacobian.reshape(-1, 12)


@dataclass
class _PhotoImage:
    """A photo in grey at the matching scale, its corners and the plane each corner shows."""

    grey: np.ndarray
    scale: float
    corners: np.ndarray
    #: Matching-scale pixel -> full-resolution pixel.
    to_full: np.ndarray


def _tiled_corners(grey: np.ndarray, settings: PoseRefinementSettings) -> np.ndarray:
    """Shi-Tomasi corners of the smoothed image picked per tile, so faint texture (paint) away
    from strong edges (furniture, doors) gets its share."""
    tiles = settings.corner_tiles
    grey = cv2.GaussianBlur(grey, (0, 0), settings.corner_smoothing_px)
    height, width = grey.shape
    found = []
    for row in range(tiles):
        for column in range(tiles):
            top, left = row * height // tiles, column * width // tiles
            tile = grey[top:(row + 1) * height // tiles, left:(column + 1) * width // tiles]
            corners = cv2.goodFeaturesToTrack(tile, settings.max_corners // tiles ** 2,
                                              settings.corner_quality,
                                              settings.corner_spacing_px)
            if corners is not None:
                found.append(corners.reshape(-1, 2) + [left, top])
    return np.concatenate(found).astype(float) if found else np.zeros((0, 2))


def _photo_image(photo: Frame, settings: PoseRefinementSettings, rgb: np.ndarray | None
                 ) -> _PhotoImage:
    """The photo at the matching scale (from `rgb` when decoded already) and its trackable
    corners."""
    grey, scale = _grey(photo, settings.feature_long_side_px, rgb)
    corners = _tiled_corners(grey, settings)
    return _PhotoImage(grey, scale, corners, np.linalg.inv(_to_scaled(scale)))


def _plane_homography(photo: Frame, photo_pose: np.ndarray, reference: Frame,
                      reference_pose: np.ndarray, normal: np.ndarray, offset: float,
                      to_full: np.ndarray) -> np.ndarray:
    """The homography from matching-scale photo pixels to reference pixels induced by a plane."""
    height = offset - normal @ photo_pose[:3, 3]
    transfer = np.eye(3) + np.outer(photo_pose[:3, 3] - reference_pose[:3, 3], normal) / height
    return (reference.K @ reference_pose[:3, :3].T @ transfer @ photo_pose[:3, :3]
            @ np.linalg.inv(photo.K) @ to_full)


def _apply_homography(homography: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Pixels mapped through a 3x3 homography."""
    mapped = np.column_stack([pixels, np.ones(len(pixels))]) @ homography.T
    return mapped[:, :2] / mapped[:, 2:]


def _corner_planes(photo: Frame, pose: np.ndarray, image: _PhotoImage, planes: _Planes
                   ) -> np.ndarray:
    """The plane each corner of the photo shows (-1 where it sees none)."""
    if not len(image.corners):
        return np.zeros(0, int)
    full = _apply_homography(image.to_full, image.corners)
    moved = replace(photo, camera_to_world=pose)
    points, index = planes.first_hit(pose[:3, 3], _rays(moved, full))
    return np.where(np.all(np.isfinite(points), axis=1), index, -1)


def _tracked_matches(photo: Frame, pose: np.ndarray, image: _PhotoImage, labels: np.ndarray,
                     reference: _Reference, planes: _Planes, settings: PoseRefinementSettings
                     ) -> _Matches | None:
    """Corners of the photo found in the reference by Lucas-Kanade tracking.

    Per plane, the reference is warped into the photo's view by the homography the plane
    induces, so the remaining motion is the small pose error, whatever the viewing angles
    and however repetitive the texture. Tracks must survive a backward check; reference points
    whose depth disagrees with the plane (furniture) are dropped.
    """
    frame = reference.frame
    window, margin = settings.track_window_px, 2 * settings.track_window_px
    height, width = image.grey.shape
    found = []
    for plane in np.unique(labels[labels >= 0]):
        homography = _plane_homography(photo, pose, frame, frame.camera_to_world,
                                       planes.normals[plane], planes.offsets[plane],
                                       image.to_full)
        corners = image.corners[labels == plane]
        in_reference = _apply_homography(homography, corners)
        k = frame.intrinsics
        corners = corners[(in_reference[:, 0] >= window) & (in_reference[:, 1] >= window)
                          & (in_reference[:, 0] < k.width - window)
                          & (in_reference[:, 1] < k.height - window)]
        if len(corners) < 4:
            continue
        left, top = np.maximum(0, np.floor(corners.min(axis=0)).astype(int) - margin)
        right, bottom = np.minimum([width, height], np.ceil(corners.max(axis=0)).astype(int)
                                   + margin)
        shift = np.array([[1.0, 0, left], [0, 1, top], [0, 0, 1]])
        grey, from_full = reference.grey, reference.from_full
        warped = cv2.warpPerspective(grey, from_full @ homography @ shift,
                                     (right - left, bottom - top),
                                     flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        crop = image.grey[top:bottom, left:right]
        start = (corners - [left, top]).astype(np.float32)
        tracked, ok, _ = cv2.calcOpticalFlowPyrLK(crop, warped, start, None,
                                                  winSize=(window, window),
                                                  maxLevel=settings.track_levels)
        back, ok_back, _ = cv2.calcOpticalFlowPyrLK(warped, crop, tracked, None,
                                                    winSize=(window, window),
                                                  maxLevel=settings.track_levels)
        good = (ok.ravel() > 0) & (ok_back.ravel() > 0) & \
            (np.linalg.norm(back - start, axis=1) < settings.track_consistency_px)
        reference_pixels = _apply_homography(homography @ shift, tracked[good].astype(float))
        photo_pixels = _apply_homography(image.to_full, corners[good])
        normals = np.repeat(planes.normals[plane][None], good.sum(), axis=0)
        offsets = np.full(good.sum(), planes.offsets[plane])
        points = _on_planes(frame, frame.camera_to_world, reference_pixels, normals, offsets)
        keep = _agrees_with_depth(frame, points, settings.depth_agreement_m, reference.depth)
        found.append((photo_pixels[keep], reference_pixels[keep], normals[keep], offsets[keep]))
    if not found:
        return None
    return _Matches(reference, *(np.concatenate(part) for part in zip(*found)))


def _view_shift_px(photo: Frame, before: np.ndarray, after: np.ndarray,
                   matches: list[_Matches]) -> float:
    """How far (median, full-resolution pixels) the matched plane points moved in the photo
    from pose `before` to `after`."""
    pixels = np.concatenate([m.photo_pixels for m in matches])
    normals = np.concatenate([m.normals for m in matches])
    offsets = np.concatenate([m.offsets for m in matches])
    points = _on_planes(photo, before, pixels, normals, offsets)
    return float(np.nanmedian(np.linalg.norm(_project(photo, after, points) - pixels, axis=1)))


def _photo_prior(settings: PoseRefinementSettings) -> np.ndarray:
    """The information of a photo's reported pose: its expected rotation and translation error."""
    return np.diag(np.concatenate([np.full(3, np.radians(settings.photo_prior_rotation_deg) ** -2),
                                   np.full(3, settings.photo_prior_translation_m ** -2)]))


def _refine_photo(photo: Frame, references: list[_Reference], planes: _Planes,
                 settings: PoseRefinementSettings, start: Frame | None = None,
                 prior: np.ndarray | None = None, rgb: np.ndarray | None = None
                 ) -> PoseRefinement:
    """Refine one photo (no depth needed) by corners tracked into its chosen references (those
    registered to the planes).

    The solve starts from `start` (the photo itself by default) held by `prior` (by default
    the photo's expected error); the change is reported from the photo's own pose. `rgb` is
    the photo's decoded image, when the caller has it.
    """
    start = start or photo
    prior = _photo_prior(settings) if prior is None else prior
    chosen = [r for r in references if r.refinement.moved]
    if not chosen:
        return _kept(photo, "no registered reference frame sees what this photo sees")
    image = _photo_image(photo, settings, rgb)
    names = [r.frame.name for r in chosen]
    pose = start.camera_to_world
    for _ in range(settings.rounds):
        labels = _corner_planes(photo, pose, image, planes)
        matches = [m for m in (_tracked_matches(photo, pose, image, labels, r, planes, settings)
                               for r in chosen) if m is not None and len(m)]
        count = sum(len(m) for m in matches)
        if count < settings.min_matches:
            return _kept(photo, f"only {count} matches on the layout planes "
                                f"(need {settings.min_matches})", inliers=count,
                         references=names)
        solved, norms = _solve_jointly(start, matches, prior, settings)
        inliers = int(np.sum(norms < 3 * settings.robust_px))
        if inliers < settings.min_matches:
            return _kept(photo, f"only {inliers} consistent matches", inliers=inliers,
                         references=names)
        shift = _view_shift_px(photo, pose, solved, matches) * image.scale
        pose = solved
        if shift <= settings.retrack_px:
            break
    names = [m.reference.frame.name for m in matches]
    result = _result(photo, pose, REFINED, inliers=inliers,
                     residual_px=float(np.median(norms[norms < 3 * settings.robust_px])),
                     references=names)
    if result.residual_px > settings.max_median_residual_px:
        return _kept(photo, f"refused: matches disagree ({result.residual_px:.1f} px median "
                            "reprojection error)", inliers=result.inliers, references=names)
    if result.translation_m > settings.max_translation_m or \
            result.rotation_deg > settings.max_rotation_deg:
        return _kept(photo, f"refused: the matches move the pose {result.translation_m * 1000:.0f}"
                            f" mm and {result.rotation_deg:.2f} degrees", inliers=result.inliers,
                     references=names)
    return result


def _refine_one(photo: Frame, references: list[_Reference], planes: _Planes,
                settings: PoseRefinementSettings, registration: Registration | None,
                rgb: np.ndarray | None = None) -> PoseRefinement:
    """A photo with depth is registered to the planes first (`registration`); a pinned
    registration is the result. Otherwise its corners are tracked into the references,
    starting from that registration and held by its information (so the planes it sees keep
    their say). When tracking finds too little, the registration alone is used: the
    directions its planes leave free stay where they were."""
    if registration is None or not registration[0].moved:
        return _refine_photo(photo, references, planes, settings, rgb=rgb)
    registered, _, information = registration
    if _pinned(registration, settings):
        return replace(registered, reason="registered to the planes: its depth pins every "
                                          "direction")
    tracked = _refine_photo(photo, references, planes, settings, registered.frame,
                            information, rgb)
    if tracked.moved:
        return tracked
    return replace(registered, reason=f"registered to the planes only ({tracked.reason}); "
                                      + (registered.reason or "every direction constrained"))


def _pinned(registration: Registration | None, settings: PoseRefinementSettings) -> bool:
    """Whether a photo's registration to the planes is tight enough to keep untracked."""
    if registration is None or not registration[0].moved:
        return False
    spread_m, spread_deg = _spread(registration[2])
    return spread_m <= settings.pinned_translation_m and \
        spread_deg <= settings.pinned_rotation_deg


def _photo_registrations(photos: list[Frame], candidates: list[_Candidate], planes: _Planes,
                         settings: PoseRefinementSettings) -> list[Registration | None]:
    """Each photo's registration to the planes by its depth map (None without depth); a
    photo that is also a candidate reference (a scan frame) has its depth read already."""
    depths = {_frame_key(c.tracked): c.depth for c in candidates}

    def registration(photo: Frame) -> Registration | None:
        if photo.depth is None:
            return None
        depth = depths.get(_frame_key(photo))
        return _register(photo, photo.load_depth() if depth is None else depth, planes,
                         settings)

    return parallel_map(registration, photos)


def _frame_key(frame: Frame) -> tuple[str, bytes]:
    """What identifies a frame as a reference: its image and its pose."""
    return str(frame.image_path), frame.camera_to_world.tobytes()


def refine_poses(photos: list[Frame], layout: Layout, references: list[Frame],
                 settings: PoseRefinementSettings = PoseRefinementSettings(),
                 progress: Progress = lambda fraction, text: None,
                 images: list[np.ndarray] | Callable[[], list[np.ndarray]] | None = None
                 ) -> list[PoseRefinement]:
    """Refine each photo's pose against the layout planes (one result per photo, in order).

    A photo with a depth map is first registered to the planes; when that pins every
    direction, it is the result. Otherwise (or without depth) the photo picks the
    `references` (frames with depth, typically the scan's) that see what it sees, those are
    registered the same way, and its corners are tracked into them. Scan frames may be passed
    as photos too (C_sampled): they have depth. `images` are the photos' decoded RGB images
    (8-bit or 0..1 float) when the caller has them, or a function that returns them: it is
    called once the references are ready, so the photos can be decoded meanwhile. References and
    photos are processed in parallel threads, BLAS on one thread (single_threaded_blas).
    """
    with single_threaded_blas():
        return _refine_poses(photos, layout, references, settings, progress, images)


def _refine_poses(photos: list[Frame], layout: Layout, references: list[Frame],
                  settings: PoseRefinementSettings, progress: Progress,
                  images: list[np.ndarray] | Callable[[], list[np.ndarray]] | None
                  ) -> list[PoseRefinement]:
    planes = _Planes.of(layout)
    candidates = parallel_map(lambda frame: _Candidate(frame, frame.load_depth()),
                              [frame for frame in references if frame.depth is not None])
    photo_registration = _photo_registrations(photos, candidates, planes, settings)
    known = {_frame_key(photo): registration
             for photo, registration in zip(photos, photo_registration) if registration}
    chosen = [[] if _pinned(registration, settings) else
              _choose_references(photo, candidates, planes, settings)
              for photo, registration in zip(photos, photo_registration)]
    needed = sorted(set().union(*chosen))
    progress(0.0, f"Registering {len(needed)} reference frames to the layout planes")
    registered = dict(zip(needed, parallel_map(
        lambda index: _Reference.of(candidates[index], planes, settings,
                                    known.get(_frame_key(candidates[index].tracked))),
        needed)))
    images = images() if callable(images) else images
    images = images if images is not None else [None] * len(photos)

    def refine(number: int) -> PoseRefinement:
        return _refine_one(photos[number], [registered[i] for i in chosen[number]], planes,
                           settings, photo_registration[number], images[number])

    progress(0.0, f"Refining the poses of {len(photos)} photos")
    results = parallel_map(refine, range(len(photos)), lambda count, number: progress(
        count / len(photos), f"Refined the pose of {photos[number].name}"))
    progress(1.0, "Poses refined")
    return results
