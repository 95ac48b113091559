"""Seam leveling of texture atlases (Waechter et al. 2014, "Let there be color!", section 4).

Global leveling (after Lempitsky and Ivanov) adds one RGB correction g per (vertex, patch). At
every seam vertex it closes the jump f_a + g_a - f_b - g_b, where f is the patch's colour along
the vertex's incident seam edges (samples weighted towards the vertex), while
lambda * (g_i - g_j)^2 over the edges inside each patch keeps the correction smooth. Each face's
three corner corrections are interpolated over its triangle in the atlas (and carried into the
padding around it).

Local leveling then Poisson-edits a strip along each patch's seams: the border texels move by
half the jump to the other side's colour at the same point of the seam (so both sides meet at
their mean), the strip keeps the patch's own gradients and its inner edge keeps its value.
Borders against untextured faces or the mesh boundary keep their own colour. The edit is solved
as the change of the texture, which is harmonic in the strip: the same system as the guided
Poisson equation.

Only patches on a seam are touched; every step is vectorised per patch. Edges between two
semantic parts of M_combined (a wall and the floor, two walls, a plane and an object) are real
colour edges, not seams: they are left alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .image_sampling import sample_bilinear
from ..pipeline.lazy_import import lazy_module
from ..triangle_mesh import TriangleMesh
from .atlas import PADDING_PX, TextureAtlas

cv2 = lazy_module("cv2", "opencv-python-headless")
ndimage = lazy_module("scipy.ndimage", "scipy")
sparse = lazy_module("scipy.sparse", "scipy")
sparse_linalg = lazy_module("scipy.sparse.linalg", "scipy")

#: MVS-Texturing's weight of the smoothness term inside patches.
SMOOTHNESS = 0.1
#: Width of the Poisson-edited strip along each seam (MVS-Texturing's default).
STRIP_PX = 20
#: Tikhonov weight that fixes the free constant of each group of patches (tiny next to the rest).
_REGULARISER = 1e-8
#: Most seam samples per edge for the global colours, and their spacing for the local step.
_MAX_EDGE_SAMPLES = 32
_LOCAL_SAMPLE_SPACING_PX = 0.5
#: How far (pixels) an outline texel may be from the border sample that fixes its change.
_OUTLINE_REACH_PX = 2.0
#: Margin (pixels) beyond the strip that holds the outline's reach and the atlas padding.
_WINDOW_MARGIN_PX = int(_OUTLINE_REACH_PX) + 2 * PADDING_PX + 2
#: Texel centres this close (in pixels) to a triangle's edge count as inside it.
_EDGE_TOLERANCE = 1e-6
#: The global correction of a large patch is evaluated on a grid this many texels apart.
_CORRECTION_STEP_PX = 4
#: Relative residual at which the Poisson strips are solved: the largest error measured was
#: 0.05/255 for jumps of 0.1, well below one step of an 8-bit texture.
_POISSON_TOLERANCE = 3e-2
_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


@dataclass(frozen=True)
class SeamLevelingReport:
    """How much seam leveling solved: mesh edges and vertices on seams, the (vertex, patch)
    unknowns of the global step (three channels each) and the texels of the local strips."""

    seam_edges: int = 0
    seam_vertices: int = 0
    global_unknowns: int = 0
    local_unknowns: int = 0


@dataclass
class _Seams:
    """The mesh's half-edges (lower vertex first), the patch of each face, and edge classes.

    `pairs` are half-edge pairs across a seam (two patches); `borders` are (own, other)
    half-edges of each patch's border, other = -1 against untextured faces or the boundary.
    """

    face_patch: np.ndarray
    face_atlas: np.ndarray
    face: np.ndarray
    start: np.ndarray
    end: np.ndarray
    corners: np.ndarray
    pairs: np.ndarray
    borders: np.ndarray

    def points(self, half_edges: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Atlas pixel coordinates (N, 2) at fraction t from the lower vertex of half-edges."""
        faces = self.face[half_edges]
        a = self.corners[faces, self.start[half_edges]]
        b = self.corners[faces, self.end[half_edges]]
        return a + (b - a) * t[:, None]

    def colours(self, images: list[np.ndarray], half_edges: np.ndarray, t: np.ndarray
                ) -> np.ndarray:
        """Bilinear atlas colours (N, 3) along half-edges, each in its own face's atlas."""
        which = self.face_atlas[self.face[half_edges]]
        points = self.points(half_edges, t)
        colours = np.zeros((len(points), 3), np.float32)
        for index in np.unique(which):
            chosen = which == index
            colours[chosen] = sample_bilinear(images[index], points[chosen, 0],
                                              points[chosen, 1])
        return colours

    def length_px(self, half_edges: np.ndarray) -> np.ndarray:
        """Length in atlas pixels of each half-edge."""
        faces = self.face[half_edges]
        return np.linalg.norm(self.corners[faces, self.end[half_edges]]
                              - self.corners[faces, self.start[half_edges]], axis=1)


@dataclass
class _PatchTexels:
    """One patch's rectangle in its atlas, its faces, their corners in the rectangle (pixels)
    and the texels they cover."""

    atlas: int
    x: int
    y: int
    faces: np.ndarray
    corners: np.ndarray
    inside: np.ndarray

    def region(self, image: np.ndarray) -> np.ndarray:
        """The patch's rectangle as a view into an atlas image."""
        height, width = self.inside.shape
        return image[self.y:self.y + height, self.x:self.x + width]


def level_seams(mesh: TriangleMesh, atlas: TextureAtlas, global_leveling: bool = True,
                local_leveling: bool = True, strip_px: int = STRIP_PX,
                smoothness: float = SMOOTHNESS, in_place: bool = False
                ) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Global then local seam leveling; a new atlas, whose images are the input's edited in
    place when `in_place` (an atlas is up to 200 MB: the pipeline has no use for the
    unleveled one), else copies (the input is left unchanged)."""
    seams = _seams(mesh, atlas)
    texels = _patch_texels(atlas, seams)
    images = atlas.images if in_place else [image.copy() for image in atlas.images]
    global_unknowns = local_unknowns = 0
    if global_leveling and len(seams.pairs):
        global_unknowns = _level_globally(mesh, seams, texels, images, smoothness)
    if local_leveling and len(seams.pairs):
        local_unknowns = _level_locally(seams, texels, images, strip_px)
    for patch in texels.values():
        region = patch.region(images[patch.atlas])
        np.clip(region, 0.0, 1.0, out=region)
    report = SeamLevelingReport(len(seams.pairs), _seam_vertex_count(mesh, seams),
                                global_unknowns, local_unknowns)
    leveled = TextureAtlas(images, atlas.face_atlas.copy(), atlas.uvs.copy(), list(atlas.patches))
    return leveled, report


def global_seam_leveling(mesh: TriangleMesh, atlas: TextureAtlas,
                         smoothness: float = SMOOTHNESS) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Only the global step: smooth per-(vertex, patch) corrections that close the seams."""
    return level_seams(mesh, atlas, local_leveling=False, smoothness=smoothness)


def local_seam_leveling(mesh: TriangleMesh, atlas: TextureAtlas,
                        strip_px: int = STRIP_PX) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Only the local step: Poisson editing in a strip along every seam."""
    return level_seams(mesh, atlas, global_leveling=False, strip_px=strip_px)


def seam_colour_jump(mesh: TriangleMesh, atlas: TextureAtlas) -> float:
    """Mean absolute colour difference (0..1) between the two sides of all seams, sampled at
    the same points along each seam edge in both patches."""
    seams = _seams(mesh, atlas)
    if not len(seams.pairs):
        return 0.0
    edges, t = _edge_samples(np.maximum(seams.length_px(seams.pairs[:, 0]),
                                        seams.length_px(seams.pairs[:, 1]))
                             / _LOCAL_SAMPLE_SPACING_PX)
    own, other = (seams.colours(atlas.images, seams.pairs[edges, side], t) for side in (0, 1))
    return float(np.abs(own - other).mean())


def _half_edges(faces: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each face's three edges as (face, start corner, end corner), the start corner holding
    the lower vertex, and the pairs of half-edges that join two faces."""
    count = len(faces)
    face = np.tile(np.arange(count), 3)
    first = np.repeat(np.arange(3), count)
    second = (first + 1) % 3
    a, b = faces[face, first], faces[face, second]
    swap = a > b
    start, end = np.where(swap, second, first), np.where(swap, first, second)
    low, high = np.minimum(a, b), np.maximum(a, b)
    order = np.lexsort((high, low))
    same = (low[order][1:] == low[order][:-1]) & (high[order][1:] == high[order][:-1])
    return face, start, end, np.column_stack([order[:-1][same], order[1:][same]])


def _seams(mesh: TriangleMesh, atlas: TextureAtlas) -> _Seams:
    """Half-edges of the mesh classified by the patches on their two sides."""
    count = mesh.face_count
    face, start, end, pairs = _half_edges(mesh.faces)
    face_patch = np.full(count, -1)
    for index, patch in enumerate(atlas.patches):
        face_patch[patch.faces] = index
    side_a, side_b = face_patch[face[pairs[:, 0]]], face_patch[face[pairs[:, 1]]]
    crease = _between_planes(mesh, face[pairs[:, 0]], face[pairs[:, 1]])
    across = (side_a >= 0) & (side_b >= 0) & (side_a != side_b)
    seam_pairs = pairs[across & ~crease]
    unpaired = np.ones(3 * count, bool)
    unpaired[pairs.ravel()] = False
    lone = np.nonzero(unpaired & (face_patch[face] >= 0))[0]
    against_untextured = np.concatenate([pairs[(side_a >= 0) & (side_b < 0), 0],
                                         pairs[(side_b >= 0) & (side_a < 0), 1]])
    keep = np.concatenate([lone, against_untextured, pairs[across & crease].ravel()])
    borders = np.concatenate([seam_pairs, seam_pairs[:, ::-1],
                              np.column_stack([keep, np.full(len(keep), -1)])])
    return _Seams(face_patch, atlas.face_atlas, face, start, end, _corner_pixels(atlas),
                  seam_pairs, borders)


def _between_planes(mesh: TriangleMesh, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Whether each face pair straddles two semantic parts (wall and floor, two walls, a
    plane and an object). The colour really changes there, and a pose error of a pixel or
    two makes each side sample the other's colour, so leveling across would tint whole
    patches: such edges are treated as borders, not seams."""
    if mesh.labels is None:
        return np.zeros(len(first), bool)
    return mesh.labels[first] != mesh.labels[second]


def _corner_pixels(atlas: TextureAtlas) -> np.ndarray:
    """Atlas pixel coordinates (F, 3, 2) of each face corner (pixel centres at integers)."""
    sizes = np.array([image.shape[:2] for image in atlas.images] or [(1, 1)], float)
    height, width = sizes[np.maximum(atlas.face_atlas, 0)].T
    x = atlas.uvs[..., 0] * width[:, None] - 0.5
    y = (1.0 - atlas.uvs[..., 1]) * height[:, None] - 0.5
    return np.stack([x, y], axis=-1)


def _edge_samples(counts: np.ndarray, most: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(edge index, fraction t in 0..1) of evenly spaced samples, ceil(count) + 1 per edge."""
    counts = np.ceil(counts).astype(np.int64) + 1
    counts = np.clip(counts, 2, most) if most else np.maximum(counts, 2)
    edges = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    t = (np.arange(len(edges)) - starts[edges]) / (counts[edges] - 1)
    return edges, t


def _patch_texels(atlas: TextureAtlas, seams: _Seams) -> dict[int, _PatchTexels]:
    """Rasterise the triangles of every patch on a seam (the others stay as they are) in its
    atlas rectangle, by patch index."""
    result = {}
    for index in np.unique(seams.face_patch[seams.face[seams.pairs]]).tolist():
        patch = atlas.patches[index]
        width, height = patch.size
        x, y = patch.offset
        corners = seams.corners[patch.faces] - np.array([x, y], float)
        result[index] = _PatchTexels(patch.atlas, x, y, patch.faces, corners,
                                     _covered_mask(corners, width, height))
    return result


def _covered(corners: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """_rasterise's texels, triangles and weights in a width x height rectangle, and per texel
    (flat) the nearest covered one (empty when none is covered)."""
    texels, faces, weights = _rasterise(corners, width, height)
    inside = np.zeros((height, width), bool)
    inside.flat[texels] = True
    nearest = _nearest(inside)[0] if len(texels) else np.zeros(0, np.int64)
    return texels, faces, weights, nearest


def _rasterise(corners: np.ndarray, width: int, height: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scan-convert triangles (n, 3, 2 pixel coordinates): the texels (flat indices) whose
    centres they cover, the triangle of each and its barycentric weights of corners 1 and 2."""
    edge_1, edge_2, det = _edges(corners)
    triangle, rows, left, right = _row_spans(corners, det, width, height)
    counts = np.maximum(right - left + 1, 0).astype(np.int64)
    # Along a row the weights are linear in the column: w = base + slope * column.
    inverse = 1.0 / det[triangle]
    x0, dy = corners[triangle, 0, 0], rows - corners[triangle, 0, 1]
    e1x, e1y = edge_1[triangle, 0], edge_1[triangle, 1]
    e2x, e2y = edge_2[triangle, 0], edge_2[triangle, 1]
    slopes = np.column_stack([e2y * inverse, -e1y * inverse])
    bases = np.column_stack([-(x0 * e2y + dy * e2x) * inverse, (dy * e1x + x0 * e1y) * inverse])
    starts = np.cumsum(counts) - counts
    column = np.arange(counts.sum()) - np.repeat(starts - left, counts)
    texels = column + np.repeat(rows * width, counts)
    weights = np.repeat(bases, counts, axis=0) + np.repeat(slopes, counts, axis=0) * column[:, None]
    return texels.astype(np.int64), np.repeat(triangle, counts), weights.astype(np.float32)


def _edges(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each triangle's edges from corner 0 to corners 1 and 2, and their cross product (the
    signed double area)."""
    edge_1, edge_2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    return edge_1, edge_2, edge_1[:, 0] * edge_2[:, 1] - edge_1[:, 1] * edge_2[:, 0]


def _row_spans(corners: np.ndarray, det: np.ndarray, width: int, height: int
               ) -> tuple[np.ndarray, ...]:
    """The rows of texel centres each non-degenerate triangle (signed double area `det`)
    crosses: triangle, row, and the first and last column covered (last < first: none)."""
    degenerate = np.abs(det) < 1e-12
    first = np.maximum(np.ceil(corners[..., 1].min(axis=1) - _EDGE_TOLERANCE), 0)
    last = np.minimum(np.floor(corners[..., 1].max(axis=1) + _EDGE_TOLERANCE), height - 1)
    row_counts = np.where(degenerate, 0, np.maximum(last - first + 1, 0)).astype(np.int64)
    triangle = np.repeat(np.arange(len(corners)), row_counts)
    rows = first[triangle] + _ramp(row_counts)
    left, right = _scanline_span(corners[triangle], rows)
    left = np.maximum(np.ceil(left - _EDGE_TOLERANCE), 0)
    right = np.minimum(np.floor(right + _EDGE_TOLERANCE), width - 1)
    return triangle, rows, left, right


def _covered_mask(corners: np.ndarray, width: int, height: int) -> np.ndarray:
    """Which texels of a width x height rectangle the triangles cover (the texels _rasterise
    finds), from their row spans alone: no per-texel arrays, which are slow to allocate."""
    _, rows, left, right = _row_spans(corners, _edges(corners)[2], width, height)
    spans = right >= left
    rows, left, right = rows[spans].astype(np.int64), left[spans].astype(np.int64), \
        right[spans].astype(np.int64)
    steps = np.zeros((height, width + 1), np.int32)
    np.add.at(steps, (rows, left), 1)
    np.add.at(steps, (rows, right + 1), -1)
    return np.cumsum(steps, axis=1, dtype=np.int32)[:, :width] > 0


def _ramp(counts: np.ndarray) -> np.ndarray:
    """0, 1, ..., count - 1 for each count, concatenated."""
    return np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)


def _scanline_span(triangles: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leftmost and rightmost x at which each row crosses its triangle (n, 3, 2)."""
    left, right = np.full(len(rows), np.inf), np.full(len(rows), -np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        xa, ya = triangles[:, a, 0], triangles[:, a, 1]
        xb, yb = triangles[:, b, 0], triangles[:, b, 1]
        low, high = np.minimum(ya, yb), np.maximum(ya, yb)
        crosses = (rows >= low - _EDGE_TOLERANCE) & (rows <= high + _EDGE_TOLERANCE)
        fraction = np.clip((rows - ya) / np.where(ya == yb, 1.0, yb - ya), 0.0, 1.0)
        x = np.where(ya == yb, np.minimum(xa, xb), xa + fraction * (xb - xa))
        x_far = np.where(ya == yb, np.maximum(xa, xb), x)
        left = np.where(crosses, np.minimum(left, x), left)
        right = np.where(crosses, np.maximum(right, x_far), right)
    return left, right


def _level_globally(mesh: TriangleMesh, seams: _Seams, texels: dict[int, _PatchTexels],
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
    for patch in texels.values():
        _add_corrections(patch, patch.region(images[patch.atlas]), unknown, corrections)
    return len(distinct)


def _seam_constraints(seams: _Seams, unknown: np.ndarray, images: list[np.ndarray]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unknown pairs (a, b) meeting at a seam vertex and the colour jump f_b - f_a there.

    f is the mean colour along the seam edges between the two patches incident to the
    vertex, each sample weighted by its closeness to the vertex (1 at it, 0 at the far end).
    """
    own, other = seams.pairs[:, 0], seams.pairs[:, 1]
    length = np.maximum(seams.length_px(own), seams.length_px(other))
    edges, t = _edge_samples(length, _MAX_EDGE_SAMPLES)
    difference = (seams.colours(images, other[edges], t)
                  - seams.colours(images, own[edges], t)).astype(np.float64)
    a, b, weight = [], [], []
    for corner, closeness in ((seams.start, 1.0 - t), (seams.end, t)):
        a.append(unknown[seams.face[own[edges]], corner[own[edges]]])
        b.append(unknown[seams.face[other[edges]], corner[other[edges]]])
        weight.append(closeness)
    a, b, weight = np.concatenate(a), np.concatenate(b), np.concatenate(weight)
    difference = np.concatenate([difference, difference]) * np.where(a < b, 1.0, -1.0)[:, None]
    span = int(unknown.max()) + 1
    keys, group = np.unique(np.minimum(a, b) * span + np.maximum(a, b), return_inverse=True)
    total = np.bincount(group, weights=weight, minlength=len(keys))
    jump = np.column_stack([np.bincount(group, weights=weight * difference[:, c],
                                        minlength=len(keys)) for c in range(3)])
    return keys // span, keys % span, jump / total[:, None]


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


def _add_corrections(patch: _PatchTexels, region: np.ndarray, unknown: np.ndarray,
                     corrections: np.ndarray) -> None:
    """Interpolate the corner corrections over each triangle; the padding takes the nearest.

    The correction is linear inside each triangle, so on a large patch it is evaluated on a
    grid _CORRECTION_STEP_PX times coarser and upsampled bilinearly, which reproduces a
    linear function exactly; only within a step of a triangle edge does it blend the two
    sides' slopes (differences far below one grey level: the corrections are smooth).
    """
    corner = corrections[unknown[patch.faces]].astype(np.float32)
    height, width = patch.inside.shape
    step = _CORRECTION_STEP_PX if min(height, width) >= 16 * _CORRECTION_STEP_PX else 1
    coarse_width, coarse_height = -(-width // step), -(-height // step)
    corners = (patch.corners + 0.5) / step - 0.5
    texels, face, weights, nearest = _covered(corners, coarse_width, coarse_height)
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


def _seam_vertex_count(mesh: TriangleMesh, seams: _Seams) -> int:
    """How many mesh vertices lie on a seam."""
    half = seams.pairs[:, 0]
    corners = np.concatenate([seams.start[half], seams.end[half]])
    return len(np.unique(mesh.faces[np.tile(seams.face[half], 2), corners]))


def _level_locally(seams: _Seams, texels: dict[int, _PatchTexels], images: list[np.ndarray],
                   strip_px: int) -> int:
    """Poisson-edit a strip along each patch's seams towards the mean of both sides; returns
    the number of texels solved."""
    borders = seams.borders[np.isin(seams.face_patch[seams.face[seams.borders[:, 0]]],
                                    list(texels))]
    own, other = borders[:, 0], borders[:, 1]
    edges, t = _edge_samples(seams.length_px(own) / _LOCAL_SAMPLE_SPACING_PX)
    own, other = own[edges], other[edges]
    seam = other >= 0
    change = np.zeros((len(own), 3), np.float32)
    change[seam] = 0.5 * (seams.colours(images, other[seam], t[seam])
                          - seams.colours(images, own[seam], t[seam]))
    points = seams.points(own, t)
    patch_of = seams.face_patch[seams.face[own]]
    order = np.argsort(patch_of, kind="stable")
    sorted_patches = patch_of[order]
    solved = 0
    for index, patch in texels.items():
        chosen = order[np.searchsorted(sorted_patches, index):
                       np.searchsorted(sorted_patches, index, side="right")]
        if patch.inside.any():
            solved += _edit_patch(patch, patch.region(images[patch.atlas]), points[chosen],
                                  seam[chosen], change[chosen], strip_px)
    return solved


def _edit_patch(patch: _PatchTexels, region: np.ndarray, points: np.ndarray, seam: np.ndarray,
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
    eroded = ndimage.binary_erosion(inside, _CROSS, border_value=0)
    outline = np.flatnonzero(inside & ~eroded)
    fixed, on_seam = _outline_changes(inside, outline, texels[within], seam[within],
                                      change[within])
    if not len(on_seam):
        return 0
    seam_outline = np.zeros((height, width), bool)
    seam_outline.flat[on_seam] = True
    nearest, distance = _nearest(seam_outline)
    free = np.flatnonzero(eroded.ravel() & (distance <= strip_px))
    if len(free):
        falloff = np.clip(1.0 - distance[free] / (strip_px + 1), 0.0, 1.0)
        fixed[free] = _harmonic(free, fixed, width, fixed[nearest[free]] * falloff[:, None])
    edited = np.zeros(inside.size, bool)
    edited[on_seam] = edited[free] = True
    # Every texel of the window, the padding too, takes its nearest covered texel's change.
    source = _nearest(inside)[0]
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
    texel = texels[:, 1] * width + texels[:, 0]
    seam_hits = np.bincount(texel[seam], minlength=inside.size)
    other_hits = np.bincount(texel[~seam], minlength=inside.size)
    sums = np.column_stack([np.bincount(texel[seam], weights=change[seam, c],
                                        minlength=inside.size) for c in range(3)])
    source, distance = (part[outline] for part in
                        _nearest((seam_hits + other_hits > 0).reshape(height, width)))
    on_seam = (seam_hits[source] > other_hits[source]) & (distance <= _OUTLINE_REACH_PX)
    fixed = np.zeros((inside.size + 1, 3))
    fixed[outline[on_seam]] = sums[source[on_seam]] / seam_hits[source[on_seam], None]
    return fixed, outline[on_seam]


def _nearest(targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel (flat), the flat index of the nearest True pixel of `targets` and the
    distance to it (OpenCV's 5x5 approximation of the Euclidean distance)."""
    distance, label = cv2.distanceTransformWithLabels((~targets).astype(np.uint8), cv2.DIST_L2,
                                                      5, labelType=cv2.DIST_LABEL_PIXEL)
    return np.flatnonzero(targets)[label.ravel() - 1], distance.ravel()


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
    return np.column_stack([
        sparse_linalg.cg(matrix, rhs[:, c], x0=guess[:, c], rtol=_POISSON_TOLERANCE)[0]
        for c in range(3)])
