"""The textured mesh seen from a camera, by ray casting: for the local evaluation, which renders
M_textured at held-out poses and compares it with the photos taken there."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import world_rays
from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .atlas import TextureAtlas, uv_texels
from .image_sampling import sample_bilinear


@dataclass
class RenderedView:
    """Per pixel: colour (H, W, 3, 0..1), the face hit (-1: none) and its depth along +z."""

    image: np.ndarray
    faces: np.ndarray
    depth: np.ndarray

    def textured(self, atlas: TextureAtlas) -> np.ndarray:
        """Pixels that show a textured face."""
        return (self.faces >= 0) & (atlas.face_atlas[np.maximum(self.faces, 0)] >= 0)


def render_view(mesh: TriangleMesh, atlas: TextureAtlas, frame: Frame) -> RenderedView:
    """What a pinhole camera at the frame's pose sees of the textured mesh (pixel centres,
    nearest surface, atlas colours through the face UVs)."""
    import open3d as o3d

    k = frame.intrinsics
    rows, columns = np.mgrid[0:k.height, 0:k.width]
    pixels = np.stack([columns, rows], axis=-1).reshape(-1, 2)
    directions = world_rays(k, frame.camera_to_world, pixels)
    origins = np.broadcast_to(frame.camera_center, directions.shape)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    hits = scene.cast_rays(o3d.core.Tensor(np.hstack([origins, directions]).astype(np.float32)))
    t = hits["t_hit"].numpy()
    faces = hits["primitive_ids"].numpy().astype(np.int64)
    faces[~np.isfinite(t)] = -1
    image = np.zeros((len(t), 3), np.float32)
    hit = faces >= 0
    u, v = hits["primitive_uvs"].numpy()[hit].T
    weights = np.stack([1.0 - u - v, u, v], axis=1)
    uv = np.einsum("nk,nkd->nd", weights, atlas.uvs[faces[hit]])
    which = atlas.face_atlas[faces[hit]]
    colours = np.zeros((hit.sum(), 3), np.float32)
    for index, texture in enumerate(atlas.images):
        chosen = which == index
        colours[chosen] = sample_bilinear(texture, *uv_texels(uv[chosen], texture))
    image[hit] = colours
    shape = (k.height, k.width)
    depth = np.where(hit, t, np.inf)  # rays have unit z, so t is the depth along +z
    return RenderedView(image.reshape(*shape, 3), faces.reshape(shape), depth.reshape(shape))
