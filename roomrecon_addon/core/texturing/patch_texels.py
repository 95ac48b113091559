"""The texels of the patches on a seam: their triangles rasterised in each atlas rectangle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from .atlas import TextureAtlas
from .seam_edges import Seams

cv2 = lazy_module("cv2", "opencv-python-headless")

#: Texel centres this close (in pixels) to a triangle's edge count as inside it.
_EDGE_TOLERANCE = 1e-6


@dataclass
class PatchTexels:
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


def patch_texels(atlas: TextureAtlas, seams: Seams) -> dict[int, PatchTexels]:
    """Rasterise the triangles of every patch on a seam (the others stay as they are) in its
    atlas rectangle, by patch index."""
    def texels_of(index: int) -> PatchTexels:
        patch = atlas.patches[index]
        width, height = patch.size
        x, y = patch.offset
        corners = seams.corners[patch.faces] - np.array([x, y], float)
        return PatchTexels(patch.atlas, x, y, patch.faces, corners,
                           covered_mask(corners, width, height))

    indices = np.unique(seams.face_patch[seams.face[seams.pairs]]).tolist()
    return dict(zip(indices, parallel_map(texels_of, indices)))


def covered(corners: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """rasterise's texels, triangles and weights in a width x height rectangle, and per texel
    (flat) the nearest covered one (empty when none is covered)."""
    texels, faces, weights = rasterise(corners, width, height)
    inside = np.zeros((height, width), bool)
    inside.flat[texels] = True
    nearest = nearest_target(inside)[0] if len(texels) else np.zeros(0, np.int64)
    return texels, faces, weights, nearest


def rasterise(corners: np.ndarray, width: int, height: int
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


def covered_mask(corners: np.ndarray, width: int, height: int) -> np.ndarray:
    """Which texels of a width x height rectangle the triangles cover (the texels rasterise
    finds), from their row spans alone: no per-texel arrays, which are slow to allocate."""
    _, rows, left, right = _row_spans(corners, _edges(corners)[2], width, height)
    spans = right >= left
    rows, left, right = rows[spans].astype(np.int64), left[spans].astype(np.int64), \
        right[spans].astype(np.int64)
    size = height * (width + 1)
    steps = (np.bincount(rows * (width + 1) + left, minlength=size)
             - np.bincount(rows * (width + 1) + right + 1, minlength=size))
    return np.cumsum(steps.reshape(height, width + 1), axis=1)[:, :width] > 0


def nearest_target(targets: np.ndarray, at: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel (flat), or per pixel of the flat indices `at`, the flat index of the nearest
    True pixel of `targets` and the distance to it (OpenCV's 5x5 approximation of the
    Euclidean distance)."""
    distance, label = cv2.distanceTransformWithLabels((~targets).astype(np.uint8), cv2.DIST_L2,
                                                      5, labelType=cv2.DIST_LABEL_PIXEL)
    label, distance = label.ravel(), distance.ravel()
    if at is not None:
        label, distance = label[at], distance[at]
    return np.flatnonzero(targets)[label - 1], distance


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
