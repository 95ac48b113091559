"""What each photo sees of each texel grid, and the photos' colours summed per texel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ....camera import NEAR_M, camera_rays, depth_agrees, to_camera, to_world
from ....pipeline.lazy_import import lazy_module
from .photos import GREY, Photo, clamped_pixels
from .settings import PlaneOptSettings
from .texels import TexelGrid

cv2 = lazy_module("cv2", "opencv-python-headless")


@dataclass(frozen=True)
class PlaneView:
    """What one photo shows of one plane: a window of the grid, the texels seen there, their
    weights (0 where unseen), and the 3x3 matrix taking a window texel (column, row, 1) to
    camera coordinates."""

    rows: slice
    columns: slice
    seen: np.ndarray
    weight: np.ndarray
    to_camera: np.ndarray

    def colours(self, photo: Photo) -> np.ndarray:
        """The photo's colours (rows, columns, 3) of the window's texels (bilinear)."""
        size = self.seen.shape[::-1]
        return cv2.warpPerspective(photo.rgb, photo.frame.intrinsics.matrix @ self.to_camera,
                                   size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)


@dataclass(frozen=True)
class TexelSums:
    """Per texel of a plane: the summed weights (H, W) and weighted colours (H, W, 3) of the
    photos."""

    weight: np.ndarray
    colour: np.ndarray

    @property
    def seen(self) -> np.ndarray:
        """The texels some photo sees."""
        return self.weight > 0

    @property
    def mean(self) -> np.ndarray:
        """The texel colours (0 where no photo sees the texel)."""
        return self.colour / np.maximum(self.weight, 1e-12)[..., None]


def _clipped(polygon: np.ndarray, half_space: np.ndarray) -> np.ndarray:
    """The part of a convex polygon (N, 3) where half_space . (x, y, z, 1) >= 0."""
    values = polygon @ half_space[:3] + half_space[3]
    kept = []
    for index in range(len(polygon)):
        following = (index + 1) % len(polygon)
        if values[index] >= 0:
            kept.append(polygon[index])
        if (values[index] >= 0) != (values[following] >= 0):
            share = values[index] / (values[index] - values[following])
            kept.append(polygon[index] + share * (polygon[following] - polygon[index]))
    return np.array(kept).reshape(-1, 3)


def _window(photo: Photo, plane: TexelGrid, margin: float) -> tuple[slice, slice] | None:
    """The rows and columns of the plane's grid the photo can show: the grid's rectangle
    clipped by the camera's viewing frustum (None when nothing is left)."""
    rows, columns = plane.shape
    corners = np.array([[0, 0, 1], [columns - 1, 0, 1], [columns - 1, rows - 1, 1],
                        [0, rows - 1, 1]], float) @ plane.to_world.T
    k = photo.frame.intrinsics
    (left, top, _), (right, bottom, _) = camera_rays(k, np.array(
        [[margin - 0.5, margin - 0.5], [k.width - 0.5 - margin, k.height - 0.5 - margin]]))
    polygon = to_camera(photo.pose, corners)
    for half_space in ([0, 0, 1, -NEAR_M], [1, 0, -left, 0], [-1, 0, right, 0],
                       [0, 1, -top, 0], [0, -1, bottom, 0]):
        polygon = _clipped(polygon, np.array(half_space, float))
        if not len(polygon):
            return None
    texels = plane.texel_coordinates(to_world(photo.pose, polygon))
    low = np.maximum(np.floor(texels.min(axis=0)).astype(int), 0)
    high = np.minimum(np.ceil(texels.max(axis=0)).astype(int) + 1, [columns, rows])
    if np.any(high <= low):
        return None
    return slice(low[1], high[1]), slice(low[0], high[0])


def plane_view(photo: Photo, plane: TexelGrid, settings: PlaneOptSettings) -> PlaneView | None:
    """The plane's texels the photo sees (inside the image, in front, within the angle and
    agreeing with its depth map) and their weights, cos(angle) / distance^2."""
    centre = photo.pose[:3, 3]
    height = float((centre - plane.origin) @ plane.normal)
    window = _window(photo, plane, settings.margin_px) if height > NEAR_M else None
    if window is None:
        return None
    rows, columns = window
    shift = np.array([[1.0, 0, columns.start], [0, 1, rows.start], [0, 0, 1]])
    to_texel_camera = photo.pose[:3, :3].T @ (plane.to_world - np.outer(centre, [0, 0, 1])) @ shift
    size = (columns.stop - columns.start, rows.stop - rows.start)
    x = np.arange(size[0], dtype=np.float32)[None, :]
    y = np.arange(size[1], dtype=np.float32)[:, None]
    camera = np.stack([np.float32(m[0]) * x + np.float32(m[1]) * y + np.float32(m[2])
                       for m in to_texel_camera], axis=-1)
    k, margin = photo.frame.intrinsics, settings.margin_px
    pixels = clamped_pixels(k, camera)
    u, v = pixels[..., 0], pixels[..., 1]
    distance2 = camera[..., 0] ** 2 + camera[..., 1] ** 2 + camera[..., 2] ** 2
    cosine = height / np.sqrt(distance2)
    seen = (plane.inside[rows, columns] & (camera[..., 2] > NEAR_M)
            & (u >= margin - 0.5) & (u <= k.width - 0.5 - margin)
            & (v >= margin - 0.5) & (v <= k.height - 0.5 - margin)
            & (cosine >= np.cos(np.radians(settings.max_angle_deg))))
    if photo.depth is not None:
        measured = cv2.warpPerspective(photo.depth,
                                       photo.frame.depth_camera().matrix @ to_texel_camera,
                                       size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        seen &= depth_agrees(measured, camera[..., 2], settings.depth_tolerance_m,
                             settings.depth_tolerance_ratio)
    weight = np.where(seen, cosine / distance2, 0).astype(np.float32)
    return PlaneView(rows, columns, seen, weight, to_texel_camera)


def plane_views(photo: Photo, planes: list[TexelGrid], settings: PlaneOptSettings
                ) -> list[PlaneView | None]:
    """The photo's view of each plane (None where it sees none of it)."""
    return [plane_view(photo, plane, settings) for plane in planes]


def colour_pass(planes: list[TexelGrid], photos: list[Photo], settings: PlaneOptSettings
                ) -> list[TexelSums]:
    """Every photo's weighted colours of every plane's texels, summed per texel."""
    sums = [TexelSums(np.zeros(plane.shape, np.float32),
                      np.zeros((*plane.shape, 3), np.float32)) for plane in planes]
    for photo in photos:
        for total, view in zip(sums, plane_views(photo, planes, settings)):
            if view is not None:
                window = view.rows, view.columns
                total.weight[window] += view.weight
                total.colour[window] += view.weight[..., None] * view.colours(photo)
    return sums


def texel_gradient(total: TexelSums) -> np.ndarray:
    """Sobel magnitude (H, W) of the grey texel colours, zero next to unseen texels."""
    grey = total.mean @ GREY
    magnitude = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    interior = cv2.erode(total.seen.astype(np.uint8), np.ones((3, 3), np.uint8))
    return magnitude * interior
