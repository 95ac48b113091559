"""Generate a simulated scan (and recaptures) with exact ground truth.

One implementation, called by batch/simulate.py and the "Generate Sample Room" operator.
The output folder is written whole or not at all: everything goes to a temporary folder
beside it, renamed into place at the end.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Generator, Iterator

import numpy as np

from ..core.errors import RoomReconError, ScanFormatError
from ..core.formats.depth import write_uint16_png
from ..core.formats.jsondoc import load_json, malformed_as_format_error, require
from ..core.formats.roomrecon_scan import write_document
from ..core.layout_geometry import floor_outline
from ..core.pipeline.lazy_import import lazy_module
from ..core.pipeline.progress import Progress, no_progress
from ..core.plane_frames import PIXELS_PER_METRE, layout_plane_frames
from ..core.scan import DepthSource, Frame, Intrinsics
from ..core.simulation.appearance import PlaneAppearance, plane_appearance
from ..core.simulation.capture import (JPEG_QUALITY, CaptureSettings, RecaptureSettings,
                                       apply_gain, auto_exposure, base_intrinsics, lidar_depth,
                                       motion_blur, off_plan_pose, perturb_pose, photo_gain,
                                       sample_frames, soften)
from ..core.simulation.geometry import RoomGeometry, room_geometry
from ..core.simulation.room import Room, load_room, room_from_document
from ..core.simulation.trajectory import EYE_HEIGHT, handheld_walk, looking_at
from . import simulation

cv2 = lazy_module("cv2", "opencv-python-headless")

ROOM_FILE = "gt/room.json"


@contextmanager
def written_whole(out: Path, overwrite: bool) -> Iterator[Path]:
    """A temporary folder that becomes `out` only if the block finishes."""
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise RoomReconError(f"{out}: output folder exists and is not empty")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)


def _write_rgba(path: Path, rgb: np.ndarray, alpha: np.ndarray) -> None:
    pixels = np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
    bgra = np.dstack([cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR), alpha.astype(np.uint8) * 255])
    cv2.imwrite(str(path), bgra)


def write_ground_truth_planes(appearances: list[PlaneAppearance], folder: Path) -> None:
    """gt/planes/<plane>.png (alpha: part of the plane), <plane>_mask.png (furniture hides
    it) and <plane>_shadow.png (furniture shadows it)."""
    folder.mkdir(parents=True, exist_ok=True)
    for appearance in appearances:
        name = appearance.frame.name
        _write_rgba(folder / f"{name}.png", appearance.ground_truth, appearance.inside)
        cv2.imwrite(str(folder / f"{name}_mask.png"), appearance.hidden.astype(np.uint8) * 255)
        cv2.imwrite(str(folder / f"{name}_shadow.png"),
                    (appearance.shadow & appearance.inside).astype(np.uint8) * 255)


def _pose_document(pose: np.ndarray) -> list:
    return np.asarray(pose, dtype=float).tolist()


def local_views(geometry: RoomGeometry, layout) -> list[tuple[str, np.ndarray]]:
    """Curated close-up poses: each picture, door and window, and each corner of the loop."""
    views = []
    for number, item in enumerate(geometry.room.items):
        wall = layout.walls[item.wall]
        centre2 = wall.start + wall.direction * (item.u + item.width / 2)
        centre = np.array([*centre2, geometry.room.floor_height + item.z + item.height / 2])
        distance = max(1.0, 1.1 * max(item.width, item.height))
        eye = centre + wall.normal * distance
        eye[2] = min(max(centre[2], 1.0), EYE_HEIGHT + 0.2)
        views.append((f"{item.kind}_{number:02d}", looking_at(eye, centre)))
    if layout.closed:
        for number, wall in enumerate(layout.walls):
            before = layout.walls[number - 1]
            inward = wall.normal[:2] + before.normal[:2]
            eye = wall.start + inward / np.linalg.norm(inward) * 1.8
            views.append((f"corner_{number:02d}", looking_at(np.array([*eye, 1.3]),
                                                              np.array([*wall.start, 1.3]))))
    return views


def generate_scan(room: str | Path | Room, out: Path, seed: int = 0,
                  capture: CaptureSettings | None = None,
                  pixels_per_metre: float = PIXELS_PER_METRE, overwrite: bool = False,
                  progress: Progress = no_progress) -> Path:
    """Simulate a handheld scan of `room` into `out` (a RoomRecon scan folder plus gt/)."""
    room = room if isinstance(room, Room) else load_room(room)
    capture = capture or CaptureSettings()
    steps = scan_generation(room, out, seed, capture, pixels_per_metre, overwrite)
    count = generation_step_count(room, capture)
    progress(0.0, "Computing plane appearances")
    for done, text in enumerate(steps, start=1):
        progress(min(1.0, done / count), text)
    return Path(out)


def generation_step_count(room: Room, capture: CaptureSettings) -> int:
    """How many pieces scan_generation yields: one per layout plane and per frame, and two
    more (the ground-truth close-ups, the scan written)."""
    return len(layout_plane_frames(room.layout())) + capture.frames + 2


def scan_generation(room: str | Path | Room, out: Path, seed: int = 0,
                    capture: CaptureSettings | None = None,
                    pixels_per_metre: float = PIXELS_PER_METRE, overwrite: bool = False
                    ) -> Generator[str, None, Path]:
    """generate_scan a piece at a time (the UI runs one per timer tick): yields the text of
    each piece done, returns `out`. Closed before its end, it leaves `out` as it was."""
    room = room if isinstance(room, Room) else load_room(room)
    capture = capture or CaptureSettings()
    rng = np.random.default_rng(seed)
    geometry = room_geometry(room)
    layout = room.layout()
    with written_whole(Path(out), overwrite) as staging, \
            tempfile.TemporaryDirectory() as texture_dir:
        appearances = []
        for frame in layout_plane_frames(layout):
            appearances.append(plane_appearance(geometry, frame, pixels_per_metre))
            yield f"Computed the {frame.name} appearance"
        write_ground_truth_planes(appearances, staging / "gt" / "planes")
        walk = handheld_walk(geometry, capture.duration_s, rng)
        frames = sample_frames(walk, geometry, capture, rng)
        gains = auto_exposure(np.array([f.timestamp for f in frames]), capture.duration_s,
                              capture.exposure_variation, capture.white_balance_variation,
                              np.random.default_rng([seed, 2]))
        with simulation.RenderSession(geometry, appearances, Path(texture_dir),
                                      pixels_per_metre) as scene:
            scan_frames = []
            for number, frame in enumerate(frames):
                scan_frames.append(_capture_frame(scene, geometry, frame, capture, rng, staging,
                                                  gains[number]))
                yield f"Rendered {frame.name} ({number + 1} of {len(frames)})"
            _write_local_views(scene, geometry, layout, capture, staging / "gt" / "local")
            yield "Rendered the ground-truth close-ups"
        write_document(scan_frames, staging, layout)
        _write_json(staging / "gt" / "frames.json", {
            "seed": seed, "capture": asdict(capture),
            "frames": [{"name": f.name, "true_camera_to_world": _pose_document(f.true_pose),
                        "reported_camera_to_world": _pose_document(f.reported_pose),
                        "blur_px": f.blur_px.tolist(), "colour_gain_rgb": gain.tolist()}
                       for f, gain in zip(frames, gains)]})
        _write_json(staging / ROOM_FILE, room_document(room))
    yield "Scan written"
    return Path(out)


def _write_json(path: Path, document: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1))


def room_document(room: Room) -> dict:
    """The room as its JSON description (for gt/room.json and recaptures)."""
    return {"name": room.name, "corners": room.corners.tolist(), "closed": room.closed,
            "floor_height": room.floor_height, "ceiling_height": room.ceiling_height,
            "textures": room.textures,
            "items": [{"kind": i.kind, "wall": i.wall, "u": i.u, "z": i.z, "width": i.width,
                       "height": i.height, "texture": i.texture} for i in room.items],
            "furniture": [{"kind": f.kind, "center": f.center.tolist(), "size": f.size.tolist(),
                           "yaw_deg": f.yaw_deg, "texture": f.texture} for f in room.furniture],
            "lights": [{"position": l.position.tolist(), "intensity": l.intensity}
                       for l in room.lights],
            "ambient": room.ambient}


def _capture_frame(scene, geometry: RoomGeometry, frame, capture: CaptureSettings,
                   rng: np.random.Generator, folder: Path, gain_rgb: np.ndarray) -> Frame:
    """Render, blur, expose and write one keyframe and its depth; return it as the scan
    reports it."""
    rendered = folder / "images" / f"{frame.name}.png"
    simulation.render_view(scene, frame.intrinsics, frame.true_pose, rendered)
    image = motion_blur(soften(cv2.imread(str(rendered)), capture.video_softening_px),
                        frame.blur_px)
    if not np.all(gain_rgb == 1.0):
        image = apply_gain(image, gain_rgb)
    image_path = _stored(rendered, capture.image_format, image)
    depth_path = folder / "depth" / f"{frame.name}.png"
    write_uint16_png(depth_path, lidar_depth(geometry, frame.intrinsics, frame.true_pose,
                                             capture, rng), 0.001)
    return Frame(frame.name, image_path, frame.intrinsics, frame.reported_pose, frame.timestamp,
                 DepthSource(depth_path, "uint16_png", capture.depth_width,
                             capture.depth_height, 0.001))


def _stored(rendered: Path, image_format: str, image: np.ndarray | None = None) -> Path:
    """`image` (by default the rendered PNG's own) stored in `image_format`: over the PNG, or
    beside it as JPEG with the PNG removed; the path it is in."""
    if image_format != "jpg":
        if image is not None:
            cv2.imwrite(str(rendered), image)
        return rendered
    image = cv2.imread(str(rendered)) if image is None else image
    path = rendered.with_suffix(".jpg")
    cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    rendered.unlink()
    return path


def _write_local_views(scene, geometry: RoomGeometry, layout, capture: CaptureSettings,
                       folder: Path) -> None:
    """gt/local: sharp photos at curated poses, as a RoomRecon scan folder with exact poses."""
    k = base_intrinsics(capture.width, capture.height, capture.horizontal_fov_deg)
    frames = []
    for name, pose in local_views(geometry, layout):
        path = folder / "images" / f"{name}.png"
        simulation.render_view(scene, k, pose, path)
        frames.append(Frame(name, path, k, pose, 0.0))
    folder.mkdir(parents=True, exist_ok=True)
    write_document(frames, folder)


def read_capture_plan(path: Path) -> list[dict]:
    """The camera of each sub-plane of a capture_plan.json: position, view direction, up."""
    document = load_json(path)
    with malformed_as_format_error(path, "capture plan"):
        cameras = []
        for entry in require(document, "subplanes", path, list):
            position = np.asarray(require(entry, "position", path, list), dtype=float)
            direction = np.asarray(require(entry, "view_direction", path, list), dtype=float)
            up = np.asarray(entry.get("up", [0.0, 0.0, 1.0]), dtype=float)
            if position.shape != (3,) or direction.shape != (3,) or up.shape != (3,) \
                    or np.linalg.norm(direction) == 0 or not np.all(np.isfinite(position)):
                raise ScanFormatError(path, "a sub-plane needs 3-D position, view_direction, up")
            cameras.append({"position": position, "view_direction": direction, "up": up})
    if not cameras:
        raise ScanFormatError(path, "the plan has no sub-planes")
    return cameras


def plan_pose(position: np.ndarray, direction: np.ndarray, up: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world looking along `direction` with image up along `up`."""
    forward = direction / np.linalg.norm(direction)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-6:
        right = np.cross(forward, [1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = right, np.cross(forward, right), forward
    pose[:3, 3] = position
    return pose


def recapture(scan: Path, plan: Path, out: Path | None = None, seed: int = 0,
              settings: RecaptureSettings | None = None,
              pixels_per_metre: float = PIXELS_PER_METRE, overwrite: bool = False,
              progress: Progress = no_progress) -> Path:
    """Render sharp portrait photos, with the phone's LiDAR depth, at a capture plan's camera
    positions (stored as PNG or JPEG like the scan's keyframes unless `settings` say).

    The camera stands a little off each planned pose (placement), and the pose written to
    scan.json is off the true one by the tracking error; gt/recaptured.json keeps the truth.
    """
    settings = settings or RecaptureSettings()
    room = room_from_document(load_json(scan / ROOM_FILE), scan / ROOM_FILE)
    cameras = read_capture_plan(plan)
    out = Path(out or scan.parent / f"{scan.name}_recaptured")
    rng = np.random.default_rng(seed)
    depth_rng = np.random.default_rng([seed, 1])
    depth_capture = CaptureSettings(depth_width=settings.depth_width,
                                    depth_height=settings.depth_height)
    capture = json.loads((scan / "gt" / "frames.json").read_text())["capture"]
    image_format = settings.image_format or capture.get("image_format", "png")
    exposure = _photo_exposure(settings, capture)
    gain_rng = np.random.default_rng([seed, 3])
    k = _portrait_intrinsics(settings, capture["horizontal_fov_deg"])
    geometry = room_geometry(room)
    outline = floor_outline(room.layout())
    with written_whole(out, overwrite) as staging, tempfile.TemporaryDirectory() as texture_dir:
        appearances = [plane_appearance(geometry, frame, pixels_per_metre)
                       for frame in layout_plane_frames(room.layout())]
        frames, truth, gains = [], [], []
        with simulation.RenderSession(geometry, appearances, Path(texture_dir),
                                      pixels_per_metre) as scene:
            for number, camera in enumerate(cameras):
                progress(number / len(cameras), f"Recapturing sub-plane {number}")
                planned = plan_pose(camera["position"], camera["view_direction"], camera["up"])
                if settings.off_plan_m or settings.off_plan_deg:
                    planned = off_plan_pose(planned, outline, 1 - 2 * (number % 2),
                                            settings.off_plan_m, settings.off_plan_deg)
                true_pose = _jittered(planned, rng, settings.placement_m, settings.placement_deg)
                reported = _jittered(true_pose, rng, settings.pose_error_m, settings.pose_error_deg)
                rendered = staging / "images" / f"photo_{number:03d}.png"
                simulation.render_view(scene, k, true_pose, rendered)
                gain = photo_gain(*exposure, gain_rng)
                gains.append(gain.tolist())
                path = _stored(rendered, image_format, None if np.all(gain == 1.0) else
                               apply_gain(cv2.imread(str(rendered)), gain))
                depth_path = staging / "depth" / f"photo_{number:03d}.png"
                write_uint16_png(depth_path, lidar_depth(geometry, k, true_pose, depth_capture,
                                                         depth_rng), 0.001)
                frames.append(Frame(f"photo_{number:03d}", path, k, reported, float(number),
                                    DepthSource(depth_path, "uint16_png", settings.depth_width,
                                                settings.depth_height, 0.001)))
                truth.append(_pose_document(true_pose))
        write_document(frames, staging)
        _write_json(staging / "gt" / "recaptured.json",
                    {"seed": seed, "settings": asdict(settings), "true_camera_to_world": truth,
                     "colour_gain_rgb": gains})
    progress(1.0, "Recaptured")
    return out


def _photo_exposure(settings: RecaptureSettings, capture: dict) -> tuple[float, float]:
    """The photos' exposure and white-balance ranges: the settings', else the scan's."""
    def chosen(value: float | None, name: str) -> float:
        return float(capture.get(name, 0.0)) if value is None else value

    return (chosen(settings.exposure_variation, "exposure_variation"),
            chosen(settings.white_balance_variation, "white_balance_variation"))


def _portrait_intrinsics(settings: RecaptureSettings, landscape_fov_deg: float) -> Intrinsics:
    """The phone's camera held upright: its long side, vertical, keeps the landscape FoV."""
    f = max(settings.width, settings.height) / 2 / np.tan(np.radians(landscape_fov_deg) / 2)
    return Intrinsics(f, f, settings.width / 2 - 0.5, settings.height / 2 - 0.5, settings.width,
                      settings.height)


def _jittered(pose: np.ndarray, rng: np.random.Generator, metres: float, degrees: float) -> np.ndarray:
    """The pose moved by a random offset of `metres` and turned by `degrees` about a random axis."""
    def random_vector(length: float) -> np.ndarray:
        vector = rng.normal(size=3)
        return vector / np.linalg.norm(vector) * length

    return perturb_pose(pose, random_vector(metres), random_vector(np.radians(degrees)))
