"""Project plane images into a camera: what a view of the textured layout looks like.

For a pixel whose centre ray first meets a layout plane, the colour is that plane's image
sampled (bilinearly) where the ray meets it. Used to check the simulator against its ground
truth, and to evaluate textured layouts at held-out camera poses.
"""

from __future__ import annotations

import numpy as np

from ..plane_frames import PIXELS_PER_METRE, PlaneFrame
from ..scan import Intrinsics
from ..texturing.image_sampling import sample_bilinear
from .capture import pixel_rays
from .geometry import RoomGeometry


def reproject_planes(geometry: RoomGeometry, frames: list[PlaneFrame],
                     images: dict[str, np.ndarray], k: Intrinsics, pose: np.ndarray,
                     pixels_per_metre: float = PIXELS_PER_METRE
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The view (H, W, C) of the plane images, and the id of the plane each pixel sees.

    Pixels that see furniture, or nothing, get plane id -1 and colour 0.
    """
    rows, columns = np.mgrid[0:k.height, 0:k.width]
    origins, directions, _ = pixel_rays(k, pose, columns, rows)
    t, ids = geometry.cast(origins, directions)
    points = origins + directions * np.where(np.isfinite(t), t, 0.0)[:, None]
    channels = next(iter(images.values())).shape[2]
    view = np.zeros((k.height * k.width, channels), np.float32)
    plane_ids = np.where(ids < geometry.first_box_id, ids, -1)
    for index, name in enumerate(geometry.plane_names):
        where = plane_ids == index
        if not np.any(where) or name not in images:
            continue
        frame = next(f for f in frames if f.name == name)
        columns_f, rows_f = frame.world_to_pixel(points[where], pixels_per_metre)
        view[where] = sample_bilinear(images[name], columns_f, rows_f)
    return view.reshape(k.height, k.width, channels), plane_ids.reshape(k.height, k.width)
