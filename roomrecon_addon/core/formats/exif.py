"""The camera facts a JPEG's EXIF block holds: focal length and orientation.

A camera app's photo has no pose but usually says its focal length. EXIF stores it as
millimetres on the sensor (FocalLength, with the sensor's pixel density in
FocalPlaneXResolution) and as the 35 mm film equivalent (FocalLengthIn35mmFilm), which relates
to the image diagonal: a 35 mm frame is 36 x 24 mm, 43.27 mm across. The block is parsed here
directly (TIFF structure inside the APP1 segment) so that Blender, which ships no Pillow, reads
it too; `exif_segment` writes the same tags for the capture simulator.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

#: The diagonal of a 36 x 24 mm film frame, the reference of FocalLengthIn35mmFilm.
FILM_DIAGONAL_MM = math.hypot(36.0, 24.0)
_ORIENTATION, _EXIF_IFD = 0x0112, 0x8769
_FOCAL_LENGTH, _FOCAL_35MM = 0x920A, 0xA405
_FOCAL_PLANE_X_RESOLUTION, _FOCAL_PLANE_UNIT = 0xA20E, 0xA210
#: FocalPlaneResolutionUnit: 2 inches, 3 centimetres, 4 millimetres (in millimetres).
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0}
_TYPE_SIZES = {3: 2, 4: 4, 5: 8, 10: 8, 11: 4, 12: 8}


@dataclass(frozen=True)
class ExifCamera:
    """What EXIF says of the camera; None where a tag is absent."""

    focal_mm: float | None = None
    focal_35mm: float | None = None
    focal_plane_px_per_mm: float | None = None
    orientation: int = 1

    @property
    def swaps_axes(self) -> bool:
        """Whether the image is shown turned a quarter (orientations 5-8): width and height swap."""
        return self.orientation in (5, 6, 7, 8)

    def focal_pixels(self, width: int, height: int) -> tuple[float, str] | None:
        """The focal length in pixels of an image shown `width` x `height`, and which tags gave
        it; None when EXIF holds no usable focal length."""
        if self.focal_mm and self.focal_plane_px_per_mm:
            return self.focal_mm * self.focal_plane_px_per_mm, (
                f"EXIF focal length {self.focal_mm:g} mm and focal plane resolution")
        if self.focal_35mm:
            diagonal = math.hypot(width, height)
            return self.focal_35mm * diagonal / FILM_DIAGONAL_MM, (
                f"EXIF 35 mm equivalent {self.focal_35mm:g} mm")
        return None


def read_exif_camera(path: Path) -> ExifCamera:
    """The EXIF camera facts of a JPEG (an empty ExifCamera for PNGs or JPEGs without EXIF, or
    when the block is malformed: a photo without facts is still a photo)."""
    try:
        with open(path, "rb") as handle:
            block = _app1_exif(handle)
        return _parse(block) if block else ExifCamera()
    except (OSError, struct.error, ValueError, IndexError, KeyError, OverflowError):
        return ExifCamera()


def _app1_exif(handle) -> bytes | None:
    """The TIFF bytes of the JPEG's EXIF APP1 segment, or None."""
    if handle.read(2) != b"\xff\xd8":
        return None
    while True:
        marker = handle.read(2)
        if len(marker) < 2 or marker[0] != 0xFF or marker[1] in (0xD9, 0xDA):
            return None
        (length,) = struct.unpack(">H", handle.read(2))
        payload = handle.read(length - 2)
        if marker[1] == 0xE1 and payload.startswith(b"Exif\x00\x00"):
            return payload[6:]


def _parse(tiff: bytes) -> ExifCamera:
    order = {b"II": "<", b"MM": ">"}[tiff[:2]]
    (first,) = struct.unpack(order + "I", tiff[4:8])
    main = _entries(tiff, order, first)
    exif = _entries(tiff, order, int(main[_EXIF_IFD])) if _EXIF_IFD in main else {}
    unit = _UNIT_MM.get(int(exif.get(_FOCAL_PLANE_UNIT, 2)))
    resolution = exif.get(_FOCAL_PLANE_X_RESOLUTION)
    return ExifCamera(
        focal_mm=_positive(exif.get(_FOCAL_LENGTH)),
        focal_35mm=_positive(exif.get(_FOCAL_35MM)),
        focal_plane_px_per_mm=_positive(resolution / unit) if resolution and unit else None,
        orientation=int(main.get(_ORIENTATION, 1)))


def _positive(value: float | None) -> float | None:
    return float(value) if value is not None and math.isfinite(value) and value > 0 else None


def _entries(tiff: bytes, order: str, offset: int) -> dict[int, float]:
    """The numeric tags of one IFD: the first value of each SHORT, LONG, RATIONAL, FLOAT or
    DOUBLE tag."""
    (count,) = struct.unpack(order + "H", tiff[offset:offset + 2])
    values = {}
    for index in range(count):
        start = offset + 2 + 12 * index
        tag, kind, number = struct.unpack(order + "HHI", tiff[start:start + 8])
        if kind not in _TYPE_SIZES or number < 1:
            continue
        field = tiff[start + 8:start + 12]
        if _TYPE_SIZES[kind] * number > 4:
            (pointer,) = struct.unpack(order + "I", field)
            field = tiff[pointer:pointer + _TYPE_SIZES[kind]]
        values[tag] = _value(order, kind, field)
    return values


def _value(order: str, kind: int, field: bytes) -> float:
    if kind == 3:
        return struct.unpack(order + "H", field[:2])[0]
    if kind == 4:
        return struct.unpack(order + "I", field[:4])[0]
    if kind in (11, 12):
        return struct.unpack(order + ("f" if kind == 11 else "d"), field[:_TYPE_SIZES[kind]])[0]
    numerator, denominator = struct.unpack(order + ("II" if kind == 5 else "ii"), field[:8])
    return numerator / denominator if denominator else math.nan


def exif_segment(focal_mm: float, focal_35mm: int) -> bytes:
    """A JPEG APP1 segment holding FocalLength and FocalLengthIn35mmFilm (little-endian TIFF)."""
    exif_ifd_offset = 8 + 2 + 12 + 4
    rational_offset = exif_ifd_offset + 2 + 2 * 12 + 4
    tiff = b"II*\x00" + struct.pack("<I", 8)
    tiff += struct.pack("<H", 1) + struct.pack("<HHII", _EXIF_IFD, 4, 1, exif_ifd_offset)
    tiff += struct.pack("<I", 0)
    tiff += struct.pack("<H", 2)
    tiff += struct.pack("<HHII", _FOCAL_LENGTH, 5, 1, rational_offset)
    tiff += struct.pack("<HHIHH", _FOCAL_35MM, 3, 1, int(focal_35mm), 0)
    tiff += struct.pack("<I", 0)
    tiff += struct.pack("<II", round(focal_mm * 1000), 1000)
    payload = b"Exif\x00\x00" + tiff
    return b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload


def with_exif(jpeg: bytes, segment: bytes) -> bytes:
    """The JPEG bytes with `segment` inserted right after the start-of-image marker."""
    if not jpeg.startswith(b"\xff\xd8"):
        raise ValueError("not a JPEG")
    return jpeg[:2] + segment + jpeg[2:]
