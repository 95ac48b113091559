"""Texels their view did not see: the part of a wall face that a chair hid in the photo.

View selection decides per face: a face half behind a chair either keeps the view that sees
the chair (and carries the chair's colour onto the wall) or loses it whole. The atlas decides
per texel instead. Each texel of a rectified patch is a known point of its plane, and two
tests say whether the patch's view saw it:
- the mesh: a ray from the point to the view's camera that meets a face of M_combined (the
  fused furniture) was blocked;
- the depth map (the view's own, or borrowed from the scan for a photo without one), for
  what the mesh lacks: where it lies well in front of the point, the view saw something
  standing before the plane.
Both are made on a grid a few texels apart, and a texel is hidden when any grid point around
it is, so the hole errs on the furniture's side. Plane2Image leaves hidden texels out, so the
hole is what the furniture hid, and inpainting fills it.
"""

from __future__ import annotations

import numpy as np

from ..camera import sample_depth_map
from ..pipeline.parallel import parallel_map
from ..scan import Frame
from .atlas import Patch, TextureAtlas, uv_texels
from .patch_texels import covered_mask, rasterise
from .views import RayBlocked, ViewSettings, sees_camera


#: The tests are made at texels this far apart (texels), each way: a view's depth map is
#: coarser than its photo, and a few texels more of hole cost nothing inpainting cannot fill.
TEST_STEP_TEXELS = 6


def hidden_texels(atlas: TextureAtlas, frames: list[Frame], blocked: RayBlocked | None,
                  settings: ViewSettings = ViewSettings()) -> list[np.ndarray]:
    """Per atlas image, a bool mask of the texels their view saw something else in front
    of. `frames` are indexed by the patches' labels minus one; `blocked` casts rays against
    M_combined (None: the mesh test is skipped). A patch that is not rectified hides
    nothing."""
    masks = [np.zeros(image.shape[:2], bool) for image in atlas.images]
    by_view: dict[int, list[Patch]] = {}
    for patch in atlas.patches:
        if patch.texel_to_world is not None:
            by_view.setdefault(patch.label, []).append(patch)

    def mark(label: int) -> None:
        frame = frames[label - 1]
        depth = frame.load_depth() if frame.depth is not None else None
        for patch in by_view[label]:
            x0, y0, x1, y1 = patch.window
            ox, oy = patch.offset
            masks[patch.atlas][oy:oy + y1 - y0, ox:ox + x1 - x0] = _hidden_in_view(
                frame, depth, patch, _covered(atlas, patch), blocked, settings)

    parallel_map(mark, list(by_view))
    return masks


def _hidden_in_view(frame: Frame, depth: np.ndarray | None, patch: Patch, covered: np.ndarray,
                    blocked: RayBlocked | None, settings: ViewSettings) -> np.ndarray:
    """(h, w) bool over the patch's window: the texels next to a grid point on the patch's
    faces (`covered`) that the view did not see, by the mesh and by the depth map. Points
    off the faces (the padding beyond a wall's foot lies under the floor) are not tested."""
    x0, y0, x1, y1 = patch.window
    step = TEST_STEP_TEXELS
    columns, rows = np.meshgrid(np.arange(x0, x1 + step, step), np.arange(y0, y1 + step, step))
    on_faces = np.zeros(columns.shape, bool)
    within = (columns < x1) & (rows < y1)
    on_faces[within] = covered[rows[within] - y0, columns[within] - x0]
    texels = np.stack([columns[on_faces], rows[on_faces], np.ones(on_faces.sum())])
    points = (patch.texel_to_world @ texels).T
    unseen = np.zeros(len(points), bool)
    if blocked is not None:
        unseen |= ~sees_camera(points, frame, blocked, settings.occlusion_offset_m)
    if depth is not None:
        unseen |= something_in_front(frame, depth, points, settings)
    grid = np.zeros(columns.shape, bool)
    grid[on_faces] = unseen
    cells = grid[:-1, :-1] | grid[1:, :-1] | grid[:-1, 1:] | grid[1:, 1:]
    return np.repeat(np.repeat(cells, step, axis=0), step, axis=1)[:y1 - y0, :x1 - x0]


def something_in_front(frame: Frame, depth: np.ndarray, points: np.ndarray,
                       settings: ViewSettings = ViewSettings()) -> np.ndarray:
    """Where the frame's depth map (metres, 0 = none) holds a surface well in front of the
    world points (N, 3): nearer than the view's depth tolerance allows."""
    measured, expected, _ = sample_depth_map(frame.depth_camera(), frame.camera_to_world,
                                             depth, points)
    tolerance = settings.depth_tolerance_m + settings.depth_tolerance_ratio * expected
    return (measured > 0) & (measured < expected - tolerance)


def _window_corners(atlas: TextureAtlas, patch: Patch) -> np.ndarray:
    """The patch's face corners (n, 3, 2) in texels of its window, from their UVs."""
    ox, oy = patch.offset
    x, y = uv_texels(atlas.uvs[patch.faces], atlas.images[patch.atlas])
    return np.stack([x - ox, y - oy], axis=-1)


def _covered(atlas: TextureAtlas, patch: Patch) -> np.ndarray:
    """(h, w) bool over the patch's window: the texels its faces cover."""
    width, height = patch.size
    return covered_mask(_window_corners(atlas, patch), width, height)


def hidden_face_areas(atlas: TextureAtlas, face_count: int) -> np.ndarray:
    """Per face (F,), the area (m2) of its texels marked hidden: what view selection gave a
    view that the furniture then kept from texturing."""
    areas = np.zeros(face_count)
    if not atlas.hidden:
        return areas
    for patch in atlas.patches:
        width, height = patch.size
        ox, oy = patch.offset
        window = atlas.hidden[patch.atlas][oy:oy + height, ox:ox + width]
        if patch.texel_to_world is None or not window.any():
            continue
        texels, triangle, _ = rasterise(_window_corners(atlas, patch), width, height)
        hidden = window.ravel()[texels]
        texel_m2 = float(np.prod(np.linalg.norm(patch.texel_to_world[:, :2], axis=0)))
        areas[patch.faces] += np.bincount(triangle[hidden], minlength=len(patch.faces)) * texel_m2
    return areas
