"""Photos without depth checked against the scan's colours, with exact answers: a surface only
the photo saw loses the photo, an exposure difference does not."""

from __future__ import annotations

import cv2
import numpy as np

from roomrecon_addon.core.scan import Frame
from roomrecon_addon.core.simulation.trajectory import looking_at
from roomrecon_addon.core.texturing.scan_consistency import scan_consistent
from roomrecon_addon.core.texturing.views import ViewSettings, read_rgb8, view_candidates
from test_texturing_views import K, wall

PLASTER = (0.75, 0.68, 0.60)
WOOD = (0.35, 0.22, 0.12)


def coloured_frame(tmp_path, name: str, eye, colour, wood_left: bool = False) -> Frame:
    """A frame looking at the wall x = 0 from `eye`, its image one colour (RGB 0..1), a band
    left of its centre wood when asked (a table top only this view saw)."""
    image = np.empty((K.height, K.width, 3), np.float32)
    image[:] = colour
    if wood_left:
        image[:, int(0.3 * K.width):int(0.45 * K.width)] = WOOD
    path = tmp_path / f"{name}.png"
    cv2.imwrite(str(path), np.round(image[..., ::-1] * 255).astype(np.uint8))
    return Frame(name, path, K, looking_at(np.array(eye, float), np.array([0.0, 1.0, 1.0])), 0.0)


def test_faces_only_the_photo_sees_something_in_front_of_lose_the_photo(tmp_path):
    mesh = wall()
    settings = ViewSettings(max_angle_deg=75.0)
    brighter = tuple(1.2 * c for c in PLASTER)  # the photo's exposure: not a reason to drop
    photo = coloured_frame(tmp_path, "photo", (3.0, 1.0, 1.0), brighter, wood_left=True)
    scan = [coloured_frame(tmp_path, f"scan_{i}", (2.5, y, 1.0), PLASTER)
            for i, y in enumerate((0.9, 1.1))]
    candidates = view_candidates(mesh, [photo], None, settings)
    kept = scan_consistent(mesh, candidates, np.array([True]), scan,
                           [read_rgb8(frame) for frame in scan], None, settings)
    dropped = set(candidates.faces.tolist()) - set(kept.faces.tolist())
    blue = candidates.colours[:, 2]
    wood, touched = set(candidates.faces[blue < 0.2].tolist()), \
        set(candidates.faces[blue < 0.65].tolist())  # plaster at 1.2 x is 0.72
    assert wood and wood <= dropped <= touched
    assert set(kept.faces.tolist()) == set(candidates.faces.tolist()) - dropped
    unchecked = scan_consistent(mesh, candidates, np.array([False]), scan,
                                [read_rgb8(frame) for frame in scan], None, settings)
    assert len(unchecked.faces) == len(candidates.faces)


def _wall_y_of_columns(frame: Frame) -> np.ndarray:
    """The wall coordinate y that each image column of a frame facing the wall x = 0 sees."""
    from roomrecon_addon.core.camera import world_rays

    pixels = np.stack([np.arange(K.width), np.full(K.width, K.cy)], axis=-1).astype(float)
    rays = world_rays(K, frame.camera_to_world, pixels)
    distance = -frame.camera_center[0] / rays[:, 0]
    return frame.camera_center[1] + distance * rays[:, 1]


def test_faces_beside_what_only_the_photo_saw_go_with_it_within_two_rings(tmp_path):
    """Wood on the cells y 0.50-0.75 m; the cells beside it (0.75-1.00 m) and cells far away
    (1.50-1.75 m) 1.3 times darker than the scan's plaster (the edge of the table's shadow,
    say: less than the 1.6 that marks a face on its own). The cells beside the wood lose the
    photo with it; the far ones, alone, keep it."""
    mesh = wall()
    settings = ViewSettings(max_angle_deg=75.0)
    photo = coloured_frame(tmp_path, "photo", (3.0, 1.0, 1.0), PLASTER)
    y = _wall_y_of_columns(photo)
    image = np.empty((K.height, K.width, 3), np.float32)
    image[:] = PLASTER
    image[:, (y > 0.5) & (y < 0.75)] = WOOD
    image[:, ((y > 0.75) & (y < 1.0)) | ((y > 1.5) & (y < 1.75))] = np.array(PLASTER) / 1.3
    cv2.imwrite(str(photo.image_path), np.round(image[..., ::-1] * 255).astype(np.uint8))
    scan = [coloured_frame(tmp_path, f"scan_{i}", (2.5, y0, 1.0), PLASTER)
            for i, y0 in enumerate((0.9, 1.1))]
    candidates = view_candidates(mesh, [photo], None, settings)
    kept = scan_consistent(mesh, candidates, np.array([True]), scan,
                           [read_rgb8(frame) for frame in scan], None, settings)
    centre_y = mesh.face_centroids()[candidates.faces, 1]
    kept_faces = set(kept.faces.tolist())

    def kept_in(low: float, high: float) -> set[bool]:
        return {face in kept_faces for face in candidates.faces[(centre_y > low)
                                                                & (centre_y < high)].tolist()}

    assert kept_in(0.5, 0.75) == {False} and kept_in(0.75, 1.0) == {False}
    assert kept_in(1.5, 1.75) == {True} and kept_in(1.0, 1.5) == {True}
