"""Checks of a read scan that its format cannot express: image files cut short (as a copy or
download that stopped leaves them), and cameras farther apart than any room. A frame with a
cut image is left out with a warning, as a frame with a missing file is; a camera beyond any
room is refused, since nothing built from it would mean anything."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from .layout_assembly import MAX_EXTENT_M

#: How much of a file's end is read to find its end marker: JPEG end-of-image, PNG IEND.
TAIL_BYTES = 65536
_JPEG_END, _JPEG_SCAN = b"\xff\xd9", b"\xff\xda"
_PNG_END = b"IEND\xaeB`\x82"


def cut_short(path: Path) -> bool:
    """Whether a JPEG or PNG file ends before its end marker, as a copy or download that
    stopped leaves it. Its header still reads, so it passes the importers' checks; OpenCV
    then cannot decode it. Other files, and files that cannot be read, are not judged here."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(8)
            handle.seek(0, 2)
            handle.seek(max(0, handle.tell() - TAIL_BYTES))
            tail = handle.read()
    except OSError:
        return False
    if head.startswith(b"\x89PNG"):
        return _PNG_END not in tail[-64:]
    if head.startswith(b"\xff\xd8"):  # the last scan must be followed by the end of image
        return tail.rfind(_JPEG_END) < max(0, tail.rfind(_JPEG_SCAN))
    return False


#: Limits no room scan reaches: frames (a 10-minute walk at 30 fps is 18000), and an image's
#: side in pixels (a 100 Mpx camera is 11648 px wide; one 16384 px square RGB image is 0.8 GB).
MAX_FRAMES = 20000
MAX_IMAGE_SIDE_PX = 16384


def check_scan_limits(scan) -> None:
    """ScanFormatError for a scan beyond the limits no room scan reaches (frames, image
    sides), before any work is spent on it."""
    if len(scan.frames) > MAX_FRAMES:
        raise ScanFormatError(scan.root, f"holds {len(scan.frames)} frames; a room scan has at "
                                         f"most {MAX_FRAMES}")
    for frame in scan.frames:
        check_image_side(frame.image_path, *frame.image_size)
        if frame.depth is not None:
            check_image_side(frame.depth.path, frame.depth.width, frame.depth.height)


def check_image_side(path: Path, width: int, height: int) -> None:
    """ScanFormatError when an image is larger than MAX_IMAGE_SIDE_PX on a side, or empty."""
    if not (0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX):
        raise ScanFormatError(path, f"image is {width}x{height} pixels; RoomRecon takes images "
                                    f"of 1 to {MAX_IMAGE_SIDE_PX} pixels a side")


def check_camera_positions(scan) -> None:
    """ScanFormatError when a camera lies farther from the scan's median camera than any room
    reaches (a pose in other units, or damaged)."""
    if not scan.frames:
        return
    centres = np.array([frame.camera_center for frame in scan.frames])
    reach = np.linalg.norm(centres - np.median(centres, axis=0), axis=1)
    worst = int(np.argmax(reach))
    if reach[worst] > MAX_EXTENT_M:
        raise ScanFormatError(scan.root, f"frame {scan.frames[worst].name}'s camera lies "
                                         f"{reach[worst]:.3g} m from the others (more than "
                                         f"{MAX_EXTENT_M:g} m, which no room reaches: wrong "
                                         "units, or a damaged pose?)")


def drop_cut_short_frames(scan) -> list[str]:
    """Leave out the frames whose colour or depth image is cut short (OpenCV cannot decode
    them); a warning naming them, or ScanFormatError when no frame is left."""
    cut = [frame for frame in scan.frames if any(cut_short(path) for path in _files(frame))]
    if not cut:
        return []
    if len(cut) == len(scan.frames):
        raise ScanFormatError(cut[0].image_path, f"this and all {len(cut)} frames' image "
                                                 "files are cut short")
    left_out = {id(frame) for frame in cut}
    scan.frames = [frame for frame in scan.frames if id(frame) not in left_out]
    named = ", ".join(frame.name for frame in cut[:5]) + (" ..." if len(cut) > 5 else "")
    return [f"{len(cut)} frames left out, their image files cut short: {named} "
            f"(first: {next(path for path in _files(cut[0]) if cut_short(path))})"]


def _files(frame) -> list[Path]:
    """A frame's colour image and its depth image, when that is a PNG."""
    depth = frame.depth
    return [frame.image_path] + ([depth.path] if depth is not None and "png" in depth.encoding
                                 else [])
