"""Texture patches and atlases: each connected group of faces that chose the same view
becomes one patch cut from that view's image, packed with padding into power-of-two atlases.
Faces no view sees stay untextured (marked for inpainting later).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import project_points
from ..errors import RoomReconError
from ..pipeline.lazy_import import lazy_module
from ..scan import Frame
from ..triangle_mesh import TriangleMesh, face_adjacency
from .mrf import NONE
from .views import unit_float

sparse = lazy_module("scipy.sparse", "scipy")
csgraph = lazy_module("scipy.sparse.csgraph", "scipy")

PADDING_PX = 2
MIN_ATLAS = 256
MAX_ATLAS = 8192
#: Atlases grow to this size at most unless one patch needs more; beyond it the patches go
#: into further atlases. 4096 is what phones and VR headsets take comfortably, and an 8192
#: float atlas (800 MB) made seam leveling ten times slower.
PREFERRED_ATLAS = 4096


@dataclass
class Patch:
    """Faces textured from one view, and the image window they use."""

    label: int
    faces: np.ndarray
    window: tuple[int, int, int, int]
    atlas: int = 0
    offset: tuple[int, int] = (0, 0)

    @property
    def size(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.window
        return x1 - x0, y1 - y0


@dataclass
class TextureAtlas:
    """Atlas images (H, W, 3 floats), per-face atlas index (-1 untextured) and corner UVs."""

    images: list[np.ndarray]
    face_atlas: np.ndarray
    uvs: np.ndarray
    patches: list[Patch]

    @property
    def untextured(self) -> np.ndarray:
        return self.face_atlas < 0


def texture_patches(mesh: TriangleMesh, labels: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(label, faces) for each connected component of faces sharing a view."""
    pairs = face_adjacency(mesh.faces)
    same = (labels[pairs[:, 0]] == labels[pairs[:, 1]]) & (labels[pairs[:, 0]] != NONE)
    pairs = pairs[same]
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(mesh.face_count, mesh.face_count))
    _, component = csgraph.connected_components(graph, directed=False)
    textured = np.nonzero(labels != NONE)[0]
    order = textured[np.argsort(component[textured], kind="stable")]
    splits = np.nonzero(np.diff(component[order]))[0] + 1
    return [(int(labels[group[0]]), group) for group in np.split(order, splits) if len(group)]


def _window(pixels: np.ndarray, frame: Frame) -> tuple[int, int, int, int]:
    """The padded integer pixel window around projected corners, clamped to the image."""
    k = frame.intrinsics
    x0 = max(0, int(np.floor(pixels[..., 0].min())) - PADDING_PX)
    y0 = max(0, int(np.floor(pixels[..., 1].min())) - PADDING_PX)
    x1 = min(k.width, int(np.ceil(pixels[..., 0].max())) + 1 + PADDING_PX)
    y1 = min(k.height, int(np.ceil(pixels[..., 1].max())) + 1 + PADDING_PX)
    return x0, y0, x1, y1


def pack(patches: list[Patch], max_size: int = MAX_ATLAS) -> list[int]:
    """Shelf-pack the patches (tallest first) into one or more square atlases of one size;
    returns the size of each atlas needed."""
    order = sorted(range(len(patches)), key=lambda i: -patches[i].size[1])
    longest = max(max(p.size) for p in patches)
    if longest > max_size:
        raise RoomReconError(f"a texture patch of {longest} px does not fit an atlas of "
                             f"{max_size} px: use photos of at most {max_size} px a side")
    side = MIN_ATLAS
    while side < longest:
        side *= 2
    area = sum(w * h for w, h in (p.size for p in patches))
    while side < min(max_size, PREFERRED_ATLAS) and area > side * side * 0.7:
        side *= 2
    sizes, atlas, x, y, shelf = [side], 0, 0, 0, 0
    for index in order:
        width, height = patches[index].size
        if x + width > side:
            x, y, shelf = 0, y + shelf, 0
        if y + height > side:
            atlas, x, y, shelf = atlas + 1, 0, 0, 0
            sizes.append(side)
        patches[index].atlas, patches[index].offset = atlas, (x, y)
        x, shelf = x + width, max(shelf, height)
    return sizes


def build_atlas(mesh: TriangleMesh, labels: np.ndarray, frames: list[Frame],
                images: list[np.ndarray | None], shifts: np.ndarray | None = None
                ) -> TextureAtlas:
    """Cut every patch from its view, pack them, and give each textured face its UVs.

    `images[i]` is frame i's RGB image, 8-bit or 0..1 float (None for frames no face chose);
    `shifts` (F, 2) moves each face's projection in its view by that many pixels (seamlesstex's
    chart alignment).
    """
    pixels = np.zeros((mesh.face_count, 3, 2))
    textured = np.nonzero(labels != NONE)[0]
    corners = mesh.vertices[mesh.faces]
    for label in np.unique(labels[textured]):
        faces = textured[labels[textured] == label]
        pixels[faces] = project_points(frames[label - 1], corners[faces])[0]
    if shifts is not None:
        pixels += shifts[:, None, :]
        for label in np.unique(labels[textured]):
            faces = textured[labels[textured] == label]
            k = frames[label - 1].intrinsics
            pixels[faces] = np.clip(pixels[faces], 0.0, [k.width - 1.0, k.height - 1.0])
    patches = [Patch(label, faces, _window(pixels[faces], frames[label - 1]))
               for label, faces in texture_patches(mesh, labels)]
    sizes = pack(patches) if patches else []
    atlases = [np.zeros((size, size, 3), np.float32) for size in sizes]
    face_atlas = np.full(mesh.face_count, -1)
    uvs = np.zeros((mesh.face_count, 3, 2))
    for patch in patches:
        x0, y0, x1, y1 = patch.window
        ox, oy = patch.offset
        side = sizes[patch.atlas]
        atlases[patch.atlas][oy:oy + y1 - y0, ox:ox + x1 - x0] = unit_float(
            images[patch.label - 1][y0:y1, x0:x1])
        uvs[patch.faces, :, 0] = (pixels[patch.faces, :, 0] - x0 + ox + 0.5) / side
        uvs[patch.faces, :, 1] = 1.0 - (pixels[patch.faces, :, 1] - y0 + oy + 0.5) / side
        face_atlas[patch.faces] = patch.atlas
    return TextureAtlas(atlases, face_atlas, uvs, patches)
