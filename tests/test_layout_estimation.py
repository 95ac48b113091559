"""Layout estimation: a scan without a layout gets one from its fused walls, floor and
ceiling, closed where the room is closed and open where it is open."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core.errors import RoomReconError
from roomrecon_addon.core.layout import Layout, layout_from_corners, signed_area
from roomrecon_addon.core.mesh_processing.layout_estimation import (ESTIMATED_SOURCE,
                                                                    WallCandidate,
                                                                    estimate_layout,
                                                                    room_outline)
from roomrecon_addon.core.triangle_mesh import TriangleMesh, concatenate


def layout_points(layout: Layout) -> np.ndarray:
    """The corners of a layout, with an open chain's last end too."""
    points = [wall.start for wall in layout.walls]
    if not layout.closed:
        points.append(layout.walls[-1].end)
    return np.array(points)


def corner_errors(estimated: Layout, truth: Layout) -> np.ndarray:
    """Each true corner's distance to its estimated one, matched one to one."""
    got, want = layout_points(estimated), layout_points(truth)
    assert len(got) == len(want), (got.round(3).tolist(), want.tolist())
    distances = np.linalg.norm(got[:, None] - want[None], axis=2)
    assert len(set(distances.argmin(axis=0))) == len(want), distances.round(3)
    return distances.min(axis=0)


def camera_positions(scan) -> np.ndarray:
    return np.array([frame.camera_to_world[:3, 3] for frame in scan.frames])


@pytest.fixture(scope="module")
def fused_rooms(tmp_path_factory):
    """The L-shaped and the open simulated rooms, scanned along their whole walk (120
    frames; small colour images, since only the depth is fused) and fused."""
    bpy = pytest.importorskip("bpy")
    from roomrecon_addon.blender.simulated_scan import generate_scan
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh
    from roomrecon_addon.core.simulation.capture import CaptureSettings

    rooms = {}
    for name in ("lshape", "open"):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        path = generate_scan(name, tmp_path_factory.mktemp(name) / "scan", seed=0,
                             capture=CaptureSettings(frames=120, width=160, height=120),
                             pixels_per_metre=20)
        scan = load_scan(path)
        rooms[name] = scan, fused_mesh(scan.frames)
    return rooms


def test_the_sample_room_is_estimated_closed_with_every_corner_within_5_cm(
        small_sample_fused):
    scan, original = small_sample_fused
    estimated = estimate_layout(original, camera_positions(scan))
    assert estimated.closed and len(estimated.walls) == 4
    assert corner_errors(estimated, scan.layout).max() < 0.05
    assert abs(estimated.floor_height - scan.layout.floor_height) < 0.03
    assert abs(estimated.ceiling_height - scan.layout.ceiling_height) < 0.03
    assert signed_area(estimated.corners()) < 0, "walls run clockwise seen from above"
    assert estimated.source == ESTIMATED_SOURCE


@pytest.mark.parametrize("name, closed, walls", [("lshape", True, 6), ("open", False, 3)])
def test_lshaped_and_open_rooms_are_estimated_with_every_corner_within_5_cm(
        fused_rooms, name, closed, walls):
    """The L's reflex corner too; the open room stays open where it has no wall, its two
    free ends where its walls end."""
    scan, original = fused_rooms[name]
    estimated = estimate_layout(original, camera_positions(scan))
    assert estimated.closed is closed and len(estimated.walls) == walls
    assert corner_errors(estimated, scan.layout).max() < 0.05
    centre = camera_positions(scan)[:, :2].mean(axis=0)
    for wall in estimated.walls:  # each normal faces the room the cameras are in
        assert (centre - wall.start) @ wall.normal[:2] > 0


def box_room_mesh(corners: np.ndarray, floor: float, ceiling: float, step: float = 0.1
                  ) -> TriangleMesh:
    """A room's inside surface as fine triangles facing into it: a wall per consecutive
    pair of the clockwise `corners`, floor and ceiling over their bounding box."""
    parts = []
    for start, end in zip(corners, np.roll(corners, -1, axis=0)):
        parts.append(_grid(np.array([*start, floor]), np.array([*(end - start), 0.0]),
                           np.array([0.0, 0.0, ceiling - floor]), step))
    low, high = corners.min(axis=0), corners.max(axis=0)
    size = high - low
    parts.append(_grid(np.array([*low, floor]), np.array([size[0], 0.0, 0.0]),
                       np.array([0.0, size[1], 0.0]), step))
    parts.append(_grid(np.array([*low, ceiling]), np.array([0.0, size[1], 0.0]),
                       np.array([size[0], 0.0, 0.0]), step))
    return concatenate(parts)


def _grid(origin: np.ndarray, u: np.ndarray, v: np.ndarray, step: float) -> TriangleMesh:
    """A parallelogram origin + s u + t v as a triangle grid, facing along u x v."""
    nu = max(1, int(np.ceil(np.linalg.norm(u) / step)))
    nv = max(1, int(np.ceil(np.linalg.norm(v) / step)))
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    vertices = origin + s.reshape(-1, 1) * u + t.reshape(-1, 1) * v
    index = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return TriangleMesh(vertices, faces)


def test_a_room_that_is_not_manhattan_and_its_furniture():
    """A pentagon with no right angle is found exactly; a cabinet in front of a wall (the
    wall visible above it) is furniture, not a wall."""
    corners = np.array([[0.0, 0.0], [-0.6, 3.0], [2.5, 4.4], [5.2, 2.6], [4.4, -0.3]])
    room = box_room_mesh(corners, 0.0, 2.5)
    cabinet = _grid(np.array([1.0, 0.3, 0.0]), np.array([0.0, 0.0, 1.2]),
                    np.array([2.0, 0.0, 0.0]), 0.1)  # facing +y, 1.2 m high
    cameras = np.array([[2.0, 2.0, 1.5], [3.0, 1.5, 1.4]])
    estimated = estimate_layout(concatenate([room, cabinet]), cameras)
    truth = layout_from_corners(corners, 0.0, 2.5)
    assert estimated.closed and len(estimated.walls) == 5
    assert corner_errors(estimated, truth).max() < 0.01
    assert abs(estimated.floor_height) < 0.01 and abs(estimated.ceiling_height - 2.5) < 0.01


def test_a_wall_found_twice_at_two_angles_does_not_open_the_room():
    """The real scan's east wall is found as two lines 10 degrees apart, and the shorter one
    meets the next wall more tightly; a one-to-one choice of successors then left the true
    wall without one and the room open. Every loop is looked at instead."""
    def wall(point, direction, span):
        direction = np.asarray(direction, float)
        return WallCandidate(np.asarray(point, float), direction / np.linalg.norm(direction),
                             span, 2.0)

    square = [wall((0, 0), (0, 1), (0.1, 3.9)), wall((0, 4), (1, 0), (0.1, 3.9)),
              wall((4, 4), (0, -1), (0.1, 3.8)), wall((4, 0), (-1, 0), (0.1, 3.9))]
    twice = wall((3.8, 2.0), (0.2, -1.95), (0.0, 1.95))
    cameras = np.array([[2.0, 2.0], [1.0, 3.0]])
    corners, closed = room_outline(square + [twice], cameras)
    assert closed
    np.testing.assert_allclose(np.sort(corners, axis=0),
                               np.sort([[0, 0], [0, 4], [4, 4], [4, 0]], axis=0), atol=1e-9)


def test_a_mesh_with_no_walls_is_refused_with_a_reason():
    floor = _grid(np.zeros(3), np.array([4.0, 0.0, 0.0]), np.array([0.0, 4.0, 0.0]), 0.2)
    ceiling = _grid(np.array([0.0, 0.0, 2.5]), np.array([0.0, 4.0, 0.0]),
                    np.array([4.0, 0.0, 0.0]), 0.2)
    with pytest.raises(RoomReconError, match="wall"):
        estimate_layout(concatenate([floor, ceiling]), np.array([[2.0, 2.0, 1.5]]), source="x")


def test_the_real_scan_without_its_annotation_gets_a_closed_room_on_its_walls():
    """At least 4 walls, each within 3 cm of the fused wall surface above the furniture (a
    cabinet row stands 15 cm in front of the south wall), the floor within 3 cm of -1.33 m."""
    pytest.importorskip("open3d")
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh
    from roomrecon_addon.core.mesh_processing.surface_fit import MeshFaces

    scan = load_scan(realdata_path("roomscanalpha"))
    mesh = fused_mesh(scan.frames)
    estimated = estimate_layout(mesh, camera_positions(scan))
    assert estimated.closed and len(estimated.walls) >= 4
    assert abs(estimated.floor_height - -1.33) < 0.03
    faces = MeshFaces.of(mesh)
    for number, wall in enumerate(estimated.walls):
        offset = faces.centroids[:, :2] - wall.start
        across, along = offset @ wall.normal[:2], offset @ wall.direction
        near = ((np.abs(across) < 0.1) & (along > 0) & (along < wall.length)
                & (faces.normals[:, :2] @ wall.normal[:2] > 0.9)
                & (faces.centroids[:, 2] > estimated.floor_height + 1.0))
        assert faces.areas[near].sum() > 0.3, number
        order = np.argsort(np.abs(across[near]))
        cumulative = np.cumsum(faces.areas[near][order])
        median = np.abs(across[near])[order][np.searchsorted(cumulative, cumulative[-1] / 2)]
        assert median < 0.03, (number, median)
