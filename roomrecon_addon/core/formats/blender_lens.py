"""Pinhole intrinsics <-> Blender camera settings (lens, sensor, shift), without bpy.

Blender's camera looks along its -Z with +Y up, the OpenGL convention; the pose side of
that is conventions.opencv_to_opengl_camera. This module does the lens side: a Blender
camera rendering at `width` x `height` whose pixels match OpenCV's K, where a pixel's centre
has integer coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..scan import Intrinsics

SENSOR_SIZE_MM = 36.0


@dataclass(frozen=True)
class BlenderCameraSettings:
    """The values to set on a bpy.types.Camera and the scene's render settings."""

    lens: float
    sensor_fit: str
    sensor_width: float
    sensor_height: float
    shift_x: float
    shift_y: float
    resolution_x: int
    resolution_y: int
    pixel_aspect_x: float
    pixel_aspect_y: float


def blender_camera_settings(k: Intrinsics) -> BlenderCameraSettings:
    """Blender camera settings that reproduce intrinsics `k` (fx != fy via pixel aspect)."""
    horizontal = k.width >= k.height
    larger = max(k.width, k.height)
    focal = k.fx if horizontal else k.fy
    lens = focal * SENSOR_SIZE_MM / larger
    aspect_x, aspect_y = (1.0, k.fx / k.fy) if horizontal else (k.fy / k.fx, 1.0)
    shift_x = (k.cx - k.width / 2 + 0.5) / larger
    shift_y = (k.height / 2 - 0.5 - k.cy) / larger
    return BlenderCameraSettings(lens, "HORIZONTAL" if horizontal else "VERTICAL",
                                 SENSOR_SIZE_MM, SENSOR_SIZE_MM, shift_x, shift_y,
                                 k.width, k.height, aspect_x, aspect_y)


def intrinsics_from_blender(settings: BlenderCameraSettings) -> Intrinsics:
    """The inverse of blender_camera_settings, for round-trip checks and camera export."""
    width, height = settings.resolution_x, settings.resolution_y
    larger = max(width, height)
    focal = settings.lens * larger / SENSOR_SIZE_MM
    if settings.sensor_fit == "HORIZONTAL":
        fx, fy = focal, focal * settings.pixel_aspect_x / settings.pixel_aspect_y
    else:
        fx, fy = focal * settings.pixel_aspect_y / settings.pixel_aspect_x, focal
    cx = settings.shift_x * larger + width / 2 - 0.5
    cy = height / 2 - 0.5 - settings.shift_y * larger
    return Intrinsics(fx, fy, cx, cy, width, height)
