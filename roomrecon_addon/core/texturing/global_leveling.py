"""Global seam leveling: smooth per-(vertex, patch) colour corrections that close the seams,
with zero mean over each semantic part so that leveling never drifts a plane's colour."""

from __future__ import annotations

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..triangle_mesh import TriangleMesh
from .patch_texels import PatchTexels, covered
from .seam_edges import Seams, edge_samples

cv2 = lazy_module("cv2", "opencv-python-headless")
sparse = lazy_module("scipy.sparse", "scipy")
sparse_linalg = lazy_module("scipy.sparse.linalg", "scipy")

#: MVS-Texturing's weight of the smoothness term inside patches.
SMOOTHNESS = 0.1
#: Tikhonov weight that fixes the free constant of each group of patches (tiny next to the rest).
_REGULARISER = 1e-8
#: Colour difference (0..1) beyond which a seam sample is more likely a registration error
#: than an exposure difference (see _agreement).
SEAM_OUTLIER_SCALE = 0.05
#: Most seam samples per edge for the global colours.
_MAX_EDGE_SAMPLES = 32
#: The global correction of a large patch is evaluated on a grid this many texels apart.
_CORRECTION_STEP_PX = 4


#: Fixed-point steps that make each part's applied (clipped) corrections zero-mean.
CLIPPED_MEAN_STEPS = 8


def level_globally(mesh: TriangleMesh, seams: Seams, texels: dict[int, PatchTexels],
                   images: list[np.ndarray], smoothness: float) -> int:
    """Solve the per-(vertex, patch) corrections of the patches on seams and add them to the
    atlas images; returns the number of (vertex, patch) unknowns."""
    textured = np.isin(seams.face_patch, list(texels))
    keys = mesh.faces[textured] * (seams.face_patch.max() + 1) + seams.face_patch[textured, None]
    distinct, inverse = np.unique(keys, return_inverse=True)
    unknown = np.full(mesh.faces.shape, -1)
    unknown[textured] = inverse.reshape(-1, 3)
    first, second, jump = _seam_constraints(seams, unknown, images)
    corrections = _solve_corrections(len(distinct), first, second, jump,
                                     _patch_edges(unknown[textured]), smoothness)
    offsets = _plane_mean_corrections(mesh, unknown, corrections,
                                      _face_headroom(mesh, texels, images))
    # Each patch edits its own rectangle of the atlas: side by side.
    parallel_map(lambda patch: _add_corrections(patch, patch.region(images[patch.atlas]),
                                                unknown, corrections, offsets),
                 list(texels.values()))
    return len(distinct)


def _face_headroom(mesh: TriangleMesh, texels: dict[int, PatchTexels],
                   images: list[np.ndarray]) -> np.ndarray:
    """Per face (F, 2, 3): how far its texture can be raised and lowered before it clips at
    1 and 0, from its colour at the centroid and near its corners (a face on no seam patch:
    unlimited)."""
    room = np.ones((mesh.face_count, 2, 3))
    for patch in texels.values():
        region = patch.region(images[patch.atlas])
        centre = patch.corners.mean(axis=1, keepdims=True)
        points = np.concatenate([centre, patch.corners + 0.2 * (centre - patch.corners)], axis=1)
        column = np.clip(np.rint(points[..., 0]).astype(int), 0, region.shape[1] - 1)
        row = np.clip(np.rint(points[..., 1]).astype(int), 0, region.shape[0] - 1)
        colours = region[row, column, :3]
        room[patch.faces, 0] = 1.0 - colours.max(axis=1)
        room[patch.faces, 1] = colours.min(axis=1)
    return room


def _plane_mean_corrections(mesh: TriangleMesh, unknown: np.ndarray,
                            corrections: np.ndarray, headroom: np.ndarray) -> np.ndarray:
    """Per face, the area-weighted mean correction of its semantic part (a wall, the floor,
    the objects; the whole mesh without labels), which is taken off again.

    Seams only fix differences of corrections; the free constant left is the mean over the
    (vertex, patch) unknowns, which drifts a plane's colour wherever vertices are denser on
    one side of a seam than the other (measured: +7 levels on a wall of the real scan).
    Corrections with zero mean over each part keep its mean colour that of its photos. The
    mean is of the corrections as applied: a correction that would lift a bright face past
    white clips there (`headroom`, (F, 2, 3): room up and down), so the constant is found by
    a few fixed-point steps on the clipped corrections (on the real scan a wall near a
    bright window drifted 3.7 levels darker when its clipped lift was taken off the rest)."""
    textured = (unknown >= 0).all(axis=1)
    face_mean = np.zeros((mesh.face_count, 3))
    face_mean[textured] = corrections[unknown[textured]].mean(axis=1)
    parts = np.zeros(mesh.face_count, np.int64) if mesh.labels is None else \
        np.unique(mesh.labels, return_inverse=True)[1].reshape(-1)
    weights = np.where(textured, mesh.face_areas(), 0.0)
    total = np.maximum(np.bincount(parts, weights=weights), 1e-12)[:, None]

    def part_mean(values: np.ndarray) -> np.ndarray:
        return np.column_stack([np.bincount(parts, weights=weights * values[:, c])
                                for c in range(3)]) / total

    means = part_mean(face_mean)
    for _ in range(CLIPPED_MEAN_STEPS):
        applied = np.clip(face_mean - means[parts], -headroom[:, 1], headroom[:, 0])
        means = means + part_mean(applied)
    return means[parts]


def _seam_constraints(seams: Seams, unknown: np.ndarray, images: list[np.ndarray]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unknown pairs (a, b) meeting at a seam vertex and the colour jump f_b - f_a there.

    The jump is the weighted median, per channel, of the colour differences sampled along the
    seam edges between the two patches incident to the vertex, each sample weighted by its
    closeness to the vertex (1 at it, 0 at the far end) and its agreement. A median, not a
    mean: where a few samples see different things (a scan frame's border on a table top the
    photo sees around), a mean follows them. On the simulated L-shaped room one such seam
    (mean jump 15 levels, median 4) bent a wall's photo by up to 23 levels.
    """
    own, other = seams.pairs[:, 0], seams.pairs[:, 1]
    length = np.maximum(seams.length_px(own), seams.length_px(other))
    edges, t = edge_samples(length, _MAX_EDGE_SAMPLES)
    difference = (seams.colours(images, other[edges], t)
                  - seams.colours(images, own[edges], t)).astype(np.float64)
    a, b, weight = [], [], []
    for corner, closeness in ((seams.start, 1.0 - t), (seams.end, t)):
        a.append(unknown[seams.face[own[edges]], corner[own[edges]]])
        b.append(unknown[seams.face[other[edges]], corner[other[edges]]])
        weight.append(closeness)
    a, b, weight = np.concatenate(a), np.concatenate(b), np.concatenate(weight)
    weight = weight * np.tile(_agreement(difference), 2)
    difference = np.concatenate([difference, difference]) * np.where(a < b, 1.0, -1.0)[:, None]
    span = int(unknown.max()) + 1
    keys, group = np.unique(np.minimum(a, b) * span + np.maximum(a, b), return_inverse=True)
    jump = np.column_stack([weighted_medians(group, difference[:, c], weight, len(keys))
                            for c in range(3)])
    return keys // span, keys % span, jump


def weighted_medians(group: np.ndarray, values: np.ndarray, weights: np.ndarray,
                     count: int) -> np.ndarray:
    """Per group 0..count-1 (every one non-empty), the weighted median of its `values` (colour
    differences, -1..1): the first value, in sorted order, at which the group's running weight
    reaches half its total."""
    # One sort by group, then value: each group's values squeezed into [group, group + 1)
    # (three times as fast as np.lexsort).
    order = np.argsort(group + (np.clip(values, -1.0, 1.0) + 1.0) * 0.49999)
    group, values, running = group[order], values[order], np.cumsum(weights[order])
    start = np.searchsorted(group, np.arange(count))
    end = np.append(start[1:], len(group))
    before = np.where(start > 0, running[start - 1], 0.0)
    half = before + 0.5 * (running[end - 1] - before)
    found = np.searchsorted(running, half)
    return values[np.clip(found, start, end - 1)]


def _agreement(difference: np.ndarray) -> np.ndarray:
    """Cauchy weights (N,) of seam samples by their colour difference (N, 3): where the two
    sides show different things (a few millimetres of registration error at a picture's
    edge), the sample says nothing about exposure and would smear a blob of correction
    over the patch. A seam whose samples all differ alike keeps its mean jump."""
    return 1.0 / (1.0 + (np.abs(difference).max(axis=1) / SEAM_OUTLIER_SCALE) ** 2)


def _patch_edges(corner_unknowns: np.ndarray) -> np.ndarray:
    """Unique (i, j) unknown pairs joined by a face edge inside one patch."""
    edges = np.sort(corner_unknowns[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    span = int(corner_unknowns.max()) + 1
    keys = np.unique(edges[:, 0] * span + edges[:, 1])
    return np.column_stack([keys // span, keys % span])


def _solve_corrections(count: int, first: np.ndarray, second: np.ndarray, jump: np.ndarray,
                       inner: np.ndarray, smoothness: float) -> np.ndarray:
    """Least squares of sum (g_a - g_b - jump)^2 + smoothness * sum (g_i - g_j)^2 by its
    normal equations (a sparse graph Laplacian), factorised once for the three channels."""
    pairs = np.concatenate([np.column_stack([first, second]), inner])
    weights = np.concatenate([np.ones(len(first)), np.full(len(inner), smoothness)])
    i, j = pairs[:, 0], pairs[:, 1]
    rows, columns = np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i])
    values = np.concatenate([weights, weights, -weights, -weights])
    normal = sparse.coo_matrix((values, (rows, columns)), shape=(count, count)).tocsc()
    normal = normal + _REGULARISER * sparse.identity(count, format="csc")
    rhs = np.zeros((count, 3))
    np.add.at(rhs, first, jump)
    np.add.at(rhs, second, -jump)
    # Symmetric positive definite: no pivoting, so the fill-reducing ordering holds. COLAMD:
    # SuperLU's minimum degree took 10 s (COLAMD 2 s) on 176k unknowns in 1000 patches.
    factor = sparse_linalg.splu(normal, permc_spec="COLAMD", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
    return factor.solve(rhs)


def _add_corrections(patch: PatchTexels, region: np.ndarray, unknown: np.ndarray,
                     corrections: np.ndarray, offsets: np.ndarray) -> None:
    """Interpolate the corner corrections over each triangle; the padding takes the nearest.

    The correction is linear inside each triangle, so on a large patch it is evaluated on a
    grid _CORRECTION_STEP_PX times coarser and upsampled bilinearly, which reproduces a
    linear function exactly; only within a step of a triangle edge does it blend the two
    sides' slopes (differences far below one grey level: the corrections are smooth).
    """
    corner = (corrections[unknown[patch.faces]]
              - offsets[patch.faces][:, None, :]).astype(np.float32)
    height, width = patch.inside.shape
    step = _CORRECTION_STEP_PX if min(height, width) >= 16 * _CORRECTION_STEP_PX else 1
    coarse_width, coarse_height = -(-width // step), -(-height // step)
    corners = (patch.corners + 0.5) / step - 0.5
    texels, face, weights, nearest = covered(corners, coarse_width, coarse_height)
    if not len(texels):
        region += corner.mean(axis=(0, 1))
        return
    entry = np.zeros(coarse_width * coarse_height, np.int64)
    entry[texels] = np.arange(len(texels))
    chosen = entry[nearest]
    face, weights = face[chosen], weights[chosen]
    base, along_1, along_2 = corner[:, 0], corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0]
    change = base[face] + weights[:, :1] * along_1[face] + weights[:, 1:] * along_2[face]
    change = change.reshape(coarse_height, coarse_width, 3)
    if step > 1:
        change = cv2.resize(change, (coarse_width * step, coarse_height * step),
                            interpolation=cv2.INTER_LINEAR)[:height, :width]
    region += change
