"""Plane2Image (paper 3.7) without a renderer: the orthographic camera and the bake quad that
show a plane's image pixel for pixel, the plane's semantic label, and the renders' colours.

The camera sits at the image centre plus `normal * distance` and looks along -normal with
`frame.up` up; its orthographic width is the image's width in metres, so the centre of
render pixel (c, r) is `PlaneFrame.pixel_to_world(c, r)`. The bake quad spans the image's
outer pixel edges with UVs [0, 1]^2, so a bake samples each pixel at that same point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RoomReconError
from ..export.plane_geometry import plane_uvs
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame, wall_plane_name

#: How far in front of its plane the camera stands (metres); it sees only what lies
#: within CLIP_MARGIN of the plane.
CAMERA_DISTANCE = 1.0
CLIP_MARGIN = 0.5


@dataclass(frozen=True)
class OrthographicView:
    """An orthographic camera (OpenCV convention) whose render is a plane's image."""

    camera_to_world: np.ndarray
    ortho_scale: float
    resolution: tuple[int, int]
    clip_start: float
    clip_end: float


def orthographic_view(frame: PlaneFrame, pixels_per_metre: float = PIXELS_PER_METRE,
                      distance: float = CAMERA_DISTANCE) -> OrthographicView:
    """The camera that renders `frame`'s image: pixel centres on the plane's pixel centres."""
    width, height = frame.image_size(pixels_per_metre)
    image_centre = frame.pixel_to_world((width - 1) / 2, (height - 1) / 2, pixels_per_metre)
    camera_to_world = np.eye(4)
    camera_to_world[:3, :3] = np.column_stack([frame.right, -frame.up, -frame.normal])
    camera_to_world[:3, 3] = image_centre + frame.normal * distance
    return OrthographicView(camera_to_world, width / pixels_per_metre, (width, height),
                            distance - CLIP_MARGIN, distance + CLIP_MARGIN)


def bake_quad(frame: PlaneFrame, pixels_per_metre: float = PIXELS_PER_METRE
              ) -> tuple[np.ndarray, np.ndarray]:
    """The image's outer corners on the plane (top-left, bottom-left, bottom-right,
    top-right: facing along the normal) and their UVs, (0, 1), (0, 0), (1, 0), (1, 1)."""
    width, height = frame.image_size(pixels_per_metre)
    columns = np.array([-0.5, -0.5, width - 0.5, width - 0.5])
    rows = np.array([-0.5, height - 0.5, height - 0.5, -0.5])
    corners = frame.pixel_to_world(columns, rows, pixels_per_metre)
    return corners, plane_uvs(frame, corners, (width, height), pixels_per_metre)


def plane_labels(frames: list[PlaneFrame]) -> dict[str, int]:
    """The rr_semantic label of each plane: wall i = i, floor = N, ceiling = N + 1.

    `frames` must be a whole layout's, in `layout_plane_frames` order.
    """
    names = [frame.name for frame in frames]
    expected = [wall_plane_name(i) for i in range(len(frames) - 2)] + ["floor", "ceiling"]
    if names != expected:
        raise RoomReconError(f"Plane2Image needs every plane of the layout (walls, floor, "
                             f"ceiling) in order, got {', '.join(names) or 'none'}")
    return {name: label for label, name in enumerate(names)}


def srgb_from_linear(linear: np.ndarray) -> np.ndarray:
    """Scene-linear colour to sRGB 0..1 (the Standard view transform), clipped to 0..1."""
    linear = np.minimum(np.maximum(np.asarray(linear, np.float32), 0.0), 1.0)
    srgb = np.power(linear, np.float32(1 / 2.4))
    srgb *= np.float32(1.055)
    srgb -= np.float32(0.055)
    dark = linear <= np.float32(0.0031308)
    srgb[dark] = linear[dark] * np.float32(12.92)
    return srgb
