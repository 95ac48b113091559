"""View candidates and data costs: projection, angle, occlusion, depth and sharpness."""

from __future__ import annotations

import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.scan import DepthSource, Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.atlas import uv_texels
from roomrecon_addon.core.texturing.views import (Candidates, ViewSettings, open3d_ray_blocker,
                                                  remove_photometric_outliers, view_candidates)
from roomrecon_addon.core.triangle_mesh import TriangleMesh, concatenate

pytest.importorskip("open3d")
K = base_intrinsics(160, 120, 70.0)


def wall(size=2.0, cells=8) -> TriangleMesh:
    """A wall in the plane x = 0 facing +x, from (0, 0, 0) to (0, size, size)."""
    steps = np.linspace(0, size, cells + 1)
    vertices = np.array([[0.0, y, z] for z in steps for y in steps])
    faces = []
    for row in range(cells):
        for column in range(cells):
            a = row * (cells + 1) + column
            b, c, d = a + 1, a + cells + 1, a + cells + 2
            faces += [[a, b, d], [a, d, c]]
    faces = np.array(faces)
    mesh = TriangleMesh(vertices, faces)
    flip = mesh.face_normals()[:, 0] < 0
    faces[flip] = faces[flip][:, ::-1]
    return TriangleMesh(vertices, faces)


def frame(tmp_path: Path, name: str, eye, target=(0, 1, 1), blur: float = 0.0,
          depth: np.ndarray | None = None) -> Frame:
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    image = (rng.random((K.height, K.width, 3)) * 255).astype(np.uint8)
    if blur:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    path = tmp_path / f"{name}.png"
    cv2.imwrite(str(path), image)
    result = Frame(name, path, K, looking_at(np.array(eye, float), np.array(target, float)), 0.0)
    if depth is not None:
        np.save(tmp_path / f"{name}_depth.npy", depth.astype(np.float32))
        result.depth = DepthSource(tmp_path / f"{name}_depth.npy", "npy", depth.shape[1],
                                   depth.shape[0])
    return result


def faces_of(candidates: Candidates, view: int) -> set:
    return set(candidates.faces[candidates.views == view].tolist())


def test_a_facing_camera_sees_every_face_and_one_behind_sees_none(tmp_path):
    mesh = wall()
    frames = [frame(tmp_path, "front", (3.0, 1, 1)), frame(tmp_path, "behind", (-3.0, 1, 1))]
    candidates = view_candidates(mesh, frames, open3d_ray_blocker(mesh))
    assert faces_of(candidates, 0) == set(range(mesh.face_count))
    assert faces_of(candidates, 1) == set()


def test_the_angle_threshold_and_the_image_bounds_are_respected(tmp_path):
    mesh = wall()
    oblique = frame(tmp_path, "oblique", (1.0, 3.5, 1), target=(0, 1, 1))  # about 68 degrees
    close = frame(tmp_path, "close", (0.7, 1, 1))  # sees only the middle of the wall
    candidates = view_candidates(mesh, [oblique, close], None)
    assert faces_of(candidates, 0) == set()
    loose = view_candidates(mesh, [oblique], None, ViewSettings(max_angle_deg=75))
    assert faces_of(loose, 0)
    assert 0 < len(faces_of(candidates, 1)) < mesh.face_count


def test_an_occluder_hides_the_faces_behind_it(tmp_path):
    mesh = wall()
    square = TriangleMesh(np.array([[1.0, 0.8, 0.8], [1.0, 1.2, 0.8], [1.0, 1.2, 1.2],
                                    [1.0, 0.8, 1.2]]), np.array([[0, 1, 2], [0, 2, 3]]))
    scene = concatenate([mesh, square])
    front = frame(tmp_path, "front", (3.0, 1, 1))
    candidates = view_candidates(mesh, [front], open3d_ray_blocker(scene))
    seen = faces_of(candidates, 0)
    centres = mesh.face_centroids()
    behind = (np.abs(centres[:, 1] - 1) < 0.2) & (np.abs(centres[:, 2] - 1) < 0.2)
    assert behind.any()
    assert not (seen & set(np.nonzero(behind)[0].tolist()))
    assert len(seen) > mesh.face_count / 2


def test_depth_maps_veto_faces_that_something_else_stands_in_front_of(tmp_path):
    mesh = wall()
    depth = np.full((30, 40), 3.0)
    depth[:, :20] = 1.5  # something 1.5 m away fills the left half of the view
    front = frame(tmp_path, "front", (3.0, 1, 1), depth=depth)
    candidates = view_candidates(mesh, [front], None)
    seen = faces_of(candidates, 0)
    assert 0 < len(seen) < mesh.face_count


def test_faces_the_camera_sees_through_are_not_painted_with_what_lies_beyond(tmp_path):
    """Where the frame's depth lies well behind the wall (a doorway, a window, a plane still
    off), the room beyond would be painted onto it: those faces have no view there."""
    mesh = wall()
    depth = np.full((30, 40), 3.0)
    depth[:, :20] = 4.5  # the left half of the view looks 1.5 m through the wall
    depth[:, 20:] = 3.1  # the right half: the wall, measured 10 cm behind the plane
    front = frame(tmp_path, "front", (3.0, 1, 1), depth=depth)
    seen = faces_of(view_candidates(mesh, [front], None), 0)
    through = np.nonzero(mesh.face_centroids()[:, 1] < 0.9)[0]  # the image's left: -y
    on_wall = np.nonzero(mesh.face_centroids()[:, 1] > 1.1)[0]
    assert set(on_wall.tolist()) <= seen and not seen & set(through.tolist())


def test_sharper_views_get_lower_costs(tmp_path):
    mesh = wall()
    sharp = frame(tmp_path, "sharp", (3.0, 1, 1))
    blurry = frame(tmp_path, "blurry", (3.0, 1.01, 1), blur=2.0)
    candidates = view_candidates(mesh, [sharp, blurry], None)
    costs = candidates.costs
    assert costs[candidates.views == 0].mean() < costs[candidates.views == 1].mean()
    assert costs.min() == pytest.approx(0.0) and costs.max() <= 1.0
    area = view_candidates(mesh, [sharp, blurry], None, ViewSettings(data_term="area"))
    assert abs(area.quality[area.views == 0].mean() - area.quality[area.views == 1].mean()) \
        < 0.05 * area.quality.mean()


def test_photometric_outliers_are_removed():
    faces = np.array([0, 0, 0, 0, 1, 1])
    colours = np.array([[0.5, 0.5, 0.5], [0.52, 0.5, 0.5], [0.49, 0.51, 0.5], [0.95, 0.1, 0.1],
                        [0.2, 0.2, 0.2], [0.9, 0.9, 0.9]])
    candidates = Candidates(faces, np.arange(6), np.ones(6), colours)
    kept = remove_photometric_outliers(candidates)
    assert kept.views.tolist() == [0, 1, 2, 4, 5]


def test_face_adjacency_pairs_faces_sharing_an_edge():
    from roomrecon_addon.core.triangle_mesh import face_adjacency

    mesh = wall(cells=2)
    pairs = {tuple(sorted(p)) for p in face_adjacency(mesh.faces).tolist()}
    # 8 triangles of a 2x2 grid: 4 diagonals inside the cells + 4 edges between cells.
    assert len(pairs) == 8


def test_view_selection_prefers_the_sharp_view_and_keeps_patches_whole(tmp_path):
    from roomrecon_addon.core.texturing.view_selection import select_face_views

    mesh = wall()
    frames = [frame(tmp_path, "blurry", (3.0, 1.0, 1), blur=2.0),
              frame(tmp_path, "sharp", (3.0, 1.05, 1))]
    selection = select_face_views(mesh, frames, open3d_ray_blocker(mesh))
    assert selection.textured_share == 1.0
    assert set(selection.labels.tolist()) == {2}


def test_plane_images_from_the_atlas_reproduce_what_the_camera_saw(tmp_path):
    """A camera photographs a smooth pattern on a wall; the wall's plane image looked up in
    the atlas through the faces' UVs gives the pattern again."""
    from roomrecon_addon.core.layout import layout_from_corners
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.texturing.atlas import build_atlas
    from roomrecon_addon.core.texturing.plane_lookup import plane_image
    from roomrecon_addon.core.texturing.views import load_rgb

    layout = layout_from_corners([[0, 0], [0, 2], [2, 2], [2, 0]], 0.0, 2.0)
    plane = layout_plane_frames(layout)[0]

    def pattern(points):
        s = (points - plane.center) @ plane.right
        t = (points - plane.center) @ plane.up
        return np.stack([0.5 + 0.4 * np.sin(3 * s), 0.5 + 0.4 * np.cos(2 * t),
                         0.5 + 0.2 * np.sin(2 * s + t)], axis=-1)

    camera = Frame("photo", tmp_path / "photo.png", base_intrinsics(320, 320, 80.0),
                   looking_at(np.array([1.6, 1.0, 1.0]), plane.center), 0.0)
    k = camera.intrinsics
    rows, columns = np.mgrid[0:k.height, 0:k.width]
    rays = np.stack([(columns - k.cx) / k.fx, (rows - k.cy) / k.fy, np.ones_like(rows, float)], -1)
    directions = rays @ camera.camera_to_world[:3, :3].T
    t = (plane.center - camera.camera_center) @ plane.normal / (directions @ plane.normal)
    seen = pattern(camera.camera_center + directions * t[..., None])
    cv2.imwrite(str(camera.image_path), (np.clip(seen, 0, 1) * 255).round().astype(np.uint8)[..., ::-1])
    mesh = wall()
    labels = np.ones(mesh.face_count, dtype=np.int64)
    atlas = build_atlas(mesh, labels, [camera], [load_rgb(camera)])
    image, textured = plane_image(plane, mesh, atlas, np.arange(mesh.face_count),
                                  pixels_per_metre=100)
    truth = pattern(plane.pixel_grid(100))
    assert textured.mean() > 0.95
    assert psnr(image, truth, textured) >= 35.0


def test_an_atlas_holds_one_patch_per_view_region_and_maps_faces_back(tmp_path):
    """Two views split a wall; at points inside its faces the atlas, through the faces' UVs
    (interpolated linearly, as a renderer does), gives what the face's view saw there."""
    from roomrecon_addon.core.camera import project_points
    from roomrecon_addon.core.texturing.image_sampling import sample_bilinear
    from roomrecon_addon.core.texturing.atlas import build_atlas, texture_patches
    from roomrecon_addon.core.texturing.views import load_rgb

    mesh = wall()
    frames = [frame(tmp_path, "left", (3.0, 0.5, 1), blur=3.0),
              frame(tmp_path, "right", (3.0, 1.5, 1), blur=3.0)]
    images = [load_rgb(f) for f in frames]
    left = mesh.face_centroids()[:, 1] < 1.0
    labels = np.where(left, 1, 2)
    labels[0] = 0  # one face no view sees
    patches = texture_patches(mesh, labels)
    assert sorted(label for label, _ in patches) == [1, 2]
    atlas = build_atlas(mesh, labels, frames, images)
    assert len(atlas.images) == 1 and atlas.images[0].shape[0] in (256, 512, 1024)
    assert atlas.untextured.tolist() == [True] + [False] * (mesh.face_count - 1)
    weights = np.array([0.2, 0.3, 0.5])
    for face in (5, 100):
        uv = weights @ atlas.uvs[face]
        from_atlas = sample_bilinear(atlas.images[0], *uv_texels(uv[None], atlas.images[0]))
        view = labels[face] - 1
        pixel = project_points(frames[view], weights @ mesh.vertices[mesh.faces[face]])[0]
        from_view = sample_bilinear(images[view], pixel[None, 0], pixel[None, 1])
        np.testing.assert_allclose(from_atlas, from_view, atol=0.01)


def test_8_bit_photos_give_what_float_photos_give(tmp_path):
    """Texturing holds its photos as 8-bit RGB (read_rgb8, a quarter of float32's memory):
    the candidates, their colours and data terms, and the atlas (to 8-bit rounding) are those
    of 0..1 floats."""
    from roomrecon_addon.core.texturing.atlas import build_atlas
    from roomrecon_addon.core.texturing.views import load_rgb, read_rgb8, view_candidates

    mesh = wall()
    frames = [frame(tmp_path, "left", (3.0, 0.5, 1)), frame(tmp_path, "right", (3.0, 1.5, 1))]
    eight_bit, floats = [read_rgb8(f) for f in frames], [load_rgb(f) for f in frames]
    assert all(image.dtype == np.uint8 for image in eight_bit)
    from_8_bit = view_candidates(mesh, frames, None, images=eight_bit)
    from_float = view_candidates(mesh, frames, None, images=floats)
    assert len(from_8_bit.faces) > mesh.face_count
    np.testing.assert_array_equal(from_8_bit.faces, from_float.faces)
    np.testing.assert_allclose(from_8_bit.colours, from_float.colours, atol=1e-6)
    # The grey of 8-bit RGB is rounded to 8 bits: the data terms agree to that rounding.
    np.testing.assert_allclose(from_8_bit.quality, from_float.quality, rtol=0.02)
    labels = np.where(mesh.face_centroids()[:, 1] < 1.0, 1, 2)
    atlas_8_bit = build_atlas(mesh, labels, frames, eight_bit)
    atlas_float = build_atlas(mesh, labels, frames, floats)
    assert atlas_8_bit.images[0].dtype == np.float32
    # Rectified patches are resampled: an 8-bit photo gives texels within one 8-bit level.
    np.testing.assert_allclose(atlas_8_bit.images[0], atlas_float.images[0], atol=1 / 255)


def test_a_long_thin_patch_gets_an_atlas_it_fits_in():
    """A strip of faces seen across a whole photo: small in area, wider than the atlas the
    area alone would ask for."""
    from roomrecon_addon.core.errors import RoomReconError
    from roomrecon_addon.core.texturing.atlas import Patch, pack

    strip = Patch(1, np.arange(3), (0, 0, 1900, 50))
    assert pack([strip]) == [(2048, 256)] and strip.offset == (0, 0)
    with pytest.raises(RoomReconError, match="at most 8192 px"):
        pack([Patch(1, np.arange(3), (0, 0, 9000, 50))])


def test_patches_beyond_one_4096_atlas_go_into_more_atlases_of_4096():
    """Twelve 1500x1000 patches (18 Mpx) need more than one 4096 atlas: two 4096 wide rather
    than one of 8192 (four times the memory); a 5000 px patch still gets the 8192 it needs."""
    from roomrecon_addon.core.texturing.atlas import Patch, pack

    patches = [Patch(1, np.arange(3), (0, 0, 1500, 1000)) for _ in range(12)]
    sizes = pack(patches)
    assert sizes == [(4096, 4096), (4096, 2048)]  # the last as tall as its two shelves need
    for patch in patches:
        x, y = patch.offset
        assert x + 1500 <= 4096 and y + 1000 <= 4096
    placed = {(p.atlas, p.offset) for p in patches}
    assert len(placed) == 12
    assert pack([Patch(1, np.arange(3), (0, 0, 5000, 100))]) == [(8192, 256)]
