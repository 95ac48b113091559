"""Mesh processing (paper section 3.4): loop check, MBB, filtering, remeshing, M_combined."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core.errors import LayoutError, RoomReconError
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.mesh_processing.loop_check import check_loop
from roomrecon_addon.core.mesh_processing.mbb import minimum_bounding_box
from roomrecon_addon.core.mesh_processing.filtering import (REMOVED_DISTANCE, REMOVED_NORMAL,
                                                            REMOVED_OUTSIDE, FilterSettings,
                                                            filter_mesh)
from roomrecon_addon.core.mesh_processing.process import (MeshProcessingSettings, check_original,
                                                          process_mesh)
from roomrecon_addon.core.simulation.room import load_room
from roomrecon_addon.core.pipeline.timing import StepClock
from roomrecon_addon.core.triangle_mesh import (TriangleMesh, boundary_edge_count,
                                                canonical_order, euler_characteristic,
                                                unique_rows)

bpy = pytest.importorskip("bpy")
from roomrecon_addon.blender.mesh_processing import mathutils_cdt  # noqa: E402

ROOM = layout_from_corners([[0, 0], [0, 4], [5, 4], [5, 0]], 0.0, 2.6)


def square(centre, normal, size=0.02) -> TriangleMesh:
    """Two triangles of a small square facing `normal`."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(normal, [0, 0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    c = np.asarray(centre, float)
    vertices = np.array([c - a * size - b * size, c + a * size - b * size,
                         c + a * size + b * size, c - a * size + b * size])
    return TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]))


def squares(specs) -> TriangleMesh:
    from roomrecon_addon.core.triangle_mesh import concatenate

    return concatenate([square(c, n) for c, n in specs])


def test_loop_check_tells_closed_from_open_and_rejects_crossings():
    assert check_loop(ROOM).closed
    opened = layout_from_corners([[0, 3], [0, 0], [4, 0], [4, 3]], 0, 2.5, closed=False)
    loop = check_loop(opened)
    assert not loop.closed and len(loop.outline) == 4
    bowtie = layout_from_corners([[0, 0], [2, 2], [2, 0], [0, 2]], 0, 2.5)
    with pytest.raises(LayoutError, match="crosses itself"):
        check_loop(bowtie)


def test_minimum_bounding_box_of_a_rotated_rectangle():
    angle = np.radians(30)
    axis = np.array([np.cos(angle), np.sin(angle)])
    across = np.array([-axis[1], axis[0]])
    corners = np.array([[0, 0], axis * 6, axis * 6 + across * 2.5, across * 2.5]) + [1, 2]
    box = minimum_bounding_box(np.vstack([corners, corners.mean(axis=0)]))
    assert (box.width, box.height) == pytest.approx((6.0, 2.5))
    np.testing.assert_allclose(box.align, axis, atol=1e-12)
    np.testing.assert_allclose(box.center, corners.mean(axis=0), atol=1e-12)


def test_each_filter_removes_what_it_should():
    mesh = squares([
        ([0.02, 2.0, 1.3], [1, 0, 0]),    # on wall 0: distance
        ([0.07, 2.0, 1.3], [1, 0, 0]),    # 7 cm from wall 0, parallel: normal
        ([0.07, 2.0, 1.3], [0, 1, 0]),    # 7 cm from wall 0, perpendicular: kept
        ([2.5, 2.0, 0.5], [0, 0, 1]),     # 50 cm above the floor: kept
        ([2.5, 2.0, 0.01], [0, 0, 1]),    # on the floor: distance
        ([-0.5, 2.0, 1.3], [1, 0, 0]),    # behind wall 0: outside the loop
        ([2.5, 2.0, 2.8], [0, 0, -1]),    # above the ceiling: outside
        ([2.5, 3.93, 1.0], [0, -1, 0]),   # 7 cm from wall 1, parallel: normal
    ])
    reasons = filter_mesh(mesh, ROOM, check_loop(ROOM)).reasons.reshape(-1, 2)[:, 0]
    assert reasons.tolist() == [REMOVED_DISTANCE, REMOVED_NORMAL, 0, 0, REMOVED_DISTANCE,
                                REMOVED_OUTSIDE, REMOVED_OUTSIDE, REMOVED_NORMAL]
    loose = FilterSettings(distance=0.01, normal_band=0.02, loop_based=False)
    relaxed = filter_mesh(mesh, ROOM, check_loop(ROOM), loose).reasons.reshape(-1, 2)[:, 0]
    assert relaxed[1] == 0 and relaxed[5] == 0


def process(layout, original=None) -> tuple:
    original = original or squares([([2.5, 2.0, 0.5], [0, 0, 1])])
    clock = StepClock()
    result = process_mesh(layout, original, MeshProcessingSettings(), mathutils_cdt, clock)
    return result, clock


@pytest.mark.parametrize("name", ["sample", "lshape"])
def test_closed_rooms_remesh_into_one_closed_labelled_surface(name):
    layout = load_room(name).layout()
    result, clock = process(layout)
    remeshed = result.layout_mesh
    assert boundary_edge_count(remeshed) == 0
    assert euler_characteristic(remeshed) == 2
    count = len(layout.walls)
    assert set(np.unique(remeshed.labels)) == set(range(count + 2))
    assert set(np.unique(result.combined.labels)) == set(range(-1, count + 2))
    assert set(clock.timings_ms) == {"layout_fitting", "layout_parsing", "loop_check",
                                     "form_floor_ceiling", "mesh_processing"}


def test_remeshed_planes_face_into_the_room_on_a_five_per_metre_grid():
    result, _ = process(ROOM)
    mesh = result.layout_mesh
    normals, centroids = mesh.face_normals(), mesh.face_centroids()
    for index, wall in enumerate(ROOM.walls):
        faces = mesh.labels == index
        assert (normals[faces] @ wall.normal > 0.999).all()
        used = np.unique(mesh.faces[faces])
        columns = int(np.ceil(wall.length * 5)) + 1
        assert len(used) == columns * (int(np.ceil(2.6 * 5)) + 1)
    assert (normals[mesh.labels == 4][:, 2] > 0.999).all()
    assert (normals[mesh.labels == 5][:, 2] < -0.999).all()
    assert np.allclose(centroids[mesh.labels == 5][:, 2], 2.6)


def test_an_open_room_uses_its_hull_and_stays_open_on_the_missing_side():
    layout = load_room("open").layout()
    result, _ = process(layout)
    assert not result.loop.closed
    assert boundary_edge_count(result.layout_mesh) > 0
    floor = result.layout_mesh.labels == len(layout.walls)
    area = result.layout_mesh.face_areas()[floor].sum()
    assert area == pytest.approx(5 * 4, rel=1e-6)


def test_the_real_scan_layout_with_its_11_cm_wall_remeshes_watertight(roomscanalpha):
    from roomrecon_addon.core.formats import load_scan

    layout = load_scan(roomscanalpha).layout
    result, _ = process(layout)
    assert boundary_edge_count(result.layout_mesh) == 0
    assert euler_characteristic(result.layout_mesh) == 2
    short = int(np.argmin([w.length for w in layout.walls]))
    assert (result.layout_mesh.labels == short).sum() >= 2


@pytest.mark.parametrize("mesh, problem", [
    (TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), int)), "empty"),
    (square([2500, 2000, 1300], [1, 0, 0], size=500), "millimetres"),
    (square([30, 30, 1], [1, 0, 0], size=2), "encloses only"),
])
def test_bad_meshes_get_a_clear_error(mesh, problem):
    with pytest.raises(RoomReconError, match=problem):
        check_original(mesh, ROOM, "mesh.ply")


def _box_distance(box, points):
    local = (points - box.center) @ box.rotation
    q = np.abs(local) - box.half
    return np.abs(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))


def test_filtering_the_fused_sample_room_removes_planes_and_keeps_furniture(small_sample_scan,
                                                                           small_sample_fused):
    """Against the simulator's truth: >= 99 % of faces on the true planes removed, >= 95 % of
    furniture faces farther than 10 cm from every plane kept."""
    from roomrecon_addon.core.mesh_processing.filtering import plane_distances
    from roomrecon_addon.core.simulation.geometry import room_geometry
    from roomrecon_addon.core.simulation.room import room_from_document

    scan, original = small_sample_fused
    room = room_from_document(json.loads((small_sample_scan / "gt" / "room.json").read_text()))
    truth = room.layout()
    centroids = original.face_centroids()
    everywhere = np.ones(len(centroids), bool)
    to_planes = np.abs(plane_distances(truth, everywhere, centroids, 0.0)[0]).min(axis=1)
    to_furniture = np.min([_box_distance(b, centroids) for b in room_geometry(room).boxes], axis=0)
    on_planes = (to_planes < 0.03) & (to_furniture > 0.10)
    furniture = (to_furniture < 0.03) & (to_planes > 0.10)
    assert on_planes.sum() > 10000 and furniture.sum() > 1000
    keep = filter_mesh(original, scan.layout, check_loop(scan.layout)).keep
    assert (~keep[on_planes]).mean() >= 0.99
    assert keep[furniture].mean() >= 0.95


def test_canonical_order_lists_a_reordered_mesh_the_same_way(small_sample_fused):
    _, original = small_sample_fused
    rng = np.random.default_rng(3)
    renumber = rng.permutation(len(original.vertices))
    faces = np.argsort(renumber)[original.faces][rng.permutation(original.face_count)]
    turns = rng.integers(0, 3, len(faces))
    faces = faces[np.arange(len(faces))[:, None], (turns[:, None] + np.arange(3)) % 3]
    shuffled = canonical_order(TriangleMesh(original.vertices[renumber], faces))
    canonical = canonical_order(original)
    assert np.array_equal(shuffled.vertices, canonical.vertices)
    assert np.array_equal(shuffled.faces, canonical.faces)
    normals = canonical.face_normals()
    assert np.allclose(np.sort(normals, axis=0), np.sort(original.face_normals(), axis=0))


def test_unique_rows_is_numpys_unique_along_rows():
    rng = np.random.default_rng(5)
    values = np.round(rng.uniform(-1, 1, (5000, 3)), 2)
    values = np.vstack([values, values[:700], [[0.0, -0.0, 0.5], [-0.0, 0.0, 0.5]]])
    rng.shuffle(values)
    expected, expected_inverse = np.unique(values, axis=0, return_inverse=True)
    rows, inverse = unique_rows(values)
    assert np.array_equal(rows, expected)
    assert np.array_equal(inverse, expected_inverse.reshape(-1))
    assert unique_rows(np.zeros((0, 3)))[0].shape == (0, 3)


def test_simplification_halves_the_faces_and_stays_on_the_fused_surface(small_sample_fused):
    """The paper's 50 % of the faces, with every fused vertex within a few millimetres of the
    simplified surface (20 mm voxels): no folded collapse pulls the mesh off the walls, as
    Open3D's quadric decimation did (58 mm on this scan)."""
    import open3d as o3d

    from roomrecon_addon.core.mesh_processing.fusion import fuse_depth, simplify

    scan, _ = small_sample_fused
    fused = fuse_depth(scan.frames)
    simplified = simplify(fused, 0.5)
    assert abs(simplified.face_count - fused.face_count / 2) <= 0.01 * fused.face_count
    referenced = np.zeros(len(simplified.vertices), bool)
    referenced[simplified.faces.ravel()] = True
    assert referenced.all()
    surface = o3d.t.geometry.RaycastingScene()
    surface.add_triangles(o3d.core.Tensor(simplified.vertices.astype(np.float32)),
                          o3d.core.Tensor(simplified.faces.astype(np.uint32)))
    distance = surface.compute_distance(o3d.core.Tensor(fused.vertices.astype(np.float32)))
    distance = distance.numpy()
    assert np.percentile(distance, 99) < 0.004 and distance.max() < 0.03  # Open3D: 6.9, 58 mm


def test_fusing_the_same_scan_twice_gives_the_same_mesh(small_sample_fused):
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh

    scan, original = small_sample_fused
    again = fused_mesh(scan.frames)
    assert np.array_equal(again.vertices, original.vertices)
    assert np.array_equal(again.faces, original.faces)


def test_fused_sample_room_agrees_with_its_layout(small_sample_fused):
    from roomrecon_addon.core.mesh_processing.plane_agreement import plane_agreement

    scan, original = small_sample_fused
    report = plane_agreement(original, scan.layout)
    for name, row in report.items():
        assert row["faces"] > 1000 and row["median_m"] < 0.02, (name, row)


def test_fusing_the_real_scan_gives_a_floor_on_the_layout_floor(roomscanalpha):
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fuse_depth
    from roomrecon_addon.core.mesh_processing.plane_agreement import plane_agreement

    scan = load_scan(roomscanalpha)
    fused = fuse_depth(scan.frames)
    assert 250_000 < fused.face_count < 400_000
    report = plane_agreement(fused, scan.layout)
    assert report["floor"]["median_m"] < 0.02
    assert report["floor"]["faces"] > 10000


def test_process_mesh_operator_builds_m_combined_with_semantics(addon, small_sample_scan):
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    bpy.context.scene.roomrecon.mesh.separate_objects = True
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    combined = bpy.data.objects["M_combined"]
    labels = np.empty(len(combined.data.polygons), dtype=np.int32)
    combined.data.attributes["rr_semantic"].data.foreach_get("value", labels)
    assert set(np.unique(labels)) == {-1, 0, 1, 2, 3, 4, 5}
    assert [m.name for m in combined.data.materials] == ["RR wall", "RR floor", "RR ceiling",
                                                         "RR object"]
    for name in ("Wall_00_mesh", "Floor_mesh", "Ceiling_mesh", "Objects"):
        assert name in bpy.data.objects
    assert bpy.data.objects["M_original"].hide_viewport
    assert "kept" in bpy.context.scene.roomrecon.mesh_status
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}  # a re-run replaces the first
    assert [c.name for c in bpy.data.collections if c.name.startswith("Mesh Processing")] == \
        ["Mesh Processing"]
    assert not any(o.name.startswith("M_combined.") for o in bpy.data.objects)


def test_process_mesh_on_a_layout_only_scan_fails_cleanly(addon):
    bpy.ops.roomrecon.import_scan(filepath=str(realdata_path("roomplan", "libroom", "Room.json")))
    before = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(RuntimeError, match="needs depth maps"):
        bpy.ops.roomrecon.process_mesh()
    assert sorted(o.name for o in bpy.data.objects) == before


def test_fusion_grows_its_voxel_hash_map_beyond_the_first_capacity(small_sample_scan):
    """A grid started far too small for the room grows as Open3D needs, and gives the same
    surface as one reserved large up front."""
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import FusionSettings, fuse_depth

    frames = load_scan(small_sample_scan).frames
    small = fuse_depth(frames, FusionSettings(block_count=16))
    large = fuse_depth(frames, FusionSettings(block_count=20000))
    assert small.face_count > 1000
    np.testing.assert_array_equal(small.faces, large.faces)
    np.testing.assert_allclose(small.vertices, large.vertices, atol=1e-6)


def test_fusion_keeps_a_surface_seen_by_min_views_depth_maps():
    """A wall 1 m away seen by four depth maps is a surface with the default (four views,
    Open3D's own), and none when five are asked for; two maps make one with two views."""
    from roomrecon_addon.core.errors import RoomReconError
    from roomrecon_addon.core.mesh_processing.fusion import FusionSettings, fuse_depth
    from roomrecon_addon.core.scan import Frame, Intrinsics
    from roomrecon_addon.core.texturing.borrowed_depth import HeldDepth

    camera = Intrinsics(80.0, 80.0, 39.5, 29.5, 80, 60)
    depth = HeldDepth(Path("wall.png"), "held", 80, 60, 1.0, np.ones((60, 80), np.float32))
    frames = [Frame(f"view_{n}", Path("wall.png"), camera, np.eye(4), float(n), depth=depth)
              for n in range(4)]
    mesh = fuse_depth(frames, FusionSettings())
    assert FusionSettings().min_views == 4 and mesh.face_count > 100
    assert np.abs(mesh.vertices[:, 2] - 1.0).max() < 0.02
    with pytest.raises(RoomReconError, match="no surface"):
        fuse_depth(frames, FusionSettings(min_views=5))
    assert fuse_depth(frames[:2], FusionSettings(min_views=2)).face_count == mesh.face_count
