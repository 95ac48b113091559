"""RoomRecon's own scan folder: `scan.json` beside images/ and depth/.

scan.json (Blender world, metres, +Z up; cameras in the OpenCV convention):
    {"format": "roomrecon-scan", "version": 1,
     "frames": [{"name": "frame_0000", "image": "images/frame_0000.png",
                 "width": 640, "height": 480,
                 "intrinsics": {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0},
                 "camera_to_world": [[r00, r01, r02, tx], ..., [0, 0, 0, 1]],
                 "timestamp": 0.0,
                 "depth": {"path": "depth/frame_0000.png", "width": 256, "height": 192,
                           "scale": 0.001}}],
     "layout": "layout.json",        # optional, see layout_file.py
     "mesh": "mesh.ply"}             # optional
Depth files are 16-bit PNG (units of `scale` metres), .npy, or raw little-endian float32.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from ..scan import DepthSource, Frame, Intrinsics, Scan, validate_intrinsics, validate_pose
from .depth import depth_encoding_for, write_uint16_png
from .images import check_image_size
from .jsondoc import load_json, malformed_as_format_error, require
from .layout_file import LAYOUT_FILE, find_layout, read_layout_file, write_layout_file

NAME = "roomrecon"
SCAN_FILE = "scan.json"


def detect(path: Path) -> str | None:
    """This format when `path` is a folder holding scan.json."""
    return NAME if path.is_dir() and (path / SCAN_FILE).is_file() else None


def read(folder: Path, options) -> Scan:
    """Read scan.json and everything it names."""
    scan_file = folder / SCAN_FILE
    document = load_json(scan_file)
    with malformed_as_format_error(scan_file, "scan"):
        if require(document, "format", scan_file, str) != "roomrecon-scan":
            raise ScanFormatError(scan_file, "'format' must be 'roomrecon-scan'")
        frames = [_read_frame(entry, folder, scan_file)
                  for entry in require(document, "frames", scan_file, list)]
        scan = Scan(root=folder, format=NAME, frames=frames)
        if "layout" in document:
            scan.layout = read_layout_file(folder / require(document, "layout", scan_file, str))
        else:
            scan.layout, scan.warnings = find_layout(folder, options)
        if "mesh" in document:
            scan.mesh_path = folder / require(document, "mesh", scan_file, str)
            if not scan.mesh_path.is_file():
                raise ScanFormatError(scan.mesh_path, "mesh file named in scan.json is missing")
    return scan


def _read_frame(entry, folder: Path, scan_file: Path) -> Frame:
    name = str(require(entry, "name", scan_file, str))
    where = f"{scan_file} (frame {name})"
    width = int(require(entry, "width", scan_file, int))
    height = int(require(entry, "height", scan_file, int))
    intrinsics = _read_intrinsics(require(entry, "intrinsics", scan_file, dict), width, height,
                                  scan_file)
    validate_intrinsics(intrinsics, where)
    image_path = folder / require(entry, "image", scan_file, str)
    check_image_size(image_path, width, height)
    frame = Frame(name=name, image_path=image_path, intrinsics=intrinsics,
                  camera_to_world=validate_pose(require(entry, "camera_to_world", scan_file,
                                                        list), where),
                  timestamp=float(require(entry, "timestamp", scan_file, float)))
    if "depth" in entry:
        depth = require(entry, "depth", scan_file, dict)
        path = folder / require(depth, "path", scan_file, str)
        if not path.is_file():
            raise ScanFormatError(path, f"depth file of frame {name} is missing")
        frame.depth = DepthSource(path, depth_encoding_for(path),
                                  int(require(depth, "width", scan_file, int)),
                                  int(require(depth, "height", scan_file, int)),
                                  float(require(depth, "scale", scan_file, float))
                                  if "scale" in depth else 1.0)
    if "depth_intrinsics" in entry:
        if frame.depth is None:
            raise ScanFormatError(scan_file, f"frame {name} has depth_intrinsics but no depth")
        frame.depth_intrinsics = validate_intrinsics(_read_intrinsics(
            entry["depth_intrinsics"], frame.depth.width, frame.depth.height, scan_file), where)
    return frame


def _read_intrinsics(entry, width: int, height: int, scan_file: Path) -> Intrinsics:
    return Intrinsics(*(float(require(entry, key, scan_file, float))
                        for key in ("fx", "fy", "cx", "cy")), width, height)


def _intrinsics_document(k: Intrinsics) -> dict:
    return {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}


def frame_document(frame: Frame, folder: Path) -> dict:
    """The scan.json entry of a frame whose files already lie inside `folder`."""
    entry = {
        "name": frame.name,
        "image": frame.image_path.relative_to(folder).as_posix(),
        "width": frame.intrinsics.width, "height": frame.intrinsics.height,
        "intrinsics": _intrinsics_document(frame.intrinsics),
        "camera_to_world": np.asarray(frame.camera_to_world, dtype=float).tolist(),
        "timestamp": frame.timestamp,
    }
    if frame.depth is not None:
        entry["depth"] = {"path": frame.depth.path.relative_to(folder).as_posix(),
                          "width": frame.depth.width, "height": frame.depth.height,
                          "scale": frame.depth.scale}
    if frame.depth_intrinsics is not None:
        entry["depth_intrinsics"] = _intrinsics_document(frame.depth_intrinsics)
    return entry


def write_document(frames: list[Frame], folder: Path, layout=None,
                   mesh_path: Path | None = None) -> Path:
    """Write scan.json (and layout.json) for frames whose files already lie in `folder`."""
    document = {"format": "roomrecon-scan", "version": 1,
                "frames": [frame_document(f, folder) for f in frames]}
    if layout is not None:
        write_layout_file(layout, folder / LAYOUT_FILE)
        document["layout"] = LAYOUT_FILE
    if mesh_path is not None:
        document["mesh"] = mesh_path.relative_to(folder).as_posix()
    path = folder / SCAN_FILE
    path.write_text(json.dumps(document, indent=1))
    return path


def write(scan: Scan, folder: Path) -> Path:
    """Export any scan as a RoomRecon scan folder: images copied, depth as 16-bit PNG in mm."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = []
    for frame in scan.frames:
        image = folder / "images" / f"{frame.name}{frame.image_path.suffix.lower()}"
        image.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(frame.image_path, image)
        copy = Frame(frame.name, image, frame.intrinsics, frame.camera_to_world,
                     frame.timestamp, depth_intrinsics=frame.depth_intrinsics)
        if frame.depth is not None:
            depth_path = folder / "depth" / f"{frame.name}.png"
            write_uint16_png(depth_path, frame.load_depth(), 0.001)
            copy.depth = DepthSource(depth_path, "uint16_png", frame.depth.width,
                                     frame.depth.height, 0.001)
        frames.append(copy)
    mesh = None
    if scan.mesh_path is not None:
        mesh = folder / f"mesh{scan.mesh_path.suffix.lower()}"
        shutil.copyfile(scan.mesh_path, mesh)
    return write_document(frames, folder, scan.layout, mesh)
