"""Malformed JSON never escapes as anything but ScanFormatError, for every JSON importer."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from conftest import realdata_path
from json_fuzzing import fuzzed_documents
from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats import ImportOptions, arkit_keyframes, load_scan, roomplan
from roomrecon_addon.core.formats.layout_file import read_layout_file

FUZZ = settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])


def reads_or_reports(read) -> None:
    """Run a reader: success and ScanFormatError are both fine, anything else fails the test."""
    try:
        result = read()
        for frame in getattr(result, "frames", []):
            if frame.depth is not None:
                frame.load_depth()
    except ScanFormatError:
        pass


LAYOUT_KEYS = ("format", "floor_height", "ceiling_height", "closed", "corners", "openings",
               "wall", "kind", "u", "z")


def valid_layout() -> dict:
    return {"format": "roomrecon-layout", "version": 1, "floor_height": 0.0,
            "ceiling_height": 2.5, "closed": True, "corners": [[0, 0], [4, 0], [4, 3], [0, 3]],
            "openings": [{"wall": 1, "kind": "window", "u": [1.0, 2.0], "z": [1.0, 2.0]}]}


SCAN_KEYS = ("format", "frames", "name", "image", "width", "height", "intrinsics", "fx", "fy",
             "cx", "cy", "camera_to_world", "timestamp", "depth", "path", "scale", "layout",
             "mesh", "depth_intrinsics")


def valid_scan() -> dict:
    return {"format": "roomrecon-scan", "version": 1, "layout": "layout.json", "frames": [
        {"name": "f0", "image": "images/f0.png", "width": 32, "height": 24,
         "intrinsics": {"fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5},
         "camera_to_world": np.eye(4).tolist(), "timestamp": 0.0,
         "depth": {"path": "depth/f0.png", "width": 16, "height": 12, "scale": 0.001}}]}


@pytest.fixture
def scan_folder(tmp_path) -> Path:
    folder = tmp_path / "scan"
    (folder / "images").mkdir(parents=True)
    (folder / "depth").mkdir()
    cv2.imwrite(str(folder / "images" / "f0.png"), np.zeros((24, 32, 3), np.uint8))
    cv2.imwrite(str(folder / "depth" / "f0.png"), np.full((12, 16), 2000, np.uint16))
    (folder / "layout.json").write_text(json.dumps(valid_layout()))
    (folder / "scan.json").write_text(json.dumps(valid_scan()))
    return folder


def test_the_unfuzzed_documents_read_cleanly(scan_folder):
    scan = load_scan(scan_folder)
    assert len(scan.frames) == 1 and len(scan.layout.walls) == 4
    np.testing.assert_allclose(scan.frames[0].load_depth(), 2.0)
    assert scan.layout.openings()[0][1].kind == "window"


@FUZZ
@given(document=fuzzed_documents(valid_scan, SCAN_KEYS))
def test_fuzzed_scan_json(scan_folder, document):
    (scan_folder / "scan.json").write_text(json.dumps(document))
    reads_or_reports(lambda: load_scan(scan_folder))


@FUZZ
@given(document=fuzzed_documents(valid_layout, LAYOUT_KEYS))
def test_fuzzed_layout_json(tmp_path, document):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(document))
    reads_or_reports(lambda: read_layout_file(path))


ROOMPLAN_KEYS = ("walls", "doors", "windows", "openings", "objects", "floors", "story",
                 "transform", "dimensions", "category", "identifier", "parentIdentifier",
                 "polygonCorners", "version")


def valid_roomplan() -> dict:
    document = json.loads(realdata_path("roomplan", "libroom", "Room.json").read_text())
    document.pop("coreModel")
    return document


@FUZZ
@given(document=fuzzed_documents(valid_roomplan, ROOMPLAN_KEYS))
def test_fuzzed_roomplan_json(tmp_path, document):
    path = tmp_path / "Room.json"
    path.write_text(json.dumps(document))
    reads_or_reports(lambda: roomplan.read_layout(path, ImportOptions()))


ARKIT_KEYS = ("camera_intrinsics", "image_resolution", "fx", "fy", "cx", "cy", "width",
              "height", "keyframes", "corner_annotation", "corners_xz", "corners_y",
              "camera_transform", "image_width", "image_height", "depth_width",
              "depth_height", "timestamp")


def valid_arkit_metadata() -> dict:
    return {"camera_intrinsics": {"fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5},
            "image_resolution": {"width": 32, "height": 24}, "keyframes": [],
            "corner_annotation": str({"corners_xz": [[0, 0], [4, 0], [4, 3], [0, 3]],
                                      "corners_y": [1.0, 1.0, 1.0, 1.0]})}


def valid_arkit_pose() -> dict:
    """A camera 1.5 m up looking straight down (ARKit: -z forward, +y up), column-major."""
    looking_down = [1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 1.5, 0, 1]
    return {"camera_transform": looking_down, "image_width": 32, "image_height": 24,
            "depth_width": 32, "depth_height": 24, "timestamp": 1.0}


@pytest.fixture
def arkit_folder(tmp_path) -> Path:
    folder = tmp_path / "arkit"
    for sub in ("images", "depth", "poses"):
        (folder / sub).mkdir(parents=True)
    cv2.imwrite(str(folder / "images" / "frame_001.jpg"), np.zeros((24, 32, 3), np.uint8))
    np.full((24, 32), 1.0, "<f4").tofile(folder / "depth" / "frame_001.depth")
    (folder / "metadata.json").write_text(json.dumps(valid_arkit_metadata()))
    (folder / "poses" / "frame_001.json").write_text(json.dumps(valid_arkit_pose()))
    return folder


def test_the_unfuzzed_arkit_folder_reads_cleanly(arkit_folder):
    scan = arkit_keyframes.read(arkit_folder, ImportOptions())
    assert len(scan.frames) == 1 and scan.layout.closed
    assert scan.layout.floor_height == pytest.approx(0.5, abs=0.01)


@FUZZ
@given(metadata=fuzzed_documents(valid_arkit_metadata, ARKIT_KEYS),
       pose=fuzzed_documents(valid_arkit_pose, ARKIT_KEYS))
def test_fuzzed_arkit_metadata_and_poses(arkit_folder, metadata, pose):
    (arkit_folder / "metadata.json").write_text(json.dumps(metadata))
    (arkit_folder / "poses" / "frame_001.json").write_text(json.dumps(pose))
    reads_or_reports(lambda: arkit_keyframes.read(arkit_folder, ImportOptions()))
