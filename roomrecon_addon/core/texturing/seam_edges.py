"""The mesh's seams: half-edges classified by the patches on their two sides, in atlas pixels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..triangle_mesh import TriangleMesh
from .atlas import TextureAtlas
from .image_sampling import sample_bilinear


@dataclass
class Seams:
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

    @classmethod
    def of(cls, mesh: TriangleMesh, atlas: TextureAtlas) -> "Seams":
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
        return cls(face_patch, atlas.face_atlas, face, start, end, _corner_pixels(atlas),
                   seam_pairs, borders)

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


def edge_samples(counts: np.ndarray, most: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(edge index, fraction t in 0..1) of evenly spaced samples, ceil(count) + 1 per edge."""
    counts = np.ceil(counts).astype(np.int64) + 1
    counts = np.clip(counts, 2, most) if most else np.maximum(counts, 2)
    edges = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    t = (np.arange(len(edges)) - starts[edges]) / (counts[edges] - 1)
    return edges, t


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
