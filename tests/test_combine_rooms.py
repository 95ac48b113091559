"""batch/combine_rooms.py: rooms scanned in one world frame exported as one file."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from conftest import REPO
from roomrecon_addon.core.formats.roomrecon_scan import write_document
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.plane_frames import layout_plane_frames

pytest.importorskip("bpy")
DENSITY = 40.0


def finished_room(folder, corners, shade: int):
    """What batch/run.py leaves for a room: report.json naming its scan and plane images."""
    layout = layout_from_corners(np.asarray(corners, float), 0.0, 2.5)
    scan = folder / "scan"
    scan.mkdir(parents=True)
    write_document([], scan, layout)
    planes = {}
    for frame in layout_plane_frames(layout):
        width, height = frame.image_size(DENSITY)
        path = folder / "out" / "planes" / f"{frame.name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), np.full((height, width, 3), shade, np.uint8))
        planes[frame.name] = str(path)
    report = {"scan": {"path": str(scan)}, "settings": {"plane2image":
                                                        {"pixels_per_metre": DENSITY}},
              "outputs": {"planes": planes}}
    (folder / "out" / "report.json").write_text(json.dumps(report))
    return folder / "out"


def combine(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "batch" / "combine_rooms.py"), *args],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def test_two_neighbouring_rooms_become_one_file_with_every_plane(tmp_path):
    from roomrecon_addon.core.export.gltf_check import summarize

    left = finished_room(tmp_path / "left", [[0, 0], [0, 3], [4, 3], [4, 0]], 90)
    right = finished_room(tmp_path / "right", [[4, 0], [4, 3], [7, 3], [7, 0]], 180)
    result = combine("--rooms", str(left), str(right), "--out", str(tmp_path / "floor"))
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stdout
    room = summarize(tmp_path / "floor" / "room.glb")
    assert room.mesh_count == 12
    assert "RR plane room_01/floor" in room.nodes
    assert (tmp_path / "floor" / "planes" / "room_01" / "wall_03.png").is_file()


def test_overlapping_rooms_are_combined_with_a_warning(tmp_path):
    first = finished_room(tmp_path / "a", [[0, 0], [0, 3], [4, 3], [4, 0]], 90)
    second = finished_room(tmp_path / "b", [[1, 1], [1, 4], [5, 4], [5, 1]], 90)
    result = combine("--rooms", str(first), str(second), "--out", str(tmp_path / "floor"))
    assert result.returncode == 0 and "overlap" in result.stdout


def test_a_room_without_plane_images_is_refused_naming_its_report(tmp_path):
    done = finished_room(tmp_path / "a", [[0, 0], [0, 3], [4, 3], [4, 0]], 90)
    unfinished = tmp_path / "b"
    unfinished.mkdir()
    (unfinished / "report.json").write_text(json.dumps({"scan": {"path": "x"}}))
    result = combine("--rooms", str(done), str(unfinished), "--out", str(tmp_path / "floor"))
    assert result.returncode == 2
    assert "report.json" in result.stderr and "plane images" in result.stderr
    assert not (tmp_path / "floor" / "room.glb").exists()
