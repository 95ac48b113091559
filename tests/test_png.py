"""The PNG encoder: what it writes decodes to exactly its pixels, in every layout, with the
filter that suits the image."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.formats.png import IDAT_BYTES, PIECE_BYTES, PNG_SIGNATURE, png_bytes


def _decoded(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)


def _chunks(png: bytes) -> list[tuple[bytes, bytes]]:
    """(type, data) of each chunk, checking each CRC."""
    assert png[:8] == PNG_SIGNATURE
    chunks, at = [], 8
    while at < len(png):
        length, kind = struct.unpack(">I4s", png[at:at + 8])
        data = png[at + 8:at + 8 + length]
        assert struct.unpack(">I", png[at + 8 + length:at + 12 + length])[0] == \
            zlib.crc32(kind + data)
        chunks.append((kind, data))
        at += 12 + length
    return chunks


def _filter_bytes(png: bytes, row_bytes: int) -> set[int]:
    stream = zlib.decompress(b"".join(data for kind, data in _chunks(png) if kind == b"IDAT"))
    return set(stream[::row_bytes + 1])


@pytest.mark.parametrize("shape", [(37, 53), (37, 53, 2), (1, 1, 3), (1, 29, 4), (31, 1, 4),
                                   (64, 48, 3)])
def test_every_layout_decodes_to_exactly_its_pixels(shape):
    pixels = np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)
    pixels[: shape[0] // 2] //= 7  # some rows compress, some do not
    decoded = _decoded(png_bytes(pixels))
    if len(shape) == 3 and shape[2] >= 3:  # OpenCV gives BGR(A)
        decoded = cv2.cvtColor(decoded, cv2.COLOR_BGRA2RGBA if shape[2] == 4
                               else cv2.COLOR_BGR2RGB)
    if len(shape) == 3 and shape[2] == 2:  # OpenCV gives grey and alpha as BGRA
        decoded = decoded[..., [0, 3]]
    np.testing.assert_array_equal(decoded.reshape(shape), pixels)


def test_the_filter_follows_the_pattern():
    """Random rows that repeat down the image take Up (each row minus the one above is
    zero), random columns that repeat across it take Sub: either way the stream is almost
    nothing, where the other filter would leave noise."""
    noise = np.random.default_rng(2).integers(0, 256, (200, 1, 3), dtype=np.uint8)
    columns = np.tile(noise, (1, 300, 1))  # each row one colour: constant along x
    for pixels, expected in ((columns.transpose(1, 0, 2), 2), (columns, 1)):
        png = png_bytes(np.ascontiguousarray(pixels))
        assert _filter_bytes(png, pixels.shape[1] * 3) == {expected}
        assert len(png) < pixels.size / 50
        np.testing.assert_array_equal(_decoded(png)[..., ::-1], pixels)


def test_a_large_stream_is_split_into_chunks():
    pixels = np.random.default_rng(8).integers(0, 256, (900, 700, 4), dtype=np.uint8)
    png = png_bytes(pixels)
    sizes = [len(data) for kind, data in _chunks(png) if kind == b"IDAT"]
    assert len(sizes) > 1 and max(sizes) <= IDAT_BYTES
    assert [kind for kind, _ in _chunks(png)][0] == b"IHDR"
    np.testing.assert_array_equal(cv2.cvtColor(_decoded(png), cv2.COLOR_BGRA2RGBA), pixels)


def test_a_stream_deflated_in_pieces_is_one_valid_zlib_stream():
    """An image of several PIECE_BYTES, deflated in pieces side by side, inflates (checksum
    and all, as zlib itself checks it) to exactly its scanlines, and decodes to its pixels."""
    rng = np.random.default_rng(9)
    pixels = rng.integers(0, 256, (1500, 2000, 3), dtype=np.uint8)
    pixels[::3] = 40  # pieces that compress and pieces that do not
    png = png_bytes(pixels)
    stream = b"".join(data for kind, data in _chunks(png) if kind == b"IDAT")
    lines = zlib.decompress(stream)
    assert len(lines) == 1500 * (1 + 2000 * 3) > 2 * PIECE_BYTES
    inflater = zlib.decompressobj()
    assert inflater.decompress(stream) == lines and inflater.eof and not inflater.unused_data
    np.testing.assert_array_equal(_decoded(png)[..., ::-1], pixels)


@pytest.mark.parametrize("pixels", [np.zeros((4, 4, 3), np.float32),
                                    np.zeros((4, 4, 5), np.uint8), np.zeros((0, 4), np.uint8)])
def test_what_is_no_8_bit_image_is_refused(pixels):
    with pytest.raises(ValueError):
        png_bytes(pixels)
