"""Registration of frames with depth to the layout planes: a robust point-to-plane ICP.

Furniture and clutter are rejected by distance, and noise is weighted by the depth the plane
predicts. Directions the seen planes leave free (along a wall when no second wall is seen)
stay at the tracked pose through a prior; the result is a pose and its information matrix.
"""

from __future__ import annotations

import numpy as np

from ...camera import depth_map_points, stepped_pose, to_world
from ...layout import Layout
from ...pipeline.parallel import parallel_map, single_threaded_blas
from ...scan import Frame
from .planes import LayoutPlanes
from .result import REFINED, PoseRefinement, kept, refinement
from .settings import PoseRefinementSettings

#: A registration: its result, whether every direction is constrained (anchored), and the
#: 6x6 information (inverse covariance) of the registered rotation and translation.
Registration = tuple[PoseRefinement, bool, np.ndarray]


def register_to_planes(frame: Frame, layout: Layout,
                       settings: PoseRefinementSettings = PoseRefinementSettings()
                       ) -> tuple[PoseRefinement, bool]:
    """Robust point-to-plane ICP of a frame's depth map against the layout planes.

    Returns the refinement and whether the pose is anchored (every direction constrained).
    A Gaussian prior at the tracked pose holds directions the seen planes leave free.
    """
    result, anchored, _ = register(frame, frame.load_depth(), LayoutPlanes.of(layout), settings)
    return result, anchored


class PlaneRegistrations:
    """Frames registered to one layout's planes, each frame once: pose refinement registers
    the photos' reference frames, and gap filling the frames that fill what the photos miss,
    often the same C_sampled frames. Any thread."""

    def __init__(self, layout: Layout,
                 settings: PoseRefinementSettings = PoseRefinementSettings()):
        self.planes, self.settings = LayoutPlanes.of(layout), settings
        self._done: dict[tuple[str, str, bytes], Registration] = {}

    def of(self, frame: Frame, depth: np.ndarray | None = None) -> Registration:
        """The frame's registration (`depth`: its depth map, when already read)."""
        key = frame.view_key()
        if key not in self._done:
            self._done[key] = register(frame, frame.load_depth() if depth is None else depth,
                                       self.planes, self.settings)
        return self._done[key]

    def __contains__(self, frame: Frame) -> bool:
        """Whether the frame (its image and pose) is registered already."""
        return frame.view_key() in self._done


def register_frames(frames: list[Frame], layout: Layout,
                    settings: PoseRefinementSettings = PoseRefinementSettings(),
                    registrations: PlaneRegistrations | None = None
                    ) -> list[PoseRefinement]:
    """Each frame (with depth) registered to the layout planes alone, in parallel threads:
    the refinement of scan frames that fill the photos' gaps, whose low resolution gains
    little from tracking. A frame without depth keeps its pose. `registrations` (of this
    layout, with these settings) are reused and added to."""
    registrations = reusable_registrations(registrations, layout, settings)

    def registered(frame: Frame) -> PoseRefinement:
        if frame.depth is None:
            return kept(frame, "no depth map to register to the planes")
        return registrations.of(frame)[0]

    with single_threaded_blas():
        return parallel_map(registered, frames)


def reusable_registrations(registrations: PlaneRegistrations | None, layout: Layout,
             settings: PoseRefinementSettings) -> PlaneRegistrations:
    """The registrations to reuse, or new ones; refused when made with other settings."""
    if registrations is None:
        return PlaneRegistrations(layout, settings)
    if registrations.settings != settings:
        raise ValueError("registrations made with other pose refinement settings")
    return registrations


def register(frame: Frame, depth: np.ndarray, planes: LayoutPlanes,
             settings: PoseRefinementSettings) -> Registration:
    """The ICP of register_to_planes on one frame and its depth map (H, W, metres). Each
    point's plane and noise are found at the first iteration and again halfway: after that
    the pose moves by millimetres only. The first half runs on every other point: it need
    only bring the pose near. Points are held as (3, N) rows and unused ones weighted 0 (not
    indexed out): twice as quick."""
    prior = _prior(settings)
    local = _depth_points(frame, depth, settings.depth_points)
    if len(local) < 100:
        return kept(frame, "too little depth to register to the planes"), False, prior
    rows = np.ascontiguousarray(local.T)
    pose, offset = frame.camera_to_world.copy(), np.zeros(6)
    decay = (settings.icp_final_distance_m / settings.icp_start_distance_m) ** (
        1 / max(1, settings.icp_iterations - 1))
    half = settings.icp_iterations // 2
    for iteration in range(settings.icp_iterations):
        if iteration in (0, half):
            index, distance = planes.nearest(to_world(pose, local), 0.1)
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
            return (kept(frame, f"only {int(used.sum())} depth points near a layout plane"),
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


def _depth_points(frame: Frame, depth: np.ndarray, count: int) -> np.ndarray:
    """Camera-space points (N, 3) of a regular subsample of about `count` pixels of the
    frame's depth map (those that have depth)."""
    step = max(1, round(np.sqrt(depth.size / count)))
    return depth_map_points(frame.depth_camera(), depth, step)


def _residual_sigma(local: np.ndarray, pose: np.ndarray, normals: np.ndarray,
                    offsets: np.ndarray, settings: PoseRefinementSettings) -> np.ndarray:
    """Expected spread (N,) of each point's (N, 3, camera space) distance to its plane
    (`normals` (N, 3), `offsets` (N,)), from the depth noise model.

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


def _prior(settings: PoseRefinementSettings) -> np.ndarray:
    """The information of a tracked pose: its expected rotation and translation error."""
    return np.diag([1 / np.radians(settings.prior_rotation_deg) ** 2] * 3
                   + [1 / settings.prior_translation_m ** 2] * 3)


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
                planes: LayoutPlanes, settings: PoseRefinementSettings) -> Registration:
    """A registration's result from its last Gauss-Newton system: the pose's information,
    whether every direction is constrained, and the planes its points lay on."""
    prior = _prior(settings)
    information = (hessian - prior) / settings.spread_inflation ** 2 + prior
    spread_m, spread_deg = spread(information)
    names = [planes.names[i] for i in np.unique(seen) if np.sum(seen == i) >= 0.02 * len(seen)]
    anchored = spread_m <= settings.anchored_translation_m and \
        spread_deg <= settings.anchored_rotation_deg
    result = refinement(frame, pose, REFINED, inliers=len(seen), references=names,
                        reason="" if anchored else
                        f"registered to {', '.join(names)}; {spread_m * 1000:.1f} mm, "
                        f"{spread_deg:.3f} degrees unconstrained")
    if result.translation_m > settings.max_translation_m or \
            result.rotation_deg > settings.max_rotation_deg:
        return (kept(frame, "registration to the planes moved the pose implausibly far"),
                False, prior)
    return result, anchored, information


def spread(information: np.ndarray) -> tuple[float, float]:
    """The largest posterior spread of a pose with this 6x6 information: translation (m) and
    rotation (degrees)."""
    covariance = np.linalg.inv(information)
    return (float(np.sqrt(np.linalg.eigvalsh(covariance[3:, 3:]).max())),
            float(np.degrees(np.sqrt(np.linalg.eigvalsh(covariance[:3, :3]).max()))))
