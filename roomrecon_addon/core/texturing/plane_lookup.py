"""Plane images from a textured mesh, without a renderer: each pixel of a plane is looked up
in the atlas through the UVs of the face that covers it. This is what an orthographic render
or a bake of the textured plane shows, so texturing can be measured in core.
"""

from __future__ import annotations

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame
from ..triangle_mesh import TriangleMesh
from .atlas import TextureAtlas, uv_texels
from .image_sampling import sample_bilinear

cv2 = lazy_module("cv2", "opencv-python-headless")

_SUBPIXEL_BITS = 4


def face_index_image(frame: PlaneFrame, mesh: TriangleMesh, faces: np.ndarray,
                     pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
    """Per pixel of the plane image, which of `faces` covers it (-1 where none does)."""
    width, height = frame.image_size(pixels_per_metre)
    index = np.full((height, width), -1, np.int32)
    scale = 1 << _SUBPIXEL_BITS
    for face in faces:
        columns, rows = frame.world_to_pixel(mesh.vertices[mesh.faces[face]], pixels_per_metre)
        polygon = np.round(np.c_[columns, rows] * scale).astype(np.int32)
        cv2.fillPoly(index, [polygon], int(face), lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)
    return index


def barycentric(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of 2-D points (N, 2) in triangles (N, 3, 2)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    denominator = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    denominator = np.where(np.abs(denominator) < 1e-12, 1e-12, denominator)
    beta = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / denominator
    gamma = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / denominator
    return np.stack([1.0 - beta - gamma, beta, gamma], axis=1)


def plane_image(frame: PlaneFrame, mesh: TriangleMesh, atlas: TextureAtlas,
                plane_faces: np.ndarray, pixels_per_metre: float = PIXELS_PER_METRE
                ) -> tuple[np.ndarray, np.ndarray]:
    """The plane's RGB image (0..1) and its textured mask, sampled from the atlas; texels
    the atlas marks hidden (their view saw something in front) are left untextured.

    The rasteriser marks every pixel a face touches, so a pixel on a border may lie just
    outside its face: it takes the colour of the nearest point of that face.
    """
    owner = face_index_image(frame, mesh, plane_faces, pixels_per_metre)
    image = np.zeros((*owner.shape, 3), np.float32)
    covered = owner >= 0
    faces = owner[covered]
    textured_faces = atlas.face_atlas[faces] >= 0
    rows, columns = np.nonzero(covered)
    rows, columns, faces = rows[textured_faces], columns[textured_faces], faces[textured_faces]
    corner_pixels = np.stack(frame.world_to_pixel(mesh.vertices[mesh.faces[faces]],
                                                  pixels_per_metre), axis=-1)
    weights = np.clip(barycentric(np.c_[columns, rows].astype(float), corner_pixels), 0, None)
    weights /= weights.sum(axis=1, keepdims=True)
    uv = np.einsum("nk,nkd->nd", weights, atlas.uvs[faces])
    seen = np.ones(len(faces), bool)
    for index, texture in enumerate(atlas.images):
        where = np.flatnonzero(atlas.face_atlas[faces] == index)
        x, y = uv_texels(uv[where], texture)
        image[rows[where], columns[where]] = sample_bilinear(texture, x, y)
        if atlas.hidden:
            hidden = atlas.hidden[index][..., None].astype(np.float32)
            seen[where] = sample_bilinear(hidden, x, y)[:, 0] < 0.5
    image[rows[~seen], columns[~seen]] = 0.0
    textured = np.zeros(owner.shape, bool)
    textured[rows[seen], columns[seen]] = True
    return image, textured
