"""Textures known exactly: procedural patterns and images, evaluated at plane coordinates.

A texture is a dict:
    {"pattern": "paint", "color": [r, g, b], "seed": 1}
    {"pattern": "tiles", "color": [...], "grout": [...], "tile_size": 0.6, "seed": 2}
    {"pattern": "planks", "color": [...], "plank_width": 0.2, "plank_length": 1.4, "seed": 3}
    {"pattern": "brick" | "gravel" | "grass", "color": [...], "tile_size": 0.6, "seed": 4}
    {"pattern": "checker", "colors": [[...], [...]], "tile_size": 0.25}
    {"image": "skimage:astronaut" | "path/to/photo.png", "tile_size": [w, h]}
Colours are sRGB in 0..1. brick, gravel and grass are scikit-image's texture photos, tinted
and tiled every `tile_size` metres. An image without `tile_size` is stretched over its
rectangle. Evaluation takes (s, t) in metres: s to the right, t upwards, (0, 0) at the
rectangle's bottom-left corner.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from ..texturing.image_sampling import sample_bilinear
from ..formats.images import read_image

PATTERNS = ("paint", "tiles", "planks", "brick", "gravel", "grass", "checker")
SKIMAGE_TEXTURES = ("brick", "gravel", "grass")


def evaluate(texture: dict, s: np.ndarray, t: np.ndarray, extent: tuple[float, float],
             base_dir: Path | None = None) -> np.ndarray:
    """RGB float32 (…, 3) of `texture` at plane coordinates (s, t) of a w x h rectangle."""
    if "image" in texture:
        return _image(texture, s, t, extent, base_dir)
    pattern = texture.get("pattern")
    if pattern not in PATTERNS:
        raise ScanFormatError(None, f"unknown texture pattern {pattern!r}; known: {PATTERNS}")
    color = np.asarray(texture.get("color", [0.8, 0.8, 0.8]), dtype=np.float32)
    seed = int(texture.get("seed", 0))
    if pattern == "paint":
        shade = 1.0 + 0.06 * _value_noise(s, t, 0.35, seed) + 0.03 * _value_noise(s, t, 0.05, seed + 1)
        return _tint(color, shade)
    if pattern == "tiles":
        return _tiles(texture, color, s, t, seed)
    if pattern == "planks":
        return _planks(texture, color, s, t, seed)
    if pattern == "checker":
        size = float(texture.get("tile_size", 0.25))
        colors = np.asarray(texture.get("colors", [[0, 0, 0], [1, 1, 1]]), dtype=np.float32)
        parity = (np.floor(s / size) + np.floor(t / size)).astype(np.int64) % 2
        return colors[parity]
    return _photo_texture(pattern, color, float(texture.get("tile_size", 0.6)), s, t)


def _tint(color: np.ndarray, shade: np.ndarray) -> np.ndarray:
    return np.clip(shade[..., None] * color, 0.0, 1.0).astype(np.float32)


def _hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice point."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float32) / 65536.0


def _value_noise(s: np.ndarray, t: np.ndarray, cell: float, seed: int) -> np.ndarray:
    """Smooth noise in [-1, 1] with features about `cell` metres across."""
    x, y = s / cell, t / cell
    ix, iy = np.floor(x), np.floor(y)
    fx, fy = x - ix, y - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    corners = [_hash(ix + dx, iy + dy, seed) for dy in (0, 1) for dx in (0, 1)]
    bottom = corners[0] * (1 - fx) + corners[1] * fx
    top = corners[2] * (1 - fx) + corners[3] * fx
    return (2.0 * (bottom * (1 - fy) + top * fy) - 1.0).astype(np.float32)


def _tiles(texture: dict, color: np.ndarray, s, t, seed: int) -> np.ndarray:
    size = float(texture.get("tile_size", 0.3))
    grout_width = float(texture.get("grout_width", 0.008))
    grout = np.asarray(texture.get("grout", color * 0.6), dtype=np.float32)
    ix, iy = np.floor(s / size), np.floor(t / size)
    shade = 0.94 + 0.12 * _hash(ix, iy, seed) + 0.02 * _value_noise(s, t, 0.03, seed)
    tiles = _tint(color, shade)
    u, v = s - ix * size, t - iy * size
    in_grout = (u < grout_width) | (v < grout_width)
    tiles[in_grout] = grout
    return tiles


def _planks(texture: dict, color: np.ndarray, s, t, seed: int) -> np.ndarray:
    width = float(texture.get("plank_width", 0.2))
    length = float(texture.get("plank_length", 1.2))
    row = np.floor(t / width)
    offset = _hash(row, row * 0 + 7, seed) * length
    column = np.floor((s + offset) / length)
    grain = 0.05 * np.sin((t / width * 9.0 + 3.0 * _value_noise(s, t, 0.15, seed)) * np.pi)
    shade = 0.85 + 0.25 * _hash(row, column, seed + 1) + grain
    planks = _tint(color, shade)
    seam = ((t - row * width) < 0.004) | (((s + offset) - column * length) < 0.004)
    planks[seam] *= 0.55
    return planks


@lru_cache(maxsize=None)
def _skimage_picture(name: str) -> np.ndarray:
    """A scikit-image sample photo as float32 RGB in 0..1."""
    import skimage.data

    if not hasattr(skimage.data, name):
        raise ScanFormatError(None, f"scikit-image has no sample image {name!r}")
    image = np.asarray(getattr(skimage.data, name)(), dtype=np.float32) / 255.0
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    return image[..., :3]


@lru_cache(maxsize=32)
def _image_file(path: str) -> np.ndarray:
    """An image file as float32 RGB in 0..1."""
    import cv2

    image = read_image(path, cv2.IMREAD_COLOR)
    if image is None:
        raise ScanFormatError(path, "texture image is missing or unreadable")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def load_picture(reference: str, base_dir: Path | None = None) -> np.ndarray:
    """The RGB picture named by "skimage:NAME" or a file path (relative to `base_dir`)."""
    if reference.startswith("skimage:"):
        return _skimage_picture(reference.split(":", 1)[1])
    path = Path(reference)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    return _image_file(str(path))


def _image(texture: dict, s, t, extent, base_dir) -> np.ndarray:
    picture = load_picture(str(texture["image"]), base_dir)
    height, width = picture.shape[:2]
    tile = texture.get("tile_size")
    tile_w, tile_h = (extent if tile is None else
                      (float(tile[0]), float(tile[1])) if isinstance(tile, list) else
                      (float(tile), float(tile)))
    x = s / tile_w * width - 0.5
    y = (tile_h - t) / tile_h * height - 0.5 if tile is None else (-t / tile_h) * height - 0.5
    return sample_bilinear(picture, x, y, wrap=tile is not None)


def _photo_texture(name: str, color: np.ndarray, tile: float, s, t) -> np.ndarray:
    grey = _skimage_picture(name)[..., 0]
    height, width = grey.shape
    shade = sample_bilinear(grey[..., None], s / tile * width - 0.5, -t / tile * height - 0.5,
                      wrap=True)[..., 0]
    return _tint(color, 0.55 + 0.9 * shade)
