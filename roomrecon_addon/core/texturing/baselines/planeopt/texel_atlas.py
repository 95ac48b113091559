"""The atlas of the texel grids: one image per plane, and the objects' vertex colours."""

from __future__ import annotations

import numpy as np

from ....camera import NEAR_M, depth_agrees, to_camera
from ....pipeline.lazy_import import lazy_module
from ....triangle_mesh import TriangleMesh
from ...atlas import TextureAtlas
from ..colormap import vertex_colour_atlas
from .photos import Photo, clamped_pixels, sampled
from .settings import PlaneOptSettings
from .texels import TexelGrid
from .visibility import TexelSums

ndimage = lazy_module("scipy.ndimage", "scipy")


def texel_atlas(mesh: TriangleMesh, planes: list[TexelGrid], sums: list[TexelSums],
                photos: list[Photo], settings: PlaneOptSettings) -> TextureAtlas:
    """One image per plane (unseen texels take the nearest seen colour), plus the objects'
    vertex-colour image; a face is untextured when none of its texels is seen."""
    face_atlas = np.full(mesh.face_count, -1)
    uvs = np.zeros((mesh.face_count, 3, 2))
    images = []
    for index, (plane, total) in enumerate(zip(planes, sums)):
        images.append(_plane_image(plane, total))
        seen = total.seen
        textured = np.array([seen[face.rows, face.columns][face.mask].any()
                             for face in plane.face_masks])
        face_atlas[plane.faces[textured]] = index
        uvs[plane.faces, :, 0] = (plane.face_texels[..., 0] + 0.5) / plane.side
        uvs[plane.faces, :, 1] = 1.0 - (plane.face_texels[..., 1] + 0.5) / plane.side
    objects = np.nonzero(mesh.labels < 0)[0]
    if len(objects):
        baked = _object_atlas(mesh.subset(mesh.labels < 0), photos, settings)
        face_atlas[objects] = np.where(baked.face_atlas >= 0, len(images), -1)
        uvs[objects] = baked.uvs
        images.append(baked.images[0])
    return TextureAtlas(images, face_atlas, uvs, [])


def _plane_image(plane: TexelGrid, total: TexelSums) -> np.ndarray:
    """The plane's square power-of-two image: the texel colours, each unseen texel filled
    with the nearest seen texel's colour and the grid's edge repeated over the rest."""
    rows, columns = plane.shape
    seen = total.seen
    if not seen.any():
        return np.zeros((plane.side, plane.side, 3), np.float32)
    nearest = ndimage.distance_transform_edt(~seen, return_distances=False, return_indices=True)
    filled = total.mean[nearest[0], nearest[1]]
    return np.pad(filled, ((0, plane.side - rows), (0, plane.side - columns), (0, 0)),
                  mode="edge")


def _vertex_normals(mesh: TriangleMesh) -> np.ndarray:
    """Area-weighted unit normals (V, 3) of the vertices (zero where no face has an area)."""
    corners = mesh.vertices[mesh.faces]
    weighted = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(mesh.vertices)
    for corner in range(3):
        np.add.at(normals, mesh.faces[:, corner], weighted)
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)


def _object_atlas(objects: TriangleMesh, photos: list[Photo], settings: PlaneOptSettings
                  ) -> TextureAtlas:
    """Object faces coloured by the weighted mean of their vertices' colours in the photos
    that see them (same criteria as the texels); faces with an unseen vertex stay untextured."""
    normals = _vertex_normals(objects)
    weight_sum = np.zeros(len(objects.vertices))
    colour_sum = np.zeros((len(objects.vertices), 3))
    for photo in photos:
        seen, weight, pixels = _vertices_seen(photo, objects.vertices, normals, settings)
        weight_sum[seen] += weight
        colour_sum[seen] += weight[:, None] * sampled(photo.rgb, pixels[:, 0], pixels[:, 1])
    colours = (colour_sum / np.maximum(weight_sum, 1e-12)[:, None]).astype(np.float32)
    return vertex_colour_atlas(objects, colours, (weight_sum > 0)[objects.faces].all(axis=1))


def _vertices_seen(photo: Photo, vertices: np.ndarray, normals: np.ndarray,
                   settings: PlaneOptSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which vertices (V, 3) the photo sees, their weights and their pixels (N, 2)."""
    centre = photo.pose[:3, 3]
    camera = to_camera(photo.pose, vertices)
    k, margin = photo.frame.intrinsics, settings.margin_px
    pixels = clamped_pixels(k, camera)
    distance = np.linalg.norm(camera, axis=1)
    cosine = np.einsum("ij,ij->i", normals, centre - vertices) / np.maximum(distance, 1e-12)
    seen = ((camera[:, 2] > NEAR_M) & (pixels[:, 0] >= margin - 0.5)
            & (pixels[:, 0] <= k.width - 0.5 - margin) & (pixels[:, 1] >= margin - 0.5)
            & (pixels[:, 1] <= k.height - 0.5 - margin)
            & (cosine >= np.cos(np.radians(settings.max_angle_deg))))
    if photo.depth is not None and seen.any():
        depth_camera = photo.frame.depth_camera()
        u, v = clamped_pixels(depth_camera, camera[seen]).T
        u = np.clip(np.round(u), 0, depth_camera.width - 1).astype(int)
        v = np.clip(np.round(v), 0, depth_camera.height - 1).astype(int)
        seen[seen] = depth_agrees(photo.depth[v, u], camera[seen, 2], settings.depth_tolerance_m,
                                  settings.depth_tolerance_ratio)
    return seen, (cosine / distance ** 2)[seen], pixels[seen]
