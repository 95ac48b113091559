"""Texels their view did not see (core.texturing.texel_visibility): a wall textured by one
photo with a box standing before it. The texels the box hides, worked out by ray and box,
must be marked; the texels it does not hide must keep their texture, by the mesh test and
by the depth test alike."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.scan import DepthSource, Frame
from roomrecon_addon.core.simulation.capture import base_intrinsics
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.atlas import build_atlas
from roomrecon_addon.core.texturing.texel_visibility import (TEST_STEP_TEXELS, _covered,
                                                             hidden_face_areas, hidden_texels)
from roomrecon_addon.core.texturing.texture_sources import (HIDDEN, UNTEXTURED, plane_sources,
                                                            source_lines)
from roomrecon_addon.core.texturing.views import open3d_ray_blocker, read_rgb8
from roomrecon_addon.core.triangle_mesh import TriangleMesh, concatenate

pytest.importorskip("open3d")
K = base_intrinsics(640, 480, 420.0)
EYE = np.array([2.4, 0.7, 1.2])
#: The box: x 0.3..0.6 m before the wall x = 0, y 0.6..1.1 m, z 0..0.8 m.
BOX_LOW, BOX_HIGH = np.array([0.3, 0.6, 0.0]), np.array([0.6, 1.1, 0.8])


def _wall() -> TriangleMesh:
    """A 2 m x 2 m wall in x = 0 facing +x, as two triangles (a face far larger than the box,
    so the per-face test alone could not keep the box off it)."""
    vertices = np.array([[0, 0, 0], [0, 2, 0], [0, 2, 2], [0, 0, 2]], float)
    return TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]))


def _box() -> TriangleMesh:
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    vertices = BOX_LOW + corners * (BOX_HIGH - BOX_LOW)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    faces = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return TriangleMesh(vertices, np.array(faces))


def _photo(tmp_path: Path, depth: np.ndarray | None = None) -> Frame:
    rng = np.random.default_rng(7)
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), (rng.random((K.height, K.width, 3)) * 255).astype(np.uint8))
    photo = Frame("photo", path, K, looking_at(EYE, np.array([0.0, 1.0, 1.0])), 0.0)
    if depth is not None:
        np.save(tmp_path / "depth.npy", depth.astype(np.float32))
        photo.depth = DepthSource(tmp_path / "depth.npy", "npy", depth.shape[1], depth.shape[0])
    return photo


def _wall_atlas(tmp_path: Path, photo: Frame):
    combined = concatenate([_wall(), _box()])
    labels = np.zeros(combined.face_count, int)
    labels[:2] = 1  # the wall's two faces take the photo; the box is not textured
    atlas = build_atlas(combined, labels, [photo], [read_rgb8(photo)])
    (patch,) = [p for p in atlas.patches if p.texel_to_world is not None]
    return combined, atlas, patch


def _texel_points(patch) -> np.ndarray:
    width, height = patch.size
    columns, rows = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    texels = np.stack([columns.ravel(), rows.ravel(), np.ones(columns.size)])
    return (patch.texel_to_world @ texels).T.reshape(height, width, 3)


def _box_hides(points: np.ndarray) -> np.ndarray:
    """Whether the segment from each point to the camera passes through the box (slabs)."""
    direction = EYE - points
    with np.errstate(divide="ignore", invalid="ignore"):
        first = (BOX_LOW - points) / direction
        second = (BOX_HIGH - points) / direction
    near = np.nanmax(np.minimum(first, second), axis=-1)
    far = np.nanmin(np.maximum(first, second), axis=-1)
    return (near <= far) & (far > 0) & (near < 1)


def _patch_mask(atlas, patch, masks) -> np.ndarray:
    width, height = patch.size
    ox, oy = patch.offset
    return masks[patch.atlas][oy:oy + height, ox:ox + width]


def _assert_hole_is_the_box(marked: np.ndarray, truth: np.ndarray, covered: np.ndarray):
    """Every texel the box hides is marked (a texel or two at its corners aside), and what is
    marked besides lies within two test steps of the box's outline."""
    truth, marked = truth & covered, marked & covered
    assert truth.sum() > 2000, "the box must hide a good part of the wall"
    assert (marked & truth).sum() >= 0.995 * truth.sum()
    distance = cv2.distanceTransform((~truth).astype(np.uint8), cv2.DIST_L2, 5)
    assert distance[marked & ~truth].max(initial=0) <= 2 * np.sqrt(2) * TEST_STEP_TEXELS
    assert (marked & ~truth).sum() < 0.3 * truth.sum()


def test_the_mesh_marks_exactly_the_texels_the_box_hides(tmp_path):
    photo = _photo(tmp_path)
    combined, atlas, patch = _wall_atlas(tmp_path, photo)
    masks = hidden_texels(atlas, [photo], open3d_ray_blocker(combined))
    truth = _box_hides(_texel_points(patch))
    _assert_hole_is_the_box(_patch_mask(atlas, patch, masks), truth, _covered(atlas, patch))


def test_the_depth_map_marks_what_the_mesh_lacks(tmp_path):
    """No mesh test: the photo's depth map alone (the box drawn into it) makes the hole."""
    photo = _photo(tmp_path)
    rows, columns = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(columns - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(rows.shape)], -1)
    turn = photo.camera_to_world[:3, :3]
    directions = rays @ turn.T
    wall_t = -EYE[0] / directions[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        first = (BOX_LOW - EYE) / directions
        second = (BOX_HIGH - EYE) / directions
    near = np.nanmax(np.minimum(first, second), axis=-1)
    far = np.nanmin(np.maximum(first, second), axis=-1)
    box_t = np.where((near <= far) & (near > 0), near, np.inf)
    depth = np.minimum(wall_t, box_t)  # z along the camera axis is t for rays with z = 1
    photo = _photo(tmp_path, depth)
    _, atlas, patch = _wall_atlas(tmp_path, photo)
    masks = hidden_texels(atlas, [photo], None)
    truth = _box_hides(_texel_points(patch))
    _assert_hole_is_the_box(_patch_mask(atlas, patch, masks), truth, _covered(atlas, patch))


def test_a_clear_view_hides_nothing_and_the_report_counts_the_hole(tmp_path):
    """Without the box nothing is hidden; with it, the hidden area moves from the photo's
    share to the untextured one, and the shares still add up to one."""
    photo = _photo(tmp_path)
    wall = _wall()
    clear = build_atlas(wall, np.ones(2, int), [photo], [read_rgb8(photo)])
    assert not any(mask.any() for mask in hidden_texels(clear, [photo],
                                                         open3d_ray_blocker(wall)))
    combined, atlas, patch = _wall_atlas(tmp_path, photo)
    atlas.hidden = hidden_texels(atlas, [photo], open3d_ray_blocker(combined))
    areas = hidden_face_areas(atlas, combined.face_count)
    truth_m2 = _box_hides(_texel_points(patch))[_covered(atlas, patch)].mean() * 4.0
    assert areas[2:].sum() == 0.0
    assert truth_m2 * 0.95 <= areas[:2].sum() <= truth_m2 * 1.35
    combined.labels = np.array([0, 0] + [-1] * 12)
    labels = np.zeros(combined.face_count, int)
    labels[:2] = 1
    sources = plane_sources(combined, labels, 1, lambda label: "wall" if label == 0 else "box",
                            areas)
    shares = sources["wall"]
    assert f"({100 * shares[HIDDEN]:.1f}% hidden by furniture)" in "\n".join(source_lines(sources))
    assert shares[HIDDEN] == pytest.approx(areas.sum() / 4.0, abs=1e-3)
    assert shares[UNTEXTURED] == pytest.approx(shares[HIDDEN], abs=1e-4)
    assert shares["photo"] + shares["scan"] + shares[UNTEXTURED] == pytest.approx(1.0, abs=1e-3)
