"""How a phone captures the room: frame timing, motion blur, pose drift and LiDAR depth.

The images are rendered from the true poses; scan.json gets the true poses plus an
accumulated drift, as visual-inertial tracking reports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import camera_rays, project
from ..layout_geometry import distance_to_outline, point_in_polygon
from ..pipeline.lazy_import import lazy_module
from ..scan import Intrinsics
from .geometry import RoomGeometry
from .trajectory import Walk

cv2 = lazy_module("cv2", "opencv-python-headless")


#: Below this image motion (px) during the exposure a frame counts as sharp.
MIN_BLUR_PX = 0.5


@dataclass
class CaptureSettings:
    """The simulated phone and the walk. Defaults: a 640x480 scan of 120 keyframes."""

    frames: int = 120
    width: int = 640
    height: int = 480
    horizontal_fov_deg: float = 64.0
    depth_width: int = 256
    depth_height: int = 192
    duration_s: float = 60.0
    exposure_s: float = 0.03
    drift_translation_m: float = 0.02
    drift_rotation_deg: float = 0.5
    depth_noise_m: float = 0.004
    depth_noise_per_m2: float = 0.002
    depth_max_m: float = 5.0
    depth_hole_fraction: float = 0.02
    intrinsics_jitter: float = 0.001
    #: Video keyframes are softer than still photos (demosaicing, noise reduction and
    #: compression in the phone's video pipeline): a Gaussian PSF of this sigma (px).
    video_softening_px: float = 1.0
    #: Keyframe files: "png" (lossless), or "jpg" as a phone writes them (the real iPhone
    #: capture's keyframes are JPEG), at JPEG_QUALITY.
    image_format: str = "png"
    #: Auto-exposure: each keyframe's gain varies within +-this share of 1, slowly along the
    #: walk as a phone's does (0: one exposure for the whole scan).
    exposure_variation: float = 0.0
    #: Auto white balance: each channel's gain varies within +-this share, more slowly.
    white_balance_variation: float = 0.0

    def __post_init__(self) -> None:
        _check_image_format(self.image_format)


#: A phone's auto-exposure and white balance over a walk, for the benchmarks' phone-like
#: rooms: gains within +-30 % and channels within +-4 %.
PHONE_EXPOSURE = {"exposure_variation": 0.3, "white_balance_variation": 0.04}


def auto_exposure(times: np.ndarray, duration: float, exposure_variation: float,
                  white_balance_variation: float, rng: np.random.Generator) -> np.ndarray:
    """Per keyframe time, the RGB gain (N, 3) of a slowly drifting auto-exposure and white
    balance: smooth curves of one to three cycles over the walk that swing, in logarithm,
    evenly about the right exposure (a phone meters towards it), up to 1 + the variation."""
    phase = 2 * np.pi * np.asarray(times, float) / max(duration, 1e-9)

    def drift(cycles: tuple[float, ...]) -> np.ndarray:
        curve = sum(rng.uniform(0.5, 1.0) * np.sin(c * phase + rng.uniform(0, 2 * np.pi))
                    for c in cycles)
        curve = curve - curve.mean()
        return curve / max(np.abs(curve).max(), 1e-12)

    exposure = (1.0 + exposure_variation) ** drift((1.0, 2.0, 3.0))
    balance = np.column_stack([(1.0 + white_balance_variation) ** drift((1.0, 1.5))
                               for _ in range(3)])
    return exposure[:, None] * balance


def photo_gain(exposure_variation: float, white_balance_variation: float,
               rng: np.random.Generator) -> np.ndarray:
    """One photo's RGB gain, its own exposure and white balance: log-uniform within
    1 + the variations either way."""
    if exposure_variation == 0.0 and white_balance_variation == 0.0:
        return np.ones(3)
    return ((1.0 + exposure_variation) ** rng.uniform(-1, 1)
            * (1.0 + white_balance_variation) ** rng.uniform(-1, 1, 3))


def apply_gain(image: np.ndarray, gain_rgb: np.ndarray) -> np.ndarray:
    """An 8-bit BGR image (as OpenCV reads it) taken with an RGB gain, clipped like a sensor."""
    scaled = image.astype(np.float32) * np.asarray(gain_rgb, np.float32)[::-1]
    return np.clip(np.round(scaled), 0, 255).astype(np.uint8)


#: The quality simulated JPEG keyframes and photos are written at.
JPEG_QUALITY = 95
IMAGE_FORMATS = ("png", "jpg")


def _check_image_format(image_format: str) -> None:
    """Refuse an image file format the simulator does not write."""
    if image_format not in IMAGE_FORMATS:
        raise ValueError(f"image_format must be one of {', '.join(IMAGE_FORMATS)}, not "
                         f"{image_format!r}")


@dataclass
class RecaptureSettings:
    """Photos taken at a capture plan's positions: sharp, portrait, slightly misplaced."""

    width: int = 1440
    height: int = 1920
    placement_m: float = 0.05
    placement_deg: float = 2.0
    pose_error_m: float = 0.01
    pose_error_deg: float = 0.2
    #: Each photo's own exposure: an RGB gain drawn within these ranges (as the scan's
    #: auto-exposure and white balance); None: the scan's own ranges.
    exposure_variation: float | None = None
    white_balance_variation: float | None = None
    #: Photos taken off the plan, as a user following another app's plan (or none) does:
    #: each camera stands this far from its planned position, sideways along what it looks
    #: at (alternating sides, staying inside the room), and is turned this much back
    #: towards it (about the vertical).
    off_plan_m: float = 0.0
    off_plan_deg: float = 0.0
    depth_width: int = 192
    depth_height: int = 256
    #: Photo files: "png", or "jpg" as a phone's camera writes them (at JPEG_QUALITY); None:
    #: as the scan's keyframes, so a lossless simulation stays lossless and a phone-like one
    #: is JPEG throughout.
    image_format: str | None = None

    def __post_init__(self) -> None:
        if self.image_format is not None:
            _check_image_format(self.image_format)


@dataclass
class SimulatedFrame:
    """One keyframe: when, where it really was, what the tracker said, and its blur."""

    name: str
    timestamp: float
    intrinsics: Intrinsics
    true_pose: np.ndarray
    reported_pose: np.ndarray
    blur_px: np.ndarray = field(default_factory=lambda: np.zeros(2))


def base_intrinsics(width: int, height: int, horizontal_fov_deg: float) -> Intrinsics:
    """A centred pinhole camera with square pixels and the given horizontal field of view."""
    fx = width / 2 / np.tan(np.radians(horizontal_fov_deg) / 2)
    return Intrinsics(fx, fx, width / 2 - 0.5, height / 2 - 0.5, width, height)


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def perturb_pose(pose: np.ndarray, translation: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
    """Move a camera's centre by `translation` and turn it about its centre (world axes)."""
    angle = np.linalg.norm(rotation_vector)
    turned = pose.copy()
    if angle > 0:
        turned[:3, :3] = rotation_about(rotation_vector, angle) @ pose[:3, :3]
    turned[:3, 3] = pose[:3, 3] + translation
    return turned


def off_plan_pose(pose: np.ndarray, outline: np.ndarray, side: int, metres: float,
                  degrees: float, clearance_m: float = 0.3) -> np.ndarray:
    """A planned camera (camera-to-world, OpenCV axes) moved `metres` sideways (along its
    horizontal image axis, towards `side` +-1 first) and turned `degrees` back towards where it
    looked, about the vertical; the side that keeps the camera inside the room `outline`
    ((N, 2), by `clearance_m`) is taken, and the move is shortened when neither does."""
    right = pose[:3, 0] * np.array([1.0, 1.0, 0.0])
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-6 else \
        np.array([1.0, 0.0, 0.0])
    for length in metres * 0.5 ** np.arange(6):
        for sign in (side, -side):
            centre = pose[:3, 3] + sign * length * right
            spot = centre[None, :2]
            if point_in_polygon(spot, outline)[0] and \
                    distance_to_outline(spot, outline)[0] >= clearance_m:
                # Moved to the right (+x of the image), the camera turns left to look back.
                return perturb_pose(pose, centre - pose[:3, 3],
                                    np.array([0.0, 0.0, sign * np.radians(degrees)]))
    return pose.copy()


def accumulated_drift(count: int, rng: np.random.Generator, translation_m: float,
                      rotation_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Random-walk drift per frame, starting at zero and reaching exactly the given maxima."""
    def walk(scale: float) -> np.ndarray:
        steps = rng.normal(size=(count, 3))
        steps[0] = 0.0
        path = np.cumsum(steps, axis=0)
        peak = np.linalg.norm(path, axis=1).max()
        return path * (scale / peak) if peak > 0 else path

    return walk(translation_m), walk(np.radians(rotation_deg))


def sample_frames(walk: Walk, geometry: RoomGeometry, settings: CaptureSettings,
                  rng: np.random.Generator) -> list[SimulatedFrame]:
    """Keyframes at even times along the walk, with blur from the motion during exposure."""
    times = np.linspace(0.0, walk.times[-1], settings.frames)
    base = base_intrinsics(settings.width, settings.height, settings.horizontal_fov_deg)
    drift_t, drift_r = accumulated_drift(settings.frames, rng, settings.drift_translation_m,
                                         settings.drift_rotation_deg)
    frames = []
    for index, time in enumerate(times):
        scale = 1.0 + settings.intrinsics_jitter * rng.uniform(-1, 1)
        k = Intrinsics(base.fx * scale, base.fy * scale, base.cx, base.cy, base.width, base.height)
        pose = walk.pose(time)
        frames.append(SimulatedFrame(
            f"frame_{index:04d}", float(time), k, pose,
            perturb_pose(pose, drift_t[index], drift_r[index]),
            blur_vector(walk, geometry, k, time, settings.exposure_s)))
    return frames


def pixel_rays(k: Intrinsics, pose: np.ndarray, columns, rows
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World ray origins (N, 3) and unit directions (N, 3) through the pixel centres at
    `columns` and `rows` (any one shape, N in all); also the z per unit t (N,)."""
    pixels = np.stack([np.asarray(columns, float), np.asarray(rows, float)], axis=-1)
    camera = camera_rays(k, pixels).reshape(-1, 3)
    lengths = np.linalg.norm(camera, axis=1)
    directions = (camera / lengths[:, None]) @ pose[:3, :3].T
    return np.broadcast_to(pose[:3, 3], directions.shape), directions, 1.0 / lengths


def blur_vector(walk: Walk, geometry: RoomGeometry, k: Intrinsics, time: float,
                exposure: float) -> np.ndarray:
    """Image motion (px) of the scene point at the image centre during the exposure."""
    pose = walk.pose(time)
    origins, directions, _ = pixel_rays(k, pose, [k.cx], [k.cy])
    t, _ = geometry.cast(origins, directions)
    if not np.isfinite(t[0]):
        return np.zeros(2)
    point = origins + directions * t[0]
    before, _ = project(k, walk.pose(max(0.0, time - exposure / 2)), point)
    after, _ = project(k, walk.pose(min(walk.times[-1], time + exposure / 2)), point)
    return (after - before)[0]


def motion_kernel(blur_px: np.ndarray) -> np.ndarray:
    """A normalised linear motion-blur kernel along `blur_px`, splatted bilinearly."""
    length = float(np.linalg.norm(blur_px))
    radius = int(np.ceil(length / 2)) + 1
    kernel = np.zeros((2 * radius + 1, 2 * radius + 1), np.float64)
    for s in np.linspace(-0.5, 0.5, max(2, int(np.ceil(length * 8)))):
        x, y = radius + s * blur_px[0], radius + s * blur_px[1]
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        kernel[y0, x0] += (1 - fx) * (1 - fy)
        kernel[y0, x0 + 1] += fx * (1 - fy)
        kernel[y0 + 1, x0] += (1 - fx) * fy
        kernel[y0 + 1, x0 + 1] += fx * fy
    return (kernel / kernel.sum()).astype(np.float32)


def soften(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """The video pipeline's softening: a Gaussian PSF (nothing when sigma is 0)."""
    if sigma_px <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)


def motion_blur(image: np.ndarray, blur_px: np.ndarray) -> np.ndarray:
    """Average the image along the blur vector; sub-pixel motion leaves it untouched."""
    if float(np.linalg.norm(blur_px)) < MIN_BLUR_PX:
        return image
    blurred = cv2.filter2D(image.astype(np.float32), -1, motion_kernel(blur_px),
                           borderType=cv2.BORDER_REFLECT)
    return np.clip(np.round(blurred), 0, 255).astype(image.dtype)


def lidar_depth(geometry: RoomGeometry, k: Intrinsics, pose: np.ndarray, settings: CaptureSettings,
                rng: np.random.Generator) -> np.ndarray:
    """A phone-like depth map: exact depth plus range-dependent noise, holes and a range cut."""
    depth_k = k.scaled_to(settings.depth_width, settings.depth_height)
    rows, columns = np.mgrid[0:settings.depth_height, 0:settings.depth_width]
    origins, directions, z_per_t = pixel_rays(depth_k, pose, columns, rows)
    t, ids = geometry.cast(origins, directions)
    depth = (t * z_per_t).reshape(rows.shape)
    noise = settings.depth_noise_m + settings.depth_noise_per_m2 * depth ** 2
    depth = depth + rng.normal(size=depth.shape) * np.where(np.isfinite(depth), noise, 0)
    holes = rng.random(depth.shape) < settings.depth_hole_fraction
    blobs = cv2.dilate((rng.random(depth.shape) < settings.depth_hole_fraction / 20)
                       .astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    invalid = ~np.isfinite(depth) | (depth > settings.depth_max_m) | holes | blobs
    depth[invalid] = 0.0
    return depth.astype(np.float32)
