"""Post-texturing on Blender's plane images: ImageMode (replace, inpaint, reload after an
external edit) and SampleMode (tile a sample over a plane, with a cheap live preview).

Operators and batch call these; the image processing itself is in core.post_texturing. Each
step computes the new pixels first and writes them last, so a failure changes nothing.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core.errors import RoomReconError
from ..core.pipeline.progress import Progress, no_progress
from ..core.post_texturing.inpainting import inpaint, untextured_mask
from ..core.post_texturing.sample_mode import SampleSettings, cut_sample, fit_image, tile_sample
from .datablocks import undone_on_error
from .plane_images import (find_plane_image, image_pixels, plane_image_name, plane_images,
                           plane_pixels_per_metre, read_image_file, set_image_pixels)

SAMPLE_IMAGE_PREFIX = "RR sample "
#: The live preview tiles at most this many pixels, then scales up to the image.
PREVIEW_PIXELS = 250_000


def replace_plane_image(image: bpy.types.Image, path: str | Path) -> None:
    """Replace a plane image's pixels with an image file's, resampled to the plane's size.

    The file's alpha is kept, so a transparent region stays untextured (to inpaint).
    """
    columns, rows = image.size
    set_image_pixels(image, fit_image(read_image_file(path), columns, rows))


def reload_plane_image(image: bpy.types.Image) -> None:
    """Read a plane image back from its file on disk, after editing it in another program."""
    path = Path(bpy.path.abspath(image.filepath_raw)) if image.filepath_raw else None
    if path is None or not path.is_file():
        raise RoomReconError(f"{image.name!r} has no file on disk to reload from: save it "
                             "(Image > Save As), edit that file, then reload")
    replace_plane_image(image, path)


def inpaint_plane_image(image: bpy.types.Image, method: str = "telea",
                        model_path: str | None = None, radius: float = 3.0) -> int:
    """Fill a plane image's untextured pixels; returns how many were filled."""
    pixels = image_pixels(image)
    filled = int(untextured_mask(pixels).sum())
    set_image_pixels(image, inpaint(pixels, method=method, model_path=model_path, radius=radius))
    return filled


def sample_from_plane(image: bpy.types.Image, left_m: float, top_m: float, width_m: float,
                      height_m: float) -> np.ndarray:
    """A rectangle (metres from the top-left corner) cut out of a plane image."""
    return cut_sample(image_pixels(image), left_m, top_m, width_m, height_m,
                      plane_pixels_per_metre(image))


def apply_sample(image: bpy.types.Image, sample: np.ndarray, settings: SampleSettings) -> None:
    """Tile a sample over a plane image at full resolution, and keep the sample beside it
    (image `RR sample <plane>`) for the live preview."""
    tiled = _opaque(tile_sample(sample, tuple(image.size), settings,
                                plane_pixels_per_metre(image)))
    kept = _sample_image(image, sample.shape[1], sample.shape[0])
    set_image_pixels(kept, _opaque(sample))
    set_image_pixels(image, tiled)


def preview_sample(image: bpy.types.Image, settings: SampleSettings) -> bool:
    """Re-tile the plane's kept sample at preview resolution; False when it has none."""
    kept = kept_sample(image)
    if kept is None:
        return False
    columns, rows = image.size
    scale = min(1.0, np.sqrt(PREVIEW_PIXELS / (columns * rows)))
    small_size = (max(1, round(columns * scale)), max(1, round(rows * scale)))
    small = tile_sample(image_pixels(kept), small_size, settings,
                        plane_pixels_per_metre(image) * scale)
    row_index = (np.arange(rows) * small.shape[0]) // rows
    column_index = (np.arange(columns) * small.shape[1]) // columns
    set_image_pixels(image, _opaque(small[row_index[:, None], column_index[None, :]]),
                     pack=False)
    return True


def kept_sample(image: bpy.types.Image) -> bpy.types.Image | None:
    """The sample SampleMode last tiled over this plane image, if any."""
    return bpy.data.images.get(SAMPLE_IMAGE_PREFIX + _plane_name(image))


def post_texture_planes(inpaint_method: str | None = "telea", model_path: str | None = None,
                        radius: float = 3.0, samples: dict[str, str | Path] | None = None,
                        sample_settings: SampleSettings = SampleSettings()) -> dict[str, str]:
    """Batch post-texturing: tile each sample file over its plane (by PlaneFrame name, e.g.
    floor, ceiling), then inpaint every plane image's remaining untextured pixels. A plane
    no photo textured at all is left as it is and said so."""
    done = {}
    for plane, path in (samples or {}).items():
        image = find_plane_image(plane_image_name(plane))
        apply_sample(image, read_image_file(path), sample_settings)
        done[image.name] = f"tiled with {Path(path).name}"
    if inpaint_method:
        pending, notes = planes_to_inpaint()
        filled = inpaint_planes(pending, inpaint_method, model_path, radius)
        write_inpainted(filled)
        done.update(notes | inpainted_notes(pending, inpaint_method))
    return done


def planes_to_inpaint() -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Every plane image with untextured pixels and texture to fill them from, by name, as
    (H, W, 4) pixels (main thread); and a note for each plane with no texture at all."""
    pending, notes = {}, {}
    for image in plane_images():
        pixels = image_pixels(image)
        holes = untextured_mask(pixels)
        if holes.all():
            notes[image.name] = "no texture to inpaint from: give it a sample (SampleMode)"
        elif holes.any():
            pending[image.name] = pixels
    return pending, notes


def inpaint_planes(pending: dict[str, np.ndarray], method: str, model_path: str | None,
                   radius: float, progress: Progress = no_progress) -> dict[str, np.ndarray]:
    """The pending planes' pixels with their holes filled (no bpy calls: any thread)."""
    filled = {}
    for number, (name, pixels) in enumerate(pending.items()):
        progress(number / max(1, len(pending)), f"Inpainting {name}")
        filled[name] = inpaint(pixels, method=method, model_path=model_path, radius=radius)
    return filled


def write_inpainted(filled: dict[str, np.ndarray]) -> None:
    """Store inpainted pixels in their plane images, all of them or (on failure) none."""
    with undone_on_error():
        for name, pixels in filled.items():
            set_image_pixels(bpy.data.images[name], pixels)


def inpainted_notes(pending: dict[str, np.ndarray], method: str) -> dict[str, str]:
    """What inpainting did to each pending plane, for the report."""
    return {name: f"{int(untextured_mask(pixels).sum())} pixels inpainted ({method})"
            for name, pixels in pending.items()}


def _sample_image(image: bpy.types.Image, width: int, height: int) -> bpy.types.Image:
    """The (new, or resized) image that keeps the sample of a plane."""
    name = SAMPLE_IMAGE_PREFIX + _plane_name(image)
    kept = bpy.data.images.get(name)
    if kept is None:
        kept = bpy.data.images.new(name, width, height, alpha=True)
    elif tuple(kept.size) != (width, height):
        kept.scale(width, height)
    return kept


def _plane_name(image: bpy.types.Image) -> str:
    return str(image.get("rr_plane", image.name))


def _opaque(pixels: np.ndarray) -> np.ndarray:
    """RGBA pixels with alpha 1: a tiled plane is textured everywhere."""
    rgba = np.ones((*pixels.shape[:2], 4), np.float32)
    rgba[..., :3] = pixels[..., :3] if pixels.shape[2] >= 3 else pixels[..., :1]
    return rgba
