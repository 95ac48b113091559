"""planeopt's parameters, in one dataclass."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PlaneOptSettings:
    """Texel size, rounds, the visibility criteria and the limits of the pose steps."""

    texel_m: float = 0.005
    iterations: int = 5
    max_angle_deg: float = 75.0
    margin_px: float = 2.0
    depth_tolerance_m: float = 0.05
    depth_tolerance_ratio: float = 0.03
    #: Texels (of strong colour gradient) each photo's pose is fitted to.
    pose_texels: int = 10000
    pose_steps: int = 4
    #: Huber width of the grey residual (0..1 intensities). The two terms count residuals
    #: in their Huber widths, which so also weigh them against each other.
    huber: float = 0.1
    #: The geometric term: every depth_step_px-th depth pixel (each way) that lies on a plane
    #: pulls the pose by its distance from it, with this Huber width (0 px: no such term).
    depth_step_px: int = 4
    depth_huber_m: float = 0.01
    #: How far one round may move a photo.
    max_translation_m: float = 0.02
    max_rotation_deg: float = 1.0
    padding_texels: int = 2
