"""The real captures in ../shared/realdata import with the numbers the issue names."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core import conventions
from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats import ImportOptions, detect_format, load_scan
from roomrecon_addon.core.formats.roomplan import layout_from_captured_room


@pytest.fixture(scope="module")
def arkit_scan():
    return load_scan(realdata_path("roomscanalpha"))


def test_arkit_scan_has_60_frames_and_a_closed_6_wall_layout(arkit_scan):
    assert arkit_scan.format == "arkit-keyframes"
    assert len(arkit_scan.frames) == 60
    layout = arkit_scan.layout
    assert layout.closed and len(layout.walls) == 6
    lengths = sorted(w.length for w in layout.walls)
    assert lengths[0] == pytest.approx(0.11, abs=0.005)  # the 11 cm wall is kept
    assert layout.ceiling_height == pytest.approx(1.67, abs=0.02)


def test_arkit_frames_carry_metadata_intrinsics_and_depth(arkit_scan):
    frame = arkit_scan.frames[0]
    assert frame.image_size == (1920, 1440)
    assert (frame.intrinsics.fx, frame.intrinsics.cx) == (1428.3756, 958.9948)
    depth_camera = frame.depth_camera()
    assert (depth_camera.width, depth_camera.height) == (256, 192)
    assert depth_camera.fx == pytest.approx(1428.3756 * 256 / 1920)
    depth = frame.load_depth()
    assert depth.shape == (192, 256) and depth.dtype == np.float32
    assert np.isfinite(depth).all() and 0.3 < np.median(depth[depth > 0]) < 5.0
    k = arkit_scan.k_average()
    assert (k.width, k.height) == (1920, 1440)
    assert (k.fx, k.fy) == pytest.approx((1428.3756, 1428.3756))
    timestamps = [f.timestamp for f in arkit_scan.frames]
    assert timestamps == sorted(timestamps)


def test_arkit_poses_convert_column_major_arkit_to_blender_opencv(arkit_scan):
    raw = json.loads((arkit_scan.root / "poses" / "frame_001.json").read_text())
    arkit = np.array(raw["camera_transform"]).reshape(4, 4).T
    pose = arkit_scan.frames[0].camera_to_world
    # The camera centre maps (x, y, z) -> (x, -z, y), and the OpenCV camera looks along
    # the ARKit camera's -z.
    np.testing.assert_allclose(pose[:3, 3], [arkit[0, 3], -arkit[2, 3], arkit[1, 3]])
    np.testing.assert_allclose(pose[:3, 2], conventions.arkit_points_to_blender(-arkit[:3, 2]))


def test_arkit_floor_is_the_floor_plane_of_the_depth_points(arkit_scan):
    """An independent RANSAC plane fit through all low depth points gives the same floor."""
    o3d = pytest.importorskip("open3d")
    lowest_camera = min(f.camera_center[2] for f in arkit_scan.frames)
    clouds = []
    for frame in arkit_scan.frames[::2]:
        depth = frame.load_depth()
        k = frame.depth_camera()
        v, u = np.nonzero(depth > 0)
        d = depth[v, u]
        camera_points = np.c_[(u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d]
        world = camera_points @ frame.camera_to_world[:3, :3].T + frame.camera_to_world[:3, 3]
        clouds.append(world[world[:, 2] < lowest_camera - 0.5])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(clouds)))
    o3d.utility.random.seed(0)
    plane, inliers = cloud.segment_plane(0.02, 3, 500)
    normal = np.array(plane[:3]) / np.linalg.norm(plane[:3])
    assert abs(normal[2]) > 0.99, "the dominant low plane should be horizontal"
    floor_z = float(np.median(np.asarray(cloud.points)[inliers][:, 2]))
    assert arkit_scan.layout.floor_height == pytest.approx(floor_z, abs=0.03)
    # The reference: about -1.33 m in ARKit y.
    assert arkit_scan.layout.floor_height == pytest.approx(-1.33, abs=0.03)


def test_arkit_import_skips_listed_frames_without_files_and_says_so(arkit_scan):
    assert any("120 keyframes listed, 60 have files" in w for w in arkit_scan.warnings)


def test_arkit_import_never_writes_into_the_scan_folder(tmp_path):
    folder = realdata_path("roomscanalpha")
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    load_scan(folder)
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*")} == before


def test_roomplan_json_gives_a_closed_room_with_its_opening_and_objects():
    scan = load_scan(realdata_path("roomplan", "libroom", "Room.json"))
    assert scan.format == "roomplan" and scan.frames == []
    layout = scan.layout
    assert layout.closed and len(layout.walls) == 7
    assert layout.floor_height == pytest.approx(-1.528, abs=1e-3)
    assert layout.ceiling_height == pytest.approx(-1.528 + 2.414, abs=1e-3)
    assert [o.kind for _, o in layout.openings()] == ["opening"]
    assert sorted(o.category for o in layout.objects) == ["chair", "chair", "table"]
    assert layout.floor_polygon is not None and len(layout.floor_polygon) == 7
    # The 7 loop corners are the RoomPlan floor polygon's.
    for corner in layout.corners():
        assert np.min(np.linalg.norm(layout.floor_polygon - corner, axis=1)) < 0.01
    assert any("duplicates" in w for w in scan.warnings)


def test_roomplan_folder_imports_as_a_layout_only_scan():
    folder = realdata_path("roomplan", "libroom")
    assert detect_format(folder) == "roomplan"
    scan = load_scan(folder)
    assert scan.frames == [] and len(scan.layout.walls) == 7


def test_roomplan_usdz_gives_the_same_walls_as_its_json(clean_blender):
    from roomrecon_addon.blender.scan_import import read_scan
    from roomrecon_addon.core.settings import ImportSettings

    folder = realdata_path("roomplan", "libroom")
    from_json = load_scan(folder / "Room.json").layout
    from_usdz = read_scan(folder / "Room.usdz", ImportSettings()).layout
    assert len(from_usdz.walls) == len(from_json.walls)
    np.testing.assert_allclose(from_usdz.corners(), from_json.corners(), atol=0.01)
    assert from_usdz.floor_height == pytest.approx(from_json.floor_height, abs=0.01)
    assert from_usdz.ceiling_height == pytest.approx(from_json.ceiling_height, abs=0.01)
    assert [i for i, _ in from_usdz.openings()] == [i for i, _ in from_json.openings()]


@pytest.mark.parametrize("name, closed, walls", [("room_1", True, 6), ("room_2", False, 8),
                                                 ("room_3", True, 4), ("room_4", False, 4)])
def test_roomplan_2022_usdz_exports_import(clean_blender, name, closed, walls):
    from roomrecon_addon.blender.scan_import import read_scan
    from roomrecon_addon.core.settings import ImportSettings

    before = {kind: len(getattr(clean_blender.data, kind)) for kind in ("objects", "meshes",
                                                                       "materials", "scenes")}
    layout = read_scan(realdata_path("roomplan", "usdz", f"{name}.usdz"), ImportSettings()).layout
    assert layout.closed == closed and len(layout.walls) == walls
    assert 1.8 < layout.ceiling_height - layout.floor_height < 4.5
    after = {kind: len(getattr(clean_blender.data, kind)) for kind in before}
    assert after == before, "reading a USDZ must leave the Blender file as it was"


def _roomplan_document():
    return json.loads(realdata_path("roomplan", "libroom", "Room.json").read_text())


def test_roomplan_version_1_documents_import_like_version_2():
    document = _roomplan_document()
    version_1 = {key: document[key] for key in ("walls", "doors", "windows", "openings", "objects")}
    for surfaces in version_1.values():
        for surface in surfaces:
            for key in ("story", "polygonCorners", "parentIdentifier", "curve"):
                surface.pop(key, None)
    version_1["version"] = 1
    new, _ = layout_from_captured_room(document, "Room.json", None)
    old, _ = layout_from_captured_room(version_1, "Room_v1.json", None)
    np.testing.assert_allclose(old.corners(), new.corners(), atol=1e-9)
    assert len(old.openings()) == len(new.openings())


def test_roomplan_story_option_picks_one_story():
    document = _roomplan_document()
    upper = copy.deepcopy(document["walls"])
    for wall in upper:
        wall["story"] = 1
        wall["transform"][13] += 3.0  # 3 m higher, in ARKit y
    document["walls"] += upper
    ground, warnings = layout_from_captured_room(document, "Room.json", None)
    first, _ = layout_from_captured_room(document, "Room.json", 1)
    assert any("several stories" in w for w in warnings)
    assert first.floor_height == pytest.approx(ground.floor_height + 3.0, abs=1e-6) or \
        first.ceiling_height == pytest.approx(ground.ceiling_height + 3.0, abs=1e-6)
    np.testing.assert_allclose(first.corners(), ground.corners(), atol=1e-9)
    with pytest.raises(ScanFormatError, match="story 5 not found"):
        layout_from_captured_room(document, "Room.json", 5)


def test_roomplan_import_never_writes_into_its_folder():
    folder = realdata_path("roomplan")
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    load_scan(folder / "libroom", ImportOptions())
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*")} == before


def test_the_decimated_preview_mesh_reads_and_lies_in_the_layout(clean_blender, arkit_scan):
    """The scan's 10k-face preview PLY: read with Blender's importer, in the layout's frame."""
    from roomrecon_addon.blender.mesh_processing import read_mesh_file
    from roomrecon_addon.core.mesh_processing.process import check_original

    path = realdata_path("roomscanalpha", "mesh_preview_decimated.ply")
    mesh = read_mesh_file(path, y_up=True)
    # 9997 faces in the file, of which 5658 distinct (one of them degenerate).
    assert 5600 <= mesh.face_count <= 5658 and len(mesh.vertices) == 5244
    assert len(clean_blender.data.objects) == 0, "reading leaves the Blender file as it was"
    heights = mesh.vertices[:, 2]
    assert heights.min() == pytest.approx(arkit_scan.layout.floor_height, abs=0.1)
    assert heights.max() == pytest.approx(arkit_scan.layout.ceiling_height, abs=0.3)
    warnings = check_original(mesh, arkit_scan.layout, str(path))
    assert all("outside the layout" in w for w in warnings)
