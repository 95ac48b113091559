"""Texture patches and atlases: each connected group of faces that chose the same view
becomes one patch taken from that view's image, packed with padding into power-of-two atlases.
Faces no view sees stay untextured (marked for inpainting later).

A flat patch (a piece of a wall, the floor or the ceiling) is rectified: its texels lie on a
regular grid on its plane, filled through the homography the plane induces in the view.
Texture coordinates are interpolated linearly across a face, which is exact on such a grid;
a crop of the photo itself is a perspective image, and a face seen obliquely would be
textured up to a few pixels off inside (on a 20 cm face 40 degrees off its photo's axis, as
much as a seam's worth of detail). Curved patches (furniture) are cropped from the view.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import project_points
from ..errors import RoomReconError
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..scan import Frame
from ..triangle_mesh import TriangleMesh, face_adjacency
from .mrf import NONE
from .views import unit_float

cv2 = lazy_module("cv2", "opencv-python-headless")
sparse = lazy_module("scipy.sparse", "scipy")
csgraph = lazy_module("scipy.sparse.csgraph", "scipy")

PADDING_PX = 2
MIN_ATLAS = 256
MAX_ATLAS = 8192
#: Atlases grow to this size at most unless one patch needs more; beyond it the patches go
#: into further atlases. 4096 is what phones and VR headsets take comfortably, and an 8192
#: float atlas (800 MB) made seam leveling ten times slower.
PREFERRED_ATLAS = 4096
#: A patch is flat (and rectified) when its face normals lie within this angle of their mean
#: and its corners within this distance of their plane.
FLAT_ANGLE_DEG = 0.5
FLAT_DISTANCE_M = 0.001
#: A rectified patch's long side may be at most this many times its crop's in the view: a
#: face seen very obliquely would otherwise ask for texels its view does not have.
RECTIFIED_GROWTH = 3.0


@dataclass
class Patch:
    """Faces textured from one view, and the image window they use (for a rectified patch,
    its texel grid, with the homography from texels to the view's pixels)."""

    label: int
    faces: np.ndarray
    window: tuple[int, int, int, int]
    atlas: int = 0
    offset: tuple[int, int] = (0, 0)
    warp: np.ndarray | None = None
    #: For a rectified patch, the affine map from its texel (u, v, 1) to the world point.
    texel_to_world: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.window
        return x1 - x0, y1 - y0


@dataclass
class TextureAtlas:
    """Atlas images (H, W, 3 floats), per-face atlas index (-1 untextured) and corner UVs.
    `hidden` holds, per atlas, the texels whose view saw something else in front of them (a
    chair before the wall): no texture there, though their face has a view (empty: none)."""

    images: list[np.ndarray]
    face_atlas: np.ndarray
    uvs: np.ndarray
    patches: list[Patch]
    hidden: list[np.ndarray] = field(default_factory=list)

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


def _rectified(mesh: TriangleMesh, face_normals: np.ndarray, faces: np.ndarray, frame: Frame,
               pixels: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int], np.ndarray] | None:
    """A flat patch's texel grid: its corners' texel coordinates (n, 3, 2), the homography
    from texels to the view's pixels, the grid's window and the affine map from texels to
    world points; None when the patch is not flat.
    The grid's spacing is the view's resolution at the patch's median depth (capped by
    RECTIFIED_GROWTH); rows run down the plane's up axis, as an image's do."""
    normals = face_normals[faces]
    normal = normals.sum(axis=0)
    normal /= max(np.linalg.norm(normal), 1e-12)
    points = mesh.vertices[mesh.faces[faces]].reshape(-1, 3)
    origin = points.mean(axis=0)
    if np.any(normals @ normal < np.cos(np.radians(FLAT_ANGLE_DEG))) or \
            np.abs((points - origin) @ normal).max() > FLAT_DISTANCE_M:
        return None
    right = np.cross([0.0, 0.0, 1.0], normal)
    if np.linalg.norm(right) < 1e-6:
        right = np.array([1.0, 0.0, 0.0]) - normal * normal[0]
    right /= np.linalg.norm(right)
    up = np.cross(normal, right)
    s, t = (points - origin) @ right, (points - origin) @ up
    depth = project_points(frame, points)[1]
    density = float(np.median(frame.intrinsics.fx / np.maximum(depth, 1e-3)))
    crop = max(np.ptp(pixels[..., 0]), np.ptp(pixels[..., 1]), 1.0)
    density = min(density, RECTIFIED_GROWTH * crop / max(np.ptp(s), np.ptp(t), 1e-6))
    u = (s - s.min()) * density + PADDING_PX
    v = (t.max() - t) * density + PADDING_PX
    window = (0, 0, int(np.ceil(u.max())) + 1 + PADDING_PX,
              int(np.ceil(v.max())) + 1 + PADDING_PX)
    # Texel (u, v, 1) -> world point -> view pixel (homogeneous).
    texel_to_world = np.column_stack([right / density, -up / density,
                                      origin + right * (s.min() - PADDING_PX / density)
                                      + up * (t.max() + PADDING_PX / density)])
    turn, centre = frame.camera_to_world[:3, :3], frame.camera_to_world[:3, 3]
    k = frame.intrinsics
    camera_matrix = np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
    warp = camera_matrix @ np.column_stack([turn.T @ texel_to_world[:, :2],
                                            turn.T @ (texel_to_world[:, 2] - centre)])
    return np.stack([u, v], axis=-1).reshape(-1, 3, 2), warp, window, texel_to_world


def _patch_image(patch: Patch, image: np.ndarray) -> np.ndarray:
    """A patch's texels as 0..1 floats: its crop of the view's image, or for a rectified
    patch the image warped onto its texel grid (bicubic, its overshoot clipped to 0..1 as
    an 8-bit image's is)."""
    x0, y0, x1, y1 = patch.window
    if patch.warp is None:
        return unit_float(image[y0:y1, x0:x1])
    warped = unit_float(cv2.warpPerspective(image, patch.warp, (x1 - x0, y1 - y0),
                                             flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                                             borderMode=cv2.BORDER_REPLICATE))
    return warped if image.dtype == np.uint8 else np.clip(warped, 0.0, 1.0, out=warped)


def pack(patches: list[Patch], max_size: int = MAX_ATLAS) -> list[tuple[int, int]]:
    """Shelf-pack the patches (tallest first) into one or more atlases of one width; returns
    the (width, height) of each. They are square but for the last, which is only as tall as
    its shelves need (a power of two): the patches beyond a full atlas often fill a sliver
    of the next, and every texel costs in seam leveling and in encoding the PNG."""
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
    atlas, x, y, shelf = 0, 0, 0, 0
    for index in order:
        width, height = patches[index].size
        if x + width > side:
            x, y, shelf = 0, y + shelf, 0
        if y + height > side:
            atlas, x, y, shelf = atlas + 1, 0, 0, 0
        patches[index].atlas, patches[index].offset = atlas, (x, y)
        x, shelf = x + width, max(shelf, height)
    last_height = MIN_ATLAS
    while last_height < y + shelf:
        last_height *= 2
    return [(side, side)] * atlas + [(side, min(side, last_height))]


def uv_texels(uvs: np.ndarray, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The texel coordinates x, y (texel centres at integers, row 0 at the top) of UVs
    (..., 2) in an atlas image (H, W, ...), whose v runs up from its bottom row as Blender's
    and glTF's do."""
    height, width = image.shape[:2]
    return uvs[..., 0] * width - 0.5, (1.0 - uvs[..., 1]) * height - 0.5


def build_atlas(mesh: TriangleMesh, labels: np.ndarray, frames: list[Frame],
                images: list[np.ndarray | None], shifts: np.ndarray | None = None
                ) -> TextureAtlas:
    """Cut every patch from its view, pack them, and give each textured face its UVs.

    `images[i]` is frame i's RGB image, 8-bit or 0..1 float (None for frames no face chose);
    `shifts` (F, 2) moves each face's projection in its view by that many pixels (seamlesstex's
    chart alignment); with shifts, patches are cropped, not rectified.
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
    patches = []
    normals = mesh.face_normals()
    for label, faces in texture_patches(mesh, labels):
        frame = frames[label - 1]
        grid = None if shifts is not None else _rectified(mesh, normals, faces, frame,
                                                          pixels[faces])
        if grid is None:
            patches.append(Patch(label, faces, _window(pixels[faces], frame)))
        else:
            pixels[faces] = grid[0]
            patches.append(Patch(label, faces, grid[2], warp=grid[1], texel_to_world=grid[3]))
    sizes = pack(patches) if patches else []
    atlases = [np.zeros((height, width, 3), np.float32) for width, height in sizes]
    face_atlas = np.full(mesh.face_count, -1)
    uvs = np.zeros((mesh.face_count, 3, 2))

    def cut(patch: Patch) -> None:
        x0, y0, x1, y1 = patch.window
        ox, oy = patch.offset
        atlases[patch.atlas][oy:oy + y1 - y0, ox:ox + x1 - x0] = _patch_image(
            patch, images[patch.label - 1])

    # Each patch fills its own rectangle: side by side (warping and converting to floats
    # release the GIL).
    parallel_map(cut, patches)
    for patch in patches:
        x0, y0, x1, y1 = patch.window
        ox, oy = patch.offset
        width, height = sizes[patch.atlas]
        uvs[patch.faces, :, 0] = (pixels[patch.faces, :, 0] - x0 + ox + 0.5) / width
        uvs[patch.faces, :, 1] = 1.0 - (pixels[patch.faces, :, 1] - y0 + oy + 0.5) / height
        face_atlas[patch.faces] = patch.atlas
    return TextureAtlas(atlases, face_atlas, uvs, patches)
