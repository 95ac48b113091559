"""Colour image files: sizes read from the PNG or JPEG header, without decoding pixels.

Reading the header directly keeps imports cheap and works inside Blender, which ships no
Pillow or OpenCV.
"""

from __future__ import annotations

import struct
from pathlib import Path

from ..errors import ScanFormatError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def is_jpeg(path) -> bool:
    """Whether an image file is a JPEG, by its name (as the formats name their files)."""
    return str(path).lower().endswith((".jpg", ".jpeg"))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers that carry the image size (baseline, progressive, ...).
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG or JPEG file, raising ScanFormatError if missing or unreadable."""
    try:
        with open(path, "rb") as handle:
            return _header_size(path, handle)
    except FileNotFoundError:
        raise ScanFormatError(path, "image file is missing") from None
    except OSError as exc:
        raise ScanFormatError(path, f"image cannot be read ({exc.strerror})") from None


def _header_size(path: Path, handle) -> tuple[int, int]:
    """Size from an open PNG or JPEG file's header."""
    head = handle.read(32)
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if head.startswith(b"\xff\xd8"):
        handle.seek(2)
        size = _jpeg_size(handle)
        if size is not None:
            return size
    raise ScanFormatError(path, "not a readable PNG or JPEG image")


def _jpeg_size(handle) -> tuple[int, int] | None:
    """Walk the JPEG markers up to the first start-of-frame and read its size."""
    while True:
        byte = handle.read(1)
        while byte == b"\xff":
            byte = handle.read(1)
        if not byte:
            return None
        marker = byte[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue
        length_bytes = handle.read(2)
        if len(length_bytes) < 2:
            return None
        length = struct.unpack(">H", length_bytes)[0]
        if length < 2:  # a segment's length counts its own two bytes; less would loop back
            return None
        if marker in _JPEG_SOF:
            data = handle.read(5)
            if len(data) < 5:
                return None
            height, width = struct.unpack(">HH", data[1:5])
            return width, height
        handle.seek(length - 2, 1)


def check_image_size(path: Path, width: int, height: int) -> None:
    """Raise ScanFormatError when an image is not `width` x `height` pixels."""
    actual = image_size(path)
    if tuple(actual) != (width, height):
        raise ScanFormatError(path, f"image is {actual[0]}x{actual[1]} but the scan says "
                                    f"{width}x{height}")


def read_image(path, flags: int):
    """cv2.imread for any path the system takes: the file's bytes are read by Python and
    decoded by OpenCV, whose own file opening mishandles paths that are not valid UTF-8 (it
    crashed on them). None when the file is missing, unreadable or not an image."""
    import cv2
    import numpy as np

    try:
        data = np.fromfile(path, np.uint8)
    except (OSError, ValueError):
        return None
    return cv2.imdecode(data, flags) if data.size else None
