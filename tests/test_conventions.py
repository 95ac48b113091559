"""Axis conventions: ARKit <-> Blender worlds, OpenGL <-> OpenCV cameras, Blender lenses."""

from __future__ import annotations

import numpy as np
import pytest

from roomrecon_addon.core import conventions
from roomrecon_addon.core.formats.blender_lens import (blender_camera_settings,
                                                       intrinsics_from_blender)
from roomrecon_addon.core.scan import Intrinsics, k_average


def random_pose(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = q, rng.normal(size=3)
    return pose


def test_arkit_up_becomes_blender_up_and_arkit_forward_becomes_blender_minus_y():
    up, toward_viewer = np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    np.testing.assert_allclose(conventions.arkit_points_to_blender(up), [0, 0, 1])
    np.testing.assert_allclose(conventions.arkit_points_to_blender(toward_viewer), [0, -1, 0])
    np.testing.assert_allclose(conventions.ARKIT_TO_BLENDER[:3, :3] @ [1.0, 2.0, 3.0], [1, -3, 2])


def test_world_conversions_round_trip():
    points = np.random.default_rng(0).normal(size=(10, 3))
    back = conventions.blender_points_to_arkit(conventions.arkit_points_to_blender(points))
    np.testing.assert_allclose(back, points)
    np.testing.assert_allclose(conventions.arkit_xz_to_blender_xy([[1.0, 2.0]]), [[1.0, -2.0]])


def test_opengl_camera_looks_along_minus_z_and_opencv_along_plus_z():
    gl_pose = random_pose(np.random.default_rng(1))
    cv_pose = conventions.opengl_to_opencv_camera(gl_pose)
    np.testing.assert_allclose(cv_pose[:3, 2], -gl_pose[:3, 2])
    np.testing.assert_allclose(cv_pose[:3, 1], -gl_pose[:3, 1])
    np.testing.assert_allclose(cv_pose[:3, 0], gl_pose[:3, 0])
    np.testing.assert_allclose(conventions.opencv_to_opengl_camera(cv_pose), gl_pose)


def test_arkit_camera_round_trips_through_blender_opencv():
    pose = random_pose(np.random.default_rng(2))
    blender = conventions.arkit_camera_to_blender_opencv(pose)
    np.testing.assert_allclose(conventions.blender_opencv_to_arkit_camera(blender), pose,
                               atol=1e-12)
    assert np.linalg.det(blender[:3, :3]) == pytest.approx(1.0)


def test_column_major_matches_simd_layout():
    matrix = np.arange(16.0).reshape(4, 4)
    values = conventions.matrix_to_column_major(matrix)
    assert values[12:15] == [3.0, 7.0, 11.0]
    np.testing.assert_array_equal(conventions.column_major_to_matrix(values), matrix)


@pytest.mark.parametrize("k", [Intrinsics(500, 500, 319.5, 239.5, 640, 480),
                               Intrinsics(1428.4, 1428.4, 958.99, 725.38, 1920, 1440),
                               Intrinsics(1600, 1600, 700.2, 980.7, 1440, 1920),
                               Intrinsics(500, 520, 300, 250, 640, 480)])
def test_blender_camera_settings_round_trip(k):
    back = intrinsics_from_blender(blender_camera_settings(k))
    np.testing.assert_allclose([back.fx, back.fy, back.cx, back.cy], [k.fx, k.fy, k.cx, k.cy])


def test_centred_principal_point_needs_no_shift():
    settings = blender_camera_settings(Intrinsics(500, 500, 319.5, 239.5, 640, 480))
    assert settings.shift_x == pytest.approx(0) and settings.shift_y == pytest.approx(0)
    assert settings.lens == pytest.approx(500 * 36 / 640)


def test_intrinsics_rescale_keeps_the_pixel_centre_convention():
    k = Intrinsics(100, 100, 49.5, 39.5, 100, 80)
    half = k.scaled_to(50, 40)
    assert (half.fx, half.cx, half.cy) == (50, 24.5, 19.5)


def test_k_average_is_the_mean_of_the_frames_intrinsics():
    from roomrecon_addon.core.scan import Frame

    def frame(k):
        return Frame("f", None, k, np.eye(4), 0.0)

    frames = [frame(Intrinsics(500, 502, 320, 240, 640, 480)),
              frame(Intrinsics(510, 508, 318, 242, 640, 480))]
    average = k_average(frames)
    assert (average.fx, average.fy, average.cx, average.cy) == (505, 505, 319, 241)
    mixed = k_average(frames + [frame(Intrinsics(1010, 1010, 639.5, 479.5, 1280, 960))])
    assert mixed.width == 640 and mixed.fx == pytest.approx(505)
    assert mixed.cx == pytest.approx((320 + 318 + 319.5) / 3)
