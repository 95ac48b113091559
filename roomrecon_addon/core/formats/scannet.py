"""ScanNet and 7-Scenes RGB-D folders (two formats: "scannet" and "7scenes").

ScanNet, as exported from a .sens file by ScanNet's SensReader:
    color/<i>.jpg                  colour frames (.png is accepted too)
    depth/<i>.png                  uint16 depth in millimetres, 0 = none (folder optional)
    pose/<i>.txt                   4x4 camera-to-world, OpenCV camera, whitespace separated
    intrinsic/intrinsic_color.txt  the colour camera matrix, 4x4 or 3x3
    intrinsic/intrinsic_depth.txt  the depth camera matrix, 4x4 or 3x3
    <scene>_vh_clean_2.ply         the scene mesh in the poses' world (optional)
A pose of "-inf" values marks lost tracking; such a frame is refused as bad input.

7-Scenes (Microsoft), a scene folder of seq-XX/ folders, or one sequence folder:
    frame-XXXXXX.color.png (or .jpg, as several public copies ship them),
    frame-XXXXXX.depth.png (uint16 mm, 65535 = none),
    frame-XXXXXX.pose.txt (4x4 camera-to-world, OpenCV camera)
The sequences of a scene share one world frame. 7-Scenes ships no intrinsics: a
camera-intrinsics.txt or intrinsics.txt (3x3 or 4x4) in the folder is read when present,
else the dataset's documented Kinect camera (fx = fy = 585, cx = 320, cy = 240 at 640x480)
is used and the scan says so in its warnings. Its depth camera is the colour camera rescaled.

Neither format records time: frames are sorted by their number, and that number is the
timestamp (later 7-Scenes sequences count on from where the one before ended). Both
worlds are taken as they are.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ScanFormatError
from ..scan import DepthSource, Frame, Intrinsics, Scan, validate_intrinsics, validate_pose
from .depth import write_uint16_png
from .images import check_image_size, image_size, read_image
from .layout_file import LAYOUT_FILE, find_layout, write_layout_file

if TYPE_CHECKING:
    from . import ImportOptions

SCANNET = "scannet"
SEVEN_SCENES = "7scenes"
COLOUR_SUFFIXES = (".jpg", ".jpeg", ".png")
SEVEN_SCENES_COLOUR = re.compile(r"frame-([0-9]+)\.color\.(?:png|jpe?g)", re.IGNORECASE)
SEVEN_SCENES_INTRINSICS_FILES = ("camera-intrinsics.txt", "intrinsics.txt")
#: The Kinect camera the 7-Scenes documentation gives, for its 640x480 images.
SEVEN_SCENES_DEFAULT_CAMERA = Intrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
#: Depth units of both formats: millimetres.
DEPTH_SCALE = 0.001
SEVEN_SCENES_INVALID_DEPTH = 65535


def detect(path: Path) -> str | None:
    """SCANNET for a folder with color/ and pose/, SEVEN_SCENES for 7-Scenes frames, else None."""
    if not path.is_dir():
        return None
    if (path / "color").is_dir() and (path / "pose").is_dir():
        return SCANNET
    return SEVEN_SCENES if _sequence_folders(path) else None


def read(folder: Path, options: ImportOptions) -> Scan:
    """Read a ScanNet or 7-Scenes folder, whichever `detect` finds."""
    variant = detect(folder)
    if variant == SCANNET:
        scan = _read_scannet(folder)
    elif variant == SEVEN_SCENES:
        scan = _read_seven_scenes(folder)
    else:
        raise ScanFormatError(folder, "neither a ScanNet nor a 7-Scenes folder")
    scan.layout, layout_warnings = find_layout(folder, options)
    scan.warnings.extend(layout_warnings)
    return scan


def _read_matrix(path: Path) -> np.ndarray:
    """A text file of whitespace-separated rows of numbers ("-inf" allowed) as a 2-D array."""
    if not path.is_file():
        raise ScanFormatError(path, "file is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScanFormatError(path, f"not a readable text file ({exc})") from None
    rows = [line.split() for line in text.splitlines() if line.strip()]
    try:
        values = [[float(v) for v in row] for row in rows]
    except ValueError as exc:
        raise ScanFormatError(path, f"expected rows of numbers ({exc})") from None
    if not rows or len({len(row) for row in rows}) != 1:
        raise ScanFormatError(path, "expected a matrix: rows of equally many numbers")
    return np.array(values)


def _read_camera_matrix(path: Path, width: int, height: int) -> Intrinsics:
    """A 3x3 (or 4x4 padded) pinhole camera matrix file, for images of width x height."""
    matrix = _read_matrix(path)
    if matrix.shape not in ((3, 3), (4, 4)):
        raise ScanFormatError(path, f"camera matrix must be 3x3 or 4x4, got {matrix.shape}")
    k = matrix[:3, :3]
    if np.abs(k[[0, 1, 2, 2], [1, 0, 0, 1]]).max() > 1e-9 or abs(k[2, 2] - 1) > 1e-9:
        raise ScanFormatError(path, "not a pinhole camera matrix [[fx 0 cx] [0 fy cy] [0 0 1]]")
    intrinsics = Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                            width, height)
    return validate_intrinsics(intrinsics, path)


def _read_pose(path: Path) -> np.ndarray:
    """A camera-to-world pose file, checked to be a finite rigid 4x4 transform."""
    return validate_pose(_read_matrix(path), path)


def _depth(path: Path, encoding: str) -> DepthSource:
    """A millimetre 16-bit PNG depth map, its size read from the file's header."""
    if not path.is_file():
        raise ScanFormatError(path, "depth file of this frame is missing")
    width, height = image_size(path)
    return DepthSource(path, encoding, width, height, DEPTH_SCALE)


def _numbered_colour_images(folder: Path) -> list[tuple[int, Path]]:
    """ScanNet's color/<i>.jpg files as (i, path), sorted by i."""
    found: dict[int, Path] = {}
    for path in folder.iterdir():
        if path.suffix.lower() in COLOUR_SUFFIXES and re.fullmatch("[0-9]+", path.stem):
            index = int(path.stem)
            if index in found:
                raise ScanFormatError(path, f"a second colour image numbered {index} "
                                            f"(beside {found[index].name})")
            found[index] = path
    return sorted(found.items())


def _read_scannet(folder: Path) -> Scan:
    """Read a SensReader export: color/, depth/, pose/ and intrinsic/."""
    images = _numbered_colour_images(folder / "color")
    if not images:
        raise ScanFormatError(folder / "color", "holds no numbered colour images (0.jpg, ...)")
    width, height = image_size(images[0][1])
    intrinsics = _read_camera_matrix(folder / "intrinsic" / "intrinsic_color.txt", width, height)
    scan = Scan(root=folder, format=SCANNET)
    depth_camera = None
    if (folder / "depth").is_dir():
        depth_camera = _scannet_depth_camera(folder, images[0][0], scan.warnings)
    for index, image in images:
        check_image_size(image, width, height)
        frame = Frame(name=str(index), image_path=image, intrinsics=intrinsics,
                      camera_to_world=_read_pose(folder / "pose" / f"{index}.txt"),
                      timestamp=float(index))
        if depth_camera is not None:
            frame.depth = _depth(folder / "depth" / f"{index}.png", "uint16_png")
            _check_depth_size(frame.depth, depth_camera)
            frame.depth_intrinsics = depth_camera.intrinsics
        scan.frames.append(frame)
    scan.mesh_path = _scannet_mesh(folder)
    return scan


@dataclass(frozen=True)
class _DepthCamera:
    """ScanNet's depth camera: its size, and its intrinsics (None: the colour one rescaled)."""

    width: int
    height: int
    intrinsics: Intrinsics | None


def _scannet_depth_camera(folder: Path, first_index: int, warnings: list[str]) -> _DepthCamera:
    """The depth camera, sized by the first depth map, from intrinsic/intrinsic_depth.txt."""
    first = _depth(folder / "depth" / f"{first_index}.png", "uint16_png")
    matrix = folder / "intrinsic" / "intrinsic_depth.txt"
    if matrix.is_file():
        return _DepthCamera(first.width, first.height,
                            _read_camera_matrix(matrix, first.width, first.height))
    warnings.append(f"{matrix}: missing; the depth camera is taken to be the colour camera "
                    "rescaled")
    return _DepthCamera(first.width, first.height, None)


def _check_depth_size(depth: DepthSource, camera: _DepthCamera) -> None:
    """Refuse a depth map whose size differs from the first one's, which the camera is for."""
    if (depth.width, depth.height) != (camera.width, camera.height):
        raise ScanFormatError(depth.path, f"depth map is {depth.width}x{depth.height}, the "
                                          f"first one is {camera.width}x{camera.height}")


def _scannet_mesh(folder: Path) -> Path | None:
    """The scene's cleaned mesh (<scene>_vh_clean_2.ply) when exactly one lies in the folder."""
    meshes = sorted(folder.glob("*_vh_clean_2.ply"))
    return meshes[0] if len(meshes) == 1 else None


def _seven_scenes_frames(folder: Path) -> list[tuple[int, Path]]:
    """A 7-Scenes sequence's frame-XXXXXX.color.png (or .jpg) files as (number, path),
    sorted."""
    found = []
    for path in folder.glob("frame-*.color.*"):
        match = SEVEN_SCENES_COLOUR.fullmatch(path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


def _sequence_folders(folder: Path) -> list[Path]:
    """The folder itself when it holds 7-Scenes frames, else its seq-XX folders that do."""
    if _seven_scenes_frames(folder):
        return [folder]
    return [seq for seq in sorted(folder.glob("seq-*")) if seq.is_dir()
            and _seven_scenes_frames(seq)]


def _seven_scenes_camera(folder: Path, width: int, height: int) -> tuple[Intrinsics, list[str]]:
    """The colour camera from an intrinsics file in the folder, else the documented Kinect one."""
    for name in SEVEN_SCENES_INTRINSICS_FILES:
        if (folder / name).is_file():
            return _read_camera_matrix(folder / name, width, height), []
    camera = SEVEN_SCENES_DEFAULT_CAMERA.scaled_to(width, height)
    return camera, [f"{folder}: 7-Scenes ships no intrinsics and no camera-intrinsics.txt was "
                    f"found; using the dataset's documented Kinect camera fx=fy=585, cx=320, "
                    f"cy=240 (at 640x480), for {width}x{height} images: fx={camera.fx:g}, "
                    f"fy={camera.fy:g}, cx={camera.cx:g}, cy={camera.cy:g}"]


def _read_seven_scenes(folder: Path) -> Scan:
    """Read a 7-Scenes scene (all its seq-XX sequences) or a single sequence folder."""
    sequences = _sequence_folders(folder)
    first_image = _seven_scenes_frames(sequences[0])[0][1]
    width, height = image_size(first_image)
    intrinsics, warnings = _seven_scenes_camera(folder, width, height)
    scan = Scan(root=folder, format=SEVEN_SCENES, warnings=warnings)
    offset = 0
    for sequence in sequences:
        numbered = _seven_scenes_frames(sequence)
        prefix = "" if sequence == folder else f"{sequence.name}_"
        has_depth = any(sequence.glob("frame-*.depth.png"))
        for number, image in numbered:
            check_image_size(image, width, height)
            scan.frames.append(_seven_scenes_frame(image, prefix, intrinsics, offset + number,
                                                   has_depth))
        offset += numbered[-1][0] + 1
    return scan


def _seven_scenes_frame(image: Path, prefix: str, intrinsics: Intrinsics, timestamp: int,
                        has_depth: bool) -> Frame:
    """One 7-Scenes frame from its colour image and the pose and depth files beside it."""
    stem = image.name[:image.name.lower().rindex(".color.")]
    frame = Frame(name=f"{prefix}{stem}", image_path=image, intrinsics=intrinsics,
                  camera_to_world=_read_pose(image.with_name(f"{stem}.pose.txt")),
                  timestamp=float(timestamp))
    if has_depth:
        frame.depth = _depth(image.with_name(f"{stem}.depth.png"), "uint16_png_max_invalid")
    return frame


def write(scan: Scan, folder: Path, variant: str = SCANNET) -> Path:
    """Export a scan as a ScanNet or 7-Scenes folder that reads back as the same scan."""
    if variant not in (SCANNET, SEVEN_SCENES):
        raise ValueError(f"variant must be {SCANNET!r} or {SEVEN_SCENES!r}, got {variant!r}")
    intrinsics = _shared([frame.intrinsics for frame in scan.frames], "colour camera")
    with_depth = [frame.depth is not None for frame in scan.frames]
    if any(with_depth) and not all(with_depth):
        raise ValueError(f"{variant} needs depth for every frame or for none")
    folder.mkdir(parents=True, exist_ok=True)
    if variant == SCANNET:
        _write_scannet(scan, intrinsics, folder)
    else:
        _write_seven_scenes(scan, intrinsics, folder)
    if scan.layout is not None:
        write_layout_file(scan.layout, folder / LAYOUT_FILE)
    return folder


def _shared(values: list, what: str):
    """The one value all frames share, as these formats store one camera for a whole scan."""
    if not values:
        raise ValueError("the scan has no frames")
    if any(value != values[0] for value in values):
        raise ValueError(f"every frame must have the same {what} in this format")
    return values[0]


def _matrix_text(matrix: np.ndarray) -> str:
    """A matrix as whitespace-separated rows, each number at full float precision."""
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in np.asarray(matrix))


def _padded(k: Intrinsics) -> np.ndarray:
    """A camera matrix padded to 4x4, as ScanNet stores it."""
    matrix = np.eye(4)
    matrix[:3, :3] = k.matrix
    return matrix


def _write_scannet(scan: Scan, intrinsics: Intrinsics, folder: Path) -> None:
    """Write color/, depth/, pose/, intrinsic/ and the mesh; images keep their file type."""
    for sub in ("color", "pose", "intrinsic"):
        (folder / sub).mkdir(exist_ok=True)
    (folder / "intrinsic" / "intrinsic_color.txt").write_text(_matrix_text(_padded(intrinsics)))
    depth_frames = [frame for frame in scan.frames if frame.depth is not None]
    if depth_frames:
        depth_camera = _shared([frame.depth_camera() for frame in depth_frames], "depth camera")
        (folder / "intrinsic" / "intrinsic_depth.txt").write_text(
            _matrix_text(_padded(depth_camera)))
    for index, frame in enumerate(scan.frames):
        suffix = frame.image_path.suffix.lower()
        shutil.copyfile(frame.image_path, folder / "color" / f"{index}{suffix}")
        (folder / "pose" / f"{index}.txt").write_text(_matrix_text(frame.camera_to_world))
        if frame.depth is not None:
            write_uint16_png(folder / "depth" / f"{index}.png", frame.load_depth(), DEPTH_SCALE)
    if scan.mesh_path is not None and scan.mesh_path.suffix.lower() == ".ply":
        shutil.copyfile(scan.mesh_path, folder / f"{folder.name}_vh_clean_2.ply")


def _write_seven_scenes(scan: Scan, intrinsics: Intrinsics, folder: Path) -> None:
    """Write one sequence of frame-XXXXXX files and camera-intrinsics.txt."""
    (folder / SEVEN_SCENES_INTRINSICS_FILES[0]).write_text(_matrix_text(intrinsics.matrix))
    for index, frame in enumerate(scan.frames):
        stem = folder / f"frame-{index:06d}"
        _write_png(frame.image_path, Path(f"{stem}.color.png"))
        Path(f"{stem}.pose.txt").write_text(_matrix_text(frame.camera_to_world))
        if frame.depth is not None:
            _check_depth_camera(frame)
            _write_seven_scenes_depth(Path(f"{stem}.depth.png"), frame.load_depth())


def _write_png(source: Path, target: Path) -> None:
    """Copy a colour image as PNG, converting other types losslessly from their pixels."""
    if source.suffix.lower() == ".png":
        shutil.copyfile(source, target)
        return
    import cv2

    pixels = read_image(source, cv2.IMREAD_UNCHANGED)
    if pixels is None:
        raise ScanFormatError(source, "not a readable image")
    if not cv2.imwrite(str(target), pixels):
        raise OSError(f"{target}: could not write the image")


def _write_seven_scenes_depth(path: Path, depth_m: np.ndarray) -> None:
    """Write millimetres as 7-Scenes does: 65535 where there is no depth."""
    limit = (SEVEN_SCENES_INVALID_DEPTH - 1) * DEPTH_SCALE
    marked = np.where(depth_m > 0, np.minimum(depth_m, limit),
                      SEVEN_SCENES_INVALID_DEPTH * DEPTH_SCALE)
    write_uint16_png(path, marked, DEPTH_SCALE)


def _check_depth_camera(frame: Frame) -> None:
    """Refuse a depth camera that is not the colour camera rescaled: 7-Scenes cannot say so."""
    if not frame.has_rescaled_depth_camera():
        raise ValueError(f"frame {frame.name}: 7-Scenes cannot store a depth camera other "
                         "than the colour camera rescaled to the depth map's size")
