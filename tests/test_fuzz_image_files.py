"""Damaged image and depth files never escape as anything but ScanFormatError: the header
reader, the EXIF reader (plain photos), the cut-short check and the depth decoders, fuzzed over
mutated real files."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import realdata_path
from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats.depth import read_depth
from roomrecon_addon.core.formats.images import image_size
from roomrecon_addon.core.formats.plain_photos import read_plain_photos
from roomrecon_addon.core.formats.plausibility import cut_short
from roomrecon_addon.core.scan import DepthSource

FUZZ = settings(max_examples=200, derandomize=True, database=None, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


def _originals() -> dict[str, bytes]:
    """A real iPhone JPEG's header and EXIF (when ../shared is here; its pixels are not
    needed), and a PNG."""
    png = cv2.imencode(".png", np.arange(48 * 64, dtype=np.uint8).reshape(48, 64))[1]
    originals = {"png": png.tobytes()}
    images = sorted(realdata_path("roomscanalpha", "images").glob("*.jpg")) \
        if realdata_path("roomscanalpha").is_dir() else []
    originals["jpg"] = (images[0].read_bytes()[:6000] + b"\xff\xd9" if images else
                        cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1].tobytes())
    return originals


ORIGINALS = _originals()


@st.composite
def damaged_files(draw) -> tuple[str, bytes]:
    """An original with a few bytes of its first 4 KB (header, EXIF) overwritten, bytes
    inserted or deleted there, and perhaps cut anywhere."""
    kind = draw(st.sampled_from(sorted(ORIGINALS)))
    data = bytearray(ORIGINALS[kind])
    for _ in range(draw(st.integers(1, 6))):
        at = draw(st.integers(0, min(4096, len(data) - 1)))
        action = draw(st.sampled_from(["set", "insert", "delete"]))
        if action == "set":
            data[at] = draw(st.integers(0, 255))
        elif action == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        else:
            del data[at:at + draw(st.integers(1, 8))]
    if draw(st.booleans()):
        data = data[:draw(st.integers(0, len(data)))]
    return kind, bytes(data)


@FUZZ
@given(damaged=damaged_files())
@example(damaged=("png", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"))  # cut in its header
@example(damaged=("jpg", b"\xff\xd8\xff\xe0\x00\x00\x00\x00"))  # a segment of length 0
def test_a_damaged_image_is_read_or_refused_naming_it(tmp_path, damaged):
    kind, data = damaged
    folder = tmp_path / "photos"
    folder.mkdir(exist_ok=True)
    for old in folder.iterdir():
        old.unlink()
    path = folder / f"photo.{kind}"
    path.write_bytes(data)
    cut_short(path)
    for read in (lambda: image_size(path), lambda: read_plain_photos(folder)):
        try:
            read()
        except ScanFormatError as error:
            assert str(error).startswith(str(folder)), error


def _depth_originals() -> dict[str, bytes]:
    """A 16-bit PNG depth map and the same as .npy, 16 x 12 pixels."""
    import io

    depth = np.arange(16 * 12, dtype=np.uint16).reshape(12, 16) * 10
    buffer = io.BytesIO()
    np.save(buffer, depth.astype(np.float32))
    return {"uint16_png": cv2.imencode(".png", depth)[1].tobytes(), "npy": buffer.getvalue()}


DEPTH_ORIGINALS = _depth_originals()


@FUZZ
@given(encoding=st.sampled_from(sorted(DEPTH_ORIGINALS)), data=st.data())
def test_a_damaged_depth_map_is_read_or_refused_naming_it(tmp_path, encoding, data):
    original = bytearray(DEPTH_ORIGINALS[encoding])
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(original) - 1))
        original[at] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(original)))
    path = tmp_path / f"depth.{encoding}"
    path.write_bytes(bytes(original[:cut]))
    try:
        read_depth(DepthSource(path, encoding, 16, 12, 0.001))
    except ScanFormatError as error:
        assert str(error).startswith(str(path)), error
