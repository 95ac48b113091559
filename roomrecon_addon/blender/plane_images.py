"""Plane images in Blender as numpy arrays: `RR plane <name>` images, (H, W, 4) float32 in
0..1 with row 0 at the top of the plane (Blender stores the bottom row first).

Plane2Image creates them, post-texturing edits them and export reads them, all through these
helpers. Each carries `image["rr_plane"] = name` and `image["rr_pixels_per_metre"] = p`;
alpha is 1 where the plane is textured and 0 where it is not.
"""

from __future__ import annotations

import hashlib
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import bpy
import numpy as np

from ..core.errors import RoomReconError, ScanFormatError
from ..core.formats.png import PNG_SIGNATURE, png_bytes
from ..core.plane2image.cameras import srgb_from_linear
from ..core.plane_frames import PIXELS_PER_METRE
from ..core.post_texturing.inpainting import untextured_mask

PLANE_IMAGE_PREFIX = "RR plane "
#: The packed-pixels version each image's in-memory buffer holds (runtime only: undo does not
#: touch it, while it does restore the image's packed file and its `rr_pixels_version`).
_buffer_versions: dict[str, int] = {}


def plane_image_name(plane: str) -> str:
    """The Blender image name of a plane (PlaneFrame.name: wall_00, floor, ceiling)."""
    return PLANE_IMAGE_PREFIX + plane


def is_plane_image(image: bpy.types.Image) -> bool:
    """Whether an image is one of the plane images."""
    return image.name.startswith(PLANE_IMAGE_PREFIX)


def plane_images() -> list[bpy.types.Image]:
    """Every plane image, by name."""
    return sorted((i for i in bpy.data.images if is_plane_image(i)), key=lambda i: i.name)


def find_plane_image(name: str) -> bpy.types.Image:
    """The plane image of this Blender name, or a RoomReconError listing the ones there are."""
    image = bpy.data.images.get(name)
    if image is None or not is_plane_image(image):
        known = ", ".join(i.name for i in plane_images()) or "none (run Plane2Image first)"
        raise RoomReconError(f"there is no plane image {name!r}; plane images: {known}")
    return image


def plane_pixels_per_metre(image: bpy.types.Image) -> float:
    """The resolution a plane image was made at (the paper's 500 px/m unless it says)."""
    return float(image.get("rr_pixels_per_metre", PIXELS_PER_METRE))


def image_pixels(image: bpy.types.Image) -> np.ndarray:
    """An image's pixels as (H, W, 4) float32, top row first, as Blender holds them (8-bit
    images: their sRGB values; float images: scene-linear). A PNG this process just packed
    is not decoded again."""
    return held_pixels(image).pixels()


@dataclass(frozen=True)
class HeldPixels:
    """An image's pixels as read on the main thread, for work in any thread: a PNG this
    process just packed keeps its 8-bit BGRA values until a worker asks for floats (a floor's
    20 million values take 0.1-0.2 s to convert, better spent beside the other planes than on
    the main thread); any other image holds the floats Blender gave."""

    eight_bits: np.ndarray | None = None  # BGRA, or BGR for an opaque image
    floats: np.ndarray | None = None

    def pixels(self) -> np.ndarray:
        """image_pixels' values: (H, W, 4) float32, top row first."""
        return self.floats if self.floats is not None else floats_of_eight_bits(self.eight_bits)

    def untextured(self) -> np.ndarray:
        """The pixels no view textured (alpha below one half), without converting."""
        if self.floats is not None:
            return untextured_mask(self.floats)
        if self.eight_bits.shape[2] == 3:
            return np.zeros(self.eight_bits.shape[:2], bool)
        return self.eight_bits[..., 3] < 128


def held_pixels(image: bpy.types.Image) -> HeldPixels:
    """An image's pixels, read now (main thread: bpy), converted to floats when asked."""
    remembered = _remembered_eight_bits(image)
    if remembered is not None:
        return HeldPixels(eight_bits=remembered)
    width, height = image.size
    if width == 0 or height == 0:
        raise RoomReconError(f"image {image.name!r} has no pixels (its file may be missing)")
    flat = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(flat)
    channels = flat.size // (width * height)
    pixels = flat.reshape(height, width, channels)[::-1]
    if channels == 4:
        return HeldPixels(floats=np.ascontiguousarray(pixels))
    rgba = np.ones((height, width, 4), np.float32)
    rgba[..., :3] = pixels[..., :3] if channels >= 3 else pixels[..., :1]
    return HeldPixels(floats=rgba)


def _remembered_eight_bits(image: bpy.types.Image) -> np.ndarray | None:
    """A clean packed image's 8-bit BGR(A) pixels from `remembered_pixels`; None when they
    are not remembered."""
    packed = image.packed_file
    if packed is None or image.is_dirty:
        return None
    bgra = remembered_pixels(packed.data)
    if bgra is None or bgra.ndim != 3 or bgra.shape[2] not in (3, 4) or bgra.dtype != np.uint8:
        return None
    return bgra


def floats_of_eight_bits(bgra: np.ndarray) -> np.ndarray:
    """8-bit BGRA (or opaque BGR) pixels as Blender gives an 8-bit image's: RGBA float32,
    each value / 255 (a lookup table: exact, and a third faster than numpy's conversion)."""
    import cv2

    to_rgba = cv2.COLOR_BGRA2RGBA if bgra.shape[2] == 4 else cv2.COLOR_BGR2RGBA
    return cv2.LUT(cv2.cvtColor(bgra, to_rgba), _EIGHT_BIT_FLOATS)


_EIGHT_BIT_FLOATS = (np.arange(256, dtype=np.float32) * np.float32(1.0 / 255.0)).reshape(256, 1)


def set_image_pixels(image: bpy.types.Image, pixels: np.ndarray, pack: bool = True) -> None:
    """Write (H, W, 4) pixels, top row first, into an image of that size.

    Packing stores them in the .blend file, so edits of generated images survive a save and
    can be undone (see reload_undone_images). An 8-bit image is packed as the PNG encoded_png
    makes (set_image_png): faster than Blender's own packing, and with an alpha channel
    whenever a pixel is not opaque. Blender would pack an image it read from an RGB PNG (an
    opaque plane) as RGB again, and a reload would make its new holes opaque.
    """
    header = _png_header(image)
    _check_size(image, pixels.shape, header)
    if pack and not _holds_floats(image, header):
        set_image_png(image, *encoded_png(pixels))
        return
    image.pixels.foreach_set(np.ascontiguousarray(pixels[::-1], np.float32).ravel())
    image.update()
    if pack:
        image.pack()
        _count_version(image)


def set_image_png(image: bpy.types.Image, png: bytes, eight_bits: np.ndarray) -> None:
    """Make a PNG (encoded_png's: its bytes and 8-bit BGR(A) pixels) an image's packed pixels,
    packed as it is instead of Blender encoding the image again (about a second for a floor);
    the image then holds the PNG's 8-bit pixels. A float image takes them as floats."""
    header = _png_header(image)
    _check_size(image, (*eight_bits.shape[:2], 4), header)
    if _holds_floats(image, header):
        image.pixels.foreach_set(floats_of_eight_bits(eight_bits)[::-1].ravel())
        image.update()
        image.pack()
    else:
        _pack_png(image, png)
    _count_version(image)


def _check_size(image: bpy.types.Image, shape: tuple[int, ...], header: bytes | None
                ) -> None:
    """A RoomReconError unless new (H, W, 4) pixels of this shape fit the image."""
    width, height = image_size(image, header)
    if tuple(shape) != (height, width, 4):
        raise RoomReconError(f"image {image.name!r} is {width}x{height} RGBA but the new "
                             f"pixels are {tuple(shape)}")


def _count_version(image: bpy.types.Image) -> None:
    """A new packed version of the image's pixels (undo compares it, reload_undone_images)."""
    version = int(image.get("rr_pixels_version", 0)) + 1
    image["rr_pixels_version"] = version
    _buffer_versions[image.name] = version


def _pack_png(image: bpy.types.Image, png: bytes) -> None:
    """Make `png` the image's packed file and its pixels: read from a scratch copy and packed
    from it, the image holds exactly the PNG's pixels and is not dirty, so export copies the
    PNG's bytes instead of encoding it again. (Packing bytes directly leaves the old buffer,
    and reloading that warns of a missing source file.)"""
    with _scratch_file(png) as path:
        if image.packed_file is not None:
            image.unpack(method="REMOVE")
        kept = image.filepath_raw
        image.source, image.filepath_raw = "FILE", str(path)
        image.reload()
        image.pack()
        image.filepath_raw = kept
    _remember_header(image, png)


def packed_png_image(name: str, png: bytes) -> bpy.types.Image:
    """A new Blender image `name` holding a PNG's pixels, packed as those very bytes (like
    _pack_png), so the image is not dirty and saving or exporting copies the bytes instead of
    encoding them again (Blender's own packing encodes at its slow default)."""
    with _scratch_file(png) as path:
        image = bpy.data.images.load(str(path), check_existing=False)
        image.pack()
    _remember_header(image, png)
    image.filepath_raw = f"//{name}"
    image.name = name
    return image


@contextmanager
def _scratch_file(png: bytes) -> Iterator[Path]:
    """A PNG's bytes in a temporary file, for Blender to read and pack."""
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "image.png"
        path.write_bytes(png)
        yield path


def eight_bit_png(pixels: np.ndarray) -> bytes:
    """The PNG of (H, W, 4) RGBA or (H, W, 3) RGB 0..1 pixels rounded to 8 bits (core's
    fast encoder). Any thread: zlib compresses without the GIL, so several images encode
    side by side."""
    return png_bytes(eight_bit(pixels))


def encoded_png(pixels: np.ndarray, alpha: np.ndarray | None = None
                ) -> tuple[bytes, np.ndarray]:
    """The PNG of (H, W, 4) RGBA or (H, W, 3) RGB 0..1 pixels (with `alpha`, (H, W), as the
    RGB's fourth channel), and its 8-bit pixels as `cv2.imdecode` would give them back
    (BGR(A)), for `remember_decoded`. An opaque image is written as RGB: a quarter less to
    encode and to store, and Blender reads it as RGBA with alpha 1. Any thread."""
    import cv2

    if alpha is not None and pixels.shape[2] != 3:
        raise ValueError(f"a separate alpha goes with RGB pixels, not {pixels.shape}")
    if alpha is None:
        rgb8 = eight_bit(pixels)
    else:
        rgb8 = np.empty((*pixels.shape[:2], 4), np.uint8)
        cv2.mixChannels([eight_bit(pixels), eight_bit(alpha)], [rgb8], [0, 0, 1, 1, 2, 2, 3, 3])
    if rgb8.shape[2] == 4 and rgb8[..., 3].min() == 255:
        rgb8 = cv2.cvtColor(rgb8, cv2.COLOR_RGBA2RGB)
    opencv_order = cv2.COLOR_RGBA2BGRA if rgb8.shape[2] == 4 else cv2.COLOR_RGB2BGR
    return png_bytes(rgb8), cv2.cvtColor(rgb8, opencv_order)


def remember_decoded(kind: str, pngs: list[bytes], decoded: list[np.ndarray]) -> None:
    """Keep the pixels (BGR(A), as `cv2.imdecode` gives them) of PNGs just packed, in place of
    those of the same `kind` remembered before ("atlases", "plane images"), so that the next
    step to read them (Plane2Image the atlases texturing made, post-texturing the plane
    images) need not decode them again."""
    _DECODED[kind] = {_digest(png): pixels for png, pixels in zip(pngs, decoded)}


def remember_plane_images(encoded: dict[str, tuple[bytes, np.ndarray]]) -> None:
    """remember_decoded for plane images (by Blender image name: the PNG just packed and its
    8-bit pixels), each in place of its own image's earlier ones only, so that inpainting one
    plane keeps the other planes' remembered."""
    for name, (png, pixels) in encoded.items():
        remember_decoded(name, [png], [pixels])


def forget_packed() -> None:
    """Forget the remembered pixels and packed headers (a file was loaded: they belong to the
    old one, and its packed files' addresses may be reused)."""
    _DECODED.clear()
    _PACKED_HEADERS.clear()


def remembered_pixels(png: bytes) -> np.ndarray | None:
    """The pixels `remember_decoded` keeps for this very PNG, or None."""
    digest = _digest(png)
    return next((kept[digest] for kept in _DECODED.values() if digest in kept), None)


def image_size(image: bpy.types.Image, header: bytes | None = None) -> tuple[int, int]:
    """An image's (width, height); for a packed PNG that is not dirty, from the PNG's header
    (`_png_header`, read here unless given), since asking Blender makes it decode the whole
    image (0.3 s for a 4096 x 4096 atlas)."""
    header = header or _png_header(image)
    if header is not None:
        return (int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big"))
    return tuple(image.size)


def _holds_floats(image: bpy.types.Image, header: bytes | None) -> bool:
    """Whether Blender holds the image as floats (16-bit and float files); for a clean packed
    PNG from its `_png_header`'s bit depth, without decoding the image (0.14 s for a wall)."""
    return header[24] > 8 if header is not None else image.is_float


def _png_header(image: bpy.types.Image) -> bytes | None:
    """The signature and IHDR chunk (25 bytes) of a packed PNG that is not dirty, else None.
    Blender copies the whole packed file to give any of it (0.04 s for a wall's 12 MB), so a
    packed file's header is kept by its address and checked against its size."""
    packed = image.packed_file
    if packed is None or image.is_dirty:
        return None
    key, size = packed.as_pointer(), packed.size
    known = _PACKED_HEADERS.get(key)
    if known is None or known[0] != size:
        known = _PACKED_HEADERS[key] = (size, packed.data[:25])
    header = known[1]
    return header if header[:8] == PNG_SIGNATURE and header[12:16] == b"IHDR" else None


def _remember_header(image: bpy.types.Image, png: bytes) -> None:
    """Note the header of the PNG just packed into `image` (see _png_header)."""
    _PACKED_HEADERS[image.packed_file.as_pointer()] = (len(png), png[:25])


#: Packed files' (size, first 25 bytes) by their address.
_PACKED_HEADERS: dict[int, tuple[int, bytes]] = {}


def _digest(data: bytes) -> bytes:
    return hashlib.blake2b(data, digest_size=16).digest()


#: Per kind, the decoded pixels of the PNGs `remember_decoded` was last given, by their bytes'
#: digest.
_DECODED: dict[str, dict[bytes, np.ndarray]] = {}


def eight_bit(pixels: np.ndarray) -> np.ndarray:
    """0..1 pixels as 8-bit values, rounded and clamped, with OpenCV (eight times faster
    than numpy's round on a floor's 20 million values)."""
    import cv2

    pixels = np.ascontiguousarray(pixels, np.float32)
    channels = pixels.shape[2] if pixels.ndim == 3 else 1
    return cv2.multiply(pixels, (255.0,) * channels, dtype=cv2.CV_8U)


@bpy.app.handlers.persistent
def reload_undone_images(*args) -> None:
    """After an undo or redo, reload the images whose packed pixels it changed.

    Blender's undo restores an image's packed file but keeps the pixel buffer in memory, so
    without this an undone edit would still show.
    """
    for image in bpy.data.images:
        version = image.get("rr_pixels_version")
        if version is not None and _buffer_versions.get(image.name, version) != version:
            image.reload()
            _buffer_versions[image.name] = version


def new_plane_image(plane: str, pixels: np.ndarray,
                    pixels_per_metre: float = PIXELS_PER_METRE) -> bpy.types.Image:
    """The plane's image holding `pixels` (H, W, 4), with its properties. An existing image
    of that name is replaced everywhere it is used, so the materials of reverted planes
    show the new one."""
    height, width = pixels.shape[:2]
    image = bpy.data.images.new(plane_image_name(plane), width, height, alpha=True)
    _install_plane_image(plane, image, pixels_per_metre)
    set_image_pixels(image, pixels)
    return image


def plane_image_from_file(plane: str, path: Path,
                          pixels_per_metre: float = PIXELS_PER_METRE) -> bpy.types.Image:
    """The plane's image read from an 8-bit PNG and packed as it is (no re-encoding), with
    its properties; it replaces an existing image of that name everywhere it is used."""
    image = bpy.data.images.load(str(path), check_existing=False)
    image.pack()
    image.filepath_raw = f"//{plane}.png"
    return _install_plane_image(plane, image, pixels_per_metre)


def _install_plane_image(plane: str, image: bpy.types.Image,
                         pixels_per_metre: float) -> bpy.types.Image:
    """Give `image` the plane image's name and properties, in place of an earlier one."""
    name = plane_image_name(plane)
    existing = bpy.data.images.get(name)
    if existing is not None and existing != image:
        existing.user_remap(image)
        bpy.data.images.remove(existing)
    image.name = name
    image.alpha_mode = "STRAIGHT"
    image["rr_plane"] = plane
    image["rr_pixels_per_metre"] = float(pixels_per_metre)
    return image


def read_image_file(path: str | Path) -> np.ndarray:
    """Any image file Blender reads, as (H, W, 4) float32 sRGB values, top row first.

    Blender holds 16-bit and float files (EXR, 16-bit PNG) scene-linear: they are encoded
    to sRGB like the 8-bit plane images.
    """
    path = Path(path)
    if not path.is_file():
        raise ScanFormatError(path, "image file is missing")
    try:
        image = bpy.data.images.load(str(path), check_existing=False)
    except RuntimeError as error:
        raise ScanFormatError(path, f"not an image Blender can read ({error})") from None
    try:
        if image.size[0] == 0 or image.size[1] == 0:
            raise ScanFormatError(path, "not an image Blender can read")
        pixels = image_pixels(image)
        if image.is_float and not image.colorspace_settings.is_data:
            pixels[..., :3] = srgb_from_linear(pixels[..., :3])
        return pixels
    finally:
        bpy.data.images.remove(image)
