"""roomrecon.import_scan in Blender: the RoomRecon collection, the stored settings, and an
unchanged scene when the import fails."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import realdata_path

bpy = pytest.importorskip("bpy")


def scene_state() -> dict:
    return {kind: sorted(b.name for b in getattr(bpy.data, kind))
            for kind in ("objects", "meshes", "collections", "cameras", "materials")}


def test_import_builds_one_object_per_plane_and_records_the_scan(addon):
    folder = realdata_path("roomscanalpha")
    result = bpy.ops.roomrecon.import_scan(filepath=str(folder / "metadata.json"),
                                           create_cameras=True)
    assert result == {"FINISHED"}
    collection = bpy.data.collections["RoomRecon"]
    names = sorted(o.name for o in collection.objects)
    assert names == ["Ceiling", "Floor"] + [f"Wall_{i:02d}" for i in range(6)]
    assert len(collection.children["Cameras"].objects) == 60
    props = bpy.context.scene.roomrecon
    assert props.scan_format == "arkit-keyframes" and props.frame_count == 60
    assert props.wall_count == 6 and props.closed
    assert props.floor_height == pytest.approx(-1.33, abs=0.03)


def test_plane_objects_face_into_the_room(addon):
    bpy.ops.roomrecon.import_scan(filepath=str(realdata_path("roomplan", "libroom", "Room.json")))
    objects = bpy.data.collections["RoomRecon"].objects
    floor, ceiling = objects["Floor"], objects["Ceiling"]
    assert floor.data.polygons[0].normal.z == pytest.approx(1.0)
    assert ceiling.data.polygons[0].normal.z == pytest.approx(-1.0)
    centre = np.mean([v.co[:2] for v in floor.data.vertices], axis=0)
    for obj in objects:
        if obj.get("rr_plane") == "wall":
            polygon = obj.data.polygons[0]
            towards_centre = centre - np.array(polygon.center[:2])
            assert np.dot(np.array(polygon.normal[:2]), towards_centre) > 0, obj.name
    openings = [o for o in objects if o.get("rr_opening")]
    assert len(openings) == 1 and openings[0].parent.name.startswith("Wall_")


def test_camera_objects_match_the_frame_poses(addon):
    from roomrecon_addon.core.formats import load_scan

    folder = realdata_path("roomscanalpha")
    bpy.ops.roomrecon.import_scan(filepath=str(folder), create_cameras=True)
    frame = load_scan(folder).frames[5]
    camera = bpy.data.objects[f"Cam_{frame.name}"]
    matrix = np.array(camera.matrix_world)
    np.testing.assert_allclose(matrix[:3, 3], frame.camera_center, atol=1e-5)
    # A Blender camera looks along its -Z: the OpenCV camera's +Z.
    np.testing.assert_allclose(-matrix[:3, 2], frame.view_direction, atol=1e-5)


def test_a_failed_import_leaves_the_scene_unchanged(addon, tmp_path):
    bpy.ops.roomrecon.import_scan(filepath=str(realdata_path("roomplan", "libroom", "Room.json")))
    before = scene_state()
    broken = tmp_path / "scan.json"
    broken.write_text("{not json")
    with pytest.raises(RuntimeError, match="scan.json: bad JSON"):
        bpy.ops.roomrecon.import_scan(filepath=str(broken))
    assert scene_state() == before


def test_a_failure_while_building_removes_what_was_built(addon, tmp_path):
    layout = {"format": "roomrecon-layout", "version": 1, "floor_height": 0.0,
              "ceiling_height": 2.5, "corners": [[0, 0], [4, 0], [4, 3], [0, 3]]}
    (tmp_path / "layout.json").write_text(json.dumps(layout))
    (tmp_path / "mesh.stl").write_text("solid nothing\nendsolid nothing\n")
    (tmp_path / "scan.json").write_text(json.dumps(
        {"format": "roomrecon-scan", "version": 1, "frames": [], "layout": "layout.json",
         "mesh": "mesh.stl"}))
    before = scene_state()
    with pytest.raises(RuntimeError, match="mesh.stl: unsupported mesh type"):
        bpy.ops.roomrecon.import_scan(filepath=str(tmp_path / "scan.json"))
    assert scene_state() == before


class RecordingLayout:
    """Stands in for a UILayout: records every call, returns itself for sub-layouts."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        def record(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return self
        return record


def test_panel_draws_the_import_section(addon):
    from roomrecon_addon.panels.main_panel import ROOMRECON_PT_import

    bpy.ops.roomrecon.import_scan(filepath=str(realdata_path("roomplan", "libroom", "Room.json")))
    panel = type("PanelStandIn", (), {"layout": RecordingLayout()})()
    ROOMRECON_PT_import.draw(panel, bpy.context)
    calls = panel.layout.calls
    assert ("operator", ("roomrecon.import_scan",), {"icon": "IMPORT"}) in calls
    assert any(name == "operator" and args == ("roomrecon.generate_sample_room",)
               for name, args, _ in calls)
    assert any(name == "label" and "7 walls (closed)" in kwargs.get("text", "")
               for name, _, kwargs in calls)


def test_a_moved_wall_object_becomes_the_layout_with_its_corners_dragged_along(addon,
                                                                              small_sample_scan):
    """Apply Layout Edits: Wall_00 (x = 0, from y 0 to 4) moved 0.3 m into the room and the
    ceiling lowered 0.1 m; the neighbouring walls end and start on the moved wall, the
    objects are rebuilt, and the scene's later steps use the edited layout."""
    from roomrecon_addon.blender.pipeline import scene_layout

    bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan))
    objects = bpy.data.collections["RoomRecon"].objects
    objects["Wall_00"].location.x += 0.3
    objects["Ceiling"].location.z -= 0.1
    assert bpy.ops.roomrecon.apply_layout_edits() == {"FINISHED"}
    layout = scene_layout(bpy.context.scene)
    np.testing.assert_allclose(layout.walls[0].start, [0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(layout.walls[0].end, [0.3, 4.0], atol=1e-6)
    np.testing.assert_allclose(layout.walls[-1].end, [0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(layout.walls[1].start, [0.3, 4.0], atol=1e-6)
    assert layout.ceiling_height == pytest.approx(2.5)
    rebuilt = bpy.data.collections["RoomRecon"].objects["Wall_00"]
    assert tuple(rebuilt.location) == (0.0, 0.0, 0.0)
    assert rebuilt.data.vertices[0].co.x == pytest.approx(0.3)
    props = bpy.context.scene.roomrecon
    assert not props.mesh.fit_layout and not props.mesh.estimate_layout
    assert len(layout.walls[0].openings) == len(
        [o for o in objects if o.get("rr_opening") and o.parent.name == "Wall_00"])


def test_a_deleted_wall_object_is_refused_and_the_layout_stays(addon, small_sample_scan):
    from roomrecon_addon.blender.pipeline import scene_layout

    bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan))
    before = scene_layout(bpy.context.scene).corners().copy()
    bpy.data.objects.remove(bpy.data.objects["Wall_02"])
    with pytest.raises(RuntimeError, match="not added or deleted"):
        bpy.ops.roomrecon.apply_layout_edits()
    np.testing.assert_array_equal(scene_layout(bpy.context.scene).corners(), before)
