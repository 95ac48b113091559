"""Plane images straight from the selected views: each pixel of a plane, seen through the
view its face was given, sampled bilinearly. This is what an orthographic render of the
textured plane shows, computed without a renderer, so texturing can be checked in core.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..image_sampling import sample_bilinear
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame
from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .mrf import NONE
from .views import project_points


def face_index_image(frame: PlaneFrame, mesh: TriangleMesh, faces: np.ndarray,
                     pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
    """Per pixel of the plane image, which of `faces` covers it (-1 where none does)."""
    width, height = frame.image_size(pixels_per_metre)
    index = np.full((height, width), -1, np.int32)
    shift = 4
    for face in faces:
        columns, rows = frame.world_to_pixel(mesh.vertices[mesh.faces[face]], pixels_per_metre)
        polygon = np.round(np.c_[columns, rows] * (1 << shift)).astype(np.int32)
        cv2.fillPoly(index, [polygon], int(face), lineType=cv2.LINE_8, shift=shift)
    return index


def project_plane(frame: PlaneFrame, mesh: TriangleMesh, labels: np.ndarray, frames: list[Frame],
                  images: list[np.ndarray], plane_faces: np.ndarray,
                  pixels_per_metre: float = PIXELS_PER_METRE) -> tuple[np.ndarray, np.ndarray]:
    """The plane's RGB image (0..1) and its textured mask, from the faces' chosen views."""
    owner = face_index_image(frame, mesh, plane_faces, pixels_per_metre)
    points = frame.pixel_grid(pixels_per_metre)
    image = np.zeros((*owner.shape, 3), np.float32)
    textured = np.zeros(owner.shape, bool)
    chosen = np.where(owner >= 0, labels[np.maximum(owner, 0)], NONE)
    for label in np.unique(chosen):
        if label == NONE:
            continue
        view = frames[label - 1]
        where = chosen == label
        pixels, _ = project_points(view, points[where])
        image[where] = sample_bilinear(images[label - 1], pixels[:, 0], pixels[:, 1])
        textured[where] = True
    return image, textured
