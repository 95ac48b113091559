"""planeopt: plane-based optimisation of texture and camera poses after Wang and Guo (2018).

Colours live in 3-D texels on a regular grid over each layout plane, one atlas image per plane
laid out like its Plane2Image image (walls upright). The photos' poses are optimised jointly with
the texel colours: rounds alternate a weighted mean of every photo's colour per texel with a few
Levenberg-Marquardt steps on each photo's 6-DoF pose. A pose's energy is the paper's two terms:
the photometric one (the photo's grey at its strongest-gradient texels against the other photos'
texel colours) and the geometric one (its depth points' distance from the planes they lie on).
Photos with depth are first fitted to the planes by the geometric term alone, so that the
photometric rounds do not lock in the drift that overlapping photos share. Object faces
(labels < 0) get per-vertex colours at the final poses, baked by colormapopt's vertex-colour
atlas into one extra image.

Left out from the paper: refining the planes themselves (the layout planes stay fixed), its
per-photo colour correction, and occlusion tests for photos without depth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ...errors import RoomReconError
from ...layout import Layout
from ...pipeline.lazy_import import lazy_module
from ...pipeline.parallel import parallel_map
from ...plane_frames import layout_plane_frames
from ...scan import Frame, Intrinsics
from ...triangle_mesh import TriangleMesh
from ..atlas import MAX_ATLAS, TextureAtlas
from .colormap import vertex_colour_atlas
from ..pose_refinement import stepped_pose
from ..views import load_rgb

cv2 = lazy_module("cv2", "opencv-python-headless")
ndimage = lazy_module("scipy.ndimage", "scipy")

Progress = Callable[[float, str], None]

#: RGB to grey, as OpenCV weighs the channels.
GREY = np.array([0.299, 0.587, 0.114], np.float32)
#: Points closer to a camera than this (along its axis) count as behind it.
NEAR_M = 0.05
_SUBPIXEL_BITS = 4


@dataclass(frozen=True)
class PlaneOptSettings:
    """Texel size, rounds, the visibility criteria and the limits of the pose steps."""

    texel_m: float = 0.005
    iterations: int = 5
    max_angle_deg: float = 75.0
    margin_px: float = 2.0
    depth_tolerance_m: float = 0.05
    depth_tolerance_ratio: float = 0.03
    #: Texels (of strong colour gradient) each photo's pose is fitted to.
    pose_texels: int = 10000
    pose_steps: int = 4
    #: Huber width of the grey residual (0..1 intensities). The two terms count residuals
    #: in their Huber widths, which so also weigh them against each other.
    huber: float = 0.1
    #: The geometric term: every depth_step_px-th depth pixel (each way) that lies on a plane
    #: pulls the pose by its distance from it, with this Huber width (0 px: no such term).
    depth_step_px: int = 4
    depth_huber_m: float = 0.01
    #: How far one round may move a photo.
    max_translation_m: float = 0.02
    max_rotation_deg: float = 1.0
    padding_texels: int = 2


@dataclass(frozen=True)
class _Photo:
    """A photo's frame, current pose, RGB image and depth map (None without depth)."""

    frame: Frame
    pose: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray | None


@dataclass(frozen=True)
class _FaceMask:
    """The texels one face covers, as a mask over a window of its plane's grid."""

    rows: slice
    columns: slice
    mask: np.ndarray


@dataclass(frozen=True)
class _Plane:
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
    face_masks: list[_FaceMask]
    inside: np.ndarray

    @property
    def to_world(self) -> np.ndarray:
        """3x3 matrix taking (column, row, 1) to the texel centre's world point."""
        return np.column_stack([self.right * self.texel, self.down * self.texel, self.origin])

    def texel_coordinates(self, points: np.ndarray) -> np.ndarray:
        """Fractional (column, row) of world points on the plane."""
        return (points - self.origin) @ np.column_stack([self.right, self.down]) / self.texel


@dataclass(frozen=True)
class _View:
    """What one photo shows of one plane: a window of the grid, the texels seen there, their
    weights (0 where unseen), and the 3x3 matrix taking a window texel (column, row, 1) to
    camera coordinates."""

    rows: slice
    columns: slice
    seen: np.ndarray
    weight: np.ndarray
    to_camera: np.ndarray

    def colours(self, photo: _Photo) -> np.ndarray:
        """The photo's colours of the window's texels (bilinear)."""
        size = self.seen.shape[::-1]
        return cv2.warpPerspective(photo.rgb, photo.frame.intrinsics.matrix @ self.to_camera,
                                   size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)


@dataclass(frozen=True)
class _Sums:
    """Per texel of a plane: the summed weights and weighted colours of the photos."""

    weight: np.ndarray
    colour: np.ndarray

    @property
    def seen(self) -> np.ndarray:
        """The texels some photo sees."""
        return self.weight > 0

    @property
    def mean(self) -> np.ndarray:
        """The texel colours (0 where no photo sees the texel)."""
        return self.colour / np.maximum(self.weight, 1e-12)[..., None]


def plane_texel_texture(mesh: TriangleMesh, photos: list[Frame], layout: Layout | None,
                        settings: PlaneOptSettings = PlaneOptSettings(),
                        progress: Progress = lambda f, t: None
                        ) -> tuple[TriangleMesh, TextureAtlas, list[Frame]]:
    """Texture the mesh's layout planes with optimised texels: the mesh (unchanged), its atlas
    and the photos with their optimised poses (photos without a finite pose are kept as they
    are). With a layout, the planes' axes are the Plane2Image ones; otherwise they are fitted
    to each label's faces."""
    planes = _plane_grids(mesh, layout, settings)
    posed = _loaded_photos(photos)
    rounds = settings.iterations
    if rounds:
        progress(0.0, "PlaneOpt: fitting the photos' depth to the planes")
        posed = [replace(photo, pose=_registered_pose(photo, planes, settings))
                 for photo in posed]
    for number in range(rounds):
        progress(number / (rounds + 1), f"PlaneOpt round {number + 1}: texel colours")
        sums = _colour_pass(planes, posed, settings)
        gradients = [_texel_gradient(total) for total in sums]
        moved = []
        for index, photo in enumerate(posed):
            progress((number + (index + 1) / (len(posed) + 1)) / (rounds + 1),
                     f"PlaneOpt round {number + 1}: pose of {photo.frame.name}")
            moved.append(replace(photo, pose=_optimised_pose(photo, planes, sums, gradients,
                                                             settings)))
        posed = moved
    progress(rounds / (rounds + 1), "PlaneOpt: texel colours at the final poses")
    sums = _colour_pass(planes, posed, settings)
    atlas = _atlas(mesh, planes, sums, posed, settings)
    poses = {id(photo.frame): photo.pose for photo in posed}
    optimised = [replace(frame, camera_to_world=poses.get(id(frame), frame.camera_to_world).copy())
                 for frame in photos]
    progress(1.0, "PlaneOpt done")
    return mesh, atlas, optimised


def _loaded_photos(photos: list[Frame]) -> list[_Photo]:
    """The photos with a finite pose, their images and depth maps loaded."""
    posed = [frame for frame in photos if np.all(np.isfinite(frame.camera_to_world))]
    if not posed:
        raise RoomReconError(f"PlaneOpt needs photos with finite camera poses, but none of "
                             f"the {len(photos)} photos given has one")
    images = parallel_map(load_rgb, posed)
    return [_Photo(frame, np.array(frame.camera_to_world, float), image,
                   frame.load_depth() if frame.depth is not None else None)
            for frame, image in zip(posed, images)]


def _plane_grids(mesh: TriangleMesh, layout: Layout | None, settings: PlaneOptSettings
                 ) -> list[_Plane]:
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
    """(centre, right, up, normal) of faces on one plane: up is +Z on a wall, the faces'
    main direction turned a quarter on a floor or ceiling, right = -normal x up."""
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
          up: np.ndarray, normal: np.ndarray, settings: PlaneOptSettings) -> _Plane:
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
    return _Plane(faces, origin, right, -up, normal, texel, (rows, columns), side, face_texels,
                  masks, inside)


def _face_masks(face_texels: np.ndarray, shape: tuple[int, int]) -> list[_FaceMask]:
    """The texels each triangle (corners in texel coordinates) covers, borders included."""
    masks = []
    for corners in face_texels:
        low = np.maximum(np.floor(corners.min(axis=0)).astype(int) - 1, 0)
        high = np.minimum(np.ceil(corners.max(axis=0)).astype(int) + 2, [shape[1], shape[0]])
        mask = np.zeros((high[1] - low[1], high[0] - low[0]), np.uint8)
        polygon = np.round((corners - low) * (1 << _SUBPIXEL_BITS)).astype(np.int32)
        cv2.fillPoly(mask, [polygon], 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)
        masks.append(_FaceMask(slice(low[1], high[1]), slice(low[0], high[0]), mask > 0))
    return masks


def _clipped(polygon: np.ndarray, half_space: np.ndarray) -> np.ndarray:
    """The part of a convex polygon (N, 3) where half_space . (x, y, z, 1) >= 0."""
    values = polygon @ half_space[:3] + half_space[3]
    kept = []
    for index in range(len(polygon)):
        following = (index + 1) % len(polygon)
        if values[index] >= 0:
            kept.append(polygon[index])
        if (values[index] >= 0) != (values[following] >= 0):
            share = values[index] / (values[index] - values[following])
            kept.append(polygon[index] + share * (polygon[following] - polygon[index]))
    return np.array(kept).reshape(-1, 3)


def _window(photo: _Photo, plane: _Plane, margin: float) -> tuple[slice, slice] | None:
    """The rows and columns of the plane's grid the photo can show: the grid's rectangle
    clipped by the camera's viewing frustum (None when nothing is left)."""
    rows, columns = plane.shape
    corners = np.array([[0, 0, 1], [columns - 1, 0, 1], [columns - 1, rows - 1, 1],
                        [0, rows - 1, 1]], float) @ plane.to_world.T
    rotation, centre = photo.pose[:3, :3], photo.pose[:3, 3]
    k = photo.frame.intrinsics
    left, right = (margin - 0.5 - k.cx) / k.fx, (k.width - 0.5 - margin - k.cx) / k.fx
    top, bottom = (margin - 0.5 - k.cy) / k.fy, (k.height - 0.5 - margin - k.cy) / k.fy
    polygon = (corners - centre) @ rotation
    for half_space in ([0, 0, 1, -NEAR_M], [1, 0, -left, 0], [-1, 0, right, 0],
                       [0, 1, -top, 0], [0, -1, bottom, 0]):
        polygon = _clipped(polygon, np.array(half_space, float))
        if not len(polygon):
            return None
    texels = plane.texel_coordinates(polygon @ rotation.T + centre)
    low = np.maximum(np.floor(texels.min(axis=0)).astype(int), 0)
    high = np.minimum(np.ceil(texels.max(axis=0)).astype(int) + 1, [columns, rows])
    if np.any(high <= low):
        return None
    return slice(low[1], high[1]), slice(low[0], high[0])


def _view(photo: _Photo, plane: _Plane, settings: PlaneOptSettings) -> _View | None:
    """The plane's texels the photo sees (inside the image, in front, within the angle and
    agreeing with its depth map) and their weights, cos(angle) / distance^2."""
    centre = photo.pose[:3, 3]
    height = float((centre - plane.origin) @ plane.normal)
    window = _window(photo, plane, settings.margin_px) if height > NEAR_M else None
    if window is None:
        return None
    rows, columns = window
    shift = np.array([[1.0, 0, columns.start], [0, 1, rows.start], [0, 0, 1]])
    to_camera = photo.pose[:3, :3].T @ (plane.to_world - np.outer(centre, [0, 0, 1])) @ shift
    size = (columns.stop - columns.start, rows.stop - rows.start)
    x = np.arange(size[0], dtype=np.float32)[None, :]
    y = np.arange(size[1], dtype=np.float32)[:, None]
    camera = [np.float32(m[0]) * x + np.float32(m[1]) * y + np.float32(m[2]) for m in to_camera]
    depth = np.maximum(camera[2], np.float32(NEAR_M))
    k, margin = photo.frame.intrinsics, settings.margin_px
    u = k.fx * camera[0] / depth + k.cx
    v = k.fy * camera[1] / depth + k.cy
    distance2 = camera[0] ** 2 + camera[1] ** 2 + camera[2] ** 2
    cosine = height / np.sqrt(distance2)
    seen = (plane.inside[rows, columns] & (camera[2] > NEAR_M)
            & (u >= margin - 0.5) & (u <= k.width - 0.5 - margin)
            & (v >= margin - 0.5) & (v <= k.height - 0.5 - margin)
            & (cosine >= np.cos(np.radians(settings.max_angle_deg))))
    if photo.depth is not None:
        measured = cv2.warpPerspective(photo.depth, photo.frame.depth_camera().matrix @ to_camera,
                                       size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        seen &= _agrees_with_depth(measured, camera[2], settings)
    weight = np.where(seen, cosine / distance2, 0).astype(np.float32)
    return _View(rows, columns, seen, weight, to_camera)


def _agrees_with_depth(measured: np.ndarray, depth: np.ndarray, settings: PlaneOptSettings
                       ) -> np.ndarray:
    """Where the depth map has no depth or matches the expected depth within tolerance."""
    tolerance = settings.depth_tolerance_m + settings.depth_tolerance_ratio * depth
    return (measured <= 0) | (np.abs(measured - depth) <= tolerance)


def _views(photo: _Photo, planes: list[_Plane], settings: PlaneOptSettings
           ) -> list[_View | None]:
    """The photo's view of each plane (None where it sees none of it)."""
    return [_view(photo, plane, settings) for plane in planes]


def _colour_pass(planes: list[_Plane], photos: list[_Photo], settings: PlaneOptSettings
                 ) -> list[_Sums]:
    """Every photo's weighted colours of every plane's texels, summed per texel."""
    sums = [_Sums(np.zeros(plane.shape, np.float32), np.zeros((*plane.shape, 3), np.float32))
            for plane in planes]
    for photo in photos:
        for total, view in zip(sums, _views(photo, planes, settings)):
            if view is not None:
                window = view.rows, view.columns
                total.weight[window] += view.weight
                total.colour[window] += view.weight[..., None] * view.colours(photo)
    return sums


def _texel_gradient(total: _Sums) -> np.ndarray:
    """Sobel magnitude of the grey texel colours, zero next to unseen texels."""
    grey = total.mean @ GREY
    magnitude = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    interior = cv2.erode(total.seen.astype(np.uint8), np.ones((3, 3), np.uint8))
    return magnitude * interior


def _pose_targets(photo: _Photo, image: np.ndarray, views: list[_View | None],
                  planes: list[_Plane], sums: list[_Sums], gradients: list[np.ndarray],
                  settings: PlaneOptSettings) -> tuple[np.ndarray, np.ndarray]:
    """World points of the photo's texels with the strongest colour gradient that other
    photos see too, and their grey colour in those other photos (so a photo is pulled
    towards the rest, not towards itself); `image` holds the photo's grey first."""
    candidates = []
    for number, (total, gradient, view) in enumerate(zip(sums, gradients, views)):
        if view is not None:
            window = view.rows, view.columns
            usable = view.seen & (total.weight[window] - view.weight > 0.1 * view.weight)
            rows, columns = np.nonzero(usable)
            candidates.append((number, rows, columns, gradient[window][rows, columns]))
    if not candidates:
        return np.zeros((0, 3)), np.zeros(0)
    chosen = _strongest(np.concatenate([c[3] for c in candidates]), settings.pose_texels)
    starts = np.cumsum([0] + [len(c[1]) for c in candidates])
    points, targets = [], []
    for (number, rows, columns, _), start, stop in zip(candidates, starts, starts[1:]):
        pick = chosen[(chosen >= start) & (chosen < stop)] - start
        view, total = views[number], sums[number]
        rows, columns = rows[pick], columns[pick]
        texels = np.column_stack([columns, rows, np.ones(len(pick))])
        u, v = _pixels(photo.frame.intrinsics, texels @ view.to_camera.T)
        own = view.weight[rows, columns]
        grid_rows, grid_columns = rows + view.rows.start, columns + view.columns.start
        others = total.colour[grid_rows, grid_columns] @ GREY - own * _sampled(image, u, v)[:, 0]
        targets.append(others / (total.weight[grid_rows, grid_columns] - own))
        grid = np.column_stack([grid_columns, grid_rows, np.ones(len(pick))])
        points.append(grid @ planes[number].to_world.T)
    return np.concatenate(points), np.concatenate(targets)


def _pixels(k: Intrinsics, camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel columns and rows of camera-coordinate points (depth clamped to NEAR_M)."""
    depth = np.maximum(camera[:, 2], NEAR_M)
    return k.fx * camera[:, 0] / depth + k.cx, k.fy * camera[:, 1] / depth + k.cy


def _sampled(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear values (N, C) of an (H, W, C) float32 image at pixels (u, v), edges clamped;
    OpenCV's remap does it, the points laid out as rows of an image."""
    width = 512
    count = len(u)
    rows = max(1, -(-count // width))
    maps = [np.pad(np.asarray(p, np.float32), (0, rows * width - count)).reshape(rows, width)
            for p in (u, v)]
    values = cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(rows * width, -1)[:count]


def _strongest(strengths: np.ndarray, count: int) -> np.ndarray:
    """Indices of `count` entries spread evenly (in index order) over the 3 x count largest."""
    if len(strengths) <= count:
        return np.arange(len(strengths))
    top = np.arange(len(strengths)) if len(strengths) <= 3 * count else \
        np.argpartition(-strengths, 3 * count)[:3 * count]
    top = np.sort(top)
    return top[np.linspace(0, len(top) - 1, count).astype(int)]


@dataclass(frozen=True)
class _PoseProblem:
    """What one photo's pose is fitted to: texel points with the grey the other photos give
    them (against the photo's grey image and its gradients), and the photo's depth points
    (camera coordinates) with the plane (normal, offset) each lies on."""

    image: np.ndarray
    points: np.ndarray
    targets: np.ndarray
    depth_points: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    def linearised(self, photo: _Photo, pose: np.ndarray, settings: PlaneOptSettings):
        """Huber cost, Jacobian (N, 6) with respect to (world rotation vector, camera centre
        shift), residuals and IRLS weights, all in units of each term's Huber width."""
        photometric, photometric_jacobian, valid = self._photometric(photo, pose)
        geometric, geometric_jacobian = self._geometric(pose)
        residual = np.concatenate([photometric / settings.huber,
                                   geometric / settings.depth_huber_m])
        jacobian = np.vstack([photometric_jacobian / settings.huber,
                              geometric_jacobian / settings.depth_huber_m])
        valid = np.concatenate([valid, np.ones(len(geometric), bool)])
        residual = np.where(valid, residual, 3.0)
        magnitude = np.abs(residual)
        weight = np.where(valid, np.minimum(1.0, 1.0 / np.maximum(magnitude, 1e-12)), 0.0)
        cost = np.where(magnitude <= 1.0, 0.5 * residual ** 2, magnitude - 0.5)
        return float(cost.sum()), jacobian, np.where(valid, residual, 0.0), weight

    def _photometric(self, photo: _Photo, pose: np.ndarray):
        """Grey differences of the texels, their Jacobian and where they fall in the image."""
        rotation, centre = pose[:3, :3], pose[:3, 3]
        offset = self.points - centre
        camera = offset @ rotation
        depth = np.maximum(camera[:, 2], NEAR_M)
        k = photo.frame.intrinsics
        u, v = _pixels(k, camera)
        valid = (camera[:, 2] > NEAR_M) & (u >= 0) & (u <= k.width - 1) & (v >= 0) & \
            (v <= k.height - 1)
        sampled = _sampled(self.image, u, v)
        along_x = sampled[:, 1] * k.fx / depth
        along_y = sampled[:, 2] * k.fy / depth
        camera_gradient = np.column_stack([along_x, along_y, -(along_x * camera[:, 0]
                                                              + along_y * camera[:, 1]) / depth])
        world_gradient = camera_gradient @ rotation.T
        jacobian = np.column_stack([np.cross(world_gradient, offset), -world_gradient])
        return sampled[:, 0] - self.targets, jacobian, valid

    def _geometric(self, pose: np.ndarray):
        """Distances of the depth points from their planes, and their Jacobian."""
        offset = self.depth_points @ pose[:3, :3].T
        residual = np.einsum("ij,ij->i", offset + pose[:3, 3], self.normals) - self.offsets
        return residual, np.column_stack([np.cross(offset, self.normals), self.normals])


def _depth_on_planes(photo: _Photo, planes: list[_Plane], settings: PlaneOptSettings
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grid of the photo's depth points (camera coordinates) that lie on a plane's faces,
    within the depth tolerance, and that plane's normal and offset."""
    if photo.depth is None or settings.depth_step_px <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    k = photo.frame.depth_camera()
    rows, columns = np.mgrid[0:k.height:settings.depth_step_px, 0:k.width:settings.depth_step_px]
    depth = photo.depth[rows, columns].ravel()
    rows, columns = rows.ravel()[depth > 0], columns.ravel()[depth > 0]
    depth = depth[depth > 0]
    camera = np.column_stack([(columns - k.cx) / k.fx * depth, (rows - k.cy) / k.fy * depth,
                              depth])
    world = camera @ photo.pose[:3, :3].T + photo.pose[:3, 3]
    distances = np.full((len(planes), len(world)), np.inf)
    for number, plane in enumerate(planes):
        texels = np.round(plane.texel_coordinates(world)).astype(int)
        height, width = plane.shape
        on = (texels[:, 0] >= 0) & (texels[:, 0] < width) & (texels[:, 1] >= 0) & \
            (texels[:, 1] < height)
        on[on] = plane.inside[texels[on, 1], texels[on, 0]]
        distances[number, on] = np.abs((world[on] - plane.origin) @ plane.normal)
    nearest = distances.argmin(axis=0)
    close = distances[nearest, np.arange(len(world))] < settings.depth_tolerance_m
    normals = np.array([plane.normal for plane in planes])[nearest[close]]
    offsets = np.array([plane.origin @ plane.normal for plane in planes])[nearest[close]]
    return camera[close], normals, offsets


def _registered_pose(photo: _Photo, planes: list[_Plane], settings: PlaneOptSettings
                     ) -> np.ndarray:
    """The photo's pose with its depth points fitted to the planes (the geometric term
    alone), so that the photometric rounds start from poses the planes agree with rather
    than lock in the drift that overlapping photos share."""
    problem = _PoseProblem(np.zeros((1, 1, 3), np.float32), np.zeros((0, 3)), np.zeros(0),
                           *_depth_on_planes(photo, planes, settings))
    if len(problem.depth_points) < 100:
        return photo.pose
    return _fitted_pose(photo, problem, settings, 3 * settings.pose_steps)


def _optimised_pose(photo: _Photo, planes: list[_Plane], sums: list[_Sums],
                    gradients: list[np.ndarray], settings: PlaneOptSettings) -> np.ndarray:
    """The photo's pose fitted to the other photos' texel colours (grey) and its depth
    points to their planes."""
    grey = cv2.cvtColor(photo.rgb, cv2.COLOR_RGB2GRAY)
    image = np.dstack([grey, cv2.Sobel(grey, cv2.CV_32F, 1, 0) / 8,
                       cv2.Sobel(grey, cv2.CV_32F, 0, 1) / 8])
    points, targets = _pose_targets(photo, image, _views(photo, planes, settings), planes, sums,
                                    gradients, settings)
    if len(points) < 100:
        return photo.pose
    problem = _PoseProblem(image, points, targets, *_depth_on_planes(photo, planes, settings))
    return _fitted_pose(photo, problem, settings, settings.pose_steps)


def _fitted_pose(photo: _Photo, problem: _PoseProblem, settings: PlaneOptSettings,
                 steps: int) -> np.ndarray:
    """Levenberg-Marquardt steps on the problem's Huber cost, the pose moved at most the
    round's limits."""
    change = np.zeros(6)
    cost, jacobian, residual, weight = problem.linearised(photo, photo.pose, settings)
    damping = 1e-3
    for _ in range(steps):
        hessian = jacobian.T @ (jacobian * weight[:, None])
        step = -np.linalg.solve(hessian + damping * np.diag(np.diag(hessian) + 1e-9),
                                jacobian.T @ (weight * residual))
        trial = _bounded(change + step, settings)
        linearised = problem.linearised(photo, stepped_pose(photo.pose, trial), settings)
        if linearised[0] < cost:
            change, (cost, jacobian, residual, weight) = trial, linearised
            damping /= 3
        else:
            damping *= 4
    return stepped_pose(photo.pose, change)


def _bounded(change: np.ndarray, settings: PlaneOptSettings) -> np.ndarray:
    """The change shortened to the round's limits on rotation and translation."""
    limits = np.radians(settings.max_rotation_deg), settings.max_translation_m
    parts = [change[:3], change[3:]]
    return np.concatenate([part * min(1.0, limit / max(np.linalg.norm(part), 1e-12))
                           for part, limit in zip(parts, limits)])


def _atlas(mesh: TriangleMesh, planes: list[_Plane], sums: list[_Sums], photos: list[_Photo],
           settings: PlaneOptSettings) -> TextureAtlas:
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


def _plane_image(plane: _Plane, total: _Sums) -> np.ndarray:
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
    """Area-weighted unit normals of the vertices (zero where no face has an area)."""
    corners = mesh.vertices[mesh.faces]
    weighted = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(mesh.vertices)
    for corner in range(3):
        np.add.at(normals, mesh.faces[:, corner], weighted)
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)


def _object_atlas(objects: TriangleMesh, photos: list[_Photo], settings: PlaneOptSettings
                  ) -> TextureAtlas:
    """Object faces coloured by the weighted mean of their vertices' colours in the photos
    that see them (same criteria as the texels); faces with an unseen vertex stay untextured."""
    normals = _vertex_normals(objects)
    weight_sum = np.zeros(len(objects.vertices))
    colour_sum = np.zeros((len(objects.vertices), 3))
    for photo in photos:
        seen, weight, pixels = _vertices_seen(photo, objects.vertices, normals, settings)
        weight_sum[seen] += weight
        colour_sum[seen] += weight[:, None] * _sampled(photo.rgb, pixels[:, 0], pixels[:, 1])
    colours = (colour_sum / np.maximum(weight_sum, 1e-12)[:, None]).astype(np.float32)
    return vertex_colour_atlas(objects, colours, (weight_sum > 0)[objects.faces].all(axis=1))


def _vertices_seen(photo: _Photo, vertices: np.ndarray, normals: np.ndarray,
                   settings: PlaneOptSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which vertices the photo sees, their weights and their pixels."""
    rotation, centre = photo.pose[:3, :3], photo.pose[:3, 3]
    camera = (vertices - centre) @ rotation
    k, margin = photo.frame.intrinsics, settings.margin_px
    pixels = np.column_stack(_pixels(k, camera))
    distance = np.linalg.norm(camera, axis=1)
    cosine = np.einsum("ij,ij->i", normals, centre - vertices) / np.maximum(distance, 1e-12)
    seen = ((camera[:, 2] > NEAR_M) & (pixels[:, 0] >= margin - 0.5)
            & (pixels[:, 0] <= k.width - 0.5 - margin) & (pixels[:, 1] >= margin - 0.5)
            & (pixels[:, 1] <= k.height - 0.5 - margin)
            & (cosine >= np.cos(np.radians(settings.max_angle_deg))))
    if photo.depth is not None and seen.any():
        depth_camera = photo.frame.depth_camera()
        u, v = _pixels(depth_camera, camera[seen])
        u = np.clip(np.round(u), 0, depth_camera.width - 1).astype(int)
        v = np.clip(np.round(v), 0, depth_camera.height - 1).astype(int)
        seen[seen] = _agrees_with_depth(photo.depth[v, u], camera[seen, 2], settings)
    return seen, (cosine / distance ** 2)[seen], pixels[seen]
