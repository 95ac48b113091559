"""Gap filling's parts with exact answers: which faces the photos leave, which frames see
them, and how their candidates join the photos'."""

from __future__ import annotations

import numpy as np

from roomrecon_addon.core.scan import Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.gap_filling import (gap_frames, uncovered_faces,
                                                        with_gap_candidates)
from roomrecon_addon.core.texturing.views import Candidates
from test_texturing_views import frame, wall

K = base_intrinsics(320, 240, 60.0)


def candidates(faces, views) -> Candidates:
    count = len(faces)
    return Candidates(np.array(faces), np.array(views), np.ones(count), np.zeros((count, 3)))


def test_a_photo_wins_every_face_it_sees_and_scan_frames_take_the_rest():
    photos = candidates([0, 1, 1], [0, 0, 1])
    frames = candidates([1, 2, 3, 3], [0, 0, 0, 1])
    assert uncovered_faces(5, photos).tolist() == [False, False, True, True, True]
    joined = with_gap_candidates(photos, frames, photo_count=2)
    assert list(zip(joined.faces.tolist(), joined.views.tolist())) == \
        [(0, 0), (1, 0), (1, 1), (2, 2), (3, 2), (3, 3)]


def test_gap_frames_are_chosen_by_the_uncovered_area_they_add():
    """A wall x = 0 (2 m); its left half is covered. A frame looking at the right half wins;
    one looking at the covered half adds nothing; one facing away sees nothing."""
    mesh = wall(cells=8)
    uncovered = mesh.face_centroids()[:, 1] > 1.0
    left = Frame("left", None, K, looking_at(np.array([1.5, 0.5, 1.0]),
                                             np.array([0.0, 0.5, 1.0])), 0.0)
    right = Frame("right", None, K, looking_at(np.array([1.5, 1.5, 1.0]),
                                               np.array([0.0, 1.5, 1.0])), 0.0)
    away = Frame("away", None, K, looking_at(np.array([1.5, 1.0, 1.0]),
                                             np.array([3.0, 1.0, 1.0])), 0.0)
    chosen, left_over = gap_frames(mesh, uncovered, [left, away, right])
    assert chosen[0] == 2 and 1 not in chosen
    assert left_over.sum() < uncovered.sum() and not (left_over & ~uncovered).any()


def test_gap_frames_count_only_what_their_depth_maps_let_them_see(tmp_path):
    """Two frames see the whole wall x = 0 from 3 m; in the first, something 1.5 m away
    hides the left half (its depth map says so). The second is chosen, and the first adds
    nothing after it: the choice follows what each frame can texture, not its frustum."""
    from roomrecon_addon.core.texturing.gap_filling import GapFillSettings
    from roomrecon_addon.core.texturing.views import ViewSettings, view_candidates

    mesh = wall()
    depth = np.full((30, 40), 3.0)
    depth[:, :20] = 1.5
    hidden = frame(tmp_path, "hidden", (3.0, 1, 1), depth=depth)
    clear = frame(tmp_path, "clear", (3.0, 1.0, 1.05), depth=np.full((30, 40), 3.0))
    everything = np.ones(mesh.face_count, bool)
    chosen, left_over = gap_frames(mesh, everything, [hidden, clear])
    assert chosen == [1]
    seen = view_candidates(mesh, [clear], None, ViewSettings(
        max_angle_deg=GapFillSettings().max_angle_deg))
    assert set(np.nonzero(~left_over)[0].tolist()) == set(seen.faces.tolist())


def test_a_large_frame_fills_gaps_decoded_reduced_with_its_camera_scaled(tmp_path):
    import cv2

    from roomrecon_addon.core.camera import project_points
    from roomrecon_addon.core.texturing.gap_filling import reduced_frames

    k = base_intrinsics(1920, 1440, 60.0)
    image = np.zeros((1440, 1920, 3), np.uint8)
    cv2.circle(image, (1500, 400), 40, (0, 0, 255), -1)
    cv2.imwrite(str(tmp_path / "big.jpg"), image)
    pose = looking_at(np.array([1.5, 1.0, 1.0]), np.array([0.0, 1.0, 1.0]))
    big = Frame("big", tmp_path / "big.jpg", k, pose, 0.0)
    (small,), (rgb,) = reduced_frames([big])
    assert rgb.shape == (360, 480, 3) and small.intrinsics.width == 480
    point = big.camera_center + 2.0 * (pose[:3, :3] @ np.array(
        [(1500 - k.cx) / k.fx, (400 - k.cy) / k.fy, 1.0]))
    pixel = np.round(project_points(small, point)[0]).astype(int)
    assert rgb[pixel[1], pixel[0], 0] > 200  # the red disc, where the scaled camera sees it
