"""Texture image acquisition (paper section 3.5): blur sampling, divide and conquer, guides,
C_recaptured and coverage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core.capture_plan.camera_spots import Room, RoomCorners
from roomrecon_addon.core.capture_plan.plan import PlanSettings, plan_capture, write_plan
from roomrecon_addon.core.capture_plan.plan_file import read_plan
from roomrecon_addon.core.capture_plan.subplanes import (divide_wall, optimal_distance,
                                                         portrait_fov_deg)
from roomrecon_addon.core.capture_plan.walk import walk_length, walking_order
from roomrecon_addon.core.capture_plan.frame_sampling import sample_sharp_frames
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.mesh_processing.loop_check import check_loop
from roomrecon_addon.core.plane_frames import layout_plane_frames
from roomrecon_addon.core.scan import Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.room import load_room

bpy = pytest.importorskip("bpy")
PHONE = base_intrinsics(640, 480, 64.0)


def test_optimal_distance_of_a_2_m_wall_with_a_60_by_45_degree_view():
    expected = max(1.0 / np.tan(np.radians(30)), 0.5 / np.tan(np.radians(22.5)))
    assert optimal_distance(2.0, 1.0, (60.0, 45.0), 0.0) == pytest.approx(expected)
    assert optimal_distance(2.0, 1.0, (60.0, 45.0), 0.1) == pytest.approx(expected * 1.1)
    assert optimal_distance(2.0, 3.0, (60.0, 45.0), 0.0) == pytest.approx(
        1.5 / np.tan(np.radians(22.5)))


def test_portrait_fov_comes_from_k_average():
    width, height = portrait_fov_deg(PHONE)
    assert width == pytest.approx(np.degrees(2 * np.arctan(240 / PHONE.fy)))
    assert height == pytest.approx(64.0)


def test_a_12_m_wall_in_a_3_m_deep_room_splits_until_d_fits():
    layout = layout_from_corners([[0, 0], [0, 3], [12, 3], [12, 0]], 0.0, 2.6)
    frame = next(f for f in layout_plane_frames(layout) if f.width == pytest.approx(12))
    settings = PlanSettings()
    room = Room(check_loop(layout).outline, settings.wall_clearance_m)
    subplanes = divide_wall(frame, room, portrait_fov_deg(PHONE), settings)
    assert len(subplanes) > 1
    assert all(s.distance <= 3 - settings.wall_clearance_m for s in subplanes)
    assert all(not s.flags and room.allows(s.position) for s in subplanes)
    widths = {round(s.size[0], 6) for s in subplanes}
    assert len(widths) == 1 and widths.pop() < 12
    # A sub-plane twice as wide would not fit: the division stopped as soon as it could.
    wider = optimal_distance(2 * subplanes[0].size[0], 2.6, portrait_fov_deg(PHONE), 0.1)
    assert wider > 3 - settings.wall_clearance_m


@pytest.mark.parametrize("name", ["sample", "lshape", "open"])
def test_sub_planes_cover_every_wall_exactly(name):
    layout = load_room(name).layout()
    plan = plan_capture(layout, PHONE, PlanSettings(full_floor_ceiling=True))
    for frame in layout_plane_frames(layout):
        parts = [s for s in plan.subplanes if s.plane == frame.name]
        if frame.name.startswith("wall_"):
            area = sum(w * h for w, h in (s.size for s in parts))
            assert area == pytest.approx(frame.width * frame.height, rel=1e-9)
            _assert_no_overlap([s.extent for s in parts])
        elif layout.closed and name == "sample":
            area = sum(w * h for w, h in (s.size for s in parts))
            assert area == pytest.approx(frame.width * frame.height, rel=1e-9)
            _assert_no_overlap([s.extent for s in parts])


def _assert_no_overlap(extents):
    for i, a in enumerate(extents):
        for b in extents[i + 1:]:
            overlap_s = min(a[1], b[1]) - max(a[0], b[0])
            overlap_t = min(a[3], b[3]) - max(a[2], b[2])
            assert overlap_s <= 1e-9 or overlap_t <= 1e-9


def test_the_sample_room_plan_has_8_to_20_sub_planes():
    plan = plan_capture(load_room("sample").layout(), PHONE)
    assert 8 <= len(plan.subplanes) <= 20
    assert {s.plane for s in plan.subplanes} == {"wall_00", "wall_01", "wall_02", "wall_03",
                                                 "floor", "ceiling"}
    walls = [s for s in plan.subplanes if s.plane.startswith("wall_")]
    for s in walls:
        np.testing.assert_allclose(s.position[2], 1.3, atol=1e-9)  # mid-wall height


def _samples(plan):
    return {s.plane: s for s in plan.subplanes if "sample" in s.flags}


@pytest.mark.parametrize("name", ["sample", "lshape", "open"])
def test_floor_and_ceiling_samples_stand_in_a_corner_and_see_its_two_walls(name):
    """So that the sample photo's depth pins its pose to three planes: the camera is as far
    from both walls of a corner where two walls meet, and the walls are in its view."""
    layout = load_room(name).layout()
    plan = plan_capture(layout, PHONE)
    walls = [(w.start, w.end) for w in layout.walls]
    for sample in _samples(plan).values():
        half_width = sample.distance * np.tan(np.radians(sample.fov_deg[0]) / 2)
        distances = [_distance_to_segment(sample.position[:2], a, b) for a, b in walls]
        near = sorted(distances)[:2]
        assert near[0] == pytest.approx(near[1], abs=1e-9)
        assert PlanSettings().wall_clearance_m <= near[0] < half_width
        assert sample.position[2] == pytest.approx(layout.floor_height + 1.5)


def _distance_to_segment(point, a, b):
    t = np.clip((point - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(point - a - t * (b - a)))


def test_only_convex_corners_where_two_walls_meet_hold_samples():
    lshape, open_room = load_room("lshape").layout(), load_room("open").layout()
    corners = RoomCorners.of(lshape, check_loop(lshape).outline)
    assert len(corners.points) == 5 and not np.any(np.all(corners.points == [3, 2.5], axis=1))
    spots = corners.spots(0.4)
    for spot, corner in zip(spots, corners.points):
        np.testing.assert_allclose(np.abs(spot - corner), [0.4, 0.4], atol=1e-9)
    open_corners = RoomCorners.of(open_room, check_loop(open_room).outline)
    np.testing.assert_allclose(sorted(open_corners.points.tolist()), [[0, 4], [5, 4]])


def test_furniture_moves_the_sample_to_another_corner_or_back_to_the_middle():
    layout = load_room("sample").layout()
    free = _samples(plan_capture(layout, PHONE))["floor"].position

    def box_in_that_corner(position, points):
        return float(np.linalg.norm(position[:2] - free[:2]) < 0.5)

    moved = _samples(plan_capture(layout, PHONE, line_of_sight=box_in_that_corner))["floor"]
    assert np.linalg.norm(moved.position[:2] - free[:2]) > 2.0
    crowded = _samples(plan_capture(layout, PHONE, line_of_sight=lambda p, t: 1.0))["floor"]
    np.testing.assert_allclose(crowded.position[:2], [2.5, 2.0])


def test_a_narrow_corridor_falls_back_and_flags_it():
    corridor = layout_from_corners([[0, 0], [0, 0.8], [6, 0.8], [6, 0]], 0.0, 2.6)
    plan = plan_capture(corridor, PHONE)
    flagged = [s for s in plan.subplanes if "fallback" in s.flags]
    assert flagged, "no position in a 0.8 m corridor sees a 2.6 m wall whole"
    room = Room(check_loop(corridor).outline, PlanSettings().wall_clearance_m)
    assert all(room.allows(s.position) for s in flagged)
    for s in flagged:
        towards = s.center - s.position
        np.testing.assert_allclose(s.view_direction, towards / np.linalg.norm(towards))


def test_furniture_in_the_line_of_sight_makes_a_position_infeasible():
    layout = load_room("sample").layout()
    free = plan_capture(layout, PHONE)
    wall = free.subplanes[[s.plane for s in free.subplanes].index("wall_00")]
    target = wall.center

    def table_in_front(position, points):
        """A wide obstacle 1.5 m in front of wall 0 (x = 1.5), blocking farther cameras."""
        return float(position[0] > 1.5)

    blocked = plan_capture(layout, PHONE, line_of_sight=table_in_front)
    parts = [s for s in blocked.subplanes if s.plane == "wall_00"]
    assert len(parts) > 1 and all(s.position[0] <= 1.5 for s in parts)
    assert np.isclose(target[0], 0.0)


def test_targets_are_ordered_for_a_short_walk():
    positions = np.random.default_rng(0).uniform(0, 5, (12, 3))
    order = walking_order(positions)
    assert sorted(order) == list(range(12))
    assert walk_length(positions[order]) < walk_length(positions)


def test_capture_plan_json_round_trips(tmp_path):
    plan = plan_capture(load_room("lshape").layout(), PHONE)
    write_plan(plan, tmp_path / "capture_plan.json")
    document = json.loads((tmp_path / "capture_plan.json").read_text())
    entry = document["subplanes"][0]
    assert {"rectangle", "position", "view_direction", "up", "fov_deg", "flags"} <= set(entry)
    again = read_plan(tmp_path / "capture_plan.json")
    assert len(again.subplanes) == len(plan.subplanes)
    np.testing.assert_allclose(again.subplanes[3].corners, plan.subplanes[3].corners)


def _frame(name, position, yaw_deg):
    from roomrecon_addon.core.simulation.trajectory import look_pose

    return Frame(name, Path(f"{name}.png"), PHONE, look_pose(np.array(position, float),
                                                               np.radians(yaw_deg), 0.0), 0.0)


def test_c_sampled_keeps_the_sharpest_of_four_and_the_frames_that_moved():
    frames = [_frame(f"f{i}", [i * 0.05, 0, 1.4], 0) for i in range(8)]
    frames[6] = _frame("f6", [0.3, 0, 1.4], 90)
    blur = [0.5, 0.3, 0.4, 0.45, 0.35, 0.6, 0.5, 0.2]
    assert sample_sharp_frames(frames, blur) == [1, 6, 7]


def test_the_real_scan_plan_covers_all_six_walls_and_every_sub_plane_gets_a_frame():
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.capture_plan.frame_sampling import frame_blurriness
    from roomrecon_addon.core.capture_plan.photo_assignment import coverage_report, nearest_frames

    scan = load_scan(realdata_path("roomscanalpha"))
    plan = plan_capture(scan.layout, scan.k_average())
    assert {s.plane for s in plan.subplanes} >= {f"wall_{i:02d}" for i in range(6)}
    narrow = [s for s in plan.subplanes if s.plane == "wall_01"]
    assert narrow and all("narrow_wall" in s.flags for s in narrow)
    blur = [frame_blurriness(f) for f in scan.frames]
    assignments = nearest_frames(plan, scan.frames, blur)
    assert all(a.frame is not None for a in assignments)
    report = coverage_report(plan, assignments, scan.frames)
    assert all(entry["covered"] == entry["total"] for entry in report.values())


def test_recaptured_photos_are_sharper_than_sampled_frames(small_sample_scan, tmp_path):
    """Photos at the plan (simulated recapture, smaller than a phone's) against C_sampled:
    mean blur lower by 0.08."""
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.capture_plan.frame_sampling import frame_blurriness
    from roomrecon_addon.core.capture_plan.photo_assignment import assign_photos
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    scan = load_scan(small_sample_scan)
    blur = [frame_blurriness(f) for f in scan.frames]
    sampled = sample_sharp_frames(scan.frames, blur)
    plan = plan_capture(scan.layout, scan.k_average())
    write_plan(plan, tmp_path / "capture_plan.json")
    photos = load_scan(recapture(small_sample_scan, tmp_path / "capture_plan.json",
                                 tmp_path / "photos",
                                 settings=RecaptureSettings(width=480, height=640),
                                 pixels_per_metre=100))
    photo_blur = [frame_blurriness(f) for f in photos.frames]
    assignments = assign_photos(plan, photos.frames, photo_blur)
    assert all(a.frame is not None for a in assignments), "every sub-plane got its photo"
    assert np.mean([blur[i] for i in sampled]) - np.mean(photo_blur) >= 0.08


def test_plan_operator_shows_guides_and_marks_targets_captured(addon, small_sample_scan):
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert bpy.ops.roomrecon.plan_capture() == {"FINISHED"}
    guides = bpy.data.collections["Capture Plan"]
    targets = sorted(o.name for o in guides.objects if o.name.startswith("Target_"))
    phones = [o for o in guides.objects if o.name.startswith("Phone_")]
    arrows = [o for o in guides.objects if o.name.startswith("Arrow_")]
    assert len(targets) == len(phones) >= 8
    assert len(phones) - 3 <= len(arrows) <= len(phones) - 1  # none between equal positions
    target = bpy.data.objects[targets[0]]
    assert target.data.materials[0].diffuse_color[0] > 0.8 and target.show_wire
    for obj in bpy.context.scene.objects:
        obj.select_set(obj == target)
    assert bpy.ops.roomrecon.mark_captured() == {"FINISHED"}
    assert target["rr_captured"] and target.hide_viewport
    bpy.ops.roomrecon.toggle_capture_guides()
    assert guides.hide_viewport
    assert bpy.ops.roomrecon.plan_capture() == {"FINISHED"}
    assert sorted(o.name for o in bpy.data.collections["Capture Plan"].objects
                  if o.name.startswith("Target_")) == targets
    assert "sub-planes" in bpy.context.scene.roomrecon.capture_status


def test_bvh_line_of_sight_counts_obstacles_away_from_the_plane():
    from roomrecon_addon.blender.capture_plan import bvh_line_of_sight
    from roomrecon_addon.core.triangle_mesh import TriangleMesh

    def wall_of_boxes(x):
        vertices = np.array([[x, -5, -5], [x, 5, -5], [x, 5, 5], [x, -5, 5]], float)
        return TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]))

    camera, targets = np.array([3.0, 0, 1]), np.array([[0.0, y, 1] for y in (-1, 0, 1)])
    assert bvh_line_of_sight(wall_of_boxes(1.5))(camera, targets) == 1.0
    assert bvh_line_of_sight(wall_of_boxes(0.3))(camera, targets) == 0.0


def test_photos_taken_off_the_plan_all_cover_their_sub_planes_and_gaps_are_listed(
        small_sample_scan, tmp_path):
    """Photos 1.5 m and 40 degrees off their planned spots (as a user on another app's plan
    takes them) still cover the plan's sub-planes; the photos of one wall left out, its
    sub-planes are the ones reported still to take."""
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.capture_plan.frame_sampling import frame_blurriness
    from roomrecon_addon.core.capture_plan.photo_assignment import (assign_photos,
                                                                    coverage_report,
                                                                    uncovered_lines)
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    scan = load_scan(small_sample_scan)
    plan = plan_capture(scan.layout, scan.k_average())
    write_plan(plan, tmp_path / "capture_plan.json")
    photos = load_scan(recapture(small_sample_scan, tmp_path / "capture_plan.json",
                                 tmp_path / "photos",
                                 settings=RecaptureSettings(width=240, height=320,
                                                            off_plan_m=1.5, off_plan_deg=40),
                                 pixels_per_metre=50)).frames
    walls = [s for s in plan.subplanes if s.plane.startswith("wall_")]
    for photo, subplane in zip(photos, plan.subplanes):
        if subplane.plane.startswith("wall_"):
            assert np.linalg.norm(photo.camera_center - subplane.position) > 0.7
    blur = [frame_blurriness(f) for f in photos]
    assignments = assign_photos(plan, photos, blur)
    wall_rows = [a for a in assignments if plan.subplanes[a.subplane].plane.startswith("wall_")]
    assert len(wall_rows) == len(walls) and all(a.covering for a in wall_rows)
    kept = [i for i, s in enumerate(plan.subplanes) if s.plane != "wall_01"]
    partial = assign_photos(plan, [photos[i] for i in kept], [blur[i] for i in kept])
    report = coverage_report(plan, partial, [photos[i] for i in kept])
    missing = [i for i, s in enumerate(plan.subplanes) if s.plane == "wall_01"]
    assert set(report["wall_01"]["uncovered"]) <= set(missing)
    assert report["wall_01"]["uncovered"], "wall_01 has no photo of its own"
    lines = uncovered_lines(report)
    assert all(line.startswith("wall_01:") for line in lines), lines
