"""seamlesstex's per-chart drift correction (Fu et al. 2018 in spirit): each chart (a patch of
faces textured from one view) is shifted in its view's image so that, in a strip across its
seams, it shows what its neighbours' views show there.

A pose error of a centimetre moves a chart by a few pixels and breaks the texture at every
seam; a translation search in image space over the seam strip undoes most of that. The
largest chart of the mesh is the anchor and stays put; the others line up, largest first.
"""

from __future__ import annotations

import numpy as np

from ..camera import project_points
from ..pipeline.lazy_import import lazy_module
from ..scan import Frame
from ..triangle_mesh import TriangleMesh, face_adjacency
from .atlas import texture_patches
from .image_sampling import sample_bilinear
from .mrf import NONE

cv2 = lazy_module("cv2", "opencv-python-headless")

#: Barycentric points on each face of the seam strip.
_STRIP_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                           [1 / 6, 1 / 6, 2 / 3]])
_ROUNDS = 2
#: A chart moves only when that lowers its seam cost by this factor: a chart that is already
#: registered (a refined pose) must not drift on noise.
_MIN_GAIN = 1.25


def align_charts(mesh: TriangleMesh, labels: np.ndarray, frames: list[Frame],
                 images: list[np.ndarray | None], search_px: int = 3) -> np.ndarray:
    """Per-face pixel shifts (F, 2) that line each chart up with its neighbours."""
    shifts = np.zeros((mesh.face_count, 2))
    charts = texture_patches(mesh, labels)
    if len(charts) < 2 or search_px <= 0:
        return shifts
    chart_of = np.full(mesh.face_count, -1)
    for index, (_, faces) in enumerate(charts):
        chart_of[faces] = index
    seams = _seam_pairs(mesh, labels, chart_of)
    greys = [None if image is None else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
             for image in images]
    order = sorted(range(len(charts)), key=lambda i: -len(charts[i][1]))
    for _ in range(_ROUNDS):
        for index in order[1:]:
            label, faces = charts[index]
            inside = seams[:, 0] == index
            if not inside.any():
                continue
            shifts[faces] = _best_shift(mesh, seams[inside, 1:], labels, shifts, frames, greys,
                                        label, search_px)
    return shifts


def _seam_pairs(mesh: TriangleMesh, labels: np.ndarray, chart_of: np.ndarray) -> np.ndarray:
    """Rows (chart, own face, neighbour face) for every adjacency across a chart border."""
    pairs = face_adjacency(mesh.faces)
    pairs = np.vstack([pairs, pairs[:, ::-1]])
    across = ((chart_of[pairs[:, 0]] != chart_of[pairs[:, 1]])
              & (labels[pairs[:, 0]] != NONE) & (labels[pairs[:, 1]] != NONE))
    pairs = pairs[across]
    return np.c_[chart_of[pairs[:, 0]], pairs]


def _best_shift(mesh: TriangleMesh, pairs: np.ndarray, labels: np.ndarray, shifts: np.ndarray,
                frames: list[Frame], greys: list, label: int, search_px: int) -> np.ndarray:
    """The shift of one chart's view that best matches its neighbours' views on the strip:
    points on both faces of every seam pair, seen by the neighbour's view (as it is shifted
    now) and by this chart's view."""
    faces = pairs.ravel()
    neighbours = np.repeat(pairs[:, 1], 2)
    points = np.einsum("sk,fkd->fsd", _STRIP_SAMPLES, mesh.vertices[mesh.faces[faces]])
    reference = np.empty(points.shape[:2])
    for ref_label in np.unique(labels[neighbours]):
        where = labels[neighbours] == ref_label
        pixels = project_points(frames[ref_label - 1], points[where])[0]
        reference[where] = _sample(greys[ref_label - 1], pixels + shifts[neighbours[where]][:, None])
    own = project_points(frames[label - 1], points)[0]
    return _search(greys[label - 1], own, reference, shifts[pairs[0, 0]], search_px)


def _search(grey: np.ndarray, pixels: np.ndarray, reference: np.ndarray, start: np.ndarray,
            search_px: int) -> np.ndarray:
    """Integer grid search around `start`, then a parabola through the best cost per axis."""
    steps = np.arange(-search_px, search_px + 1)
    valid = np.isfinite(reference)
    costs = np.full((len(steps), len(steps)), np.inf)
    for i, dy in enumerate(steps):
        for j, dx in enumerate(steps):
            values = _sample(grey, pixels + start + np.array([dx, dy]))
            both = valid & np.isfinite(values)
            if both.sum() < 8:
                continue
            a, b = values[both], reference[both]
            costs[i, j] = np.mean(((a - a.mean()) - (b - b.mean())) ** 2)
    if not np.isfinite(costs).any():
        return start
    i, j = np.unravel_index(np.argmin(costs), costs.shape)
    if costs[search_px, search_px] <= _MIN_GAIN * costs[i, j]:
        return start
    return start + np.array([steps[j] + _vertex(costs[i], j), steps[i] + _vertex(costs[:, j], i)])


def _vertex(costs: np.ndarray, at: int) -> float:
    """Sub-step offset of a parabola's minimum through costs[at-1..at+1] (0 at the edges)."""
    if at == 0 or at == len(costs) - 1 or not np.isfinite(costs[at - 1:at + 2]).all():
        return 0.0
    left, middle, right = costs[at - 1], costs[at], costs[at + 1]
    curvature = left - 2 * middle + right
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5)) if curvature > 0 else 0.0


def _sample(grey: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear grey values at pixels (..., 2); NaN outside the image."""
    height, width = grey.shape
    inside = ((pixels[..., 0] >= 0) & (pixels[..., 0] <= width - 1)
              & (pixels[..., 1] >= 0) & (pixels[..., 1] <= height - 1))
    values = sample_bilinear(grey[..., None], pixels[..., 0], pixels[..., 1])[..., 0]
    return np.where(inside, values, np.nan)
