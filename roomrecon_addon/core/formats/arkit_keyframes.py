"""ARKit keyframe exports (as from RoomScanAlpha): metadata.json, poses/, images/, depth/.

- metadata.json: `camera_intrinsics` {fx, fy, cx, cy} at `image_resolution`, `keyframes`
  and `corner_annotation` (a dict, or a string holding a Python-literal dict) whose
  `corners_xz` are room corners in ARKit's floor plane and `corners_y` ceiling heights.
- poses/<frame>.json: `camera_transform`, 16 floats of a column-major simd_float4x4 mapping
  the ARKit camera (+y up, looking along -z) to ARKit's world (+y up); image and depth sizes.
- depth/<frame>.depth: little-endian float32 metres; NaN or 0 means no depth.
The floor height is not stored: it is estimated from the depth maps.
"""

from __future__ import annotations

import ast
import json
import shutil
from pathlib import Path

import numpy as np

from .. import conventions
from ..errors import ScanFormatError
from ..layout import Layout, layout_from_corners
from ..scan import DepthSource, Frame, Intrinsics, Scan, validate_intrinsics, validate_pose
from .floor_estimation import estimate_floor_height
from .images import check_image_size, is_jpeg
from .jsondoc import load_json, malformed_as_format_error, require

NAME = "arkit-keyframes"
METADATA = "metadata.json"


def detect(path: Path) -> str | None:
    """This format when `path` holds metadata.json with camera_intrinsics, and poses/."""
    if not (path.is_dir() and (path / METADATA).is_file() and (path / "poses").is_dir()):
        return None
    try:
        document = json.loads((path / METADATA).read_text())
    except (OSError, ValueError):
        return NAME
    return NAME if isinstance(document, dict) and "camera_intrinsics" in document else None


def read(folder: Path, options) -> Scan:
    """Read every keyframe that has a pose file, then the corner layout."""
    metadata_path = folder / METADATA
    metadata = load_json(metadata_path)
    with malformed_as_format_error(metadata_path, "ARKit metadata"):
        intrinsics = _read_intrinsics(metadata, metadata_path)
        pose_files = sorted((folder / "poses").glob("*.json"))
        if not pose_files:
            raise ScanFormatError(folder / "poses", "no pose files (*.json)")
        frames = [_read_frame(folder, pose_file, intrinsics) for pose_file in pose_files]
    scan = Scan(root=folder, format=NAME, frames=frames)
    listed = len(metadata.get("keyframes", [])) if isinstance(metadata.get("keyframes"), list) else 0
    if listed > len(frames):
        scan.warnings.append(f"{metadata_path}: {listed} keyframes listed, {len(frames)} have "
                             "files; the others are skipped")
    if "corner_annotation" in metadata:
        scan.layout = _read_layout(metadata, metadata_path, frames)
    # A decimated preview mesh is too coarse for occlusion tests; only a full mesh.ply counts.
    if (folder / "mesh.ply").is_file():
        scan.mesh_path, scan.mesh_y_up = folder / "mesh.ply", True
    return scan


def _read_intrinsics(metadata, path: Path) -> Intrinsics:
    camera = require(metadata, "camera_intrinsics", path, dict)
    resolution = require(metadata, "image_resolution", path, dict)
    intrinsics = Intrinsics(*(float(require(camera, k, path, float)) for k in ("fx", "fy", "cx", "cy")),
                            int(require(resolution, "width", path, int)),
                            int(require(resolution, "height", path, int)))
    return validate_intrinsics(intrinsics, path)


def _read_frame(folder: Path, pose_file: Path, intrinsics: Intrinsics) -> Frame:
    document = load_json(pose_file)
    with malformed_as_format_error(pose_file, "ARKit pose"):
        values = require(document, "camera_transform", pose_file, list)
        if len(values) != 16:
            raise ScanFormatError(pose_file, f"camera_transform needs 16 floats, got {len(values)}")
        arkit_pose = validate_pose(conventions.column_major_to_matrix(values), pose_file)
        size = (int(document.get("image_width", intrinsics.width)),
                int(document.get("image_height", intrinsics.height)))
        if size != (intrinsics.width, intrinsics.height):
            raise ScanFormatError(pose_file, f"image size {size[0]}x{size[1]} differs from "
                                             f"metadata's {intrinsics.width}x{intrinsics.height}")
        name = pose_file.stem
        image_path = folder / "images" / f"{name}.jpg"
        check_image_size(image_path, intrinsics.width, intrinsics.height)
        frame = Frame(name=name, image_path=image_path, intrinsics=intrinsics,
                      camera_to_world=conventions.arkit_camera_to_blender_opencv(arkit_pose),
                      timestamp=float(require(document, "timestamp", pose_file, float)))
        depth_path = folder / "depth" / f"{name}.depth"
        if depth_path.is_file():
            frame.depth = DepthSource(depth_path, "float32_raw",
                                      int(require(document, "depth_width", pose_file, int)),
                                      int(require(document, "depth_height", pose_file, int)))
    return frame


def _corner_annotation(metadata, path: Path) -> dict:
    annotation = metadata["corner_annotation"]
    if isinstance(annotation, str):
        try:
            annotation = ast.literal_eval(annotation)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            raise ScanFormatError(path, "corner_annotation is not a readable literal") from None
    if not isinstance(annotation, dict):
        raise ScanFormatError(path, "corner_annotation must be a dict")
    return annotation


def _read_layout(metadata, path: Path, frames: list[Frame]) -> Layout:
    """Corners from corners_xz, ceiling from corners_y, floor estimated from the depth maps."""
    annotation = _corner_annotation(metadata, path)
    corners_xz = np.asarray(require(annotation, "corners_xz", path, list), dtype=float)
    ceilings = np.asarray(require(annotation, "corners_y", path, list), dtype=float)
    if corners_xz.ndim != 2 or corners_xz.shape[1] != 2:
        raise ScanFormatError(path, f"corners_xz must be (x, z) pairs, got shape {corners_xz.shape}")
    if ceilings.shape != (len(corners_xz),) or not np.all(np.isfinite(ceilings)):
        raise ScanFormatError(path, "corners_y needs one finite height per corner")
    floor = estimate_floor_height(frames, source=str(path))
    return layout_from_corners(conventions.arkit_xz_to_blender_xy(corners_xz), floor,
                               float(np.median(ceilings)), source=path, closed=True)


def write(scan: Scan, folder: Path) -> Path:
    """Export a single-camera scan as an ARKit keyframe folder (layout as corners, if any)."""
    intrinsics = {f.intrinsics for f in scan.frames}
    if len(intrinsics) != 1:
        raise ValueError("the ARKit keyframe format stores one camera; frames differ")
    k = intrinsics.pop()
    for sub in ("images", "depth", "poses"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    keyframes = [_write_frame(frame, folder) for frame in scan.frames]
    metadata = {"camera_intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
                "image_resolution": {"width": k.width, "height": k.height},
                "keyframes": keyframes, "keyframe_count": len(keyframes)}
    if scan.layout is not None:
        corners = conventions.blender_points_to_arkit(
            np.c_[scan.layout.corners(), np.zeros(len(scan.layout.walls))])[:, [0, 2]]
        metadata["corner_annotation"] = {
            "corners_xz": corners[::-1].tolist(),
            "corners_y": [scan.layout.ceiling_height] * len(corners)}
    path = folder / METADATA
    path.write_text(json.dumps(metadata, indent=1))
    return path


def _write_frame(frame: Frame, folder: Path) -> dict:
    if not is_jpeg(frame.image_path):
        raise ValueError(f"{frame.image_path}: the ARKit keyframe format stores JPEG images")
    shutil.copyfile(frame.image_path, folder / "images" / f"{frame.name}.jpg")
    pose = {"camera_transform": conventions.matrix_to_column_major(
                conventions.blender_opencv_to_arkit_camera(frame.camera_to_world)),
            "image_width": frame.intrinsics.width, "image_height": frame.intrinsics.height,
            "timestamp": frame.timestamp}
    entry = {"filename": f"{frame.name}.jpg", "timestamp": frame.timestamp}
    if frame.depth is not None:
        frame.load_depth().astype("<f4").tofile(folder / "depth" / f"{frame.name}.depth")
        pose.update(depth_width=frame.depth.width, depth_height=frame.depth.height)
        entry["depth_filename"] = f"{frame.name}.depth"
    (folder / "poses" / f"{frame.name}.json").write_text(json.dumps(pose))
    return entry
