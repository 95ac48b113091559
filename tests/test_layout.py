"""Layout conventions: clockwise walls, normals into the room, openings, layout.json, assembly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roomrecon_addon.core.errors import LayoutError, ScanFormatError
from roomrecon_addon.core.formats.layout_file import read_layout_file, write_layout_file
from roomrecon_addon.core.layout import layout_from_corners, signed_area
from roomrecon_addon.core.formats.layout_assembly import OpeningBox, WallSegment, assemble_layout

SQUARE_CCW = [[0, 0], [4, 0], [4, 3], [0, 3]]


def test_counter_clockwise_corners_become_clockwise_walls_with_inward_normals():
    layout = layout_from_corners(SQUARE_CCW, 0.0, 2.5)
    assert layout.closed and len(layout.walls) == 4
    assert signed_area(layout.corners()) < 0
    centre = np.array([2.0, 1.5, 1.25])
    for wall in layout.walls:
        assert np.dot(wall.normal, centre - wall.center) > 0
        np.testing.assert_allclose(np.linalg.norm(wall.normal), 1.0)


def test_seen_from_inside_the_first_corner_is_on_the_left():
    layout = layout_from_corners(SQUARE_CCW, 0.0, 2.5)
    for wall in layout.walls:
        facing_wall = -wall.normal[:2]
        right_of_viewer = np.array([facing_wall[1], -facing_wall[0]])
        assert np.dot(wall.end - wall.start, right_of_viewer) > 0


def test_wall_corners_wind_counter_clockwise_seen_from_inside():
    wall = layout_from_corners(SQUARE_CCW, 0.0, 2.5).walls[0]
    a, b, c, _ = wall.corners_3d()
    face_normal = np.cross(b - a, c - a)
    assert np.dot(face_normal, wall.normal) > 0


def test_an_open_chain_faces_its_centroid():
    layout = layout_from_corners([[0, 3], [0, 0], [4, 0], [4, 3]], 0.0, 2.5, closed=False)
    assert not layout.closed and len(layout.walls) == 3
    for wall in layout.walls:
        assert np.dot(wall.normal[:2], np.array([2.0, 1.0]) - (wall.start + wall.end) / 2) > 0


@pytest.mark.parametrize("corners, problem", [
    ([[0, 0], [1, 0]], "at least 3 walls"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "zero length"),
    ([[0, 0], [1, 0], [np.nan, 1]], "non-finite"),
    ([[0, 0, 0], [1, 0, 0], [1, 1, 0]], r"\(x, y\) pairs"),
])
def test_bad_layouts_are_rejected(corners, problem):
    with pytest.raises(LayoutError, match=problem):
        layout_from_corners(corners, 0.0, 2.5, source="room.json")


def test_ceiling_must_be_above_floor():
    with pytest.raises(LayoutError, match="not above the floor"):
        layout_from_corners(SQUARE_CCW, 2.0, 1.0)


def test_layout_file_round_trips_with_openings_on_the_right_walls(tmp_path):
    document = {"format": "roomrecon-layout", "version": 1, "floor_height": -1.0,
                "ceiling_height": 1.5, "corners": SQUARE_CCW,
                "openings": [{"wall": 0, "kind": "door", "u": [0.5, 1.5], "z": [-1.0, 1.0]}]}
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(document))
    layout = read_layout_file(path)
    [(index, door)] = layout.openings()
    wall = layout.walls[index]
    # The door was 0.5-1.5 m from (0, 0) along the wall from (0, 0) to (4, 0).
    door_start = wall.start + wall.direction * door.u0
    door_end = wall.start + wall.direction * door.u1
    np.testing.assert_allclose(sorted([door_start[0], door_end[0]]), [0.5, 1.5])
    np.testing.assert_allclose([door_start[1], door_end[1]], [0, 0])
    write_layout_file(layout, tmp_path / "again.json")
    again = read_layout_file(tmp_path / "again.json")
    np.testing.assert_allclose(again.corners(), layout.corners())
    assert again.openings() == layout.openings()


def test_layout_file_errors_name_the_file(tmp_path):
    path = tmp_path / "layout.json"
    path.write_text('{"format": "roomrecon-layout", "floor_height": 0, "corners": []}')
    with pytest.raises(ScanFormatError, match="layout.json.*ceiling_height"):
        read_layout_file(path)


def segment(a, b, name, floor=0.0, ceiling=2.5, thickness=0.0):
    return WallSegment(np.array(a, float), np.array(b, float), floor, ceiling, name, thickness)


def test_assembly_orders_shuffled_walls_into_a_clockwise_loop():
    segments = [segment([4, 3], [4, 0], "e"), segment([0, 0], [0, 3], "w"),
                segment([4, 0], [0, 0], "s"), segment([0, 3], [4, 3], "n")]
    layout, warnings = assemble_layout(segments, [], "room.json")
    assert layout.closed and len(layout.walls) == 4 and not warnings
    assert signed_area(layout.corners()) < 0
    assert layout.walls[0].length == pytest.approx(4.0)


def test_assembly_merges_a_duplicate_wall_and_drops_a_stub():
    segments = [segment([0, 0], [4, 0], "s"), segment([4, 0], [4, 3], "e"),
                segment([4, 3], [0, 3], "n"), segment([0, 3], [0, 0], "w"),
                segment([1.0, 0.01], [2.0, 0.01], "duplicate"),
                segment([2, 3], [2, 2.5], "stub")]
    layout, warnings = assemble_layout(segments, [], "room.json")
    assert layout.closed and len(layout.walls) == 4
    assert any("duplicate" in w and "merged" in w for w in warnings)
    assert any("stub" in w and "dropped" in w for w in warnings)


def test_thick_walls_meet_at_their_centre_line_corners():
    t = 0.16
    segments = [segment([-t / 2, 0], [4 + t / 2, 0], "s", thickness=t),
                segment([4, -t / 2], [4, 3 + t / 2], "e", thickness=t),
                segment([4 + t / 2, 3], [-t / 2, 3], "n", thickness=t),
                segment([0, 3 + t / 2], [0, -t / 2], "w", thickness=t)]
    layout, _ = assemble_layout(segments, [], "room.usdz")
    assert layout.closed
    np.testing.assert_allclose(sorted(map(tuple, layout.corners())),
                               [(0, 0), (0, 3), (4, 0), (4, 3)], atol=1e-9)


def test_walls_with_a_gap_make_an_open_room():
    segments = [segment([0, 0], [4, 0], "s"), segment([4, 0], [4, 3], "e"),
                segment([4, 3], [0, 3], "n")]
    layout, warnings = assemble_layout(segments, [], "room.json")
    assert not layout.closed and len(layout.walls) == 3
    assert any("open" in w for w in warnings)
    inside = np.array([2.0, 1.5])
    for wall in layout.walls:
        assert np.dot(wall.normal[:2], inside - (wall.start + wall.end) / 2) > 0


def test_openings_attach_to_the_wall_they_lie_on():
    segments = [segment([0, 0], [4, 0], "s"), segment([4, 0], [4, 3], "e"),
                segment([4, 3], [0, 3], "n"), segment([0, 3], [0, 0], "w")]
    door = OpeningBox("door", np.array([4.0, 1.0, 1.0]), 0.8, 2.0)
    layout, _ = assemble_layout(segments, [door, door], "room.json")
    [(index, opening)] = layout.openings()
    wall = layout.walls[index]
    assert wall.start[0] == pytest.approx(4) and wall.end[0] == pytest.approx(4)
    middle = wall.start + wall.direction * (opening.u0 + opening.u1) / 2
    np.testing.assert_allclose(middle, [4.0, 1.0])
    assert (opening.z0, opening.z1) == (0.0, 2.0)
