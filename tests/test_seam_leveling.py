"""Seam leveling (Waechter et al. 2014, sec. 4) on a flat wall photographed by views whose
brightness differs from the true texture by known offsets."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from roomrecon_addon.core.texturing.image_sampling import sample_bilinear
from roomrecon_addon.core.scan import Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.atlas import TextureAtlas, build_atlas, uv_texels
from roomrecon_addon.core.texturing.seam_leveling import (global_seam_leveling, level_seams,
                                                          local_seam_leveling, seam_colour_jump)
from roomrecon_addon.core.triangle_mesh import TriangleMesh

K = base_intrinsics(320, 240, 70.0)
WALL_M = 2.0
LEVEL = 1 / 255


def wall(cells: int = 8) -> TriangleMesh:
    """A square wall in the plane x = 0 facing +x, from (0, 0, 0) to (0, 2, 2)."""
    steps = np.linspace(0, WALL_M, cells + 1)
    z, y = np.meshgrid(steps, steps, indexing="ij")
    vertices = np.column_stack([np.zeros(z.size), y.ravel(), z.ravel()])
    a = (np.arange(cells)[:, None] * (cells + 1) + np.arange(cells)[None, :]).ravel()
    b, c, d = a + 1, a + cells + 1, a + cells + 2
    faces = np.concatenate([np.column_stack([a, d, b]), np.column_stack([a, c, d])])
    return TriangleMesh(vertices, faces)


def true_texture(points: np.ndarray) -> np.ndarray:
    """A smooth colour pattern on the wall (0.25..0.75)."""
    y, z = points[..., 1], points[..., 2]
    return np.stack([0.5 + 0.2 * np.sin(2.0 * y + 1.0), 0.5 + 0.2 * np.cos(1.5 * z),
                     0.5 + 0.1 * np.sin(y + 2.0 * z)], axis=-1)


def photo(eye, offset=lambda points: 0.0) -> tuple[Frame, np.ndarray]:
    """A view of the wall from `eye` and its image: the true texture plus `offset(points)`."""
    target = np.array([0.0, eye[1], eye[2]])
    frame = Frame("view", Path("unused.png"), K, looking_at(np.array(eye, float), target), 0.0)
    rows, columns = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(columns - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)], -1)
    directions = rays @ frame.camera_to_world[:3, :3].T
    points = frame.camera_center + directions * (-eye[0] / directions[..., 0])[..., None]
    colour = true_texture(points) + np.asarray(offset(points))[..., None]
    return frame, colour.astype(np.float32)


def two_views(offset, mesh: TriangleMesh) -> tuple[TextureAtlas, np.ndarray]:
    """The left half of the wall textured by an exact view, the right half by one off by
    `offset`."""
    views = [photo((2.2, 0.8, 1.0)), photo((2.2, 1.2, 1.0), offset)]
    labels = np.where(mesh.face_centroids()[:, 1] < WALL_M / 2, 1, 2)
    return atlas_of(mesh, labels, views), labels


def atlas_of(mesh: TriangleMesh, labels: np.ndarray, views) -> TextureAtlas:
    return build_atlas(mesh, labels, [v[0] for v in views], [v[1] for v in views])


def vertex_colours(mesh: TriangleMesh, atlas: TextureAtlas) -> tuple[np.ndarray, np.ndarray]:
    """Atlas colours at every textured face corner (corners map exactly), and the truth."""
    textured = np.nonzero(~atlas.untextured)[0]
    colours = []
    for face in textured:
        image = atlas.images[atlas.face_atlas[face]]
        colours.append(sample_bilinear(image, *uv_texels(atlas.uvs[face], image)))
    return np.concatenate(colours), true_texture(mesh.vertices[mesh.faces[textured]].reshape(-1, 3))


def test_global_leveling_closes_a_constant_brightness_jump():
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.1, mesh)
    before = seam_colour_jump(mesh, atlas)
    leveled, report = global_seam_leveling(mesh, atlas)
    after = seam_colour_jump(mesh, leveled)
    assert before == pytest.approx(0.1, abs=2 * LEVEL)
    assert after < 0.5 * LEVEL
    colours, truth = vertex_colours(mesh, leveled)
    residual = colours - truth
    assert np.abs(residual - residual.mean(axis=0)).max() < LEVEL
    assert report.seam_vertices == 9
    assert report.global_unknowns == len(mesh.vertices) + 9


def test_leveling_in_place_edits_the_input_images_and_gives_the_same_result():
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.1, mesh)
    original = [image.copy() for image in atlas.images]
    copied, _ = level_seams(mesh, atlas)
    for image, before in zip(atlas.images, original):
        np.testing.assert_array_equal(image, before)
    edited, _ = level_seams(mesh, atlas, in_place=True)
    assert all(a is b for a, b in zip(edited.images, atlas.images))
    for image, expected in zip(edited.images, copied.images):
        np.testing.assert_array_equal(image, expected)


def test_an_edge_between_two_planes_is_a_colour_edge_and_is_not_leveled():
    """The same jump, but the two halves are different semantic parts (say a wall and a
    door frame's object): nothing is leveled, the atlas comes back unchanged."""
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.1, mesh)
    parts = replace(mesh, labels=np.where(mesh.face_centroids()[:, 1] < WALL_M / 2, 0, -1))
    leveled, report = level_seams(parts, atlas)
    assert report.seam_edges == 0
    for before, after in zip(atlas.images, leveled.images):
        np.testing.assert_array_equal(before, after)


def test_global_leveling_follows_a_brightness_ramp_along_the_seam():
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.02 + 0.04 * p[..., 2], mesh)
    before = seam_colour_jump(mesh, atlas)
    after = seam_colour_jump(mesh, global_seam_leveling(mesh, atlas)[0])
    assert before > 0.05
    assert after < 0.5 * LEVEL


def test_three_patches_meeting_at_a_vertex_are_leveled_together():
    mesh = wall()
    views = [photo((2.2, 0.8, 0.8)), photo((2.2, 1.2, 0.8), lambda p: 0.08),
             photo((2.2, 1.0, 1.2), lambda p: -0.06)]
    centroids = mesh.face_centroids()
    labels = np.where(centroids[:, 2] > 1.0, 3, np.where(centroids[:, 1] < 1.0, 1, 2))
    atlas = atlas_of(mesh, labels, views)
    leveled, report = level_seams(mesh, atlas)
    assert seam_colour_jump(mesh, atlas) > 0.05
    assert seam_colour_jump(mesh, leveled) < 0.5 * LEVEL
    assert report.seam_vertices == 9 + 4


def test_local_leveling_removes_a_jump_that_varies_faster_than_the_vertices():
    """A jump with a 0.2 m period along the seam, vertices 0.25 m apart: the global step
    cannot follow it, the Poisson strip does."""
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.06 * np.sin(2 * np.pi * p[..., 2] / 0.2), mesh)
    before = seam_colour_jump(mesh, atlas)
    after_global = seam_colour_jump(mesh, global_seam_leveling(mesh, atlas)[0])
    leveled, report = level_seams(mesh, atlas)
    after_both = seam_colour_jump(mesh, leveled)
    assert after_global > 0.5 * before
    assert after_both < 0.1 * before
    assert report.local_unknowns > 0


def test_local_leveling_alone_meets_in_the_middle_and_keeps_the_texture_away_from_seams():
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.1, mesh)
    leveled, report = local_seam_leveling(mesh, atlas, strip_px=10)
    assert seam_colour_jump(mesh, leveled) < 2 * LEVEL
    assert report.global_unknowns == 0
    colours, truth = vertex_colours(mesh, leveled)
    far = np.abs(mesh.vertices[mesh.faces[~atlas.untextured]].reshape(-1, 3)[:, 1] - 1.0) > 0.25
    original, _ = vertex_colours(mesh, atlas)
    np.testing.assert_allclose(colours[far], original[far], atol=1e-6)


def test_a_few_seam_samples_that_see_something_else_do_not_set_the_jump():
    """The right view is 0.1 too bright, and along 12 cm of the seam it sees something
    brighter still (0.1 more) just beside it, as a scan frame sees a table top that the
    photo sees around. The jump at each seam vertex is its samples' median: the wall is
    leveled alike everywhere (a mean moved the vertices near the object by 1.2 levels)."""
    mesh = wall()

    def offset(points):
        beside = (np.abs(points[..., 1] - 1.0) < 0.03) & (np.abs(points[..., 2] - 0.85) < 0.06)
        return 0.1 + 0.1 * beside

    atlas, _ = two_views(offset, mesh)
    leveled, _ = global_seam_leveling(mesh, atlas)
    colours, truth = vertex_colours(mesh, leveled)
    residual = colours - truth
    assert np.abs(residual - np.median(residual, axis=0)).max() < 0.5 * LEVEL


def test_weighted_medians_of_groups():
    from roomrecon_addon.core.texturing.global_leveling import weighted_medians

    group = np.array([1, 0, 0, 1, 0, 2, 1])
    values = np.array([0.5, 0.3, -0.1, 0.9, 0.2, -0.7, 0.4])
    weights = np.array([1.0, 1.0, 1.0, 5.0, 0.5, 2.0, 1.0])
    np.testing.assert_array_equal(weighted_medians(group, values, weights, 3), [0.2, 0.9, -0.7])


def test_untextured_faces_keep_their_borders_and_nothing_outside_patches_changes():
    mesh = wall()
    atlas, labels = two_views(lambda p: 0.1, mesh)
    labels = labels.copy()
    labels[mesh.face_centroids()[:, 2] > 1.5] = 0
    views = [photo((2.2, 0.8, 1.0)), photo((2.2, 1.2, 1.0), lambda p: 0.1)]
    atlas = atlas_of(mesh, labels, views)
    copies = [image.copy() for image in atlas.images], atlas.uvs.copy(), atlas.face_atlas.copy()
    leveled, _ = level_seams(mesh, atlas)
    for image, copy in zip(atlas.images, copies[0]):
        np.testing.assert_array_equal(image, copy)
    np.testing.assert_array_equal(atlas.uvs, copies[1])
    np.testing.assert_array_equal(atlas.face_atlas, copies[2])
    covered = np.zeros(atlas.images[0].shape[:2], bool)
    for patch in atlas.patches:
        (width, height), (x, y) = patch.size, patch.offset
        covered[y:y + height, x:x + width] = True
    np.testing.assert_array_equal(leveled.images[0][~covered], atlas.images[0][~covered])
    assert seam_colour_jump(mesh, leveled) < LEVEL
    np.testing.assert_array_equal(leveled.untextured, labels == 0)


def test_borders_against_untextured_faces_keep_their_colour_inside_the_strip():
    """The top of the wall is untextured; 26 px beside the seam, inside a 40 px strip, the
    texture moves except where it meets the untextured faces."""
    mesh = wall()
    centroids = mesh.face_centroids()
    labels = np.where(centroids[:, 1] < 1.0, 1, 2)
    labels[centroids[:, 2] > 1.5] = 0
    views = [photo((2.2, 0.8, 1.0)), photo((2.2, 1.2, 1.0), lambda p: 0.1)]
    atlas = atlas_of(mesh, labels, views)
    leveled, _ = local_seam_leveling(mesh, atlas, strip_px=40)
    change = np.abs(vertex_colours(mesh, leveled)[0] - vertex_colours(mesh, atlas)[0]).max(axis=1)
    corners = mesh.vertices[mesh.faces[~atlas.untextured]].reshape(-1, 3)
    beside_seam = np.isclose(np.abs(corners[:, 1] - 1.0), 0.25)
    on_border = beside_seam & np.isclose(corners[:, 2], 1.5)
    inside = beside_seam & np.isclose(corners[:, 2], 1.0)
    assert on_border.any() and inside.any()
    assert change[on_border].max() < 0.1 * LEVEL
    assert change[inside].min() > 2 * LEVEL


def split_atlas(atlas: TextureAtlas) -> TextureAtlas:
    """The same atlas with its second patch moved into an image of its own."""
    patch = atlas.patches[1]
    (width, height), (x, y) = patch.size, patch.offset
    rows, columns = atlas.images[0].shape[:2]
    first, second = atlas.images[0].copy(), np.zeros_like(atlas.images[0])
    second[:height, :width] = first[y:y + height, x:x + width]
    first[y:y + height, x:x + width] = 0
    uvs, face_atlas = atlas.uvs.copy(), atlas.face_atlas.copy()
    uvs[patch.faces, :, 0] -= x / columns
    uvs[patch.faces, :, 1] += y / rows
    face_atlas[patch.faces] = 1
    return TextureAtlas([first, second], face_atlas, uvs,
                        [atlas.patches[0], replace(patch, atlas=1, offset=(0, 0))])


def test_patches_in_different_atlas_images_are_leveled_alike():
    mesh = wall()
    atlas, _ = two_views(lambda p: 0.1 + 0.05 * np.sin(2 * np.pi * p[..., 2] / 0.2), mesh)
    together, _ = level_seams(mesh, atlas)
    apart, _ = level_seams(mesh, split_atlas(atlas))
    for index, patch in enumerate(atlas.patches):
        (width, height), (x, y) = patch.size, patch.offset
        expected = together.images[0][y:y + height, x:x + width]
        x, y = (0, 0) if index == 1 else (x, y)
        np.testing.assert_allclose(apart.images[index][y:y + height, x:x + width], expected,
                                   atol=1e-4)


def test_an_untextured_mesh_passes_through():
    mesh = wall()
    atlas = atlas_of(mesh, np.zeros(mesh.face_count, int), [photo((2.2, 1.0, 1.0))])
    leveled, report = level_seams(mesh, atlas)
    assert leveled.images == [] and leveled.untextured.all()
    assert report.seam_edges == 0 and seam_colour_jump(mesh, leveled) == 0.0


def test_a_mesh_without_seams_is_returned_unchanged():
    mesh = wall()
    views = [photo((2.2, 1.0, 1.0))]
    atlas = atlas_of(mesh, np.ones(mesh.face_count, int), views)
    leveled, report = level_seams(mesh, atlas)
    np.testing.assert_array_equal(leveled.images[0], atlas.images[0])
    assert report.seam_edges == 0 and report.seam_vertices == 0


def test_a_20k_face_mesh_with_two_patches_is_leveled_quickly():
    mesh = wall(cells=100)
    atlas, _ = two_views(lambda p: 0.1, mesh)
    start = time.perf_counter()
    leveled, report = level_seams(mesh, atlas)
    seconds = time.perf_counter() - start
    assert mesh.face_count == 20000
    assert seam_colour_jump(mesh, leveled) < LEVEL
    assert report.seam_vertices == 101
    assert seconds < 5.0


def test_rasterised_texels_are_those_whose_centres_lie_in_each_triangle():
    from roomrecon_addon.core.texturing.patch_texels import rasterise

    rng = np.random.default_rng(7)
    width, height = 40, 30
    corners = rng.uniform([-5, -5], [width + 5, height + 5], size=(60, 3, 2))
    corners[:20] = corners[:20, :1] + rng.uniform(-4, 4, size=(20, 3, 2))  # small ones
    texels, triangles, weights = rasterise(corners, width, height)
    rows, columns = np.divmod(np.arange(width * height), width)
    centres = np.column_stack([columns, rows]).astype(float)
    expected = set()
    for index, (a, b, c) in enumerate(corners):
        matrix = np.column_stack([b - a, c - a])
        w = np.linalg.solve(matrix, (centres - a).T).T
        inside = (w >= 0).all(axis=1) & (w.sum(axis=1) <= 1)
        expected |= {(int(t), index) for t in np.nonzero(inside)[0]}
    assert set(zip(texels.tolist(), triangles.tolist())) == expected
    a, b, c = (corners[triangles, k] for k in range(3))
    rebuilt = a + weights[:, :1] * (b - a) + weights[:, 1:] * (c - a)
    np.testing.assert_allclose(rebuilt, centres[texels], atol=1e-3)


def test_the_covered_mask_holds_exactly_the_rasterised_texels():
    """The mask built from row spans alone agrees texel for texel with the rasteriser, also
    for corners on texel centres and triangles reaching past the rectangle."""
    from roomrecon_addon.core.texturing.patch_texels import covered_mask, rasterise

    rng = np.random.default_rng(11)
    for trial in range(12):
        width, height = (int(v) for v in rng.integers(5, 120, 2))
        corners = rng.uniform(-3, [width + 3, height + 3], size=(int(rng.integers(1, 80)), 3, 2))
        if trial % 3 == 0:
            corners = np.round(corners)
        texels, _, _ = rasterise(corners, width, height)
        expected = np.zeros((height, width), bool)
        expected.flat[texels] = True
        np.testing.assert_array_equal(covered_mask(corners, width, height), expected)



def test_the_nearest_target_of_chosen_pixels_is_the_nearest_true_pixel():
    """nearest_target at chosen pixels gives what it gives for every pixel, there; and the
    nearest target is truly near (OpenCV's 5x5 distance is within 2 % of the Euclidean)."""
    from roomrecon_addon.core.texturing.patch_texels import nearest_target

    rng = np.random.default_rng(5)
    targets = rng.random((60, 90)) < 0.01
    every, distance = nearest_target(targets)
    chosen = rng.choice(targets.size, 300, replace=False)
    some, some_distance = nearest_target(targets, chosen)
    np.testing.assert_array_equal(some, every[chosen])
    np.testing.assert_array_equal(some_distance, distance[chosen])
    rows, columns = np.divmod(chosen, 90)
    points = np.argwhere(targets)
    exact = np.sqrt(((points[None] - np.stack([rows, columns], 1)[:, None]) ** 2).sum(-1)).min(1)
    found = np.hypot(rows - some // 90, columns - some % 90)
    assert np.all(found <= exact * 1.02 + 1e-9)

def test_leveling_keeps_the_walls_mean_colour_where_vertices_are_denser_on_one_side():
    """The right half's photo is 0.3 brighter (a large jump) and its half is triangulated
    eight times finer: a correction pinned by the mean over the (vertex, patch) unknowns
    would lift the wall's mean colour by about 27 levels; the seam closes, and the
    area-weighted mean colour stays within a level of the photos'."""
    columns = np.concatenate([np.linspace(0, 1, 3), np.linspace(1, WALL_M, 17)[1:]])
    rows = np.linspace(0, WALL_M, 9)
    z, y = np.meshgrid(rows, columns, indexing="ij")
    vertices = np.column_stack([np.zeros(z.size), y.ravel(), z.ravel()])
    count = len(columns)
    a = (np.arange(len(rows) - 1)[:, None] * count + np.arange(count - 1)[None, :]).ravel()
    b, c, d = a + 1, a + count, a + count + 1
    mesh = TriangleMesh(vertices, np.concatenate([np.column_stack([a, d, b]),
                                                  np.column_stack([a, c, d])]))
    atlas, _ = two_views(lambda p: 0.3, mesh)
    leveled, _ = global_seam_leveling(mesh, atlas)
    assert seam_colour_jump(mesh, leveled) < LEVEL

    def area_weighted_mean(result: TextureAtlas) -> np.ndarray:
        colours, _ = vertex_colours(mesh, result)
        areas = np.repeat(mesh.face_areas()[~result.untextured], 3)
        return (colours * areas[:, None]).sum(axis=0) / areas.sum()

    drift = area_weighted_mean(leveled) - area_weighted_mean(atlas)
    assert np.abs(drift).max() < LEVEL, drift * 255


def test_a_correction_that_clips_at_white_does_not_darken_the_rest_of_its_plane():
    """Two faces of one wall, of equal area: the seam asks the bright one (5 levels of
    headroom) to rise by 0.2 and the other to stay. Taking the plain mean (0.1) off both
    would lift the bright face only to white and lower the other by 0.1: the wall 0.025
    darker on average. The applied corrections must average zero."""
    from roomrecon_addon.core.texturing.global_leveling import _plane_mean_corrections
    from roomrecon_addon.core.triangle_mesh import TriangleMesh

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    mesh = TriangleMesh(vertices, np.array([[0, 1, 2], [1, 3, 2]]), labels=np.array([0, 0]))
    unknown = np.array([[0, 1, 2], [3, 4, 5]])
    corrections = np.zeros((6, 3))
    corrections[:3] = 0.2
    headroom = np.ones((2, 2, 3))
    headroom[0, 0] = 0.05
    offsets = _plane_mean_corrections(mesh, unknown, corrections, headroom)
    applied = np.clip(corrections[unknown].mean(axis=1) - offsets, -headroom[:, 1],
                      headroom[:, 0])
    assert np.abs(applied.mean(axis=0)).max() < 1e-3, applied
    assert np.all(applied[0] == pytest.approx(0.05)) and np.all(applied[1] < 0)


def test_conjugate_gradients_solve_a_poisson_system_to_the_tolerance_asked():
    """A 5-point Laplacian on a 30 x 30 grid: the residual ends below rtol |b|, and the
    solution agrees with a direct solve to the same relative accuracy."""
    import scipy.sparse as sparse
    import scipy.sparse.linalg as sparse_linalg

    from roomrecon_addon.core.texturing.local_leveling import conjugate_gradients

    n = 30
    line = sparse.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    laplacian = (sparse.kron(line, sparse.eye(n)) + sparse.kron(sparse.eye(n), line)).tocsr()
    rhs = np.random.default_rng(4).random(n * n)
    exact = sparse_linalg.spsolve(laplacian.tocsc(), rhs)
    for rtol in (1e-2, 1e-6):
        solved = conjugate_gradients(laplacian, rhs, np.zeros(n * n), rtol)
        assert np.linalg.norm(rhs - laplacian @ solved) <= rtol * np.linalg.norm(rhs)
        assert np.linalg.norm(solved - exact) < 1e3 * rtol * np.linalg.norm(exact)


def test_conjugate_gradients_with_nothing_to_solve_return_zero_from_any_guess():
    """A strip whose fixed changes are all zero in a channel, from a guess that is not: the
    solution is zero (this system, from the sample room photographed off the plan, divided
    by zero once its float32 residual underflowed)."""
    import scipy.sparse

    from roomrecon_addon.core.texturing.local_leveling import conjugate_gradients

    matrix = scipy.sparse.csr_matrix(np.array([[4, 0, 0], [0, 4, -1], [0, -1, 4]], np.float32))
    guess = np.array([0.00019093, 0.00020629, 0.00021503], np.float32)
    solution = conjugate_gradients(matrix, np.zeros(3, np.float32), guess, 3e-2)
    np.testing.assert_array_equal(solution, np.zeros(3))
