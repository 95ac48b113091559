"""The texel grid over each layout plane of the mesh, and the texels each face covers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ....errors import RoomReconError
from ....layout import Layout
from ....pipeline.lazy_import import lazy_module
from ....plane_frames import layout_plane_frames
from ....triangle_mesh import TriangleMesh
from ...atlas import MAX_ATLAS
from .settings import PlaneOptSettings

cv2 = lazy_module("cv2", "opencv-python-headless")

_SUBPIXEL_BITS = 4


@dataclass(frozen=True)
class FaceMask:
    """The texels one face covers, as a mask over a window of its plane's grid."""

    rows: slice
    columns: slice
    mask: np.ndarray


@dataclass(frozen=True)
class TexelGrid:
    """A plane's texel grid: texel (column, row) is centred at origin + texel * (column *
    right + row * down); `normal` points to the side the plane is seen from."""

    faces: np.ndarray
    origin: np.ndarray
    right: np.ndarray
    down: np.ndarray
    normal: np.ndarray
    texel: float
    shape: tuple[int, int]
    side: int
    face_texels: np.ndarray
    face_masks: list[FaceMask]
    inside: np.ndarray

    @property
    def to_world(self) -> np.ndarray:
        """3x3 matrix taking (column, row, 1) to the texel centre's world point."""
        return np.column_stack([self.right * self.texel, self.down * self.texel, self.origin])

    def texel_coordinates(self, points: np.ndarray) -> np.ndarray:
        """Fractional (column, row) (N, 2) of world points (N, 3) on the plane."""
        return (points - self.origin) @ np.column_stack([self.right, self.down]) / self.texel


def texel_grids(mesh: TriangleMesh, layout: Layout | None, settings: PlaneOptSettings
                ) -> list[TexelGrid]:
    """One texel grid per layout plane label of the mesh, in label order."""
    labels = mesh.labels if mesh.labels is not None else np.full(mesh.face_count, -1)
    present = np.unique(labels[labels >= 0])
    if not len(present):
        raise RoomReconError("PlaneOpt textures layout planes, but the mesh has no face "
                             "labelled as a wall, floor or ceiling")
    frames = layout_plane_frames(layout) if layout is not None else None
    if frames is not None and present[-1] >= len(frames):
        raise RoomReconError(f"the mesh has plane label {present[-1]}, but the layout has only "
                             f"{len(frames)} planes")
    grids = []
    for label in present:
        faces = np.nonzero(labels == label)[0]
        corners = mesh.vertices[mesh.faces[faces]]
        if frames is None:
            axes = _fitted_axes(corners)
        else:
            frame = frames[label]
            axes = frame.center, frame.right, frame.up, frame.normal
        grids.append(_grid(faces, corners, *axes, settings))
    return grids


def _fitted_axes(corners: np.ndarray) -> tuple[np.ndarray, ...]:
    """(centre, right, up, normal) of faces (F, 3, 3) on one plane: up is +Z on a wall, the
    faces' main direction turned a quarter on a floor or ceiling, right = -normal x up."""
    summed = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]).sum(axis=0)
    normal = summed / np.linalg.norm(summed)
    points = corners.reshape(-1, 3)
    centre = points.mean(axis=0)
    if abs(normal[2]) < 0.9:
        up = np.array([0.0, 0.0, 1.0]) - normal[2] * normal
    else:
        main = np.linalg.svd(points - centre, full_matrices=False)[2][0]
        up = np.cross(normal, main - (main @ normal) * normal)
    up /= np.linalg.norm(up)
    return centre, np.cross(-normal, up), up, normal


def _grid(faces: np.ndarray, corners: np.ndarray, centre: np.ndarray, right: np.ndarray,
          up: np.ndarray, normal: np.ndarray, settings: PlaneOptSettings) -> TexelGrid:
    """The texel grid over the faces' bounding rectangle, padded, with the faces' masks."""
    texel, pad = settings.texel_m, settings.padding_texels
    s = (corners - centre) @ right
    t = (corners - centre) @ up
    columns = int(np.ceil((s.max() - s.min()) / texel - 1e-6)) + 1 + 2 * pad
    rows = int(np.ceil((t.max() - t.min()) / texel - 1e-6)) + 1 + 2 * pad
    side = 1 << int(np.ceil(np.log2(max(rows, columns))))
    if side > MAX_ATLAS:
        raise RoomReconError(f"a plane of {(s.max() - s.min()):.1f} x {(t.max() - t.min()):.1f} m "
                             f"needs {side} texels a side at {texel * 1000:.1f} mm, more than "
                             f"an atlas holds ({MAX_ATLAS}): use larger texels")
    origin = centre + right * (s.min() - pad * texel) + up * (t.max() + pad * texel)
    face_texels = np.stack([s - s.min() + pad * texel, t.max() + pad * texel - t], -1) / texel
    masks = _face_masks(face_texels, (rows, columns))
    inside = np.zeros((rows, columns), bool)
    for face in masks:
        inside[face.rows, face.columns] |= face.mask
    return TexelGrid(faces, origin, right, -up, normal, texel, (rows, columns), side,
                     face_texels, masks, inside)


def _face_masks(face_texels: np.ndarray, shape: tuple[int, int]) -> list[FaceMask]:
    """The texels each triangle (corners in texel coordinates, (F, 3, 2)) covers, borders
    included."""
    masks = []
    for corners in face_texels:
        low = np.maximum(np.floor(corners.min(axis=0)).astype(int) - 1, 0)
        high = np.minimum(np.ceil(corners.max(axis=0)).astype(int) + 2, [shape[1], shape[0]])
        mask = np.zeros((high[1] - low[1], high[0] - low[0]), np.uint8)
        polygon = np.round((corners - low) * (1 << _SUBPIXEL_BITS)).astype(np.int32)
        cv2.fillPoly(mask, [polygon], 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)
        masks.append(FaceMask(slice(low[1], high[1]), slice(low[0], high[0]), mask > 0))
    return masks
