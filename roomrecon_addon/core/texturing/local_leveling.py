"""Local seam leveling: Poisson editing of a strip along each patch's seams."""

from __future__ import annotations

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from .atlas import PADDING_PX
from .patch_texels import PatchTexels, nearest_target
from .seam_edges import Seams, edge_samples

cv2 = lazy_module("cv2", "opencv-python-headless")
sparse = lazy_module("scipy.sparse", "scipy")

#: Width of the Poisson-edited strip along each seam (MVS-Texturing's default).
STRIP_PX = 20
#: Spacing (pixels) of the seam samples for the local step.
LOCAL_SAMPLE_SPACING_PX = 0.5
#: How far (pixels) an outline texel may be from the border sample that fixes its change.
_OUTLINE_REACH_PX = 2.0
#: Margin (pixels) beyond the strip that holds the outline's reach and the atlas padding.
_WINDOW_MARGIN_PX = int(_OUTLINE_REACH_PX) + 2 * PADDING_PX + 2
#: Relative residual at which the Poisson strips are solved: the largest error measured was
#: 0.05/255 for jumps of 0.1, well below one step of an 8-bit texture.
_POISSON_TOLERANCE = 3e-2
_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=np.uint8)


def level_locally(seams: Seams, texels: dict[int, PatchTexels], images: list[np.ndarray],
                  strip_px: int) -> int:
    """Poisson-edit a strip along each patch's seams towards the mean of both sides; returns
    the number of texels solved."""
    borders = seams.borders[np.isin(seams.face_patch[seams.face[seams.borders[:, 0]]],
                                    list(texels))]
    own, other = borders[:, 0], borders[:, 1]
    edges, t = edge_samples(seams.length_px(own) / LOCAL_SAMPLE_SPACING_PX)
    own, other = own[edges], other[edges]
    seam = other >= 0
    change = np.zeros((len(own), 3), np.float32)
    change[seam] = 0.5 * (seams.colours(images, other[seam], t[seam])
                          - seams.colours(images, own[seam], t[seam]))
    points = seams.points(own, t)
    patch_of = seams.face_patch[seams.face[own]]
    order = np.argsort(patch_of, kind="stable")
    sorted_patches = patch_of[order]

    def edit(index: int) -> int:
        patch = texels[index]
        chosen = order[np.searchsorted(sorted_patches, index):
                       np.searchsorted(sorted_patches, index, side="right")]
        if not patch.inside.any():
            return 0
        return _edit_patch(patch, patch.region(images[patch.atlas]), points[chosen],
                           seam[chosen], change[chosen], strip_px)

    # Every patch edits its own rectangle of the atlas, and the changes were all measured
    # first, so the patches are edited side by side.
    return sum(parallel_map(edit, list(texels)))


def _edit_patch(patch: PatchTexels, region: np.ndarray, points: np.ndarray, seam: np.ndarray,
                change: np.ndarray, strip_px: int) -> int:
    """Fix the patch's outline texels (half the jump across seams, none elsewhere), let the
    change be harmonic in the strip, and add it; returns the number of texels solved.

    The work is done in a window around the patch's seams: the strip, plus the outline's
    reach and the atlas padding around the strip (texels of the rectangle farther from the
    patch's triangles, which no lookup reaches, may keep their colour).
    """
    full_height, full_width = patch.inside.shape
    texels = np.rint(points - [patch.x, patch.y]).astype(np.int64)
    texels = np.clip(texels, 0, [full_width - 1, full_height - 1])
    rows, columns = _seam_window(patch.inside.shape, texels[seam], strip_px + _WINDOW_MARGIN_PX)
    inside = patch.inside[rows, columns]
    height, width = inside.shape
    texels -= [columns.start, rows.start]
    within = ((texels >= 0) & (texels < [width, height])).all(axis=1)
    eroded = cv2.erode(inside.view(np.uint8), _CROSS, borderType=cv2.BORDER_CONSTANT,
                       borderValue=0).view(bool)
    outline = np.flatnonzero(inside & ~eroded)
    fixed, on_seam = _outline_changes(inside, outline, texels[within], seam[within],
                                      change[within])
    if not len(on_seam):
        return 0
    seam_outline = np.zeros((height, width), bool)
    seam_outline.flat[on_seam] = True
    nearest, distance = nearest_target(seam_outline)
    free = np.flatnonzero(eroded.ravel() & (distance <= strip_px))
    if len(free):
        falloff = np.clip(1.0 - distance[free] / (strip_px + 1), 0.0, 1.0)
        fixed[free] = _harmonic(free, fixed, width, fixed[nearest[free]] * falloff[:, None])
    edited = np.zeros(inside.size, bool)
    edited[on_seam] = edited[free] = True
    # Every texel of the window, the padding too, takes its nearest covered texel's change.
    source = nearest_target(inside)[0]
    touched = np.flatnonzero(edited[source])
    region[rows, columns][touched // width, touched % width] += \
        fixed[source[touched]].astype(np.float32)
    return len(free)


def _seam_window(shape: tuple[int, int], texels: np.ndarray, margin: int
                 ) -> tuple[slice, slice]:
    """Rows and columns of the rectangle within `margin` of the seam samples' texels (x, y)."""
    low = np.maximum(texels.min(axis=0) - margin, 0)
    high = np.minimum(texels.max(axis=0) + margin + 1, shape[::-1])
    return slice(int(low[1]), int(high[1])), slice(int(low[0]), int(high[0]))


def _outline_changes(inside: np.ndarray, outline: np.ndarray, texels: np.ndarray,
                     seam: np.ndarray, change: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per texel of the window, the change fixed at the outline texels (the nearest border
    sample's, when one is within reach: half the jump on a seam, zero elsewhere), and the
    outline texels on a seam; border samples are given by their texels (x, y)."""
    height, width = inside.shape
    # Per texel any sample hits (numbered in `hit`): how many seam and other samples hit it
    # and the sum of the seam samples' changes there.
    hit, number = np.unique(texels[:, 1] * width + texels[:, 0], return_inverse=True)
    seam_hits = np.bincount(number[seam], minlength=len(hit))
    other_hits = np.bincount(number[~seam], minlength=len(hit))
    sums = np.column_stack([np.bincount(number[seam], weights=change[seam, c],
                                        minlength=len(hit)) for c in range(3)])
    hits = np.zeros(inside.size, bool)
    hits[hit] = True
    nearest, distance = nearest_target(hits.reshape(height, width), outline)
    source = np.searchsorted(hit, nearest)  # the number of each outline texel's nearest hit
    on_seam = (seam_hits[source] > other_hits[source]) & (distance <= _OUTLINE_REACH_PX)
    fixed = np.zeros((inside.size + 1, 3))
    fixed[outline[on_seam]] = sums[source[on_seam]] / seam_hits[source[on_seam], None]
    return fixed, outline[on_seam]


def _harmonic(free: np.ndarray, fixed: np.ndarray, width: int, guess: np.ndarray
              ) -> np.ndarray:
    """Solve the 5-point Laplace equation at the free texels (flat indices, none on the
    rectangle's edge) with the other texels' values of `fixed` as Dirichlet conditions, by
    conjugate gradients from `guess` (in float32: the tolerance is far above its precision)."""
    index = np.full(len(fixed), -1)
    index[free] = np.arange(len(free))
    rows, columns = [np.arange(len(free))], [np.arange(len(free))]
    values = [np.full(len(free), 4.0)]
    rhs = np.zeros((len(free), 3))
    for step in (1, -1, width, -width):
        neighbour = free + step
        inner = index[neighbour] >= 0
        rows.append(np.nonzero(inner)[0])
        columns.append(index[neighbour[inner]])
        values.append(np.full(inner.sum(), -1.0))
        rhs += fixed[neighbour]
    entries = (np.concatenate(values), (np.concatenate(rows), np.concatenate(columns)))
    matrix = sparse.coo_matrix(entries, shape=(len(free), len(free)), dtype=np.float32).tocsr()
    rhs, guess = rhs.astype(np.float32), guess.astype(np.float32)
    return np.column_stack([conjugate_gradients(matrix, rhs[:, c], guess[:, c],
                                                _POISSON_TOLERANCE) for c in range(3)])


def conjugate_gradients(matrix, rhs: np.ndarray, guess: np.ndarray, rtol: float) -> np.ndarray:
    """x with matrix @ x = rhs (a symmetric positive definite sparse matrix) by conjugate
    gradients from `guess`, until |residual| <= rtol |rhs|: the iterates of scipy's cg,
    without its per-step overhead, which was most of the time on the strips' small systems
    (1.7 times as fast on 225 to 3600 unknowns)."""
    if not rhs.any():
        return np.zeros_like(guess)  # the only solution; iterating on would end in underflow
    solution, residual = guess.copy(), rhs - matrix @ guess
    goal, squared = rtol * float(np.linalg.norm(rhs)), float(residual @ residual)
    direction = residual.copy()
    for _ in range(10 * len(rhs)):
        if squared ** 0.5 <= goal:
            break
        product = matrix @ direction
        curvature = float(direction @ product)
        if curvature <= 0.0:
            break  # the direction underflowed: the residual is at float32's floor
        step = squared / curvature
        solution += step * direction
        residual -= step * product
        new_squared = float(residual @ residual)
        direction *= new_squared / squared
        direction += residual
        squared = new_squared
    return solution
