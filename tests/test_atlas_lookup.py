"""Plane2Image by direct lookup (core.plane2image.atlas_lookup), against known answers: an
atlas holding a known function, mapped onto a wall by two triangles."""

from __future__ import annotations

import numpy as np
import pytest

from roomrecon_addon.core.plane2image.atlas_lookup import (TexturedTriangles, _row_spans,
                                                           plane_image_from_atlases)
from roomrecon_addon.core.plane_frames import PlaneFrame

PIXELS_PER_METRE = 100.0


def _wall() -> PlaneFrame:
    """A 2 m x 1 m wall facing -y, its image 200 x 100 pixels."""
    return PlaneFrame("wall", center=np.array([1.0, 0.0, 0.5]), right=np.array([1.0, 0, 0]),
                      up=np.array([0, 0, 1.0]), normal=np.array([0, -1.0, 0]), width=2.0,
                      height=1.0)


def _atlas() -> np.ndarray:
    """512 x 256 RGB whose red is the column, green the row and blue constant (smooth, so a
    bilinear read gives the exact position)."""
    rows, columns = np.mgrid[0:256, 0:512].astype(np.float32)
    return np.stack([columns / 511, rows / 255, np.full_like(rows, 0.25)], axis=-1)


def _two_triangles(left_m: float = 0.0, right_m: float = 2.0) -> TexturedTriangles:
    """The wall from `left_m` to `right_m` as two triangles, UVs spanning the whole atlas."""
    corners = np.array([[[left_m, 0, 0], [right_m, 0, 0], [right_m, 0, 1]],
                        [[left_m, 0, 0], [right_m, 0, 1], [left_m, 0, 1]]])
    uvs = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    return TexturedTriangles(corners, uvs, np.zeros(2, int))


def test_every_pixel_reads_the_atlas_where_its_uvs_point():
    image = plane_image_from_atlases(_wall(), _two_triangles(), [_atlas()], PIXELS_PER_METRE)
    assert image.shape == (100, 200, 4) and (image[..., 3] == 1).all()
    rows, columns = np.mgrid[0:100, 0:200]
    atlas_x = (columns + 0.5) / 200 * 512 - 0.5  # pixel centre -> u -> atlas column
    atlas_y = (rows + 0.5) / 100 * 256 - 0.5
    np.testing.assert_allclose(image[..., 0], np.clip(atlas_x, 0, 511) / 511, atol=2e-3)
    np.testing.assert_allclose(image[..., 1], np.clip(atlas_y, 0, 255) / 255, atol=2e-3)
    np.testing.assert_allclose(image[..., 2], 0.25, atol=1e-6)


def test_pixels_no_triangle_covers_are_transparent_black():
    image = plane_image_from_atlases(_wall(), _two_triangles(0.5, 1.5), [_atlas()],
                                     PIXELS_PER_METRE)
    centres = (np.arange(200) + 0.5) / PIXELS_PER_METRE
    covered = (centres >= 0.5) & (centres <= 1.5)
    assert (image[:, covered, 3] == 1).all() and (image[:, ~covered, 3] == 0).all()
    assert (image[:, ~covered, :3] == 0).all()


def test_an_8_bit_atlas_gives_its_values_over_255():
    atlas = np.round(_atlas() * 255).astype(np.uint8)
    as_bytes = plane_image_from_atlases(_wall(), _two_triangles(), [atlas], PIXELS_PER_METRE)
    as_floats = plane_image_from_atlases(_wall(), _two_triangles(), [atlas / np.float32(255)],
                                         PIXELS_PER_METRE)
    np.testing.assert_allclose(as_bytes, as_floats, atol=1.5 / 255)


def test_each_triangle_reads_its_own_atlas():
    triangles = _two_triangles()
    triangles.atlas = np.array([0, 1])
    red, blue = np.zeros((4, 4, 3), np.float32), np.zeros((4, 4, 3), np.float32)
    red[..., 0], blue[..., 2] = 1.0, 1.0
    image = plane_image_from_atlases(_wall(), triangles, [red, blue], PIXELS_PER_METRE)
    rows, columns = np.mgrid[0:100, 0:200]
    lower_right = (99 - rows) / 99 <= columns / 199  # below the diagonal: the first triangle
    assert (image[lower_right & (abs((99 - rows) / 99 - columns / 199) > 0.02), 0] == 1).all()
    assert (image[~lower_right & (abs((99 - rows) / 99 - columns / 199) > 0.02), 2] == 1).all()


@pytest.mark.parametrize("seed", range(5))
def test_a_pixel_is_covered_exactly_when_its_centre_lies_in_a_triangle(seed):
    rng = np.random.default_rng(seed)
    triangles = rng.uniform(-10, 74, (40, 3, 2))
    triangle, row, first, last = _row_spans(triangles, 64, 48)
    covered = np.zeros((40, 48, 64), bool)
    for t, r, a, b in zip(triangle, row, first, last):
        covered[t, r, a:b + 1] = True
    rows, columns = np.mgrid[0:48, 0:64].astype(float)
    for number, (a, b, c) in enumerate(triangles):
        def side(p, q):
            return (q[0] - p[0]) * (rows - p[1]) - (q[1] - p[1]) * (columns - p[0])
        sign = np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        inside = (sign * side(a, b) >= 0) & (sign * side(b, c) >= 0) & (sign * side(c, a) >= 0)
        assert (covered[number] == inside).all(), number


def test_a_plane_without_textured_triangles_is_all_transparent():
    empty = TexturedTriangles(np.zeros((0, 3, 3)), np.zeros((0, 3, 2)), np.zeros(0, int))
    image = plane_image_from_atlases(_wall(), empty, [_atlas()], PIXELS_PER_METRE)
    assert image.shape == (100, 200, 4) and not image.any()


@pytest.mark.parametrize("eight_bit", [False, True])
def test_texels_an_alpha_marks_unseen_are_left_out_as_holes(eight_bit):
    """An atlas alpha of 0 over a block (texels its view saw furniture at) gives holes,
    transparent black, exactly where the block maps; the rest keeps its colour (float and
    8-bit atlases alike)."""
    alpha = np.full((256, 512), 255, np.uint8)
    alpha[64:192, 128:256] = 0
    atlas = np.round(_atlas() * 255).astype(np.uint8) if eight_bit else _atlas()
    image = plane_image_from_atlases(_wall(), _two_triangles(), [atlas], PIXELS_PER_METRE,
                                     [alpha])
    rows, columns = np.mgrid[0:100, 0:200]
    atlas_x = (columns + 0.5) / 200 * 512 - 0.5
    atlas_y = (rows + 0.5) / 100 * 256 - 0.5
    inside = (atlas_x > 128.5) & (atlas_x < 254.5) & (atlas_y > 64.5) & (atlas_y < 190.5)
    outside = (atlas_x < 126.5) | (atlas_x > 256.5) | (atlas_y < 62.5) | (atlas_y > 192.5)
    assert (image[inside] == 0).all()
    assert (image[outside, 3] == 1).all()
    everything = plane_image_from_atlases(_wall(), _two_triangles(), [atlas], PIXELS_PER_METRE)
    np.testing.assert_array_equal(image[outside], everything[outside])
