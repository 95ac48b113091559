"""Candidate views per face and their data costs (MVS-Texturing, with the paper's criteria).

A view is a candidate for a face when all three vertices project inside the image (with a
margin), the face is front-facing and seen within the angle threshold (45 degrees in the
paper; MVS-Texturing uses 75), no surface of the mesh blocks the rays from the vertices (and
the centroid) to the camera centre, and nothing in the frame's depth map stands in front of
the face. The data term is MVS-Texturing's gradient magnitude integral (mean Sobel magnitude over the
projected face times its projected area) or the area alone, normalised to costs in 0..1.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..camera import NEAR_M, project_points, sample_depth_map
from ..errors import ScanFormatError
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..pipeline.progress import Progress, no_progress
from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .image_sampling import sample_bilinear
from ..formats.images import read_image

cv2 = lazy_module("cv2", "opencv-python-headless")

#: (origins (N, 3), unit directions (N, 3), lengths (N,)) -> True where something is hit
#: before the length is reached.
RayBlocked = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Barycentric sample points inside a triangle: its centroid and a ring around it.
_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                     [1 / 6, 1 / 6, 2 / 3], [0.5, 0.25, 0.25], [0.25, 0.5, 0.25],
                     [0.25, 0.25, 0.5]])


@dataclass(frozen=True)
class ViewSettings:
    """The candidate criteria and the data term."""

    max_angle_deg: float = 45.0
    margin_px: float = 2.0
    depth_tolerance_m: float = 0.10
    depth_tolerance_ratio: float = 0.03
    #: A face whose frame depth lies this much farther away is not there in that view: the
    #: camera sees through it (a doorway, a window, an opening, or a plane still off).
    beyond_tolerance_m: float = 0.25
    data_term: str = "gmi"
    occlusion_offset_m: float = 0.01


@dataclass
class Candidates:
    """(face, view) pairs with their quality, normalised cost and mean colour (0..1 RGB)."""

    faces: np.ndarray
    views: np.ndarray
    quality: np.ndarray
    colours: np.ndarray

    @property
    def costs(self) -> np.ndarray:
        """MVS-Texturing's normalisation: 1 - quality / the best quality of any pair."""
        top = self.quality.max(initial=0.0)
        return 1.0 - self.quality / top if top > 0 else np.ones_like(self.quality)

    def subset(self, keep: np.ndarray) -> "Candidates":
        return Candidates(self.faces[keep], self.views[keep], self.quality[keep],
                          self.colours[keep])


def open3d_ray_blocker(mesh: TriangleMesh) -> RayBlocked:
    """Ray casts against the mesh with Open3D's Embree scene."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    # One cast at a time: the scene is built on its first cast, and each cast is parallel.
    lock = threading.Lock()

    def blocked(origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        rays = np.hstack([origins, directions]).astype(np.float32)
        with lock:
            hits = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        return hits < lengths

    return blocked


def gradient_magnitude(image: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude of the grey image, in units of 0..1 intensity (8-bit or
    0..1 float input)."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    scale = _unit_scale(grey)
    dx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3, scale=scale)
    dy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3, scale=scale)
    return np.sqrt(dx * dx + dy * dy)


def _unit_scale(image: np.ndarray) -> float:
    """The factor that takes an image's values to 0..1 intensity (8-bit or 0..1 float)."""
    return 1.0 / 255 if image.dtype == np.uint8 else 1.0


def _sample(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    values = image if image.ndim == 3 else image[..., None]
    return sample_bilinear(values, pixels[..., 0], pixels[..., 1])


#: OpenCV's decoding flags by reduction: a JPEG decodes at 1/2, 1/4 or 1/8 much faster.
_REDUCED_COLOUR = {1: "IMREAD_COLOR", 2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4",
                   8: "IMREAD_REDUCED_COLOR_8"}


def read_rgb8(frame: Frame, reduction: int = 1) -> np.ndarray:
    """A frame's image as 8-bit RGB (H, W, 3 uint8), as texturing holds its photos: a
    quarter of the memory of float32, which a phone scan's dozens of 1920x1440 frames need.
    `reduction` (1, 2, 4 or 8) decodes it that many times smaller."""
    image = read_image(frame.image_path, getattr(cv2, _REDUCED_COLOUR[reduction]))
    if image is None:
        raise ScanFormatError(frame.image_path, "image is missing or unreadable")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_rgb8_images(frames: list[Frame]) -> list[np.ndarray]:
    """Every frame's image (read_rgb8), decoded in parallel: OpenCV decodes without the GIL."""
    return parallel_map(read_rgb8, frames)


def unit_float(image: np.ndarray) -> np.ndarray:
    """An 8-bit image as float32 in 0..1; a float image as float32, unchanged."""
    if image.dtype == np.uint8:
        return np.divide(image, np.float32(255), dtype=np.float32)
    return image.astype(np.float32, copy=False)


def load_rgb(frame: Frame) -> np.ndarray:
    """A frame's image as float32 RGB in 0..1."""
    return unit_float(read_rgb8(frame))


def view_candidates(mesh: TriangleMesh, frames: list[Frame], blocked: RayBlocked | None,
                    settings: ViewSettings = ViewSettings(),
                    progress: Progress = no_progress,
                    images: list[np.ndarray] | None = None) -> Candidates:
    """Every (face, view) pair that passes the candidate tests, with its data quality.
    `images` are the frames' RGB images (read_rgb8) when already loaded (else each is read
    here). The frames are processed in parallel threads (`blocked` must be thread-safe)."""
    geometry = FaceGeometry.of(mesh)

    def candidates_in(index: int) -> tuple[np.ndarray, ...]:
        image = images[index] if images is not None else read_rgb8(frames[index])
        return _frame_candidates(mesh, geometry, frames[index], index, blocked, settings,
                                 image)

    parts = parallel_map(candidates_in, range(len(frames)), lambda count, index: progress(
        count / len(frames), f"Visibility in {frames[index].name}"))
    return Candidates(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


@dataclass(frozen=True)
class FaceGeometry:
    """What the candidate test needs of a mesh, worked out once for all the views."""

    vertices: np.ndarray
    faces: np.ndarray
    corners: np.ndarray
    centroids: np.ndarray
    normals: np.ndarray

    @classmethod
    def of(cls, mesh: TriangleMesh) -> "FaceGeometry":
        corners = mesh.vertices[mesh.faces]
        return cls(mesh.vertices, mesh.faces, corners, corners.mean(axis=1),
                   mesh.face_normals())


def in_view(geometry: FaceGeometry, frame: Frame, settings: ViewSettings
            ) -> tuple[np.ndarray, np.ndarray]:
    """The candidate test's geometry: (F,) True for the faces whose three corners project
    inside the image (with the margin) in front of the camera and that are seen within the
    angle; and the corners' pixels (F, 3, 2)."""
    k, margin = frame.intrinsics, settings.margin_px
    to_camera = frame.camera_center - geometry.centroids
    distance = np.linalg.norm(to_camera, axis=1)
    cosine = np.einsum("ij,ij->i", geometry.normals, to_camera) / np.maximum(distance, 1e-12)
    pixels, depths = project_points(frame, geometry.vertices)
    inside = ((depths > NEAR_M) & (pixels[:, 0] >= margin - 0.5)
              & (pixels[:, 0] <= k.width - 0.5 - margin) & (pixels[:, 1] >= margin - 0.5)
              & (pixels[:, 1] <= k.height - 0.5 - margin))
    facing = cosine >= np.cos(np.radians(settings.max_angle_deg))
    return inside[geometry.faces].all(axis=1) & facing, pixels[geometry.faces]


def seen_without_occlusion_test(geometry: FaceGeometry, frame: Frame, settings: ViewSettings
                                ) -> np.ndarray:
    """(F,) True for the faces that pass every candidate test but the ray casts against the
    mesh (in view and, where the frame has depth, depth-consistent): nearly the candidate
    test's answer at a fraction of its cost."""
    seen, _ = in_view(geometry, frame, settings)
    if frame.depth is not None and seen.any():
        faces = np.nonzero(seen)[0]
        seen[faces] = _depth_consistent_faces(frame, geometry.corners[faces], settings)
    return seen


def _frame_candidates(mesh, geometry: FaceGeometry, frame: Frame, index: int, blocked,
                      settings: ViewSettings, image: np.ndarray):
    keep, pixels = in_view(geometry, frame, settings)
    faces = np.nonzero(keep)[0]
    if len(faces) and blocked is not None:
        faces = faces[_unoccluded(mesh, faces, frame, blocked, settings)]
    if len(faces) and frame.depth is not None:
        faces = faces[_depth_consistent_faces(frame, geometry.corners[faces], settings)]
    samples = np.einsum("sk,fkd->fsd", _SAMPLES, pixels[faces])
    colours = _sample(image, samples).mean(axis=1) * _unit_scale(image)
    area = 0.5 * np.abs(np.cross(pixels[faces, 1] - pixels[faces, 0],
                                 pixels[faces, 2] - pixels[faces, 0]))
    if settings.data_term == "area":
        quality = area
    else:
        gradient = _sample(gradient_magnitude(image), samples)[..., 0].mean(axis=1)
        quality = gradient * area
    return faces, np.full(len(faces), index), quality.astype(np.float64), colours


def sees_camera(points: np.ndarray, frame: Frame, blocked: RayBlocked, offset: float
                ) -> np.ndarray:
    """Which world points (N, 3) the frame's camera centre sees: no face of the mesh meets
    the ray between them (starting `offset` metres off each end)."""
    towards = frame.camera_center - points
    lengths = np.linalg.norm(towards, axis=1)
    directions = towards / lengths[:, None]
    return ~blocked(points + directions * offset, directions, lengths - 2 * offset)


def _unoccluded(mesh: TriangleMesh, faces: np.ndarray, frame: Frame, blocked: RayBlocked,
                settings: ViewSettings) -> np.ndarray:
    """Faces whose three vertices and centroid all see the camera centre.

    The centroid catches thin occluders (a table top) that pass between the vertices.
    """
    vertices = np.unique(mesh.faces[faces])
    visible = np.zeros(len(mesh.vertices), bool)
    offset = settings.occlusion_offset_m
    visible[vertices] = sees_camera(mesh.vertices[vertices], frame, blocked, offset)
    centroids = mesh.vertices[mesh.faces[faces]].mean(axis=1)
    return visible[mesh.faces[faces]].all(axis=1) & sees_camera(centroids, frame, blocked,
                                                                offset)


#: The depth test's points in a face: its centroid and its corners drawn this far towards
#: it (the corners themselves lie on the edges the next face shares).
CORNER_INSET = 0.2


def _depth_consistent_faces(frame: Frame, corners: np.ndarray, settings: ViewSettings
                            ) -> np.ndarray:
    """Faces (corners (F, 3, 3)) the depth map agrees with at the centroid and near each
    corner: a face the furniture hides in part (a box in front of a wall's lower corner)
    must not take the box's colour because its centroid is clear."""
    centroids = corners.mean(axis=1, keepdims=True)
    points = np.concatenate([centroids, corners + CORNER_INSET * (centroids - corners)], axis=1)
    return depth_consistent(frame, points.reshape(-1, 3), settings).reshape(-1, 4).all(axis=1)


def depth_consistent(frame: Frame, centroids: np.ndarray, settings: ViewSettings) -> np.ndarray:
    """Faces the depth map agrees with (or where it has no depth): nothing stands in front of
    them, which catches what the mesh lacks (a thin table top between the camera and a
    wall), and the depth does not lie well beyond them, so the room seen through a doorway,
    a window or a plane still off is never painted onto the plane. A layout plane a little
    in front of or behind the measured wall keeps its views."""
    measured, expected, _ = sample_depth_map(frame.depth_camera(), frame.camera_to_world,
                                             frame.load_depth(), centroids)
    tolerance = settings.depth_tolerance_m + settings.depth_tolerance_ratio * expected
    beyond = settings.beyond_tolerance_m + settings.depth_tolerance_ratio * expected
    return (measured <= 0) | ((measured >= expected - tolerance)
                              & (measured <= expected + beyond))


def remove_photometric_outliers(candidates: Candidates, sigma: float = 0.1,
                                iterations: int = 10) -> Candidates:
    """Drop views whose colour of a face is far from the consensus of its other views.

    Per face, a Gaussian-weighted mean of the candidates' colours is iterated (a mean shift
    in colour space, as MVS-Texturing's photometric consistency check); views farther than
    3 sigma from it are removed. Faces with fewer than 3 views are left alone.
    """
    order = np.argsort(candidates.faces, kind="stable")
    faces, colours = candidates.faces[order], candidates.colours[order]
    face_count = faces.max(initial=-1) + 1
    counts = np.bincount(faces, minlength=face_count)
    mean = np.zeros((face_count, 3))
    np.add.at(mean, faces, colours)
    mean /= np.maximum(counts, 1)[:, None]
    for _ in range(iterations):
        weights = np.exp(-np.sum((colours - mean[faces]) ** 2, axis=1) / (2 * sigma ** 2))
        total = np.bincount(faces, weights=weights, minlength=face_count)
        shifted = np.zeros((face_count, 3))
        np.add.at(shifted, faces, colours * weights[:, None])
        mean = np.where(total[:, None] > 0, shifted / np.maximum(total, 1e-12)[:, None], mean)
    far = np.linalg.norm(colours - mean[faces], axis=1) > 3 * sigma
    keep_sorted = ~far | (counts[faces] < 3)
    keep = np.empty(len(order), bool)
    keep[order] = keep_sorted
    return candidates.subset(keep)
