"""planeopt (plane texels with joint pose optimisation), checked on a box room rendered from
known textures at known poses, and end to end on the simulated sample room."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.errors import RoomReconError
from roomrecon_addon.core.texturing.image_sampling import sample_bilinear
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.evaluation.metrics import psnr
from roomrecon_addon.core.plane_frames import layout_plane_frames
from roomrecon_addon.core.scan import DepthSource, Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics, rotation_about
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.baselines.planeopt import PlaneOptSettings, plane_texel_texture
from roomrecon_addon.core.texturing.plane_lookup import plane_image
from roomrecon_addon.core.triangle_mesh import TriangleMesh, concatenate

K = base_intrinsics(320, 240, 70.0)
LAYOUT = layout_from_corners([[0, 0], [0, 3], [3, 3], [3, 0]], 0.0, 2.4)
PLANES = layout_plane_frames(LAYOUT)
WALL, BEHIND, CEILING = 0, 2, 5
#: Cameras facing wall 0 (x = 0) and the floor in front of it; wall 2 and the ceiling are
#: behind or above every one of them.
EYES = [((2.0, 1.0, 1.4), (0.0, 1.2, 0.9)), ((2.0, 1.8, 1.4), (0.0, 1.8, 0.9)),
        ((2.2, 1.4, 1.6), (0.0, 1.5, 0.5)), ((1.8, 2.2, 1.3), (0.0, 2.6, 1.0)),
        ((1.6, 0.6, 1.5), (0.0, 0.4, 0.8))]
TRUE_POSES = [looking_at(np.array(eye), np.array(target)) for eye, target in EYES]
#: The object: a small square 2 mm in front of wall 0.
OBJECT_CENTRE = np.array([0.002, 1.5, 1.0])
DENSITY = 100.0
#: The ground-truth plane images of conftest's small_sample_scan (px/m).
SAMPLE_DENSITY = 100.0


def texture(plane: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A smooth colour pattern (detail down to 9 cm) at plane coordinates (x right, y up)."""
    phase = 1.3 * plane
    tau = 2 * np.pi
    red = 0.5 + 0.18 * np.sin(tau * x / 0.31 + phase) * np.cos(tau * y / 0.23) \
        + 0.12 * np.sin(tau * (x + 0.7 * y) / 0.11 + phase)
    green = 0.5 + 0.2 * np.cos(tau * y / 0.17 + 2 * phase + 3 * x) + 0.1 * np.sin(tau * x / 0.13)
    blue = 0.45 + 0.15 * np.sin(tau * (x - y) / 0.19 + phase) \
        + 0.1 * np.cos(tau * x / 0.4) * np.sin(tau * y / 0.09)
    return np.stack([red, green, blue], axis=-1)


def truth_at(plane: int, points: np.ndarray) -> np.ndarray:
    """The true colour of world points on a plane."""
    frame = PLANES[plane]
    offset = points - frame.center
    return texture(plane, offset @ frame.right, offset @ frame.up)


def render(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The RGB image and the depth map a camera inside the box room sees."""
    rows, columns = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(columns - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)], -1)
    directions = rays @ pose[:3, :3].T
    centre = pose[:3, 3]
    distances = []
    for frame in PLANES:
        facing = directions @ frame.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            distance = (frame.center - centre) @ frame.normal / facing
        distances.append(np.where((facing < 0) & (distance > 0), distance, np.inf))
    distances = np.array(distances)
    nearest = distances.argmin(axis=0)
    depth = distances.min(axis=0)
    points = centre + directions * depth[..., None]
    image = np.zeros((*depth.shape, 3))
    for plane in range(len(PLANES)):
        image[nearest == plane] = truth_at(plane, points[nearest == plane])
    return image, depth


def photographed(folder, name: str, true_pose: np.ndarray, reported: np.ndarray) -> Frame:
    """A photo (with its depth map) taken at `true_pose` and reported at `reported`."""
    image, depth = render(true_pose)
    cv2.imwrite(str(folder / f"{name}.png"), (np.clip(image, 0, 1) * 255).round()
                .astype(np.uint8)[..., ::-1])
    np.save(folder / f"{name}_depth.npy", depth.astype(np.float32))
    return Frame(name, folder / f"{name}.png", K, reported, 0.0,
                 DepthSource(folder / f"{name}_depth.npy", "npy", K.width, K.height))


def grid(centre, right, up, width: float, height: float, cells: int, label: int
         ) -> TriangleMesh:
    """A width x height rectangle of 2 x cells^2 triangles facing right x up."""
    x, y = np.meshgrid(np.linspace(-width / 2, width / 2, cells + 1),
                       np.linspace(-height / 2, height / 2, cells + 1))
    vertices = centre + x.reshape(-1, 1) * right + y.reshape(-1, 1) * up
    faces = []
    for row in range(cells):
        for column in range(cells):
            a = row * (cells + 1) + column
            faces += [[a, a + 1, a + cells + 2], [a, a + cells + 2, a + cells + 1]]
    faces = np.array(faces)
    mesh = TriangleMesh(vertices, faces)
    normal = np.cross(right, up)
    flip = mesh.face_normals() @ normal < 0
    faces[flip] = faces[flip][:, ::-1]
    return TriangleMesh(vertices, faces, np.full(len(faces), label))


def room_mesh() -> TriangleMesh:
    """The box room's six planes (labels 0..5) and the small object square (label -1)."""
    planes = [grid(f.center, f.right, f.up, f.width, f.height, 8, label)
              for label, f in enumerate(PLANES)]
    square = grid(OBJECT_CENTRE, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.4,
                  0.4, 4, -1)
    return concatenate(planes + [square])


def perturbed(pose: np.ndarray, shift, axis, degrees: float) -> np.ndarray:
    """The pose moved by `shift` (m) and turned by `degrees` about `axis`."""
    moved = pose.copy()
    moved[:3, :3] = rotation_about(np.array(axis, float), np.radians(degrees)) @ pose[:3, :3]
    moved[:3, 3] += shift
    return moved


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (degrees) between two camera-to-world poses."""
    cosine = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return (float(np.linalg.norm(a[:3, 3] - b[:3, 3])),
            float(np.degrees(np.arccos(np.clip(cosine, -1, 1)))))


def seen_by_a_camera(points: np.ndarray, margin: float = 4.0) -> np.ndarray:
    """Points every ray of which reaches some camera's image well inside its border."""
    seen = np.zeros(points.shape[:-1], bool)
    for pose in TRUE_POSES:
        camera = (points - pose[:3, 3]) @ pose[:3, :3]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K.fx * camera[..., 0] / camera[..., 2] + K.cx
            v = K.fy * camera[..., 1] / camera[..., 2] + K.cy
        seen |= (camera[..., 2] > 0.1) & (u > margin) & (u < K.width - 1 - margin) & \
            (v > margin) & (v < K.height - 1 - margin)
    return seen


def wall_psnr(mesh: TriangleMesh, atlas) -> float:
    """PSNR of wall 0's plane image against its true texture where a camera sees it."""
    image, textured = plane_image(PLANES[WALL], mesh, atlas, np.nonzero(mesh.labels == WALL)[0],
                                  DENSITY)
    points = PLANES[WALL].pixel_grid(DENSITY)
    keep = textured & seen_by_a_camera(points)
    assert keep.mean() > 0.4
    return psnr(image, truth_at(WALL, points), keep)


@pytest.fixture(scope="module")
def exact(tmp_path_factory):
    """The room textured from photos whose poses are exact."""
    folder = tmp_path_factory.mktemp("planeopt_exact")
    photos = [photographed(folder, f"photo{i}", pose, pose) for i, pose in enumerate(TRUE_POSES)]
    mesh = room_mesh()
    reports = []
    textured = plane_texel_texture(mesh, photos, LAYOUT, PlaneOptSettings(iterations=2),
                                   lambda fraction, text: reports.append((fraction, text)))
    return (mesh, *textured, reports)


@pytest.fixture(scope="module")
def misplaced(tmp_path_factory):
    """Photos 1 and 3 reported a centimetre and 0.3 degrees off: the room textured without
    pose optimisation, with it from the colours alone (no depth), and with depth too."""
    folder = tmp_path_factory.mktemp("planeopt_misplaced")
    reported = list(TRUE_POSES)
    reported[1] = perturbed(TRUE_POSES[1], [0.0, 0.008, -0.006], [0.3, 1.0, 0.2], 0.3)
    reported[3] = perturbed(TRUE_POSES[3], [0.006, -0.005, 0.006], [1.0, -0.2, 0.5], 0.3)
    photos = [photographed(folder, f"photo{i}", true, pose)
              for i, (true, pose) in enumerate(zip(TRUE_POSES, reported))]
    colour_only = [replace(photo, depth=None) for photo in photos]
    mesh = room_mesh()
    unoptimised = PlaneOptSettings(iterations=0)
    return {"photos": photos,
            "fixed": plane_texel_texture(mesh, colour_only, LAYOUT, unoptimised),
            "photometric": plane_texel_texture(mesh, colour_only, LAYOUT),
            "with_depth": plane_texel_texture(mesh, photos, LAYOUT)}


def test_texels_reproduce_the_wall_texture_from_exact_poses(exact):
    _, mesh, atlas, photos, _ = exact
    assert wall_psnr(mesh, atlas) >= 30.0
    for photo, pose in zip(photos, TRUE_POSES):
        translation, rotation = pose_error(photo.camera_to_world, pose)
        assert translation < 0.003 and rotation < 0.1, (photo.name, translation, rotation)


def test_progress_is_reported_per_round_and_photo_up_to_done(exact):
    reports = exact[-1]
    fractions = [fraction for fraction, _ in reports]
    assert fractions == sorted(fractions) and fractions[0] >= 0 and fractions[-1] == 1.0
    texts = [text for _, text in reports]
    for number in (1, 2):
        assert sum(text.startswith(f"PlaneOpt round {number}: pose of") for text in texts) == \
            len(TRUE_POSES)


def test_every_plane_image_is_a_power_of_two_square_with_the_objects_image_last(exact):
    _, mesh, atlas, _, _ = exact
    assert len(atlas.images) == len(PLANES) + 1 and atlas.patches == []
    for image in atlas.images:
        assert image.dtype == np.float32 and image.shape[0] == image.shape[1]
        assert image.shape[0] & (image.shape[0] - 1) == 0
        assert 0.0 <= image.min() and image.max() <= 1.0
    assert set(atlas.face_atlas[mesh.labels == -1]) == {len(PLANES)}


def test_faces_no_photo_sees_stay_untextured_and_seen_faces_get_texture(exact):
    _, mesh, atlas, _, _ = exact
    for plane in (BEHIND, CEILING):
        assert np.all(atlas.face_atlas[mesh.labels == plane] == -1)
    corners = mesh.vertices[mesh.faces]
    on_wall = mesh.labels == WALL
    fully_seen = seen_by_a_camera(corners).all(axis=1)
    unseen = ~seen_by_a_camera(corners, margin=-3.0).any(axis=1) & \
        ~seen_by_a_camera(corners.mean(axis=1), margin=-3.0)
    assert (on_wall & fully_seen).sum() >= 30 and (on_wall & unseen).sum() >= 10
    assert np.all(atlas.face_atlas[on_wall & fully_seen] == WALL)
    assert np.all(atlas.face_atlas[on_wall & unseen] == -1)


def test_uvs_take_a_face_corner_to_the_texel_holding_its_colour(exact):
    """A wall vertex in the middle of the photos: its UV names a texel centre holding the
    point's true colour, and the next texels right and up hold the colours a texel along the
    plane's right and up axes."""
    _, mesh, atlas, _, _ = exact
    faces = np.nonzero((mesh.labels == WALL) & (atlas.face_atlas == WALL))[0]
    corners = mesh.vertices[mesh.faces[faces]]
    distance = np.linalg.norm(corners - [0.0, 1.5, 1.125], axis=2)
    face, corner = np.unravel_index(np.argmin(distance), distance.shape)
    vertex = corners[face, corner]
    u, v = atlas.uvs[faces[face], corner]
    image = atlas.images[WALL]
    side = image.shape[0]
    column, row = u * side - 0.5, (1 - v) * side - 0.5
    np.testing.assert_allclose([column, row], np.round([column, row]), atol=1e-6)
    colour = image[int(round(row)), int(round(column))]
    np.testing.assert_allclose(colour, truth_at(WALL, vertex), atol=0.03)
    step = PlaneOptSettings().texel_m
    texel_right, texel_up = truth_at(WALL, vertex + PLANES[WALL].right * step), \
        truth_at(WALL, vertex + PLANES[WALL].up * step)
    np.testing.assert_allclose(image[int(round(row)), int(round(column)) + 1], texel_right,
                               atol=0.03)
    np.testing.assert_allclose(image[int(round(row)) - 1, int(round(column))], texel_up,
                               atol=0.03)


def test_object_vertices_take_the_colour_the_photos_show_there(exact):
    _, mesh, atlas, _, _ = exact
    faces = np.nonzero(mesh.labels == -1)[0]
    image = atlas.images[-1]
    side = image.shape[0]
    uvs = atlas.uvs[faces].reshape(-1, 2)
    colours = sample_bilinear(image, uvs[:, 0] * side - 0.5, (1 - uvs[:, 1]) * side - 0.5)
    points = mesh.vertices[mesh.faces[faces]].reshape(-1, 3)
    np.testing.assert_allclose(colours, truth_at(WALL, points), atol=0.06)


def test_photometric_optimisation_undoes_small_pose_errors_and_sharpens_the_texture(misplaced):
    """From the colours alone (no depth maps): the misplaced photos come at least twice as
    close to their true poses, the exact ones stay within a few millimetres, and the wall's
    texture gets clearly closer to the truth."""
    photos, optimised = misplaced["photos"], misplaced["photometric"][2]
    for index in (1, 3):
        before = pose_error(photos[index].camera_to_world, TRUE_POSES[index])
        after = pose_error(optimised[index].camera_to_world, TRUE_POSES[index])
        assert after[0] < 0.5 * before[0] and after[1] < 0.5 * before[1], (index, before, after)
    for index in (0, 2, 4):
        translation, rotation = pose_error(optimised[index].camera_to_world, TRUE_POSES[index])
        assert translation < 0.004 and rotation < 0.15, (index, translation, rotation)
    without = wall_psnr(*misplaced["fixed"][:2])
    with_poses = wall_psnr(*misplaced["photometric"][:2])
    assert with_poses > without + 1.0, (without, with_poses)


def test_depth_on_the_planes_brings_every_pose_to_the_truth(misplaced):
    """With depth maps the geometric term pins each photo to the planes: every pose ends
    within a millimetre of the truth and the texture is as good as from exact poses."""
    for photo, pose in zip(misplaced["with_depth"][2], TRUE_POSES):
        translation, rotation = pose_error(photo.camera_to_world, pose)
        assert translation < 0.001 and rotation < 0.05, (photo.name, translation, rotation)
    assert wall_psnr(*misplaced["with_depth"][:2]) >= 40.0


def test_photos_come_back_as_new_frames_in_order(misplaced):
    photos, returned = misplaced["photos"], misplaced["fixed"][2]
    assert [p.name for p in returned] == [p.name for p in photos]
    for before, after in zip(photos, returned):
        np.testing.assert_array_equal(before.camera_to_world, after.camera_to_world)
        assert before is not after and before.camera_to_world is not after.camera_to_world


def test_without_a_layout_the_planes_are_fitted_to_their_faces(tmp_path):
    """The walls' texel grids then run along the wall and up, as with the layout."""
    photos = [photographed(tmp_path, f"photo{i}", pose, pose) for i, pose in enumerate(TRUE_POSES)]
    mesh, atlas, _ = plane_texel_texture(room_mesh(), photos, None, PlaneOptSettings(iterations=0))
    assert wall_psnr(mesh, atlas) >= 30.0


def test_impossible_inputs_say_what_is_missing(tmp_path):
    mesh = room_mesh()
    photo = photographed(tmp_path, "photo", TRUE_POSES[0], TRUE_POSES[0])
    with pytest.raises(RoomReconError, match="no face labelled"):
        plane_texel_texture(replace(mesh, labels=np.full(mesh.face_count, -1)), [photo], LAYOUT)
    with pytest.raises(RoomReconError, match="none of the 1 photos"):
        plane_texel_texture(mesh, [replace(photo, camera_to_world=np.full((4, 4), np.nan))],
                            LAYOUT)
    with pytest.raises(RoomReconError, match="larger texels"):
        plane_texel_texture(mesh, [photo], LAYOUT, PlaneOptSettings(texel_m=0.0002))
    triangle = layout_from_corners([[0, 0], [0, 3], [3, 0]], 0.0, 2.4)
    with pytest.raises(RoomReconError, match="plane label 5, but the layout has only 5"):
        plane_texel_texture(mesh, [photo], triangle)


def test_the_sample_room_is_textured_nearly_everywhere_and_near_its_true_planes(
        small_sample_scan, small_sample_processed):
    """End to end on the simulated sample room (M_combined from its fused depth, C_sampled):
    nearly every layout face is textured, and the plane images (where not hidden by
    furniture) come clearly closer to the true planes with the pose optimisation than
    without; a wrong texel mapping scores about 19 dB here."""
    pytest.importorskip("open3d")
    from roomrecon_addon.core.capture_plan.frame_sampling import (frame_blurriness,
                                                                  sample_sharp_frames)

    scan, processed = small_sample_processed
    combined = processed.combined
    sampled = sample_sharp_frames(scan.frames, [frame_blurriness(f) for f in scan.frames])
    photos = [scan.frames[i] for i in sampled]
    frames = layout_plane_frames(scan.layout)
    scores = {}
    for iterations in (0, 2):
        mesh, atlas, _ = plane_texel_texture(combined, photos, scan.layout,
                                             PlaneOptSettings(texel_m=0.01, iterations=iterations))
        assert np.mean(atlas.face_atlas[mesh.labels >= 0] >= 0) > 0.9
        scores[iterations] = np.mean([plane_psnr(small_sample_scan, frame, mesh, atlas, index)
                                      for index, frame in enumerate(frames)])
    assert scores[2] >= 28.5 and scores[2] >= scores[0] + 1.0, scores


def plane_psnr(scan_dir, frame, mesh: TriangleMesh, atlas, label: int) -> float:
    """PSNR of a plane's image against the simulator's gt/planes (100 px/m), where textured
    and not hidden by furniture."""
    image, textured = plane_image(frame, mesh, atlas, np.nonzero(mesh.labels == label)[0],
                                  SAMPLE_DENSITY)
    planes = scan_dir / "gt" / "planes"
    truth = cv2.cvtColor(cv2.imread(str(planes / f"{frame.name}.png")), cv2.COLOR_BGR2RGB)
    hidden = cv2.imread(str(planes / f"{frame.name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    return psnr(image, truth / 255.0, textured & ~hidden)


def test_the_texturing_step_runs_planeopt_and_reports_each_pose_change(tmp_path):
    """texture_mesh with method planeopt (as batch and the operator call it): its atlas, the
    photos at their optimised poses, and the pose change of each in the report."""
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh

    reported = list(TRUE_POSES)
    reported[1] = perturbed(TRUE_POSES[1], [0.0, 0.008, -0.006], [0.3, 1.0, 0.2], 0.3)
    photos = [photographed(tmp_path, f"photo{i}", true, pose)
              for i, (true, pose) in enumerate(zip(TRUE_POSES, reported))]
    settings = TexturingSettings(method="planeopt", planeopt_iterations=2)
    result = texture_mesh(room_mesh(), photos, settings, LAYOUT, None)
    summary = result.summary()
    assert summary["method"] == "planeopt" and summary["photos"] == len(photos)
    assert wall_psnr(result.mesh, result.atlas) >= 30.0
    changes = {change["photo"]: change for change in summary["pose_changes"]}
    assert set(changes) == {photo.name for photo in photos}
    assert changes["photo1"]["translation_m"] > 0.005
    assert changes["photo0"]["translation_m"] < 0.003
    assert pose_error(result.frames[1].camera_to_world, TRUE_POSES[1])[0] < 0.003
    assert "planeopt" in summary["timings_ms"]
