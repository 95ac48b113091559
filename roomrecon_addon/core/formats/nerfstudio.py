"""nerfstudio scan folders: `transforms.json` beside the images and optional depth maps.

transforms.json (nerfstudio's data format, which extends instant-ngp's):
    {"camera_model": "OPENCV",
     "fl_x": 500.0, "fl_y": 500.0, "cx": 320.0, "cy": 240.0, "w": 640, "h": 480,
     "depth_unit_scale_factor": 0.001,           # metres per depth unit, optional
     "frames": [{"file_path": "images/frame_0000.png",
                 "transform_matrix": [[r00, r01, r02, tx], ..., [0, 0, 0, 1]],
                 "depth_file_path": "depth/frame_0000.png",    # optional
                 "timestamp": 0.0}]}                           # optional
`transform_matrix` is camera-to-world with an OpenGL camera (+y up, looking along -z); the
world frame is taken as it is. Camera keys may sit at the top level, in a frame (overriding
the top level), or both. `camera_angle_x` (horizontal field of view in radians) stands in
for a missing fl_x; fl_y defaults to fl_x, cx and cy to the image centre, w and h to the
image file's size. A file_path without a suffix names a .png (the NeRF synthetic scenes).
Depth units default to millimetres for 16-bit PNG and metres otherwise. Distortion
coefficients are ignored with a warning; non-perspective camera models are refused.
Frames keep the document's order; a frame without "timestamp" gets its index. Paths are
relative to the folder.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..conventions import opencv_to_opengl_camera, opengl_to_opencv_camera
from ..errors import ScanFormatError
from ..scan import DepthSource, Frame, Intrinsics, Scan, validate_intrinsics, validate_pose
from .depth import depth_encoding_for, write_uint16_png
from .images import check_image_size, image_size
from .jsondoc import load_json, malformed_as_format_error, require
from .layout_file import LAYOUT_FILE, find_layout, write_layout_file

if TYPE_CHECKING:
    from . import ImportOptions

NAME = "nerfstudio"
TRANSFORMS_FILE = "transforms.json"

#: Keys describing the camera, allowed both at the top level and in a frame.
CAMERA_KEYS = ("camera_model", "fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x",
               "k1", "k2", "k3", "k4", "p1", "p2")
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
#: nerfstudio camera models that are pinhole cameras (with distortion we ignore).
PERSPECTIVE_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
#: Metres per depth unit when transforms.json does not say, by depth encoding.
DEFAULT_DEPTH_SCALE = {"uint16_png": 0.001, "npy": 1.0, "float32_raw": 1.0}
#: The depth unit the writer uses (millimetres).
WRITE_DEPTH_SCALE = 0.001


def detect(path: Path) -> str | None:
    """This format when `path` is a folder holding transforms.json."""
    return NAME if path.is_dir() and (path / TRANSFORMS_FILE).is_file() else None


def read(folder: Path, options: ImportOptions) -> Scan:
    """Read transforms.json and the images and depth maps it lists."""
    transforms = folder / TRANSFORMS_FILE
    document = load_json(transforms)
    with malformed_as_format_error(transforms, "transforms"):
        entries = require(document, "frames", transforms, list)
        if not entries:
            raise ScanFormatError(transforms, "lists no frames")
        depth_scale = _depth_scale(document, transforms)
        frames, distorted = [], False
        for index, entry in enumerate(entries):
            camera = _camera(document, entry, index, transforms)
            frames.append(_read_frame(entry, camera, index, folder, transforms, depth_scale))
            distorted = distorted or _has_distortion(camera, transforms)
    scan = Scan(root=folder, format=NAME, frames=frames)
    if distorted:
        scan.warnings.append(f"{transforms}: lens distortion coefficients are ignored; "
                             "the images are treated as undistorted pinhole images")
    scan.layout, layout_warnings = find_layout(folder, options)
    scan.warnings.extend(layout_warnings)
    return scan


def _camera(document: dict, entry, index: int, source: Path) -> dict:
    """The camera keys that apply to one frame: the top level's, overridden by the frame's."""
    if not isinstance(entry, dict):
        raise ScanFormatError(source, f"frame {index} is not a JSON object")
    camera = {key: value for part in (document, entry)
              for key, value in part.items() if key in CAMERA_KEYS}
    model = camera.get("camera_model", "OPENCV")
    if model not in PERSPECTIVE_MODELS:
        raise ScanFormatError(source, f"frame {index}: camera_model {model!r} is not a "
                                      f"perspective camera (expected one of "
                                      f"{', '.join(PERSPECTIVE_MODELS)})")
    return camera


def _has_distortion(camera: dict, source: Path) -> bool:
    """Whether the camera has a nonzero lens distortion coefficient (which we ignore)."""
    return any(_number(camera, key, source) != 0 for key in DISTORTION_KEYS if key in camera)


def _read_frame(entry: dict, camera: dict, index: int, folder: Path, source: Path,
                depth_scale: float | None) -> Frame:
    """One frame: its image, camera, pose, timestamp and optional depth map."""
    where = f"{source} (frame {index})"
    image_path = _image_path(folder, require(entry, "file_path", source, str), index)
    intrinsics = validate_intrinsics(_intrinsics(camera, image_path, source), where)
    check_image_size(image_path, intrinsics.width, intrinsics.height)
    pose = validate_pose(require(entry, "transform_matrix", source, list), where)
    frame = Frame(name=image_path.stem, image_path=image_path, intrinsics=intrinsics,
                  camera_to_world=opengl_to_opencv_camera(pose),
                  timestamp=_timestamp(entry, index, source))
    if "depth_file_path" in entry:
        depth_path = _existing_file(folder / require(entry, "depth_file_path", source, str),
                                    f"depth file of frame {index}")
        frame.depth = _depth_source(depth_path, depth_scale, frame.image_size)
    return frame


def _is_file(path: Path) -> bool:
    """Whether `path` is a file; a path the system cannot look up is a ScanFormatError."""
    try:
        return path.is_file()
    except OSError as exc:
        raise ScanFormatError(path, f"path cannot be looked up ({exc.strerror})") from None


def _existing_file(path: Path, what: str) -> Path:
    """`path` if it is a file, else a ScanFormatError naming it."""
    if not _is_file(path):
        raise ScanFormatError(path, f"{what} named in {TRANSFORMS_FILE} is missing")
    return path


def _image_path(folder: Path, relative: str, index: int) -> Path:
    """The image of a frame; a suffix-less path names a .png, as in the NeRF synthetic data."""
    path = folder / relative
    if not path.suffix and not _is_file(path) and _is_file(path.with_suffix(".png")):
        path = path.with_suffix(".png")
    return _existing_file(path, f"image of frame {index}")


def _number(mapping: dict, key: str, source: Path) -> float:
    """mapping[key] as a float (JSON int or float)."""
    return float(require(mapping, key, source, float))


def _whole_number(mapping: dict, key: str, source: Path) -> int:
    """mapping[key] as an int; a float is accepted when it is whole (some tools write 640.0)."""
    value = _number(mapping, key, source)
    if not value.is_integer():
        raise ScanFormatError(source, f"{key!r} must be a whole number, got {value}")
    return int(value)


def _intrinsics(camera: dict, image_path: Path, source: Path) -> Intrinsics:
    """The pinhole camera of a frame, with nerfstudio's defaults filled in."""
    if "w" in camera and "h" in camera:
        width, height = _whole_number(camera, "w", source), _whole_number(camera, "h", source)
    else:
        width, height = image_size(image_path)
    if "fl_x" in camera:
        fx = _number(camera, "fl_x", source)
    elif "camera_angle_x" in camera:
        fx = _focal_from_angle(_number(camera, "camera_angle_x", source), width, source)
    else:
        raise ScanFormatError(source, "the camera needs 'fl_x' or 'camera_angle_x'")
    fy = _number(camera, "fl_y", source) if "fl_y" in camera else fx
    cx = _number(camera, "cx", source) if "cx" in camera else width / 2
    cy = _number(camera, "cy", source) if "cy" in camera else height / 2
    return Intrinsics(fx, fy, cx, cy, width, height)


def _focal_from_angle(angle: float, width: int, source: Path) -> float:
    """The focal length in pixels of a horizontal field of view in radians."""
    if not 0 < angle < math.pi:
        raise ScanFormatError(source, f"camera_angle_x must lie between 0 and pi, got {angle}")
    return 0.5 * width / math.tan(0.5 * angle)


def _timestamp(entry: dict, index: int, source: Path) -> float:
    """The frame's "timestamp" when given, else its index."""
    if "timestamp" not in entry:
        return float(index)
    value = _number(entry, "timestamp", source)
    if not math.isfinite(value):
        raise ScanFormatError(source, f"frame {index}: timestamp is not finite")
    return value


def _depth_scale(document: dict, source: Path) -> float | None:
    """The document's depth_unit_scale_factor, or None to use the encoding's default."""
    if "depth_unit_scale_factor" not in document:
        return None
    scale = _number(document, "depth_unit_scale_factor", source)
    if not (math.isfinite(scale) and scale > 0):
        raise ScanFormatError(source, f"depth_unit_scale_factor must be positive, got {scale}")
    return scale


def _depth_source(path: Path, scale: float | None, colour_size: tuple[int, int]) -> DepthSource:
    """Where a frame's depth lives, its size read from the file's header."""
    encoding = depth_encoding_for(path)
    width, height = _depth_size(path, encoding, colour_size)
    return DepthSource(path, encoding, width, height,
                       DEFAULT_DEPTH_SCALE[encoding] if scale is None else scale)


def _depth_size(path: Path, encoding: str, colour_size: tuple[int, int]) -> tuple[int, int]:
    """(width, height) of a depth file without decoding it; raw floats must match the image."""
    if encoding == "uint16_png":
        return image_size(path)
    if encoding == "npy":
        return _npy_size(path)
    width, height = colour_size
    if path.stat().st_size != 4 * width * height:
        raise ScanFormatError(path, f"raw float32 depth must have the image's size "
                                    f"{width}x{height} ({4 * width * height} bytes)")
    return width, height


def _npy_size(path: Path) -> tuple[int, int]:
    """(width, height) of a 2-D .npy array, from its header only."""
    try:
        shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
    except (ValueError, OSError) as exc:
        raise ScanFormatError(path, f"depth is not a readable .npy array ({exc})") from None
    if len(shape) != 2:
        raise ScanFormatError(path, f"depth array must be 2-D, got shape {shape}")
    return shape[1], shape[0]


def write(scan: Scan, folder: Path) -> Path:
    """Export a scan as a nerfstudio folder: images copied, depth as 16-bit PNG in mm."""
    if not scan.frames:
        raise ValueError("a nerfstudio scan needs at least one frame")
    names = [frame.name for frame in scan.frames]
    if len(set(names)) != len(names):
        raise ValueError("frame names must be unique: they name the exported files")
    folder.mkdir(parents=True, exist_ok=True)
    document: dict = {"camera_model": "OPENCV"}
    entries = [_write_frame(frame, folder) for frame in scan.frames]
    cameras = [_camera_document(frame.intrinsics) for frame in scan.frames]
    if all(camera == cameras[0] for camera in cameras):
        document.update(cameras[0])
    else:
        for entry, camera in zip(entries, cameras):
            entry.update(camera)
    if any(frame.depth is not None for frame in scan.frames):
        document["depth_unit_scale_factor"] = WRITE_DEPTH_SCALE
    document["frames"] = entries
    if scan.layout is not None:
        write_layout_file(scan.layout, folder / LAYOUT_FILE)
    path = folder / TRANSFORMS_FILE
    path.write_text(json.dumps(document, indent=1))
    return path


def registration_document(frames: list[Frame], sources: list[str]) -> dict:
    """A transforms.json document of frames where they lie (absolute image paths, nothing
    copied): the texture photos' refined poses and intrinsics, for other tools to reuse the
    registration. `sources` says per frame what it is ("photo" or "scan frame")."""
    entries = []
    for frame, source in zip(frames, sources):
        entry = {"file_path": str(Path(frame.image_path).resolve()),
                 "transform_matrix": opencv_to_opengl_camera(frame.camera_to_world).tolist(),
                 "timestamp": float(frame.timestamp), "name": frame.name, "source": source}
        entry.update(_camera_document(frame.intrinsics))
        entries.append(entry)
    return {"camera_model": "OPENCV", "frames": entries}


def _camera_document(k: Intrinsics) -> dict:
    """The transforms.json camera keys of a pinhole camera."""
    return {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height}


def _write_frame(frame: Frame, folder: Path) -> dict:
    """Copy a frame's files into `folder` and return its transforms.json entry."""
    image = folder / "images" / f"{frame.name}{frame.image_path.suffix.lower()}"
    image.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(frame.image_path, image)
    entry = {"file_path": image.relative_to(folder).as_posix(),
             "transform_matrix": opencv_to_opengl_camera(frame.camera_to_world).tolist(),
             "timestamp": float(frame.timestamp)}
    if frame.depth is not None:
        _check_depth_camera(frame)
        depth = folder / "depth" / f"{frame.name}.png"
        write_uint16_png(depth, frame.load_depth(), WRITE_DEPTH_SCALE)
        entry["depth_file_path"] = depth.relative_to(folder).as_posix()
    return entry


def _check_depth_camera(frame: Frame) -> None:
    """Refuse a depth camera that is not the colour camera rescaled: nerfstudio cannot say so."""
    if not frame.has_rescaled_depth_camera():
        raise ValueError(f"frame {frame.name}: nerfstudio cannot store a depth camera other "
                         "than the colour camera rescaled to the depth map's size")
