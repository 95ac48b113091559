"""A photo's pose fitted by Levenberg-Marquardt to the other photos' texel colours (the
photometric term) and its depth points to the planes (the geometric term)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ....camera import NEAR_M, depth_map_points, stepped_pose, to_world
from ....pipeline.lazy_import import lazy_module
from .photos import GREY, Photo, clamped_pixels, sampled
from .settings import PlaneOptSettings
from .texels import TexelGrid
from .visibility import PlaneView, TexelSums, plane_views

cv2 = lazy_module("cv2", "opencv-python-headless")


@dataclass(frozen=True)
class PoseProblem:
    """What one photo's pose is fitted to: texel points (N, 3) with the grey (N,) the other
    photos give them (against the photo's grey image and its gradients, (H, W, 3)), and the
    photo's depth points (M, 3, camera coordinates) with the plane (normals (M, 3), offsets
    (M,)) each lies on."""

    image: np.ndarray
    points: np.ndarray
    targets: np.ndarray
    depth_points: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    def linearised(self, photo: Photo, pose: np.ndarray, settings: PlaneOptSettings):
        """Huber cost, Jacobian (N, 6) with respect to (world rotation vector, camera centre
        shift), residuals and IRLS weights, all in units of each term's Huber width."""
        photometric, photometric_jacobian, valid = self._photometric(photo, pose)
        geometric, geometric_jacobian = self._geometric(pose)
        residual = np.concatenate([photometric / settings.huber,
                                   geometric / settings.depth_huber_m])
        jacobian = np.vstack([photometric_jacobian / settings.huber,
                              geometric_jacobian / settings.depth_huber_m])
        valid = np.concatenate([valid, np.ones(len(geometric), bool)])
        residual = np.where(valid, residual, 3.0)
        magnitude = np.abs(residual)
        weight = np.where(valid, np.minimum(1.0, 1.0 / np.maximum(magnitude, 1e-12)), 0.0)
        cost = np.where(magnitude <= 1.0, 0.5 * residual ** 2, magnitude - 0.5)
        return float(cost.sum()), jacobian, np.where(valid, residual, 0.0), weight

    def _photometric(self, photo: Photo, pose: np.ndarray):
        """Grey differences of the texels, their Jacobian and where they fall in the image."""
        rotation, centre = pose[:3, :3], pose[:3, 3]
        offset = self.points - centre
        camera = offset @ rotation
        depth = np.maximum(camera[:, 2], NEAR_M)
        k = photo.frame.intrinsics
        u, v = clamped_pixels(k, camera).T
        valid = (camera[:, 2] > NEAR_M) & (u >= 0) & (u <= k.width - 1) & (v >= 0) & \
            (v <= k.height - 1)
        samples = sampled(self.image, u, v)
        along_x = samples[:, 1] * k.fx / depth
        along_y = samples[:, 2] * k.fy / depth
        camera_gradient = np.column_stack([along_x, along_y, -(along_x * camera[:, 0]
                                                              + along_y * camera[:, 1]) / depth])
        world_gradient = camera_gradient @ rotation.T
        jacobian = np.column_stack([np.cross(world_gradient, offset), -world_gradient])
        return samples[:, 0] - self.targets, jacobian, valid

    def _geometric(self, pose: np.ndarray):
        """Distances of the depth points from their planes, and their Jacobian."""
        offset = self.depth_points @ pose[:3, :3].T
        residual = np.einsum("ij,ij->i", offset + pose[:3, 3], self.normals) - self.offsets
        return residual, np.column_stack([np.cross(offset, self.normals), self.normals])


def registered_pose(photo: Photo, planes: list[TexelGrid], settings: PlaneOptSettings
                    ) -> np.ndarray:
    """The photo's pose with its depth points fitted to the planes (the geometric term
    alone), so that the photometric rounds start from poses the planes agree with rather
    than lock in the drift that overlapping photos share."""
    problem = PoseProblem(np.zeros((1, 1, 3), np.float32), np.zeros((0, 3)), np.zeros(0),
                          *_depth_on_planes(photo, planes, settings))
    if len(problem.depth_points) < 100:
        return photo.pose
    return _fitted_pose(photo, problem, settings, 3 * settings.pose_steps)


def optimised_pose(photo: Photo, planes: list[TexelGrid], sums: list[TexelSums],
                   gradients: list[np.ndarray], settings: PlaneOptSettings) -> np.ndarray:
    """The photo's pose fitted to the other photos' texel colours (grey) and its depth
    points to their planes."""
    grey = cv2.cvtColor(photo.rgb, cv2.COLOR_RGB2GRAY)
    image = np.dstack([grey, cv2.Sobel(grey, cv2.CV_32F, 1, 0) / 8,
                       cv2.Sobel(grey, cv2.CV_32F, 0, 1) / 8])
    points, targets = _pose_targets(photo, image, plane_views(photo, planes, settings), planes,
                                    sums, gradients, settings)
    if len(points) < 100:
        return photo.pose
    problem = PoseProblem(image, points, targets, *_depth_on_planes(photo, planes, settings))
    return _fitted_pose(photo, problem, settings, settings.pose_steps)


def _depth_on_planes(photo: Photo, planes: list[TexelGrid], settings: PlaneOptSettings
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grid of the photo's depth points (N, 3, camera coordinates) that lie on a plane's
    faces, within the depth tolerance, and that plane's normal (N, 3) and offset (N,)."""
    if photo.depth is None or settings.depth_step_px <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    camera = depth_map_points(photo.frame.depth_camera(), photo.depth, settings.depth_step_px)
    world = to_world(photo.pose, camera)
    distances = np.full((len(planes), len(world)), np.inf)
    for number, plane in enumerate(planes):
        texels = np.round(plane.texel_coordinates(world)).astype(int)
        height, width = plane.shape
        on = (texels[:, 0] >= 0) & (texels[:, 0] < width) & (texels[:, 1] >= 0) & \
            (texels[:, 1] < height)
        on[on] = plane.inside[texels[on, 1], texels[on, 0]]
        distances[number, on] = np.abs((world[on] - plane.origin) @ plane.normal)
    nearest = distances.argmin(axis=0)
    close = distances[nearest, np.arange(len(world))] < settings.depth_tolerance_m
    normals = np.array([plane.normal for plane in planes])[nearest[close]]
    offsets = np.array([plane.origin @ plane.normal for plane in planes])[nearest[close]]
    return camera[close], normals, offsets


def _pose_targets(photo: Photo, image: np.ndarray, views: list[PlaneView | None],
                  planes: list[TexelGrid], sums: list[TexelSums], gradients: list[np.ndarray],
                  settings: PlaneOptSettings) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) of the photo's texels with the strongest colour gradient that
    other photos see too, and their grey colour (N,) in those other photos (so a photo is
    pulled towards the rest, not towards itself); `image` holds the photo's grey first."""
    candidates = []
    for number, (total, gradient, view) in enumerate(zip(sums, gradients, views)):
        if view is not None:
            window = view.rows, view.columns
            usable = view.seen & (total.weight[window] - view.weight > 0.1 * view.weight)
            rows, columns = np.nonzero(usable)
            candidates.append((number, rows, columns, gradient[window][rows, columns]))
    if not candidates:
        return np.zeros((0, 3)), np.zeros(0)
    chosen = _strongest(np.concatenate([c[3] for c in candidates]), settings.pose_texels)
    starts = np.cumsum([0] + [len(c[1]) for c in candidates])
    points, targets = [], []
    for (number, rows, columns, _), start, stop in zip(candidates, starts, starts[1:]):
        pick = chosen[(chosen >= start) & (chosen < stop)] - start
        view, total = views[number], sums[number]
        rows, columns = rows[pick], columns[pick]
        texels = np.column_stack([columns, rows, np.ones(len(pick))])
        u, v = clamped_pixels(photo.frame.intrinsics, texels @ view.to_camera.T).T
        own = view.weight[rows, columns]
        grid_rows, grid_columns = rows + view.rows.start, columns + view.columns.start
        others = total.colour[grid_rows, grid_columns] @ GREY - own * sampled(image, u, v)[:, 0]
        targets.append(others / (total.weight[grid_rows, grid_columns] - own))
        grid = np.column_stack([grid_columns, grid_rows, np.ones(len(pick))])
        points.append(grid @ planes[number].to_world.T)
    return np.concatenate(points), np.concatenate(targets)


def _strongest(strengths: np.ndarray, count: int) -> np.ndarray:
    """Indices of `count` entries spread evenly (in index order) over the 3 x count largest."""
    if len(strengths) <= count:
        return np.arange(len(strengths))
    top = np.arange(len(strengths)) if len(strengths) <= 3 * count else \
        np.argpartition(-strengths, 3 * count)[:3 * count]
    top = np.sort(top)
    return top[np.linspace(0, len(top) - 1, count).astype(int)]


def _fitted_pose(photo: Photo, problem: PoseProblem, settings: PlaneOptSettings,
                 steps: int) -> np.ndarray:
    """Levenberg-Marquardt steps on the problem's Huber cost, the pose moved at most the
    round's limits."""
    change = np.zeros(6)
    cost, jacobian, residual, weight = problem.linearised(photo, photo.pose, settings)
    damping = 1e-3
    for _ in range(steps):
        hessian = jacobian.T @ (jacobian * weight[:, None])
        step = -np.linalg.solve(hessian + damping * np.diag(np.diag(hessian) + 1e-9),
                                jacobian.T @ (weight * residual))
        trial = _bounded(change + step, settings)
        linearised = problem.linearised(photo, stepped_pose(photo.pose, trial), settings)
        if linearised[0] < cost:
            change, (cost, jacobian, residual, weight) = trial, linearised
            damping /= 3
        else:
            damping *= 4
    return stepped_pose(photo.pose, change)


def _bounded(change: np.ndarray, settings: PlaneOptSettings) -> np.ndarray:
    """The change (6,) shortened to the round's limits on rotation and translation."""
    limits = np.radians(settings.max_rotation_deg), settings.max_translation_m
    parts = [change[:3], change[3:]]
    return np.concatenate([part * min(1.0, limit / max(np.linalg.norm(part), 1e-12))
                           for part, limit in zip(parts, limits)])
