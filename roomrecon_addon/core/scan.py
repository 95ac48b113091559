"""The scan: colour frames with depth, intrinsics and OpenCV camera-to-world poses.

Every importer converts into these types; everything downstream reads only these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import ScanFormatError

if TYPE_CHECKING:
    from .layout import Layout

#: How far a rotation block may be from orthonormal and still count as rigid.
RIGID_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels of one image of `width` x `height` pixels.

    OpenCV's pixel convention: pixel (u, v) has its centre at integer coordinates, so the
    top-left pixel's centre is (0, 0) and the image spans -0.5 .. width - 0.5.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled_to(self, width: int, height: int) -> "Intrinsics":
        """The same camera seen at another resolution (for example the depth map's)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, width, height)


@dataclass(frozen=True)
class DepthSource:
    """Where a frame's depth map lives and how to decode it into metres.

    `encoding` is one of: "float32_raw" (little-endian float32, row-major), "uint16_png"
    (integer units times `scale` metres), "uint16_png_max_invalid" (the same, with 65535
    meaning no depth, as in 7-Scenes), "npy" (float array in units times `scale`).
    """

    path: Path
    encoding: str
    width: int
    height: int
    scale: float = 1.0

    def load(self) -> np.ndarray:
        """Read the depth map as float32 metres; missing depth (NaN, inf, 0) becomes 0."""
        from .formats.depth import read_depth

        return read_depth(self)


@dataclass
class Frame:
    """One colour image of the scan, its camera and optionally its depth map."""

    name: str
    image_path: Path
    intrinsics: Intrinsics
    camera_to_world: np.ndarray
    timestamp: float
    depth: DepthSource | None = None
    depth_intrinsics: Intrinsics | None = None
    #: The focal length's relative uncertainty (one sigma): 0 for calibrated cameras (a
    #: scan's), more for photos localised with EXIF's or an estimated focal length, whose
    #: pose refinement then solves the focal length too.
    focal_uncertainty: float = 0.0
    #: Photos with the same non-empty camera id were taken by one camera at one zoom (the
    #: same EXIF focal length and image size): pose refinement gives them one focal length.
    camera_id: str = ""

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the colour image in pixels."""
        return self.intrinsics.width, self.intrinsics.height

    @property
    def K(self) -> np.ndarray:
        """The colour image's 3x3 camera matrix."""
        return self.intrinsics.matrix

    @property
    def camera_center(self) -> np.ndarray:
        """The camera's position in world coordinates."""
        return self.camera_to_world[:3, 3].copy()

    @property
    def view_direction(self) -> np.ndarray:
        """The unit vector the camera looks along (its +z axis, OpenCV convention)."""
        return self.camera_to_world[:3, 2].copy()

    def view_key(self) -> tuple[str, str, bytes]:
        """What makes one view, for work done once per view: the frame's name, its image and
        its pose (a refined frame is another view of the same image)."""
        return self.name, str(self.image_path), self.camera_to_world.tobytes()

    def depth_camera(self) -> Intrinsics:
        """Intrinsics of the depth map: given explicitly, else the colour camera rescaled."""
        if self.depth is None:
            raise ValueError(f"frame {self.name} has no depth map")
        if self.depth_intrinsics is not None:
            return self.depth_intrinsics
        return self.intrinsics.scaled_to(self.depth.width, self.depth.height)

    def has_rescaled_depth_camera(self) -> bool:
        """Whether the depth camera is the colour camera rescaled (the only kind most formats store)."""
        expected = self.intrinsics.scaled_to(self.depth.width, self.depth.height)
        given = self.depth_camera()
        return bool(np.allclose([given.fx, given.fy, given.cx, given.cy],
                                [expected.fx, expected.fy, expected.cx, expected.cy], rtol=1e-9))

    def load_depth(self) -> np.ndarray:
        """The depth map in metres along the camera's +z; 0 where there is none."""
        if self.depth is None:
            raise ValueError(f"frame {self.name} has no depth map")
        return self.depth.load()


@dataclass
class Scan:
    """An indoor capture: frames in one world frame, an optional mesh and an optional layout."""

    root: Path
    format: str
    frames: list[Frame] = field(default_factory=list)
    layout: "Layout | None" = None
    mesh_path: Path | None = None
    warnings: list[str] = field(default_factory=list)
    #: The mesh file is in ARKit's +Y-up world (ARKit exports) rather than Blender's.
    mesh_y_up: bool = False

    def k_average(self) -> Intrinsics:
        """K_average of the paper: the mean fx, fy, cx, cy over the scan's frames."""
        return k_average(self.frames)


def k_average(frames: list[Frame]) -> Intrinsics:
    """Average the intrinsics of `frames` (the paper's K_average).

    Frames of different sizes are first rescaled to the most common size, so a mixed set
    (for example portrait recaptures beside landscape frames) still gives one camera.
    """
    if not frames:
        raise ValueError("K_average needs at least one frame")
    sizes = [f.image_size for f in frames]
    width, height = max(set(sizes), key=sizes.count)
    scaled = [f.intrinsics.scaled_to(width, height) for f in frames]
    fx, fy, cx, cy = np.mean([[k.fx, k.fy, k.cx, k.cy] for k in scaled], axis=0)
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), width, height)


def validate_pose(matrix, source: str | Path) -> np.ndarray:
    """Check that `matrix` is a finite rigid 4x4 transform and return it as float64.

    Raises ScanFormatError naming `source` when the shape is wrong, a value is not finite,
    the rotation is not orthonormal with determinant +1, or the last row is not (0, 0, 0, 1).
    """
    try:
        pose = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ScanFormatError(source, f"pose is not a numeric matrix ({exc})") from None
    if pose.shape != (4, 4):
        raise ScanFormatError(source, f"pose must be a 4x4 matrix, got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ScanFormatError(source, "pose holds non-finite values (NaN or inf)")
    rotation = pose[:3, :3]
    orthonormal_error = np.abs(rotation.T @ rotation - np.eye(3)).max()
    if orthonormal_error > RIGID_TOLERANCE or np.linalg.det(rotation) < 0:
        raise ScanFormatError(
            source, f"pose is not rigid (rotation off orthonormal by {orthonormal_error:.3g}, "
            f"determinant {np.linalg.det(rotation):.3g})")
    if np.abs(pose[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOLERANCE:
        raise ScanFormatError(source, f"pose's last row must be 0 0 0 1, got {pose[3].tolist()}")
    return pose


def validate_intrinsics(intrinsics: Intrinsics, source: str | Path) -> Intrinsics:
    """Check that focal lengths and image size are positive and finite."""
    values = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy]
    if not all(np.isfinite(v) for v in values) or intrinsics.fx <= 0 or intrinsics.fy <= 0:
        raise ScanFormatError(source, f"invalid intrinsics {values}")
    if intrinsics.width <= 0 or intrinsics.height <= 0:
        raise ScanFormatError(
            source, f"invalid image size {intrinsics.width}x{intrinsics.height}")
    return intrinsics
