"""One Gauss-Newton over a photo's pose and its references' poses.

Each reference is held by its registration's information; the reprojection of the references'
plane points in the photo is minimised with Huber weights.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...camera import NEAR_M, camera_pixels, camera_rays, stepped_pose, to_camera
from ...scan import Frame, Intrinsics
from .settings import PoseRefinementSettings
from .tracking import Matches


@dataclass
class StackedMatches:
    """The matches of a photo with all its references in one set of arrays, so the joint
    solve is vectorised over them: each match's reference index (N,), photo pixel (N, 2), ray
    in that reference's camera (N, 3, z = 1) and the plane it lies on (normals (N, 3),
    offsets (N,))."""

    owner: np.ndarray
    photo_pixels: np.ndarray
    camera_rays: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def of(cls, matches: list[Matches]) -> "StackedMatches":
        owner = np.repeat(np.arange(len(matches)), [len(m) for m in matches])
        rays = np.concatenate([camera_rays(m.reference.frame.intrinsics, m.reference_pixels)
                               for m in matches])
        return cls(owner, np.concatenate([m.photo_pixels for m in matches]), rays,
                   *(np.concatenate([getattr(m, name) for m in matches])
                     for name in ("normals", "offsets")))


def solve_jointly(photo: Frame, matches: list[Matches], photo_prior: np.ndarray,
                  settings: PoseRefinementSettings, focal_sigma: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The photo's pose and its references' poses that best explain the matches.

    Gauss-Newton over all of them: each reference keeps its registration to the planes as a
    Gaussian prior (its information matrix), so a reference pins the photo only in the
    directions its planes constrain, and the photo in turn corrects a reference along a
    direction its planes leave free. Matches are weighted by Huber IRLS, and those beyond 3
    robust widths are dropped after the first iteration. `photo_prior` is the 6x6 information
    of the photo's starting pose. With `focal_sigma` > 0 the photo's focal length is solved
    too, held by a prior of that relative width (a photo localised with EXIF's rounded focal
    length: on a wall seen face-on a 1 % focal error shifts the pose by 1 % of the distance).
    Returns the photo pose (4x4), every match's final reprojection error (N,, px), the
    focal length's scale and its posterior relative sigma (0 when the focal length is held).
    """
    stacked = StackedMatches.of(matches)
    count = len(matches)
    informations = np.array([m.reference.information for m in matches])
    pose = photo.camera_to_world
    references = np.array([m.reference.frame.camera_to_world for m in matches])
    free = 7 if focal_sigma > 0 else 6
    prior = np.zeros((free, free))
    prior[:6, :6] = photo_prior
    if free == 7:
        prior[6, 6] = focal_sigma ** -2
    offsets = np.zeros(free + 6 * count)
    log_focal = 0.0
    rows = np.searchsorted(np.repeat(stacked.owner, 2), np.arange(count))
    for iteration in range(settings.solve_iterations):
        camera = scaled_focal(photo.intrinsics, np.exp(log_focal))
        error, jacobian = _linearised(camera, pose, stacked, references)
        if free == 7:
            jacobian = np.concatenate([jacobian[:, :6], _focal_column(camera, error, stacked),
                                       jacobian[:, 6:]], axis=1)
        norm = np.linalg.norm(error.reshape(-1, 2), axis=1)
        weight = np.minimum(1.0, settings.robust_px / np.maximum(norm, 1e-12))
        if iteration:
            weight[norm > 3 * settings.robust_px] = 0.0
        weight = np.repeat(weight, 2) / settings.robust_px ** 2
        blocks = np.add.reduceat(jacobian[:, :, None] * (jacobian * weight[:, None])[:, None, :],
                                 rows, axis=0)
        sums = np.add.reduceat(jacobian * (weight * error)[:, None], rows, axis=0)
        hessian = np.zeros((free + 6 * count,) * 2)
        gradient = np.zeros(free + 6 * count)
        hessian[:free, :free] = prior + blocks[:, :free, :free].sum(axis=0)
        gradient[:free] = prior @ offsets[:free] + sums[:, :free].sum(axis=0)
        for number in range(count):
            block = slice(free + 6 * number, free + 6 + 6 * number)
            hessian[block, block] = blocks[number, free:, free:] + informations[number]
            hessian[block, :free] = blocks[number, free:, :free]
            hessian[:free, block] = blocks[number, :free, free:]
            gradient[block] = sums[number, free:] + informations[number] @ offsets[block]
        step = -np.linalg.solve(hessian, gradient)
        offsets += step
        pose = stepped_pose(pose, step[:6])
        log_focal += step[6] if free == 7 else 0.0
        references = np.array([stepped_pose(r, d)
                               for r, d in zip(references, step[free:].reshape(-1, 6))])
        if np.abs(step).max() < 1e-8:
            break
    # The focal length's spread from the last step's Hessian (its inverse: the covariance).
    focal_spread = np.sqrt(np.linalg.inv(hessian)[6, 6]) if free == 7 else 0.0
    error, _ = _linearised(scaled_focal(photo.intrinsics, np.exp(log_focal)), pose, stacked,
                           references)
    return (pose, np.linalg.norm(error.reshape(-1, 2), axis=1), float(np.exp(log_focal)),
            float(focal_spread))


def scaled_focal(camera: Intrinsics, scale: float) -> Intrinsics:
    """The camera with its focal length scaled (principal point kept)."""
    return replace(camera, fx=camera.fx * scale, fy=camera.fy * scale)


def _focal_column(camera: Intrinsics, error: np.ndarray, matches: StackedMatches
                  ) -> np.ndarray:
    """d(pixel)/d(log focal) (2N, 1): a projected pixel moves away from the principal point in
    proportion to its distance from it (0 where the point is behind the photo)."""
    projected = error.reshape(-1, 2) + matches.photo_pixels
    column = projected - [camera.cx, camera.cy]
    behind = np.abs(error.reshape(-1, 2)).max(axis=1) >= 1e3
    column[behind] = 0.0
    return column.reshape(-1, 1)


def _linearised(kp: Intrinsics, pose: np.ndarray, matches: StackedMatches,
                references: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection errors (2N,, flattened; 1e3 px where a point is behind the photo) and
    their analytic Jacobian (2N x 12) with respect to steps of the photo's pose and of each
    match's reference pose (rotation vector about the centre in world axes, then translation,
    as `stepped_pose` takes them)."""
    rotations, centres = references[matches.owner, :3, :3], references[matches.owner, :3, 3]
    rays = np.einsum("nij,nj->ni", rotations, matches.camera_rays)
    normals = matches.normals
    facing = np.einsum("ij,ij->i", normals, rays)
    depth = (matches.offsets - np.einsum("ij,ij->i", normals, centres)) / facing
    points = centres + depth[:, None] * rays
    camera = to_camera(pose, points)
    z = camera[:, 2]
    valid = z > NEAR_M
    z = np.where(valid, z, 1.0)
    error = camera_pixels(kp, camera, z) - matches.photo_pixels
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
