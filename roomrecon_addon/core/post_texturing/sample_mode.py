"""SampleMode (paper appendix A.2): a sample image tiled over a plane image.

The four parameters: a sample covers `width_m` x `height_m` of the plane; consecutive samples
are `offset_m` apart (the gap between them shows `gap_colour`, like grout); the samples are
turned by `angle_deg` counter-clockwise as the plane image is shown, i.e. about the plane's
normal. At 0 degrees a sample's rows run along the image's right axis and its columns along
the image's up axis, which for the floor and the ceiling is -MBB_align and +MBB_align
(plane_frames). The lattice is centred on the plane: one sample's top-left corner is at the
plane's centre, so the tiling spins about the centre as the angle changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RoomReconError
from ..plane_frames import PIXELS_PER_METRE, PlaneFrame
from ..texturing.image_sampling import sample_bilinear


@dataclass(frozen=True)
class SampleSettings:
    """How a sample is laid over a plane: its size, the gap between copies and the turn."""

    width_m: float = 0.5
    height_m: float = 0.5
    offset_m: float = 0.0
    angle_deg: float = 0.0
    gap_colour: tuple[float, float, float] = (0.5, 0.5, 0.5)

    def check(self) -> None:
        """Raise RoomReconError on sizes that cannot tile."""
        if not (self.width_m > 0 and self.height_m > 0):
            raise RoomReconError(f"a sample must have a positive size, got {self.width_m} x "
                                 f"{self.height_m} m")
        if self.offset_m < 0:
            raise RoomReconError(f"the sample offset must be zero or more, got {self.offset_m} m")


def tile_sample(sample: np.ndarray, plane: PlaneFrame | tuple[int, int],
                settings: SampleSettings = SampleSettings(),
                pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
    """The plane image (rows, columns, C) covered with copies of an (h, w, C) sample.

    `plane` is a PlaneFrame or the image's (columns, rows), as PlaneFrame.image_size gives.
    """
    settings.check()
    sample = _as_image(sample)
    columns, rows = plane.image_size(pixels_per_metre) if isinstance(plane, PlaneFrame) else plane
    tile = fit_image(sample, max(1, round(settings.width_m * pixels_per_metre)),
                     max(1, round(settings.height_m * pixels_per_metre)))
    along, across = _sample_coordinates(columns, rows, settings.angle_deg, pixels_per_metre)
    period_x = settings.width_m + settings.offset_m
    period_y = settings.height_m + settings.offset_m
    x, y = np.mod(along, period_x), np.mod(across, period_y)
    scale_x, scale_y = tile.shape[1] / settings.width_m, tile.shape[0] / settings.height_m
    image = sample_bilinear(tile, x * scale_x - 0.5, y * scale_y - 0.5,
                            wrap=settings.offset_m == 0)
    gap = (x >= settings.width_m) | (y >= settings.height_m)
    image[gap] = _gap_value(settings.gap_colour, tile.shape[2])
    return image


def _sample_coordinates(columns: int, rows: int, angle_deg: float, pixels_per_metre: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel centre in metres along the sample's rows and down its columns."""
    row_index, column_index = np.mgrid[0:rows, 0:columns].astype(np.float32)
    x = (column_index + 0.5 - columns / 2) / pixels_per_metre
    y = (row_index + 0.5 - rows / 2) / pixels_per_metre
    angle = np.radians(angle_deg)
    # A counter-clockwise turn on screen (image y points down) by `angle`.
    return x * np.cos(angle) - y * np.sin(angle), x * np.sin(angle) + y * np.cos(angle)


def fit_image(sample: np.ndarray, columns: int, rows: int) -> np.ndarray:
    """An (h, w, C) image resampled to rows x columns: box-averaged first when it is much
    larger, then bilinear (a sample to its size on the plane, or a replacement image)."""
    factor_y, factor_x = max(1, sample.shape[0] // rows), max(1, sample.shape[1] // columns)
    if factor_y > 1 or factor_x > 1:
        cropped = sample[:sample.shape[0] // factor_y * factor_y,
                         :sample.shape[1] // factor_x * factor_x]
        sample = cropped.reshape(cropped.shape[0] // factor_y, factor_y,
                                 cropped.shape[1] // factor_x, factor_x, -1).mean(axis=(1, 3))
    if sample.shape[:2] == (rows, columns):
        return sample.astype(np.float32)
    y = (np.arange(rows) + 0.5) * sample.shape[0] / rows - 0.5
    x = (np.arange(columns) + 0.5) * sample.shape[1] / columns - 0.5
    return sample_bilinear(sample, x[None, :], y[:, None])


def _gap_value(colour, channels: int) -> np.ndarray:
    """The gap colour with as many channels as the sample (opaque when it has alpha)."""
    value = np.ones(channels, np.float32)
    value[:min(3, channels)] = np.asarray(colour, np.float32)[:min(3, channels)]
    return value


def _as_image(sample: np.ndarray) -> np.ndarray:
    """A non-empty (h, w, C) float32 image."""
    sample = np.asarray(sample, np.float32)
    if sample.ndim == 2:
        sample = sample[..., None]
    if sample.ndim != 3 or sample.shape[0] == 0 or sample.shape[1] == 0:
        raise RoomReconError(f"a sample must be a non-empty (h, w, C) image, got {sample.shape}")
    return sample


def cut_sample(image: np.ndarray, left_m: float, top_m: float, width_m: float, height_m: float,
               pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
    """The pixels of a width x height m rectangle whose top-left corner is (left, top) metres
    from the image's top-left corner (a sample cut out of a plane image)."""
    first_column, first_row = round(left_m * pixels_per_metre), round(top_m * pixels_per_metre)
    last_column = round((left_m + width_m) * pixels_per_metre)
    last_row = round((top_m + height_m) * pixels_per_metre)
    rows, columns = image.shape[:2]
    if not (0 <= first_column < last_column <= columns and 0 <= first_row < last_row <= rows):
        raise RoomReconError(
            f"the sample rectangle {width_m:g} x {height_m:g} m at ({left_m:g}, {top_m:g}) m "
            f"is empty or leaves the {columns / pixels_per_metre:g} x "
            f"{rows / pixels_per_metre:g} m image")
    return np.array(image[first_row:last_row, first_column:last_column], np.float32)
