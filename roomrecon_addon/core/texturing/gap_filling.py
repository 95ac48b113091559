"""Scan frames where the photos miss (ours-*): faces that no photo sees are textured from the
sharp scan frames (C_sampled) that see them, and a photo wins wherever it sees a face.

The frames are chosen greedily by the uncovered area they add, by the candidate test without
its ray casts (projection, angle and the frame's depth map; the whole test, with the ray
casts and the colours, runs on the chosen ones only), so that pose refinement and visibility
run on a handful of frames rather than on all of C_sampled.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..pipeline.parallel import parallel_map
from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .views import (Candidates, FaceGeometry, RayBlocked, ViewSettings, read_rgb8,
                    seen_without_occlusion_test, view_candidates)

#: How often gap filling looks again for frames that see what is still uncovered.
GAP_FILL_ROUNDS = 3

#: Scan frames that fill gaps are decoded reduced (1/2, 1/4 or 1/8, as a JPEG decodes fast)
#: to no less than this width: a phone's 1920 px keyframes would multiply the atlas and the
#: seam leveling for texture that only fills what the photos miss.
FILL_MIN_WIDTH_PX = 480

#: Frames -> (the frames with refined poses, the report's pose change of each).
Register = Callable[[list[Frame]], tuple[list[Frame], list[dict]]]


@dataclass(frozen=True)
class GapFillSettings:
    """Which scan frames fill the photos' gaps, and how obliquely they may see a face."""

    #: Scan frames may texture a gap seen this obliquely (MVS-Texturing's 75 degrees): an
    #: oblique texture is better than none, and post-texturing may replace it.
    max_angle_deg: float = 75.0
    #: A frame is taken while it adds at least this share of the uncovered area...
    min_added_share: float = 0.002
    #: ...and at most this many frames are taken.
    max_frames: int = 40


def uncovered_faces(face_count: int, candidates: Candidates) -> np.ndarray:
    """(F,) True for faces that no candidate view sees."""
    covered = np.zeros(face_count, bool)
    covered[candidates.faces] = True
    return ~covered


class Sightings:
    """Per scan frame, the faces it likely sees (`seen_without_occlusion_test`), worked out
    once per frame for all of gap filling's rounds."""

    def __init__(self, mesh: TriangleMesh, settings: ViewSettings):
        self._geometry, self._settings = FaceGeometry.of(mesh), settings
        self._seen: dict[tuple[str, str, bytes], np.ndarray] = {}

    def of(self, frames: list[Frame]) -> np.ndarray:
        """(len(frames), F) True where a frame likely sees a face."""
        missing = [frame for frame in frames if frame.view_key() not in self._seen]
        found = parallel_map(lambda frame: seen_without_occlusion_test(
            self._geometry, frame, self._settings), missing)
        self._seen.update((frame.view_key(), seen) for frame, seen in zip(missing, found))
        return np.stack([self._seen[frame.view_key()] for frame in frames])


def _key(frame: Frame) -> str:
    """The image a frame shows: gap filling takes no image twice (a photo that is also a
    scan frame, or a frame already taken)."""
    return str(frame.image_path)


def gap_frames(mesh: TriangleMesh, uncovered: np.ndarray, frames: list[Frame],
               settings: GapFillSettings = GapFillSettings(), total_area: float | None = None,
               sightings: Sightings | None = None) -> tuple[list[int], np.ndarray]:
    """Indices of the frames that see most of the `uncovered` faces' area, chosen greedily
    (each adds the most not yet seen, down to `min_added_share` of `total_area`, by default
    the uncovered area), and the faces still uncovered after them."""
    faces = np.nonzero(uncovered)[0]
    if not len(faces) or not frames:
        return [], uncovered.copy()
    if sightings is None:
        sightings = Sightings(mesh, ViewSettings(max_angle_deg=settings.max_angle_deg))
    areas = mesh.face_areas()[faces]
    seen = sightings.of(frames)[:, faces]
    remaining, chosen = np.ones(len(faces), bool), []
    total = areas.sum() if total_area is None else total_area
    while len(chosen) < settings.max_frames:
        added = (seen & remaining) @ areas
        best = int(np.argmax(added))
        if added[best] < settings.min_added_share * total:
            break
        chosen.append(best)
        remaining &= ~seen[best]
    left = np.zeros_like(uncovered)
    left[faces[remaining]] = True
    return chosen, left


def with_gap_candidates(photo_candidates: Candidates, frame_candidates: Candidates,
                        photo_count: int) -> Candidates:
    """The photos' candidates and, for the faces no photo sees, the scan frames' (their
    views numbered after the photos'): a photo wins wherever it sees a face."""
    covered = ~uncovered_faces(max(photo_candidates.faces.max(initial=-1),
                                   frame_candidates.faces.max(initial=-1)) + 1,
                               photo_candidates)
    gaps = frame_candidates.subset(~covered[frame_candidates.faces])
    return Candidates(np.concatenate([photo_candidates.faces, gaps.faces]),
                      np.concatenate([photo_candidates.views, gaps.views + photo_count]),
                      np.concatenate([photo_candidates.quality, gaps.quality]),
                      np.concatenate([photo_candidates.colours, gaps.colours]))


@dataclass
class GapFill:
    """The scan frames that texture what the photos miss (pose-refined), their images, the
    candidates of photos and frames together, and the frames' pose changes."""

    frames: list[Frame]
    images: list[np.ndarray]
    candidates: Candidates
    pose_changes: list[dict]


def fill_gaps(mesh: TriangleMesh, photos: list[Frame], photo_candidates: Candidates,
              sampled: list[Frame], scan_frames: list[Frame], blocked: RayBlocked | None,
              view_settings: ViewSettings, register: Register | None = None) -> GapFill:
    """The scan frames that see the faces no photo sees (C_sampled first, then the rest of
    the scan), refined by `register` when given, and their candidates on those faces only
    (seen within the wider gap-filling angle). The frames are chosen by the candidate test
    without its ray casts; what the ray casts and the refined poses then leave uncovered is
    looked for again (GAP_FILL_ROUNDS in all)."""
    settings = GapFillSettings()
    wide = replace(view_settings, max_angle_deg=settings.max_angle_deg)
    sightings = Sightings(mesh, wide)
    uncovered = uncovered_faces(mesh.face_count, photo_candidates)
    total = float(mesh.face_areas()[uncovered].sum())
    frames, images, parts, changes = [], [], [], []
    for _ in range(GAP_FILL_ROUNDS):
        taken = {_key(frame) for frame in photos + frames}
        new = _pooled_gap_frames(mesh, taken, uncovered, total, (sampled, scan_frames),
                                 settings, sightings)
        if not new:
            break
        if register is not None:
            new, registered = register(new)
            changes += registered
        new, new_images = reduced_frames(new)
        found = view_candidates(mesh, new, blocked, wide, images=new_images)
        parts.append(Candidates(found.faces, found.views + len(frames), found.quality,
                                found.colours))
        uncovered &= uncovered_faces(mesh.face_count, found)
        frames, images = frames + new, images + new_images
    if not frames:
        return GapFill([], [], photo_candidates, [])
    frame_candidates = Candidates(*(np.concatenate([getattr(p, name) for p in parts])
                                    for name in ("faces", "views", "quality", "colours")))
    return GapFill(frames, images, with_gap_candidates(photo_candidates, frame_candidates,
                                                       len(photos)), changes)


def _pooled_gap_frames(mesh: TriangleMesh, taken: set[str], uncovered: np.ndarray,
                       total_area: float, pools: tuple[list[Frame], ...],
                       settings: GapFillSettings, sightings: Sightings) -> list[Frame]:
    """The frames that see the `uncovered` faces, from each pool in turn, leaving out the
    images already `taken`."""
    chosen = []
    for pool in pools:
        names = taken | {_key(frame) for frame in chosen}
        available = [frame for frame in pool if _key(frame) not in names]
        picked, uncovered = gap_frames(mesh, uncovered, available, settings, total_area,
                                       sightings)
        chosen += [available[i] for i in picked]
    return chosen


def reduced_frames(frames: list[Frame], min_width: int = FILL_MIN_WIDTH_PX
                   ) -> tuple[list[Frame], list[np.ndarray]]:
    """The frames with their images (8-bit RGB) decoded at the largest reduction that keeps
    them `min_width` wide, and their intrinsics scaled to match."""
    def reduced(frame: Frame) -> tuple[Frame, np.ndarray]:
        reduction = max(r for r in (1, 2, 4, 8) if frame.intrinsics.width / r >= min_width
                        or r == 1)
        image = read_rgb8(frame, reduction)
        height, width = image.shape[:2]
        if reduction > 1:
            frame = replace(frame, intrinsics=frame.intrinsics.scaled_to(width, height))
        return frame, image

    pairs = parallel_map(reduced, frames)
    return [frame for frame, _ in pairs], [image for _, image in pairs]
