"""The texturing step's parts with exact answers: the method's photos, seamlesstex's chart
alignment, colormapopt's vertex-colour atlas and the method setting."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.camera import project_points
from roomrecon_addon.core.errors import RoomReconError, ScanFormatError
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.plane_frames import layout_plane_frames
from roomrecon_addon.core.scan import Frame
from roomrecon_addon.core.settings import TexturingSettings, load_settings
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.pipeline import method_photos
from roomrecon_addon.core.texturing.views import load_rgb, read_rgb8
from test_texturing_views import wall

K = base_intrinsics(320, 320, 80.0)
PLANE = layout_plane_frames(layout_from_corners([[0, 0], [0, 2], [2, 2], [2, 0]], 0.0, 2.0))[0]


def pattern(points: np.ndarray) -> np.ndarray:
    """A smooth colour pattern on the wall x = 0, with detail at a few centimetres."""
    s = (points - PLANE.center) @ PLANE.right
    t = (points - PLANE.center) @ PLANE.up
    return np.stack([0.5 + 0.3 * np.sin(9 * s) * np.cos(7 * t),
                     0.5 + 0.3 * np.cos(11 * t + 2 * s), 0.5 + 0.2 * np.sin(5 * s + 8 * t)], -1)


def photograph(path, pose: np.ndarray) -> None:
    """What a pinhole camera at `pose` sees of the pattern (every ray meets the wall)."""
    rows, columns = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(columns - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones_like(rows, float)], -1)
    directions = rays @ pose[:3, :3].T
    centre = pose[:3, 3]
    t = (PLANE.center - centre) @ PLANE.normal / (directions @ PLANE.normal)
    seen = pattern(centre + directions * t[..., None])
    cv2.imwrite(str(path), (np.clip(seen, 0, 1) * 255).round().astype(np.uint8)[..., ::-1])


def test_methods_texture_from_their_own_photos():
    frames = [Frame(f"f{i}", None, K, np.eye(4), float(i)) for i in range(6)]
    recaptured = [Frame("photo", None, K, np.eye(4), 0.0)]
    assert method_photos(TexturingSettings(method="mvstex"), frames, [1, 4], recaptured) == \
        [frames[1], frames[4]]
    assert method_photos(TexturingSettings(), frames, [1, 4], recaptured) == recaptured
    with pytest.raises(RoomReconError, match="C_recaptured"):
        method_photos(TexturingSettings(method="ours-seamlesstex"), frames, [1], [])


def test_an_unknown_method_in_a_settings_file_names_the_file(tmp_path):
    path = tmp_path / "settings.json"
    path.write_text(json.dumps({"texturing": {"method": "magic"}}))
    with pytest.raises(ScanFormatError, match="settings.json.*one of"):
        load_settings(path)
    path.write_text(json.dumps({"texturing": {"method": "colormapopt", "smoothness": 1}}))
    assert load_settings(path).texturing.method == "colormapopt"


TRUE_POSES = [looking_at(np.array([1.6, 0.8, 1.0]), np.array([0.0, 0.8, 1.0])),
              looking_at(np.array([1.6, 1.3, 1.0]), np.array([0.0, 1.3, 1.0]))]


def split_wall(tmp_path, second_pose: np.ndarray):
    """A wall whose left part is textured by an exact photo and the rest by a second photo
    reported at `second_pose`."""
    frames = []
    for index, (truth, pose) in enumerate(zip(TRUE_POSES, [TRUE_POSES[0], second_pose])):
        photograph(tmp_path / f"view{index}.png", truth)
        frames.append(Frame(f"view{index}", tmp_path / f"view{index}.png", K, pose, 0.0))
    mesh = wall(cells=16)
    labels = np.where(mesh.face_centroids()[:, 1] < 1.2, 1, 2)
    return mesh, labels, frames, [read_rgb8(f) for f in frames]


def test_chart_alignment_leaves_registered_charts_where_they_are(tmp_path):
    from roomrecon_addon.core.texturing.chart_alignment import align_charts

    mesh, labels, frames, images = split_wall(tmp_path, TRUE_POSES[1])
    assert np.all(align_charts(mesh, labels, frames, images, search_px=4) == 0)


def test_chart_alignment_undoes_a_small_pose_error(tmp_path):
    """Two photos split a wall; the second one's reported pose is a centimetre off. The
    search shifts its chart by the pixel error that pose error makes on the seam."""
    from roomrecon_addon.core.texturing.chart_alignment import align_charts

    reported = TRUE_POSES[1].copy()
    reported[:3, 3] += [0.0, 0.012, -0.008]
    mesh, labels, frames, images = split_wall(tmp_path, reported)
    true_poses = TRUE_POSES
    centroids = mesh.face_centroids()
    shifts = align_charts(mesh, labels, frames, images, search_px=4)
    assert np.all(shifts[labels == 1] == 0), "the larger chart is the anchor"
    seam = (np.abs(centroids[:, 1] - 1.2) < 0.15) & (labels == 2)
    points = centroids[seam]
    expected = (project_points(Frame("", None, K, true_poses[1], 0), points)[0]
                - project_points(frames[1], points)[0]).mean(axis=0)
    assert np.linalg.norm(expected) > 1.5
    np.testing.assert_allclose(shifts[labels == 2][0], expected, atol=0.35)


def test_vertex_colours_bake_into_an_atlas_that_reproduces_them():
    """Each face's cell interpolates its vertex colours linearly: a colour that is linear in
    position comes back exactly from the atlas through the UVs."""
    from roomrecon_addon.core.texturing.baselines.colormap import vertex_colour_atlas
    from roomrecon_addon.core.texturing.plane_lookup import plane_image

    mesh = wall(cells=6)
    colours = np.stack([0.1 + 0.4 * mesh.vertices[:, 1], 0.2 + 0.3 * mesh.vertices[:, 2],
                        0.5 + 0.1 * mesh.vertices[:, 1] - 0.1 * mesh.vertices[:, 2]], -1)
    textured = np.ones(mesh.face_count, bool)
    textured[3] = False
    atlas = vertex_colour_atlas(mesh, colours.astype(np.float32), textured)
    assert atlas.images[0].shape[0] & (atlas.images[0].shape[0] - 1) == 0
    assert atlas.untextured.tolist() == [False] * 3 + [True] + [False] * (mesh.face_count - 4)
    image, seen = plane_image(PLANE, mesh, atlas, np.arange(mesh.face_count),
                              pixels_per_metre=50)
    points = PLANE.pixel_grid(50)[seen]
    expected = np.stack([0.1 + 0.4 * points[:, 1], 0.2 + 0.3 * points[:, 2],
                         0.5 + 0.1 * points[:, 1] - 0.1 * points[:, 2]], -1)
    assert seen.mean() > 0.9
    np.testing.assert_allclose(image[seen], expected, atol=0.02)


def test_a_textured_wall_rendered_from_its_photo_pose_gives_the_photo_back(tmp_path):
    """Local evaluation's renderer: the atlas seen through the camera that made it shows what
    that camera saw, and the depth is the distance along the optical axis."""
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.texturing.atlas import build_atlas
    from roomrecon_addon.core.texturing.view_rendering import render_view

    mesh = wall(cells=8)
    pose = looking_at(np.array([1.6, 1.0, 1.0]), np.array([0.0, 1.0, 1.0]))
    photograph(tmp_path / "photo.png", pose)
    camera = Frame("photo", tmp_path / "photo.png", K, pose, 0.0)
    photo = load_rgb(camera)
    atlas = build_atlas(mesh, np.ones(mesh.face_count, int), [camera], [photo])
    view = render_view(mesh, atlas, camera)
    seen = view.textured(atlas)
    assert seen.mean() > 0.5  # the 2 m wall fills the middle of an 80 degree view from 1.6 m
    assert psnr(view.image, photo, seen) > 35.0
    np.testing.assert_allclose(view.depth[seen], 1.6, atol=1e-4)
    assert np.all(view.faces[~seen] == -1)


@pytest.mark.parametrize("rectified", [True, False])
def test_an_oblique_photo_textures_large_flat_faces_without_perspective_error(tmp_path,
                                                                            rectified):
    """A photo 50 degrees off a wall made of two 2 m triangles: texture coordinates run
    linearly across a face, so a crop of the perspective photo puts its middle centimetres
    off; the rectified patch (texels on the plane) reproduces the wall. seamlesstex's shifts
    keep the crop, which shows what rectification is for."""
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.texturing.atlas import build_atlas
    from roomrecon_addon.core.texturing.plane_lookup import plane_image

    mesh = wall(cells=1)
    target = np.array([0.0, 1.0, 1.0])
    turn = np.radians(50)
    pose = looking_at(target + 2.0 * np.array([np.cos(turn), np.sin(turn), 0.0]), target)
    photograph(tmp_path / "photo.png", pose)
    camera = Frame("photo", tmp_path / "photo.png", K, pose, 0.0)
    shifts = None if rectified else np.zeros((mesh.face_count, 2))
    atlas = build_atlas(mesh, np.ones(mesh.face_count, int), [camera], [read_rgb8(camera)],
                        shifts)
    assert (atlas.patches[0].warp is not None) == rectified
    image, seen = plane_image(PLANE, mesh, atlas, np.arange(mesh.face_count), 100)
    truth = pattern(PLANE.pixel_grid(100))
    in_view = seen & (project_points(camera, PLANE.pixel_grid(100))[1] > 0)
    pixels = project_points(camera, PLANE.pixel_grid(100))[0]
    in_view &= (pixels[..., 0] > 2) & (pixels[..., 0] < K.width - 3) & \
        (pixels[..., 1] > 2) & (pixels[..., 1] < K.height - 3)
    assert in_view.mean() > 0.3
    score = psnr(image, truth, in_view)
    assert score > 30.0 if rectified else score < 25.0, score
