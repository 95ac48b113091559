"""Readable but suspicious input: image files cut short are warned about, cameras farther
apart than any room are refused (core.formats.plausibility)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, realdata_path
from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.formats.plausibility import cut_short


def _picture() -> np.ndarray:
    rng = np.random.default_rng(0)
    return cv2.GaussianBlur(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8), (5, 5), 0)


@pytest.mark.parametrize("suffix, params", [(".jpg", [cv2.IMWRITE_JPEG_QUALITY, 90]),
                                            (".jpg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
                                            (".png", [])])
def test_a_file_cut_anywhere_is_cut_short_and_the_whole_file_is_not(tmp_path, suffix, params):
    data = cv2.imencode(suffix, _picture(), params)[1].tobytes()
    whole = tmp_path / f"whole{suffix}"
    whole.write_bytes(data)
    assert not cut_short(whole)
    for share in (0.3, 0.6, 0.95):
        cut = tmp_path / f"cut{share}{suffix}"
        cut.write_bytes(data[:int(len(data) * share)])
        assert cut_short(cut), (suffix, share)
    assert not cut_short(tmp_path / "missing.jpg")


def test_the_real_iphone_keyframes_are_whole():
    images = sorted(realdata_path("roomscanalpha", "images").glob("*.jpg"))
    assert images and not [path for path in images if cut_short(path)]


@pytest.fixture
def scan_copy(tmp_path, small_sample_scan) -> Path:
    scan = tmp_path / "scan"
    shutil.copytree(small_sample_scan, scan)
    return scan


def _batch(scan: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), "--scan", str(scan),
                           "--out", str(out), "--stop-after", "capture_plan"],
                          capture_output=True, text=True, cwd=REPO)


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_a_frame_with_a_cut_image_is_left_out_with_a_warning(tmp_path, scan_copy, suffix):
    """OpenCV cannot decode an image cut short: its frame is left out, as a frame with a
    missing file is, and the report and stderr say which."""
    png = scan_copy / "images" / "frame_0007.png"
    data = cv2.imencode(suffix, cv2.imread(str(png)))[1].tobytes()
    png.unlink()
    (scan_copy / "images" / f"frame_0007{suffix}").write_bytes(data[:len(data) * 2 // 3])
    index = json.loads((scan_copy / "scan.json").read_text())
    index["frames"][7]["image"] = f"images/frame_0007{suffix}"
    (scan_copy / "scan.json").write_text(json.dumps(index))
    scan = load_scan(scan_copy)
    assert len(scan.frames) == len(index["frames"]) - 1
    assert "frame_0007" not in [frame.name for frame in scan.frames]
    assert any(w.startswith("1 frames left out, their image files cut short: frame_0007")
               for w in scan.warnings)
    if suffix == ".png":
        return  # the batch run below is the same for both
    result = _batch(scan_copy, tmp_path / "out")
    assert result.returncode == 0, result.stderr
    assert "warning: 1 frames left out, their image files cut short" in result.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any(f"frame_0007{suffix}" in w for w in report["scan"]["warnings"])
    assert report["scan"]["frames"] == len(index["frames"]) - 1


def test_a_scan_whose_images_are_all_cut_is_refused(scan_copy):
    for image in (scan_copy / "images").glob("*.png"):
        image.write_bytes(image.read_bytes()[:2000])
    with pytest.raises(ScanFormatError, match="all 60 frames' image files are cut short"):
        load_scan(scan_copy)


def test_a_camera_a_billion_billion_km_away_is_refused_naming_the_frame(tmp_path, scan_copy):
    document = json.loads((scan_copy / "scan.json").read_text())
    document["frames"][3]["camera_to_world"][0][3] = 1e30
    (scan_copy / "scan.json").write_text(json.dumps(document))
    with pytest.raises(ScanFormatError, match="frame_0003's camera lies 1e\\+30 m"):
        load_scan(scan_copy)
    result = subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), "--scan",
                             str(scan_copy), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: {scan_copy}: frame frame_0003's camera lies 1e+30 m from the others (more "
        "than 500 m, which no room reaches: wrong units, or a damaged pose?)"]
    assert not (tmp_path / "out").exists()


def test_a_cut_photo_is_left_out_with_its_reason(tmp_path):
    from roomrecon_addon.core.capture_plan.photo_localisation import localise_photo
    from roomrecon_addon.core.formats.plain_photos import read_plain_photos

    data = cv2.imencode(".jpg", _picture())[1].tobytes()
    (tmp_path / "photo.jpg").write_bytes(data[:len(data) // 2])
    photo, = read_plain_photos(tmp_path)
    placed = localise_photo(photo, [])
    assert placed.frame is None and "cut short" in placed.reason


def test_scans_beyond_the_limits_no_room_reaches_are_refused_up_front(tmp_path):
    from types import SimpleNamespace

    from roomrecon_addon.core.formats.plain_photos import read_plain_photos
    from roomrecon_addon.core.formats.plausibility import MAX_FRAMES, check_scan_limits

    frame = SimpleNamespace(image_path=tmp_path / "a.png", image_size=(640, 480), depth=None)
    check_scan_limits(SimpleNamespace(root=tmp_path, frames=[frame] * MAX_FRAMES))
    with pytest.raises(ScanFormatError, match=f"holds {MAX_FRAMES + 1} frames"):
        check_scan_limits(SimpleNamespace(root=tmp_path, frames=[frame] * (MAX_FRAMES + 1)))
    wide = tmp_path / "photos" / "panorama.png"
    wide.parent.mkdir()
    cv2.imwrite(str(wide), np.zeros((2, 20000), np.uint8))
    with pytest.raises(ScanFormatError, match="panorama.png: image is 20000x2 pixels"):
        read_plain_photos(wide.parent)
