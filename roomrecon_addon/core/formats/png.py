"""PNG encoding of 8-bit images at the speed the pipeline needs, with the standard library.

Texturing, Plane2Image and inpainting each pack megapixels of PNG, and encoding them was the
larger part of those steps. OpenCV 4.11 (the last wheel built for numpy 1.x, which bpy pins)
leaves libpng to pick a filter per row by trying all five, much of its encoding time. Here
one filter serves the whole image, Sub or Up (each byte minus the same channel's one pixel
to the left or one row above: one numpy subtraction), whichever compresses a sample of the
rows smaller, and zlib compresses at level 1 with run-length matching. On the sample room's
plane images: 1.7 times as fast as OpenCV's fastest settings, for files 16 % larger. zlib
releases the GIL while it compresses, so a large image is compressed in pieces side by side
in threads, and several images are encoded side by side.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from ..pipeline.parallel import parallel_map

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG colour types by channel count: grey, grey and alpha, RGB, RGBA.
_COLOUR_TYPES = {1: 0, 2: 4, 3: 2, 4: 6}
#: The compressed stream is split into IDAT chunks of at most this many bytes (OpenCV's
#: reader warns of chunks over a few megabytes; libpng writes 8 KiB ones).
IDAT_BYTES = 1 << 20
#: The filter is chosen on every this many-th row.
SAMPLE_EVERY = 16
#: Streams are deflated in pieces of this many bytes, side by side (an 8-bit 4096 x 4096
#: RGB atlas is 12 of them).
PIECE_BYTES = 4 << 20
#: A zlib stream's header: deflate with a 32 KiB window, the fastest level.
_ZLIB_HEADER = b"\x78\x01"
_SUB, _UP = 1, 2


def png_bytes(pixels: np.ndarray) -> bytes:
    """The PNG of 8-bit (H, W) grey, (H, W, 2) grey and alpha, (H, W, 3) RGB or (H, W, 4)
    RGBA pixels, row 0 at the top."""
    pixels = np.asarray(pixels)
    if pixels.dtype != np.uint8:
        raise ValueError(f"a PNG is encoded from 8-bit pixels, got {pixels.dtype}")
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if pixels.ndim != 3 or pixels.shape[2] not in _COLOUR_TYPES or 0 in pixels.shape[:2]:
        raise ValueError(f"a PNG holds (H, W) or (H, W, 1-4) pixels, got {pixels.shape}")
    height, width, channels = pixels.shape
    values = pixels.reshape(height, width * channels)
    filter_type = _best_filter(values, channels)
    stream = _compressed(_filtered(values, channels, filter_type))
    header = struct.pack(">IIBBBBB", width, height, 8, _COLOUR_TYPES[channels], 0, 0, 0)
    data = [_chunk(b"IDAT", stream[start:start + IDAT_BYTES])
            for start in range(0, len(stream), IDAT_BYTES)]
    return b"".join([PNG_SIGNATURE, _chunk(b"IHDR", header), *data, _chunk(b"IEND", b"")])


def _best_filter(values: np.ndarray, channels: int) -> int:
    """Sub or Up, whichever compresses every SAMPLE_EVERY-th row smaller: tiles' grout and
    planks' seams favour one or the other, and the choice (two samples of a sixteenth of the
    rows) costs about an eighth of the work."""
    if len(values) < 2:
        return _SUB
    sizes = {kind: len(_compressed(_filtered(values, channels, kind, SAMPLE_EVERY)))
             for kind in (_SUB, _UP)}
    return min(sizes, key=sizes.get)


def _filtered(values: np.ndarray, channels: int, kind: int, step: int = 1) -> memoryview:
    """The scanlines of (H, W x C) values as PNG filter `kind` makes them: the filter's byte,
    then each byte minus the same channel's byte one pixel to the left (Sub) or one row above
    (Up), modulo 256, with zero beyond the image's edges. Every row with `step` 1, else every
    `step`-th from row 1 (a sample to choose the filter by)."""
    current = values if step == 1 else values[1::step]
    lines = np.empty((len(current), 1 + values.shape[1]), np.uint8)
    lines[:, 0] = kind
    if kind == _SUB:
        lines[:, 1:1 + channels] = current[:, :channels]
        np.subtract(current[:, channels:], current[:, :-channels], out=lines[:, 1 + channels:])
    elif step == 1:
        lines[0, 1:] = values[0]
        np.subtract(values[1:], values[:-1], out=lines[1:, 1:])
    else:
        np.subtract(current, values[:-1:step][:len(current)], out=lines[:, 1:])
    return memoryview(lines).cast("B")


def _compressed(lines: memoryview) -> bytes:
    """The zlib stream of filtered scanlines, at level 1 with run-length matching. A long
    stream is deflated in pieces of PIECE_BYTES side by side, as pigz does: each piece on
    its own (no match reaches back into the one before), all but the last ended by a sync
    flush on a byte boundary, so that they join into one stream; then the checksum of all."""
    pieces = [lines[start:start + PIECE_BYTES] for start in range(0, len(lines), PIECE_BYTES)]

    def deflated(number: int) -> bytes:
        compressor = zlib.compressobj(1, zlib.DEFLATED, -15, 9, zlib.Z_RLE)
        last = number == len(pieces) - 1
        return compressor.compress(pieces[number]) + compressor.flush(
            zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)

    body = parallel_map(deflated, range(len(pieces)))
    return b"".join([_ZLIB_HEADER, *body, struct.pack(">I", zlib.adler32(lines))])


def _chunk(kind: bytes, data: bytes) -> bytes:
    """One PNG chunk: length, type, data and the CRC of type and data."""
    return b"".join([struct.pack(">I", len(data)), kind, data,
                     struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))])
