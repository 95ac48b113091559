"""Post-texturing on Blender's plane images: ImageMode (replace, inpaint, reload after an
external edit) and SampleMode (tile a sample over a plane, with a cheap live preview).

Operators and batch call these; the image processing itself is in core.post_texturing. Each
step computes the new pixels first and writes them last, so a failure changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..core.errors import RoomReconError
from ..core.pipeline.parallel import parallel_map
from ..core.pipeline.progress import Progress, no_progress
from ..core.post_texturing.inpainting import inpainted_alpha, inpainted_colour
from ..core.post_texturing.sample_mode import SampleSettings, cut_sample, fit_image, tile_sample
from .datablocks import undone_on_error
from .plane_images import (HeldPixels, encoded_png, find_plane_image, floats_of_eight_bits,
                           held_pixels, image_pixels, plane_image_name, plane_images,
                           plane_pixels_per_metre, read_image_file, remember_plane_images,
                           set_image_pixels, set_image_png)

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


def inpaint_plane_image(image: bpy.types.Image, method: str = "exemplar",
                        model_path: str | None = None, radius: float = 3.0) -> int:
    """Fill a plane image's untextured pixels; returns how many were filled."""
    plane = PendingPlane(held_pixels(image), plane_pixels_per_metre(image))
    filled = inpainted_plane(plane, method, model_path, radius)
    write_inpainted({image.name: filled})
    return filled.filled_px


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


def post_texture_planes(inpaint_method: str | None = "exemplar", model_path: str | None = None,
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
        done.update(notes | inpainted_notes(filled, inpaint_method))
    return done


@dataclass(frozen=True)
class PendingPlane:
    """A plane image's pixels to inpaint, as read on the main thread, and its resolution."""

    held: HeldPixels
    pixels_per_metre: float

    @property
    def pixels(self) -> np.ndarray:
        """The (H, W, 4) float32 pixels (converted on each call)."""
        return self.held.pixels()


@dataclass(frozen=True)
class InpaintedPlane:
    """A plane image inpainted: how many pixels were filled, what the method found, and the
    result as the PNG to pack and its 8-bit values (BGR, or BGRA while some pixels stay
    untextured), encoded in the worker."""

    filled_px: int
    details: dict
    png: bytes
    eight_bits: np.ndarray

    @property
    def pixels(self) -> np.ndarray:
        """The (H, W, 4) float32 pixels the image holds once written (converted on each call)."""
        return floats_of_eight_bits(self.eight_bits)


def planes_to_inpaint() -> tuple[dict[str, PendingPlane], dict[str, str]]:
    """Every plane image with untextured pixels and texture to fill them from, by name
    (main thread); and a note for each plane with no texture at all."""
    pending, notes = {}, {}
    for image in plane_images():
        held = held_pixels(image)
        holes = held.untextured()
        if holes.all():
            notes[image.name] = "no texture to inpaint from: give it a sample (SampleMode)"
        elif holes.any():
            pending[image.name] = PendingPlane(held, plane_pixels_per_metre(image))
    return pending, notes


def inpaint_planes(pending: dict[str, PendingPlane], method: str, model_path: str | None,
                   radius: float, progress: Progress = no_progress
                   ) -> dict[str, InpaintedPlane]:
    """The pending planes with their holes filled (no bpy calls: any thread)."""
    progress(0.0, f"Inpainting {len(pending)} plane images")

    def done(count: int, name: str) -> None:
        progress(count / max(1, len(pending)), f"Inpainted {name}")

    names = list(pending)
    filled = parallel_map(lambda name: inpainted_plane(pending[name], method, model_path,
                                                       radius), names, done)
    return dict(zip(names, filled))


def inpainted_plane(plane: PendingPlane, method: str, model_path: str | None, radius: float
                    ) -> InpaintedPlane:
    """One plane's holes filled and encoded as the PNG to pack (no bpy calls: any thread)."""
    pixels, fill = plane.held.pixels(), plane.held.untextured()
    colour, details = inpainted_colour(pixels, fill, method, model_path, radius,
                                       plane.pixels_per_metre)
    return InpaintedPlane(int(fill.sum()), details,
                          *encoded_png(colour, inpainted_alpha(pixels, fill)))


def write_inpainted(filled: dict[str, InpaintedPlane]) -> None:
    """Store inpainted pixels in their plane images, all of them or (on failure) none, with
    the tile the exemplar method found (shown in SampleMode). The planes' PNGs were encoded
    by the workers, so packing them costs no encoding on the main thread."""
    with undone_on_error():
        for name, plane in filled.items():
            set_image_png(bpy.data.images[name], plane.png, plane.eight_bits)
            _keep_estimate(bpy.data.images[name], plane.details)
    remember_plane_images({name: (plane.png, plane.eight_bits) for name, plane in filled.items()})


def inpainted_notes(filled: dict[str, InpaintedPlane], method: str) -> dict[str, str]:
    """What inpainting did to each plane, for the report."""
    return {name: f"{plane.filled_px} pixels inpainted ({method}{_pattern_note(plane.details)})"
            for name, plane in filled.items()}


def estimated_tile(image: bpy.types.Image) -> dict | None:
    """The repeating tile the exemplar method found in a plane image, if it found one:
    width_m, height_m and angle_deg, as SampleMode takes them."""
    if "rr_tile_width_m" not in image:
        return None
    return {key: float(image[f"rr_tile_{key}"]) for key in ("width_m", "height_m", "angle_deg")}


def _keep_estimate(image: bpy.types.Image, details: dict) -> None:
    """Record the lattice an exemplar fill found on the image (its custom properties)."""
    for key in ("width_m", "height_m", "angle_deg"):
        if details.get("pattern") == "periodic":
            image[f"rr_tile_{key}"] = details[key]
        elif f"rr_tile_{key}" in image:
            del image[f"rr_tile_{key}"]


def _pattern_note(details: dict) -> str:
    if details.get("pattern") == "periodic":
        return (f": repeats every {details['width_m']:.3f} x {details['height_m']:.3f} m at "
                f"{details['angle_deg']:.1f} deg")
    if details.get("pattern") == "aperiodic":
        return ": no period, copied along its most self-similar shifts"
    return ""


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
