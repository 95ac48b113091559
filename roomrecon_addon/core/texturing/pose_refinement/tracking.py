"""Lucas-Kanade tracking of a photo's corners into plane-warped references.

A photo's corners (Shi-Tomasi, per tile) are tracked into references that are warped into the
photo's view by the homography each layout plane induces, so only the small pose error is left
to find, at any viewing angle and on repetitive tiles or planks. Tracks must pass a backward
check, and reference points whose depth disagrees with the plane (furniture) are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...camera import world_rays
from ...pipeline.lazy_import import lazy_module
from ...scan import Frame
from .images import grey_image, to_scaled
from .planes import LayoutPlanes, on_planes
from .references import Reference, inside_depth_map_and_agreeing
from .settings import PoseRefinementSettings

cv2 = lazy_module("cv2", "opencv-python-headless")


@dataclass
class PhotoImage:
    """A photo in grey at the matching scale, its corners and the plane each corner shows."""

    grey: np.ndarray
    scale: float
    corners: np.ndarray
    #: Matching-scale pixel -> full-resolution pixel.
    to_full: np.ndarray


@dataclass
class Matches:
    """Guided matches of a photo with one reference: photo pixels (N, 2), reference pixels
    (N, 2), and the planes they lie on (normals (N, 3), offsets (N,))."""

    reference: Reference
    photo_pixels: np.ndarray
    reference_pixels: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.photo_pixels)


def photo_image(photo: Frame, settings: PoseRefinementSettings, rgb: np.ndarray | None
                ) -> PhotoImage:
    """The photo at the matching scale (from `rgb` when decoded already) and its trackable
    corners."""
    grey, scale = grey_image(photo, settings.feature_long_side_px, rgb)
    corners = _tiled_corners(grey, settings)
    return PhotoImage(grey, scale, corners, np.linalg.inv(to_scaled(scale)))


def _tiled_corners(grey: np.ndarray, settings: PoseRefinementSettings) -> np.ndarray:
    """Shi-Tomasi corners (N, 2) of the smoothed image picked per tile, so faint texture
    (paint) away from strong edges (furniture, doors) gets its share."""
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


def _plane_homography(photo: Frame, photo_pose: np.ndarray, reference: Frame,
                      reference_pose: np.ndarray, normal: np.ndarray, offset: float,
                      to_full: np.ndarray) -> np.ndarray:
    """The 3x3 homography from matching-scale photo pixels to reference pixels induced by a
    plane."""
    height = offset - normal @ photo_pose[:3, 3]
    transfer = np.eye(3) + np.outer(photo_pose[:3, 3] - reference_pose[:3, 3], normal) / height
    return (reference.K @ reference_pose[:3, :3].T @ transfer @ photo_pose[:3, :3]
            @ np.linalg.inv(photo.K) @ to_full)


def _apply_homography(homography: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) mapped through a 3x3 homography."""
    mapped = np.column_stack([pixels, np.ones(len(pixels))]) @ homography.T
    return mapped[:, :2] / mapped[:, 2:]


def _brightness_matched(warped: np.ndarray, crop: np.ndarray) -> np.ndarray:
    """The warped reference scaled to the photo crop's mean brightness where it has image:
    Lucas-Kanade assumes equal brightness, and a phone exposes each photo and frame on its
    own (30 % apart on a simulated phone walk cost the tracking 3 dB of wall PSNR)."""
    covered = warped > 0
    if not covered.any():
        return warped
    gain = float(crop[covered].mean()) / max(float(warped[covered].mean()), 1e-6)
    if abs(gain - 1.0) < 0.01:
        return warped
    return np.clip(np.round(warped.astype(np.float32) * gain), 0, 255).astype(warped.dtype)


def corner_planes(photo: Frame, pose: np.ndarray, image: PhotoImage, planes: LayoutPlanes
                  ) -> np.ndarray:
    """The plane each corner of the photo shows (-1 where it sees none)."""
    if not len(image.corners):
        return np.zeros(0, int)
    full = _apply_homography(image.to_full, image.corners)
    points, index = planes.first_hit(pose[:3, 3], world_rays(photo.intrinsics, pose, full))
    return np.where(np.all(np.isfinite(points), axis=1), index, -1)


def tracked_matches(photo: Frame, pose: np.ndarray, image: PhotoImage, labels: np.ndarray,
                    reference: Reference, planes: LayoutPlanes,
                    settings: PoseRefinementSettings) -> Matches | None:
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
        warped = _brightness_matched(warped, crop)
        start = (corners - [left, top]).astype(np.float32)
        options = dict(winSize=(window, window), maxLevel=settings.track_levels,
                       minEigThreshold=settings.track_min_eigenvalue)
        tracked, ok, _ = cv2.calcOpticalFlowPyrLK(crop, warped, start, None, **options)
        back, ok_back, _ = cv2.calcOpticalFlowPyrLK(warped, crop, tracked, None, **options)
        good = (ok.ravel() > 0) & (ok_back.ravel() > 0) & \
            (np.linalg.norm(back - start, axis=1) < settings.track_consistency_px)
        reference_pixels = _apply_homography(homography @ shift, tracked[good].astype(float))
        photo_pixels = _apply_homography(image.to_full, corners[good])
        normals = np.repeat(planes.normals[plane][None], good.sum(), axis=0)
        offsets = np.full(good.sum(), planes.offsets[plane])
        points = on_planes(frame, frame.camera_to_world, reference_pixels, normals, offsets)
        keep = inside_depth_map_and_agreeing(frame, points, settings.depth_agreement_m,
                                             reference.depth)
        found.append((photo_pixels[keep], reference_pixels[keep], normals[keep], offsets[keep]))
    if not found:
        return None
    return Matches(reference, *(np.concatenate(part) for part in zip(*found)))
