"""Pose refinement of texture photos against the layout, before texturing (issue 5/7, part 6).

A centimetre of pose error erases the advantage of sharp photos, so every photo's pose is
refined (6-DoF, small) against what the exact layout planes predict:

1. Reference frames with depth (the scan's frames) are registered to the layout planes by a
   robust point-to-plane ICP; furniture and clutter are rejected by distance. Directions the
   planes do not constrain (along a wall when no second wall is seen) stay at the tracked pose
   through a prior, and a reference counts as anchored only when its posterior spread is small.
2. A photo's SIFT features are matched to the anchored references' features near where the
   layout predicts them (guided matching: repetitive tiles and planks stay unambiguous). Each
   reference feature is a 3-D point on a layout plane (ray-plane intersection, checked against
   the reference's depth so furniture is dropped), so the photo's pose follows from a robust
   Gauss-Newton PnP over those points, re-matched once with a tight radius.

The refinement never mutates its inputs; each result says how far the pose moved and why a pose
was kept when there was too little to match.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..layout import Layout
from ..plane_frames import layout_plane_frames
from ..scan import Frame

Progress = Callable[[float, str], None]

REFINED = "refined"
KEPT = "kept"


@dataclass(frozen=True)
class PoseRefinementSettings:
    """How far poses may be off, how features are matched and when a pose is trusted."""

    #: Registration of reference frames to the planes by their depth maps.
    depth_step: int = 3
    icp_iterations: int = 12
    icp_start_distance_m: float = 0.10
    icp_final_distance_m: float = 0.03
    #: Depth noise: sigma = depth_sigma_m + depth_sigma_per_m2 * depth^2 (phone LiDAR-like).
    depth_sigma_m: float = 0.005
    depth_sigma_per_m2: float = 0.002
    #: Depth points whose surface normal is further than this from the plane's are not used.
    normal_agreement_deg: float = 25.0
    #: How much more the posterior spread is trusted to be than the independent-noise one.
    spread_inflation: float = 3.0
    #: The tracked poses' expected error: the prior that holds unconstrained directions.
    prior_translation_m: float = 0.02
    prior_rotation_deg: float = 0.5
    #: A reference is anchored when its pose's posterior spread is below these.
    anchored_translation_m: float = 0.008
    anchored_rotation_deg: float = 0.15
    #: Features: SIFT on images scaled to at most this many pixels on their long side.
    feature_long_side_px: int = 960
    sift_contrast: float = 0.005
    ratio_test: float = 0.85
    #: Guided matching radii in full-resolution photo pixels: first pass, then after a solve.
    search_radius_px: float = 30.0
    final_radius_px: float = 8.0
    max_references: int = 8
    depth_agreement_m: float = 0.04
    robust_px: float = 1.0
    min_matches: int = 25
    #: A solve whose median reprojection error is above this is not trusted (wrong matches).
    max_median_residual_px: float = 1.4
    #: A change larger than this is refused (the matches are more likely wrong than the pose).
    max_translation_m: float = 0.15
    max_rotation_deg: float = 3.0


@dataclass
class PoseRefinement:
    """One frame's refined pose: a copy of the frame, the change applied and how it went."""

    frame: Frame
    translation_m: float
    rotation_deg: float
    status: str
    inliers: int = 0
    residual_px: float = float("nan")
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
        offset = points[:, None, :] - self.centers[None]
        along = np.abs(np.einsum("npk,pk->np", offset, self.rights))
        across = np.abs(np.einsum("npk,pk->np", offset, self.ups))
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


@dataclass
class _Reference:
    """A reference frame registered to the planes, with its features placed on them."""

    frame: Frame
    anchored: bool
    refinement: PoseRefinement
    points: np.ndarray | None = None
    descriptors: np.ndarray | None = None
    pixels: np.ndarray | None = None


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two 3x3 rotations, in degrees."""
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(a.T @ b).as_rotvec())))


def _applied(pose: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The pose turned by step[:3] (rotation vector, world axes, about its centre) and moved
    by step[3:]."""
    moved = pose.copy()
    moved[:3, :3] = Rotation.from_rotvec(step[:3]).as_matrix() @ pose[:3, :3]
    moved[:3, 3] = pose[:3, 3] + step[3:]
    return moved


def _result(frame: Frame, pose: np.ndarray, status: str, **details) -> PoseRefinement:
    """A refinement result: the frame copied with `pose`, and the change from its old pose."""
    return PoseRefinement(replace(frame, camera_to_world=pose.copy()),
                          float(np.linalg.norm(pose[:3, 3] - frame.camera_to_world[:3, 3])),
                          _rotation_deg(frame.camera_to_world[:3, :3], pose[:3, :3]), status,
                          **details)


def _kept(frame: Frame, reason: str, **details) -> PoseRefinement:
    """The original pose kept, with the reason."""
    return _result(frame, frame.camera_to_world, KEPT, reason=reason, **details)


def _depth_points(frame: Frame, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space points of every `step`-th depth pixel and their surface normals.

    Normals come from neighbouring pixels; pixels without a well-defined normal (holes,
    depth edges) are left out, so furniture edges cannot pass for a plane.
    """
    depth = frame.load_depth()
    camera = frame.depth_camera()
    rows, columns = np.mgrid[0:depth.shape[0]:step, 0:depth.shape[1]:step]
    z = depth[rows, columns]
    grid = np.stack([(columns - camera.cx) / camera.fx * z,
                     (rows - camera.cy) / camera.fy * z, z], axis=-1)
    across = grid[1:-1, 2:] - grid[1:-1, :-2]
    down = grid[2:, 1:-1] - grid[:-2, 1:-1]
    normals = np.cross(across, down)
    length = np.linalg.norm(normals, axis=-1)
    inner = z[1:-1, 1:-1]
    neighbours = np.stack([z[1:-1, 2:], z[1:-1, :-2], z[2:, 1:-1], z[:-2, 1:-1]])
    smooth = (inner > 0) & np.all(neighbours > 0, axis=0) & \
        np.all(np.abs(neighbours - inner) < 0.05 + 0.05 * inner, axis=0) & (length > 0)
    return grid[1:-1, 1:-1][smooth], normals[smooth] / length[smooth][:, None]


def register_to_planes(frame: Frame, planes: _Planes, settings: PoseRefinementSettings
                       ) -> tuple[PoseRefinement, bool]:
    """Robust point-to-plane ICP of a frame's depth map against the layout planes.

    Returns the refinement and whether the pose is anchored (every direction constrained).
    A Gaussian prior at the tracked pose holds directions the seen planes leave free.
    """
    local, local_normals = _depth_points(frame, settings.depth_step)
    if len(local) < 100:
        return _kept(frame, "too little depth to register to the planes"), False
    prior = np.diag([1 / np.radians(settings.prior_rotation_deg) ** 2] * 3
                    + [1 / settings.prior_translation_m ** 2] * 3)
    pose, offset = frame.camera_to_world.copy(), np.zeros(6)
    decay = (settings.icp_final_distance_m / settings.icp_start_distance_m) ** (
        1 / max(1, settings.icp_iterations - 1))
    for iteration in range(settings.icp_iterations):
        threshold = settings.icp_start_distance_m * decay ** iteration
        world = local @ pose[:3, :3].T + pose[:3, 3]
        index, distance = planes.nearest(world, 0.1)
        facing = np.einsum("ij,ij->i", local_normals @ pose[:3, :3].T, planes.normals[index])
        agreeing = np.abs(facing) > np.cos(np.radians(settings.normal_agreement_deg))
        used = (distance < threshold) & agreeing
        if used.sum() < 100:
            return _kept(frame, f"only {int(used.sum())} depth points near a layout plane"), False
        points, normals = world[used], planes.normals[index[used]]
        residual = np.einsum("ij,ij->i", points, normals) - planes.offsets[index[used]]
        jacobian = np.column_stack([np.cross(points - pose[:3, 3], normals), normals])
        sigma = settings.depth_sigma_m + settings.depth_sigma_per_m2 * local[used, 2] ** 2
        weights = np.minimum(1.0, 1.5 * sigma / np.maximum(np.abs(residual), 1e-12)) / sigma ** 2
        hessian = jacobian.T @ (jacobian * weights[:, None]) + prior
        gradient = jacobian.T @ (weights * residual) + prior @ offset
        step = -np.linalg.solve(hessian, gradient)
        pose, offset = _applied(pose, step), offset + step
    covariance = np.linalg.inv(hessian) * settings.spread_inflation ** 2
    spread_m = float(np.sqrt(np.linalg.eigvalsh(covariance[3:, 3:]).max()))
    spread_deg = float(np.degrees(np.sqrt(np.linalg.eigvalsh(covariance[:3, :3]).max())))
    seen = [planes.names[i] for i in np.unique(index[used])
            if np.sum(index[used] == i) >= 0.02 * used.sum()]
    anchored = spread_m <= settings.anchored_translation_m and \
        spread_deg <= settings.anchored_rotation_deg
    result = _result(frame, pose, REFINED, inliers=int(used.sum()), references=seen,
                     reason="" if anchored else
                     f"registered to {', '.join(seen)}; {spread_m * 1000:.0f} mm unconstrained")
    if result.translation_m > settings.max_translation_m or \
            result.rotation_deg > settings.max_rotation_deg:
        return _kept(frame, "registration to the planes moved the pose implausibly far"), False
    return result, anchored


def _grey(frame: Frame, long_side: int) -> tuple[np.ndarray, float]:
    """The frame's image in grey, scaled down to at most `long_side` pixels, and the scale."""
    image = cv2.imread(str(frame.image_path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise FileNotFoundError(f"{frame.image_path}: image is missing or unreadable")
    scale = min(1.0, long_side / max(image.shape))
    if scale < 1.0:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return image, scale


def _features(frame: Frame, settings: PoseRefinementSettings) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints (full-resolution pixel coordinates) and descriptors of a frame."""
    image, scale = _grey(frame, settings.feature_long_side_px)
    keypoints, descriptors = cv2.SIFT_create(0, 3, settings.sift_contrast).detectAndCompute(
        image, None)
    if not keypoints:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    pixels = np.array([k.pt for k in keypoints]) / scale + (1 / scale - 1) / 2
    return pixels, descriptors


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


def _place_features(reference: _Reference, planes: _Planes, settings: PoseRefinementSettings
                    ) -> None:
    """Detect the reference's features and put each on the layout plane its ray meets.

    Features whose depth disagrees with the plane (furniture, clutter) are dropped.
    """
    frame = reference.frame
    pixels, descriptors = _features(frame, settings)
    points, _ = planes.first_hit(frame.camera_center, _rays(frame, pixels)) if len(pixels) \
        else (np.zeros((0, 3)), None)
    keep = np.all(np.isfinite(points), axis=1)
    if frame.depth is not None and len(pixels):
        keep &= _agrees_with_depth(frame, points, settings.depth_agreement_m)
    reference.pixels, reference.points = pixels[keep], points[keep]
    reference.descriptors = descriptors[keep]


def _agrees_with_depth(frame: Frame, points: np.ndarray, tolerance: float) -> np.ndarray:
    """Points whose depth matches the frame's depth map (or where the map has none)."""
    depth = frame.load_depth()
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


def _overlap(reference: Frame, points: np.ndarray) -> int:
    """How many of the points fall inside the reference's image, in front of it."""
    pixels = _project(reference, reference.camera_to_world, points)
    k = reference.intrinsics
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < k.width) & (pixels[:, 1] >= 0) & \
        (pixels[:, 1] < k.height)
    near = np.linalg.norm(points - reference.camera_center, axis=1) < 5.0
    return int(np.sum(inside & near))


def _choose_references(photo: Frame, references: list[_Reference], planes: _Planes,
                       settings: PoseRefinementSettings) -> list[_Reference]:
    """The anchored references that see most of what the photo sees."""
    footprint = _footprint(photo, planes)
    if not len(footprint):
        return []
    scored = [(_overlap(r.frame, footprint), i) for i, r in enumerate(references) if r.anchored]
    scored = sorted((s for s in scored if s[0] >= 0.1 * len(footprint)), reverse=True)
    return [references[i] for _, i in scored[:settings.max_references]]


def _guided_matches(photo_pixels: np.ndarray, photo_descriptors: np.ndarray,
                    predicted: np.ndarray, descriptors: np.ndarray, radius: float,
                    ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (photo feature, reference feature) whose descriptors match best near the
    predicted position, passing the ratio test against other features in the radius."""
    valid = np.nonzero(np.all(np.isfinite(predicted), axis=1))[0]
    if not len(valid) or not len(photo_pixels):
        return np.zeros(0, int), np.zeros(0, int)
    near = cKDTree(photo_pixels).query_ball_point(predicted[valid], radius)
    photo_index, reference_index = [], []
    for reference, candidates in zip(valid, near):
        if not candidates:
            continue
        distance = np.linalg.norm(photo_descriptors[candidates] - descriptors[reference], axis=1)
        order = np.argsort(distance)
        if len(order) > 1 and distance[order[0]] > ratio * distance[order[1]]:
            continue
        photo_index.append(candidates[order[0]])
        reference_index.append(reference)
    photo_index, reference_index = np.array(photo_index, int), np.array(reference_index, int)
    unique = np.unique(photo_index, return_counts=True)
    single = np.isin(photo_index, unique[0][unique[1] == 1])
    return photo_index[single], reference_index[single]


def _solve_pose(photo: Frame, pose: np.ndarray, pixels: np.ndarray, points: np.ndarray,
                robust_px: float, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Robust Gauss-Newton (Huber) on the photo's 6-DoF pose; also the final residuals (px)."""
    k = photo.intrinsics
    for _ in range(iterations):
        camera = _camera_points(pose, points)
        x, y, z = camera.T
        residual = np.column_stack([k.fx * x / z + k.cx, k.fy * y / z + k.cy]) - pixels
        rotation_t = pose[:3, :3].T
        arm = points - pose[:3, 3]
        d_du = np.column_stack([k.fx / z, np.zeros_like(z), -k.fx * x / z ** 2])
        d_dv = np.column_stack([np.zeros_like(z), k.fy / z, -k.fy * y / z ** 2])
        skew = np.zeros((len(points), 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -arm[:, 2], arm[:, 1], -arm[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = arm[:, 2], -arm[:, 1], arm[:, 0]
        d_rotation = rotation_t[None] @ skew
        jacobian = np.concatenate([
            np.concatenate([np.einsum("nk,nkj->nj", d, d_rotation), -d @ rotation_t], axis=1)
            for d in (d_du, d_dv)])
        flat = np.concatenate([residual[:, 0], residual[:, 1]])
        norm = np.tile(np.linalg.norm(residual, axis=1), 2)
        weights = np.minimum(1.0, robust_px / np.maximum(norm, 1e-12))
        hessian = jacobian.T @ (jacobian * weights[:, None])
        step = -np.linalg.solve(hessian + 1e-9 * np.eye(6), jacobian.T @ (weights * flat))
        pose = _applied(pose, step)
        if np.abs(step).max() < 1e-9:
            break
    final = _project(photo, pose, points) - pixels
    return pose, np.linalg.norm(final, axis=1)


def _match_all(photo: Frame, pose: np.ndarray, photo_features, chosen: list[_Reference],
               radius: float, settings: PoseRefinementSettings) -> tuple[np.ndarray, np.ndarray]:
    """Photo pixels and layout points of the guided matches with every chosen reference."""
    pixels, descriptors = photo_features
    matched_pixels, matched_points = [], []
    for reference in chosen:
        predicted = _project(photo, pose, reference.points)
        mine, theirs = _guided_matches(pixels, descriptors, predicted, reference.descriptors,
                                       radius, settings.ratio_test)
        matched_pixels.append(pixels[mine])
        matched_points.append(reference.points[theirs])
    if not chosen:
        return np.zeros((0, 2)), np.zeros((0, 3))
    return np.concatenate(matched_pixels), np.concatenate(matched_points)


def refine_photo(photo: Frame, references: list[_Reference], planes: _Planes,
                 settings: PoseRefinementSettings) -> PoseRefinement:
    """Refine one photo (no depth needed) by guided feature matches on the layout planes."""
    chosen = _choose_references(photo, references, planes, settings)
    if not chosen:
        return _kept(photo, "no anchored reference frame sees what this photo sees")
    for reference in chosen:
        if reference.points is None:
            _place_features(reference, planes, settings)
    features = _features(photo, settings)
    names = [r.frame.name for r in chosen]
    pose = photo.camera_to_world
    for radius in (settings.search_radius_px, settings.final_radius_px):
        pixels, points = _match_all(photo, pose, features, chosen, radius, settings)
        if len(pixels) < settings.min_matches:
            return _kept(photo, f"only {len(pixels)} feature matches on the layout planes "
                                f"(need {settings.min_matches})", inliers=len(pixels),
                         references=names)
        pose, residual = _solve_pose(photo, pose, pixels, points, settings.robust_px)
        inliers = residual < 3 * settings.robust_px
        if inliers.sum() < settings.min_matches:
            return _kept(photo, f"only {int(inliers.sum())} consistent matches",
                         inliers=int(inliers.sum()), references=names)
        pose, residual = _solve_pose(photo, pose, pixels[inliers], points[inliers],
                                     settings.robust_px)
    result = _result(photo, pose, REFINED, inliers=int(len(residual)),
                     residual_px=float(np.median(residual)), references=names)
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
                settings: PoseRefinementSettings) -> PoseRefinement:
    """Depth registration when it pins the pose down, else feature matching.

    A registration that leaves a direction free is not used: on the simulated room it moved
    exact photo poses by several millimetres (far walls, noisy depth).
    """
    if photo.depth is not None:
        registration, anchored = register_to_planes(photo, planes, settings)
        if anchored:
            return registration
    return refine_photo(photo, references, planes, settings)


def refine_poses(photos: list[Frame], layout: Layout, references: list[Frame],
                 settings: PoseRefinementSettings = PoseRefinementSettings(),
                 progress: Progress = lambda fraction, text: None) -> list[PoseRefinement]:
    """Refine each photo's pose against the layout planes (one result per photo, in order).

    `references` (frames with depth, typically the scan's) are registered to the planes
    first. A photo with a depth map is registered the same way; when that leaves a direction
    unconstrained (or it has no depth), its features are matched to the anchored references.
    Scan frames may be passed as photos too (C_sampled): they have depth.
    """
    planes = _Planes.of(layout)
    registered = []
    for number, frame in enumerate(r for r in references if r.depth is not None):
        progress(0.5 * number / max(1, len(references)), f"Registering {frame.name} to the layout")
        refinement, anchored = register_to_planes(frame, planes, settings)
        registered.append(_Reference(refinement.frame, anchored, refinement))
    results = []
    for number, photo in enumerate(photos):
        progress(0.5 + 0.5 * number / max(1, len(photos)), f"Refining the pose of {photo.name}")
        results.append(_refine_one(photo, registered, planes, settings))
    progress(1.0, "Poses refined")
    return results
