"""Layouts no real room has are refused up front, with one line naming the file: thousands of
walls (merging duplicates is quadratic in them) and walls a kilometre away (a room built on
them would not fit in memory)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core.errors import RoomReconError, ScanFormatError
from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.formats.layout_assembly import WallSegment, assemble_layout
from roomrecon_addon.core.formats.layout_file import read_layout_file


def test_a_roomplan_file_of_4000_walls_is_refused_before_any_work(tmp_path):
    """Measured: refused in 0.13 s (1.6 MB); it took over two minutes to assemble."""
    room = json.loads(realdata_path("roomplan", "libroom", "Room.json").read_text())
    room["walls"] = [copy.deepcopy(wall) for wall in room["walls"] * 450][:4000]
    path = tmp_path / "Room.json"
    path.write_text(json.dumps(room))
    with pytest.raises(ScanFormatError, match="holds 4000 walls; a room has at most 500"):
        load_scan(path)


def test_walls_a_million_metres_away_are_refused():
    corners = np.array([[0.0, 0.0], [1e6, 0.0], [1e6, 1e6], [0.0, 1e6]])
    segments = [WallSegment(corners[i], corners[(i + 1) % 4], 0.0, 2.5) for i in range(4)]
    with pytest.raises(RoomReconError, match="a wall reaches 1e\\+06 m from the origin"):
        assemble_layout(segments, [], "far.json")


def test_a_roomplan_file_is_parsed_once_per_import(tmp_path, monkeypatch):
    """Detecting the format and reading the layout share one parse (it was three)."""
    path = tmp_path / "Room.json"
    path.write_bytes(realdata_path("roomplan", "libroom", "Room.json").read_bytes())
    parsed = []
    real_loads = json.loads
    monkeypatch.setattr(json, "loads", lambda text, **kw: parsed.append(1) or real_loads(text))
    assert len(load_scan(path).layout.walls) == 7
    assert len(parsed) == 1
    path.write_text(path.read_text().replace('"walls":[', '"walls":[', 1) + " ")  # changed
    load_scan(path)
    assert len(parsed) == 2, "a changed file is parsed again"


def test_a_room_of_the_most_walls_allowed_assembles_exactly():
    """500 walls (the limit) around a 40 m circle: each wall kept, each corner where it was.
    Measured: 0.16 s (the pairwise loops took 4.1 s)."""
    angles = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    points = np.c_[np.cos(angles), np.sin(angles)] * 40
    segments = [WallSegment(points[i], points[(i + 1) % 500], 0.0, 2.5) for i in range(500)]
    layout, warnings = assemble_layout(segments, [], "round.json")
    assert len(layout.walls) == 500 and warnings == []
    starts = np.array([wall.start for wall in layout.walls])
    assert np.abs(np.sort(starts, axis=0) - np.sort(points, axis=0)).max() < 1e-9


def test_a_roomplan_file_in_millimetres_is_refused_as_wrong_units(tmp_path):
    """A room a thousand times too large (metres read as millimetres)."""
    room = json.loads(realdata_path("roomplan", "libroom", "Room.json").read_text())
    for wall in room["walls"]:
        wall["transform"][12:15] = [value * 1000 for value in wall["transform"][12:15]]
        wall["dimensions"] = [value * 1000 for value in wall["dimensions"]]
    path = tmp_path / "Room.json"
    path.write_text(json.dumps(room))
    with pytest.raises(ScanFormatError, match="a room lies within 500 m \\(wrong units\\?\\)"):
        load_scan(path)


@pytest.mark.parametrize("corners, message", [
    ([[np.cos(a) * 5, np.sin(a) * 5] for a in np.linspace(0, 6.28, 100000, endpoint=False)],
     "holds 100000 corners; a room has at most 500 walls"),
    ([[0, 0], [1e7, 0], [1e7, 1e7]], "a wall reaches 1e\\+07 m from the origin"),
])
def test_a_layout_json_no_room_has_is_refused(tmp_path, corners, message):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps({"format": "roomrecon-layout", "version": 1, "floor_height": 0.0,
                                "ceiling_height": 2.5, "closed": True, "corners": corners}))
    with pytest.raises(ScanFormatError, match=message):
        read_layout_file(path)
