"""A triangle mesh as numpy arrays, with an optional integer label per face."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TriangleMesh:
    """Vertices (N, 3) in metres, triangles (F, 3) of vertex indices, labels (F,) or None."""

    vertices: np.ndarray
    faces: np.ndarray
    labels: np.ndarray | None = None

    @property
    def face_count(self) -> int:
        return len(self.faces)

    def face_centroids(self) -> np.ndarray:
        """The centre of each triangle."""
        return self.vertices[self.faces].mean(axis=1)

    def face_normals(self) -> np.ndarray:
        """Unit normal of each triangle (zero for degenerate ones), by the right-hand rule."""
        corners = self.vertices[self.faces]
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        return np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)

    def face_areas(self) -> np.ndarray:
        """Area of each triangle."""
        corners = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                             corners[:, 2] - corners[:, 0]), axis=1)

    def subset(self, keep: np.ndarray) -> "TriangleMesh":
        """The faces where `keep` is True, with unused vertices dropped."""
        faces = self.faces[keep]
        used, inverse = np.unique(faces, return_inverse=True)
        labels = None if self.labels is None else self.labels[keep]
        return TriangleMesh(self.vertices[used], inverse.reshape(-1, 3), labels)


def concatenate(meshes: list[TriangleMesh]) -> TriangleMesh:
    """One mesh holding all faces of `meshes` (labels must be present on all or none)."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + offset for m, offset in zip(meshes, offsets)])
    labels = None
    if all(m.labels is not None for m in meshes):
        labels = np.concatenate([m.labels for m in meshes])
    return TriangleMesh(vertices, faces, labels)


def canonical_order(mesh: TriangleMesh) -> TriangleMesh:
    """The same surface with its vertices sorted by position and its faces sorted, each
    starting at its smallest vertex (winding kept); exact duplicate vertices are merged.

    Multithreaded builders (Open3D's voxel hash map) list one surface in a different order on
    each run, and order-dependent steps after them (quadric decimation) then give different
    meshes; in canonical order they give the same one every time."""
    vertices, inverse = unique_rows(mesh.vertices)
    faces = inverse[mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & \
        (faces[:, 2] != faces[:, 0])
    faces = faces[keep]
    first = np.argmin(faces, axis=1)
    faces = faces[np.arange(len(faces))[:, None], (first[:, None] + np.arange(3)) % 3]
    order = np.lexsort(faces.T[::-1])
    labels = None if mesh.labels is None else mesh.labels[keep][order]
    return TriangleMesh(vertices, faces[order], labels)


def unique_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of an (N, K) array in lexicographic order, and each row's index among
    them: `np.unique(values, axis=0, return_inverse=True)`, by a lexsort of the columns
    (0.10 s instead of 0.28 s on a fused room's 200k vertices)."""
    values = np.asarray(values)
    if not len(values):
        return values.copy(), np.zeros(0, np.int64)
    order = np.lexsort(values.T[::-1])
    ordered = values[order]
    starts = np.ones(len(values), bool)
    starts[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(len(values), np.int64)
    inverse[order] = np.cumsum(starts) - 1
    return ordered[starts], inverse


def weld(mesh: TriangleMesh, tolerance: float = 1e-6) -> TriangleMesh:
    """Merge vertices closer than `tolerance` into one (the first of each group)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(mesh.vertices).query_pairs(tolerance, output_type="ndarray")
    count = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(count, count))
    _, group = connected_components(graph, directed=False)
    _, first, inverse = np.unique(group, return_index=True, return_inverse=True)
    return TriangleMesh(mesh.vertices[first], inverse[mesh.faces], mesh.labels)


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many faces use each."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(edges, axis=0, return_counts=True)


def euler_characteristic(mesh: TriangleMesh) -> int:
    """V - E + F over the vertices the faces use (2 for a closed sphere-like surface)."""
    edges, _ = edge_counts(mesh.faces)
    return len(np.unique(mesh.faces)) - len(edges) + len(mesh.faces)


def boundary_edge_count(mesh: TriangleMesh) -> int:
    """Edges used by exactly one face (0 for a closed surface)."""
    _, counts = edge_counts(mesh.faces)
    return int(np.count_nonzero(counts == 1))


def face_adjacency(faces: np.ndarray) -> np.ndarray:
    """(E, 2) pairs of faces that share an edge."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owners = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owners = edges[order], owners[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    return np.column_stack([owners[:-1][same], owners[1:][same]])
