"""What every plane looks like: albedo times lighting, with and without furniture.

The ground truth of a plane is its appearance with the furniture removed (no furniture and
no furniture shadows), seen orthographically in the Plane2Image convention. The rendered
scene uses the same appearance with the furniture's shadows baked in, so that frames and
ground truth differ only where furniture hides or darkens a plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.lazy_import import lazy_module
from ..plane_frames import PlaneFrame
from .geometry import RoomGeometry, hit_box
from .room import Room
from .textures import evaluate

cv2 = lazy_module("cv2", "opencv-python-headless")

#: Lighting is smooth but for shadows: compute it on a grid this many times coarser.
LIGHTING_STEP = 8
#: A texel counts as shadowed by furniture when furniture darkens it by this much.
SHADOW_THRESHOLD = 0.02
#: Share of a lamp's output that goes up (to the ceiling); the rest falls off downwards.
UPWARD_EMISSION = 0.1
MIN_LIGHT_DISTANCE = 0.3
#: Furniture hides a plane where it stands within this distance in front of it (m).
HIDING_DISTANCE = 0.5


@dataclass
class PlaneAppearance:
    """One plane's images at the ground-truth resolution (rows, columns)."""

    frame: PlaneFrame
    albedo: np.ndarray
    lighting_empty: np.ndarray
    lighting_furnished: np.ndarray
    inside: np.ndarray
    hidden: np.ndarray

    @property
    def ground_truth(self) -> np.ndarray:
        """RGB of the plane with the furniture removed."""
        return np.clip(self.albedo * self.lighting_empty[..., None], 0.0, 1.0)

    @property
    def rendered(self) -> np.ndarray:
        """RGB of the plane as the scene shows it, furniture shadows included."""
        return np.clip(self.albedo * self.lighting_furnished[..., None], 0.0, 1.0)

    @property
    def shadow(self) -> np.ndarray:
        """Texels that furniture darkens."""
        return self.lighting_empty - self.lighting_furnished > SHADOW_THRESHOLD


def plane_albedo(room: Room, frame: PlaneFrame, points: np.ndarray) -> np.ndarray:
    """Albedo of a plane at its texel points: its texture with pictures, doors and windows."""
    s = (points - frame.center) @ frame.right + frame.width / 2
    t = (points - frame.center) @ frame.up + frame.height / 2
    albedo = evaluate(room.texture_for(frame.name), s, t, (frame.width, frame.height),
                      room.source_dir)
    if frame.name.startswith("wall_"):
        index = int(frame.name.split("_")[1])
        for item in (i for i in room.items if i.wall == index):
            z = t - (room.floor_height - (frame.center[2] - frame.height / 2)) - item.z
            where = (s >= item.u) & (s < item.u + item.width) & (z >= 0) & (z < item.height)
            if np.any(where):
                albedo[where] = evaluate(item.texture, s[where] - item.u, z[where],
                                         (item.width, item.height), room.source_dir)
    return albedo


def emission_lobe(directions: np.ndarray) -> np.ndarray:
    """A ceiling lamp's output towards unit `directions`: mostly downwards, a little upwards."""
    return UPWARD_EMISSION + (1.0 - UPWARD_EMISSION) * np.clip(-directions[:, 2], 0.0, None)


def irradiance(geometry: RoomGeometry, points: np.ndarray, normal: np.ndarray,
               furniture: bool) -> np.ndarray:
    """Ambient plus point-light irradiance at points (N, 3), shadows from the room's
    surfaces and, with `furniture`, from the furniture."""
    room = geometry.room
    total = np.full(len(points), room.ambient)
    start = points + normal * 1e-4
    for light in room.lights:
        to_light = light.position - start
        distance = np.linalg.norm(to_light, axis=1)
        direction = to_light / distance[:, None]
        cosine = np.clip(direction @ normal, 0.0, None)
        t, _ = geometry.cast(start, direction, planes=True, boxes=furniture)
        lit = t >= distance - 1e-6
        total += (light.intensity * emission_lobe(-direction) * cosine
                  / np.maximum(distance, MIN_LIGHT_DISTANCE) ** 2 * lit)
    return total


def outline_mask(geometry: RoomGeometry, frame: PlaneFrame, pixels_per_metre: float) -> np.ndarray:
    """Pixels of a floor or ceiling image inside the room's outline (rasterised)."""
    width, height = frame.image_size(pixels_per_metre)
    height_z = frame.center[2]
    corners = np.c_[geometry.outline, np.full(len(geometry.outline), height_z)]
    columns, rows = frame.world_to_pixel(corners, pixels_per_metre)
    shift = 8
    polygon = np.round(np.c_[columns, rows] * (1 << shift)).astype(np.int32)
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [polygon], 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


def hidden_by_furniture(geometry: RoomGeometry, frame: PlaneFrame, points: np.ndarray,
                        pixels_per_metre: float) -> np.ndarray:
    """Texels behind furniture that stands within HIDING_DISTANCE in front of the plane.

    Each box is cast against only the texels under its footprint on the plane.
    """
    hidden = np.zeros(points.shape[:2], dtype=bool)
    for box in geometry.boxes:
        corners = box.corners()
        distances = (corners - frame.center) @ frame.normal
        if distances.min() > HIDING_DISTANCE or distances.max() < 0:
            continue
        columns, rows = frame.world_to_pixel(corners, pixels_per_metre)
        c0, c1 = (np.clip([np.floor(columns.min()), np.ceil(columns.max()) + 1], 0,
                          points.shape[1]).astype(int))
        r0, r1 = (np.clip([np.floor(rows.min()), np.ceil(rows.max()) + 1], 0,
                          points.shape[0]).astype(int))
        if c1 <= c0 or r1 <= r0:
            continue
        window = points[r0:r1, c0:c1].reshape(-1, 3) + frame.normal * 1e-4
        t = hit_box(box, window, np.broadcast_to(frame.normal, window.shape))
        hidden[r0:r1, c0:c1] |= (t <= HIDING_DISTANCE).reshape(r1 - r0, c1 - c0)
    return hidden


def _coarse_lighting(geometry: RoomGeometry, frame: PlaneFrame, size: tuple[int, int],
                     pixels_per_metre: float, furniture: bool) -> np.ndarray:
    width, height = size
    rows, columns = np.mgrid[0:height:LIGHTING_STEP, 0:width:LIGHTING_STEP]
    points = frame.pixel_to_world(columns + (LIGHTING_STEP - 1) / 2,
                                  rows + (LIGHTING_STEP - 1) / 2, pixels_per_metre)
    coarse = irradiance(geometry, points.reshape(-1, 3), frame.normal, furniture)
    coarse = coarse.reshape(rows.shape).astype(np.float32)
    return cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR)


def plane_appearance(geometry: RoomGeometry, frame: PlaneFrame,
                     pixels_per_metre: float) -> PlaneAppearance:
    """Albedo, both lightings and the masks of one plane at `pixels_per_metre`."""
    size = frame.image_size(pixels_per_metre)
    points = frame.pixel_grid(pixels_per_metre)
    flat = points.reshape(-1, 3)
    albedo = plane_albedo(geometry.room, frame, flat).reshape(*points.shape[:2], 3)
    if frame.name in ("floor", "ceiling"):
        inside = outline_mask(geometry, frame, pixels_per_metre)
    else:
        inside = np.ones(points.shape[:2], dtype=bool)
    hidden = hidden_by_furniture(geometry, frame, points, pixels_per_metre) & inside
    return PlaneAppearance(frame, albedo, _coarse_lighting(geometry, frame, size,
                                                           pixels_per_metre, False),
                           _coarse_lighting(geometry, frame, size, pixels_per_metre, True),
                           inside, hidden)
