"""Plane2Image by direct lookup: a plane's image read straight from the texture atlases.

The planes are flat and each face's UVs are known, so every pixel of a plane's image lies on
one textured triangle, and the triangle's affine map takes the pixel to its place in the
atlas. Pixels are assigned to triangles by their centres (as a renderer without
anti-aliasing does), and the atlas is sampled bilinearly (as Blender's "Linear" texture
interpolation does). The result matches a Workbench render or a Cycles bake of the same
faces, without a render engine, in a fraction of their time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame

cv2 = lazy_module("cv2", "opencv-python-headless")

#: A triangle smaller than this in the plane's image (pixels squared) covers no pixel centre
#: reliably and has no stable affine map; it is left out.
MIN_AREA_PX2 = 1e-9


@dataclass
class TexturedTriangles:
    """A plane's textured triangles: world corners (T, 3, 3), UVs (T, 3, 2), with v up as in
    Blender, and the atlas of each (T,)."""

    corners: np.ndarray
    uvs: np.ndarray
    atlas: np.ndarray


def plane_image_from_atlases(frame: PlaneFrame, triangles: TexturedTriangles,
                             atlases: list[np.ndarray],
                             pixels_per_metre: float = PIXELS_PER_METRE,
                             alphas: list[np.ndarray | None] = ()) -> np.ndarray:
    """The plane's image (H, W, 4) float32, row 0 at the top: the atlases' colour where a
    triangle covers a pixel's centre, alpha 1 there, and 0 (colour and alpha) elsewhere.
    `atlases` are (h, w, 3) arrays, row 0 at the top: uint8 (read as value / 255) or float;
    `alphas`, per atlas, (h, w) values below one half at texels to leave out (None: none)."""
    sizes = [atlas.shape[1::-1] for atlas in atlases]
    return sampled_image(plane_lookup(frame, triangles, sizes, pixels_per_metre), atlases,
                         alphas)


def plane_lookup(frame: PlaneFrame, triangles: TexturedTriangles,
                 atlas_sizes: list[tuple[int, int]],
                 pixels_per_metre: float = PIXELS_PER_METRE) -> "AtlasLookup":
    """Where each pixel of the plane's image reads the atlases ((width, height) each); the
    atlases' pixels are not needed yet, so they can be read meanwhile."""
    width, height = frame.image_size(pixels_per_metre)
    columns, rows = frame.world_to_pixel(triangles.corners.reshape(-1, 3, 3),
                                         pixels_per_metre)
    pixels = np.stack([columns, rows], axis=-1)
    to_atlas = _pixel_to_atlas(pixels, triangles, atlas_sizes)
    return AtlasLookup.of(pixels, to_atlas, triangles.atlas, width, height)


def sampled_image(lookup: "AtlasLookup", atlases: list[np.ndarray],
                  alphas: list[np.ndarray | None] = ()) -> np.ndarray:
    """The plane's image from its lookup: each covered pixel bilinearly from its atlas,
    except the pixels `alphas` mark unseen (unseen_pixels), left out as holes."""
    used = np.flatnonzero(np.bincount(lookup.atlas.ravel() + 1,
                                      minlength=len(atlases) + 1)[1:])
    seen = lookup.atlas >= 0
    if any(alpha is not None for alpha in alphas):
        seen &= ~unseen_pixels(lookup, alphas)
    if all(atlases[number].dtype == np.uint8 for number in used):
        return _sampled_from_bytes(lookup, atlases, used, seen)
    image = np.zeros(lookup.atlas.shape + (4,), np.float32)
    for number in used:
        sampled = cv2.remap(atlases[number], lookup.atlas_x, lookup.atlas_y, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
        scale = np.float32(1.0 / 255.0 if sampled.dtype == np.uint8 else 1.0)
        np.copyto(image[..., :3], sampled * scale, where=(lookup.atlas == number)[..., None])
    image[..., 3] = seen
    image[~seen] = 0.0
    return image


def _sampled_from_bytes(lookup: "AtlasLookup", atlases: list[np.ndarray], used: np.ndarray,
                        seen: np.ndarray) -> np.ndarray:
    """sampled_image from 8-bit atlases: composed in 8 bits, then made floats once (numpy's
    masked float copies took six times as long as the sampling itself)."""
    rgb = np.zeros(lookup.atlas.shape + (3,), np.uint8)
    for number in used:
        sampled = cv2.remap(atlases[number], lookup.atlas_x, lookup.atlas_y, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
        cv2.copyTo(sampled, (lookup.atlas == number).astype(np.uint8), rgb)
    rgba = cv2.cvtColor(rgb, cv2.COLOR_RGB2RGBA)
    rgba = cv2.copyTo(rgba, seen.astype(np.uint8))  # zero where nothing is seen
    return cv2.multiply(rgba, (1.0 / 255.0,) * 4, dtype=cv2.CV_32F)


def unseen_pixels(lookup: "AtlasLookup", alphas: list[np.ndarray | None]) -> np.ndarray:
    """The covered pixels whose atlas texels their view did not see (something stood in
    front): each atlas's alpha (H, W; None where every texel was seen), read bilinearly,
    below one half there."""
    unseen = np.zeros(lookup.atlas.shape, bool)
    for number, alpha in enumerate(alphas):
        if alpha is None or not (lookup.atlas == number).any():
            continue
        sampled = cv2.remap(alpha, lookup.atlas_x, lookup.atlas_y, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
        half = 127.5 if sampled.dtype == np.uint8 else 0.5
        unseen |= (lookup.atlas == number) & (sampled < half)
    return unseen


@dataclass
class AtlasLookup:
    """Where each pixel of a plane's image reads its colour: an atlas (-1: no triangle
    covers the pixel's centre) and the (x, y) there, as images of the plane's size."""

    atlas: np.ndarray
    atlas_x: np.ndarray
    atlas_y: np.ndarray

    @classmethod
    def of(cls, pixels: np.ndarray, to_atlas: np.ndarray, atlas_of: np.ndarray, width: int,
           height: int) -> "AtlasLookup":
        """Rasterise the triangles (pixel corners (T, 3, 2)) by pixel centres, one row span
        at a time: a centre on an edge is inside, and a later triangle overwrites."""
        lookup = cls(np.full((height, width), -1, np.int32),
                     np.zeros((height, width), np.float32), np.zeros((height, width), np.float32))
        triangle, row, first, last = _row_spans(pixels, width, height)
        counts = last - first + 1
        along = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        columns = np.repeat(first, counts) + along
        rows = np.repeat(row, counts)
        maps = to_atlas[triangle]
        for image, axis in ((lookup.atlas_x, 0), (lookup.atlas_y, 1)):
            at_first = maps[:, axis, 0] * first + maps[:, axis, 1] * row + maps[:, axis, 2]
            image[rows, columns] = (np.repeat(at_first, counts)
                                    + np.repeat(maps[:, axis, 0], counts) * along)
        lookup.atlas[rows, columns] = np.repeat(atlas_of[triangle], counts)
        return lookup


def _row_spans(pixels: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """(triangle, row, first column, last column) of every non-empty run of pixel centres
    (pixel (c, r) has its centre at (c, r)) that a triangle covers, clipped to the image."""
    y = pixels[..., 1]
    area = np.cross(pixels[:, 1] - pixels[:, 0], pixels[:, 2] - pixels[:, 0])
    low = np.clip(np.ceil(y.min(axis=1)), 0, height).astype(np.int64)
    high = np.clip(np.floor(y.max(axis=1)), -1, height - 1).astype(np.int64)
    counts = np.where(np.abs(area) > MIN_AREA_PX2, np.maximum(high - low + 1, 0), 0)
    triangle = np.repeat(np.arange(len(pixels)), counts)
    row = low[triangle] + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    left = np.full(len(row), np.inf)
    right = np.full(len(row), -np.inf)
    for k in range(3):
        start, end = pixels[triangle, k], pixels[triangle, (k + 1) % 3]
        rise = end[:, 1] - start[:, 1]
        crosses = ((np.minimum(start[:, 1], end[:, 1]) <= row)
                   & (row <= np.maximum(start[:, 1], end[:, 1])) & (rise != 0))
        x = start[:, 0] + (row - start[:, 1]) * (end[:, 0] - start[:, 0]) \
            / np.where(rise != 0, rise, 1.0)
        left = np.where(crosses, np.minimum(left, x), left)
        right = np.where(crosses, np.maximum(right, x), right)
    first = np.maximum(np.ceil(left), 0)
    last = np.minimum(np.floor(right), width - 1)
    keep = np.isfinite(left) & (first <= last)
    return (triangle[keep], row[keep], first[keep].astype(np.int64),
            last[keep].astype(np.int64))


def _pixel_to_atlas(pixels: np.ndarray, triangles: TexturedTriangles,
                    atlas_sizes: list[tuple[int, int]]) -> np.ndarray:
    """(T, 2, 3) affine maps from a plane image's (column, row) to the triangle's atlas
    (x, y) in pixels, row 0 at the top (degenerate triangles get zeros)."""
    sizes = np.array(atlas_sizes, float).reshape(-1, 2)[triangles.atlas]
    target = np.stack([triangles.uvs[..., 0] * sizes[:, None, 0] - 0.5,
                       (1.0 - triangles.uvs[..., 1]) * sizes[:, None, 1] - 0.5], axis=-1)
    edges = np.stack([pixels[:, 1] - pixels[:, 0], pixels[:, 2] - pixels[:, 0]], axis=-1)
    moved = np.stack([target[:, 1] - target[:, 0], target[:, 2] - target[:, 0]], axis=-1)
    determinant = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
    solvable = np.abs(determinant) > MIN_AREA_PX2
    inverse = np.stack([np.stack([edges[:, 1, 1], -edges[:, 0, 1]], -1),
                        np.stack([-edges[:, 1, 0], edges[:, 0, 0]], -1)], axis=1)
    inverse /= np.where(solvable, determinant, 1.0)[:, None, None]
    linear = moved @ inverse
    maps = np.zeros((len(pixels), 2, 3))
    maps[:, :, :2] = linear
    maps[:, :, 2] = target[:, 0] - np.einsum("tij,tj->ti", linear, pixels[:, 0])
    maps[~solvable] = 0.0
    return maps
