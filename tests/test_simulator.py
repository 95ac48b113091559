"""The capture simulator against its own exact ground truth (a small room, fast to render)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.evaluation.metrics import blur, psnr
from roomrecon_addon.core.plane_frames import layout_plane_frames
from roomrecon_addon.core.simulation.capture import MIN_BLUR_PX, CaptureSettings, RecaptureSettings
from roomrecon_addon.core.simulation.geometry import room_geometry
from roomrecon_addon.core.simulation.reprojection import reproject_planes
from roomrecon_addon.core.simulation.room import load_room, room_from_document
from roomrecon_addon.core.simulation.textures import evaluate

bpy = pytest.importorskip("bpy")

SMALL_ROOM = {
    "name": "small", "corners": [[0, 0], [0, 2.5], [3, 2.5], [3, 0]], "closed": True,
    "floor_height": 0.0, "ceiling_height": 2.4,
    "textures": {"walls": {"pattern": "paint", "color": [0.85, 0.8, 0.7], "seed": 1},
                 "floor": {"pattern": "planks", "color": [0.5, 0.35, 0.2], "seed": 2},
                 "ceiling": {"pattern": "tiles", "color": [0.9, 0.9, 0.9], "tile_size": 0.5},
                 "wall_01": {"pattern": "brick", "color": [0.7, 0.4, 0.3], "tile_size": 1.5}},
    "items": [{"kind": "picture", "wall": 1, "u": 0.8, "z": 1.0, "width": 1.0, "height": 0.8,
               "texture": {"image": "skimage:astronaut"}},
              {"kind": "door", "wall": 0, "u": 0.5, "z": 0.0, "width": 0.8, "height": 2.0,
               "texture": {"pattern": "planks", "color": [0.4, 0.3, 0.2], "seed": 3}}],
    "furniture": [{"kind": "box", "center": [2.0, 2.2], "size": [0.8, 0.5, 0.7],
                   "texture": {"pattern": "paint", "color": [0.2, 0.3, 0.6], "seed": 4}}],
    "lights": [{"position": [1.5, 1.25, 2.0], "intensity": 1.0}], "ambient": 0.75}
CAPTURE = CaptureSettings(frames=16, width=160, height=120, depth_width=64, depth_height=48,
                          duration_s=16.0)


def small_room():
    return room_from_document(json.loads(json.dumps(SMALL_ROOM)), "small")


def generate(folder: Path, seed: int = 3, capture: CaptureSettings = CAPTURE) -> Path:
    from roomrecon_addon.blender.simulated_scan import generate_scan

    bpy.ops.wm.read_factory_settings(use_empty=True)
    return generate_scan(small_room(), folder, seed=seed, capture=capture)


@pytest.fixture(scope="module")
def scan(tmp_path_factory) -> Path:
    return generate(tmp_path_factory.mktemp("sim") / "small")


@pytest.fixture(scope="module")
def jpeg_scan(tmp_path_factory) -> Path:
    """The same scan with its keyframes written as JPEG, as a phone does."""
    from dataclasses import replace

    return generate(tmp_path_factory.mktemp("sim") / "jpeg",
                    capture=replace(CAPTURE, image_format="jpg"))


def ground_truth_images(folder: Path, frames) -> dict:
    images = {}
    for frame in frames:
        gt = cv2.imread(str(folder / "gt" / "planes" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
        shadow = cv2.imread(str(folder / "gt" / "planes" / f"{frame.name}_shadow.png"), 0)
        images[frame.name] = np.dstack([gt[..., :3], shadow]).astype(np.float32)
    return images


def true_poses(folder: Path) -> list[np.ndarray]:
    truth = json.loads((folder / "gt" / "frames.json").read_text())["frames"]
    return [np.array(f["true_camera_to_world"]) for f in truth]


def test_same_seed_gives_a_byte_identical_scan(scan, tmp_path):
    again = generate(tmp_path / "again")
    assert (again / "scan.json").read_bytes() == (scan / "scan.json").read_bytes()
    for image in sorted((scan / "images").glob("*.png")):
        assert (again / "images" / image.name).read_bytes() == image.read_bytes(), image.name
    for depth in sorted((scan / "depth").glob("*.png")):
        assert (again / "depth" / depth.name).read_bytes() == depth.read_bytes(), depth.name


def test_another_seed_gives_another_walk(scan, tmp_path):
    other = generate(tmp_path / "other", seed=4)
    assert (other / "scan.json").read_bytes() != (scan / "scan.json").read_bytes()


def test_jpeg_keyframes_are_the_same_frames_compressed_as_a_phone_does(scan, jpeg_scan):
    jpeg = load_scan(jpeg_scan)
    png = load_scan(scan)
    assert [f.image_path.suffix for f in jpeg.frames] == [".jpg"] * len(png.frames)
    assert not list((jpeg_scan / "images").glob("*.png"))
    for a, b in zip(jpeg.frames, png.frames):
        np.testing.assert_array_equal(a.camera_to_world, b.camera_to_world)
        compressed, lossless = (cv2.imread(str(f.image_path)) / 255.0 for f in (a, b))
        assert 35.0 <= psnr(compressed, lossless) < 60.0, a.name
    with pytest.raises(ValueError, match="image_format"):
        CaptureSettings(image_format="tiff")
    with pytest.raises(ValueError, match="image_format"):
        RecaptureSettings(image_format="tiff")


def test_recaptured_photos_are_stored_like_the_keyframes_unless_told(scan, jpeg_scan,
                                                                    tmp_path):
    """A phone-like (JPEG) scan gets JPEG photos, a lossless one PNG; a setting overrides."""
    from dataclasses import replace

    from roomrecon_addon.blender.simulated_scan import recapture

    plan = tmp_path / "capture_plan.json"
    plan.write_text(json.dumps({"subplanes": [
        {"position": [1.5, 1.0, 1.2], "view_direction": [0, 1, 0], "up": [0, 0, 1]}]}))
    small = RecaptureSettings(width=120, height=160)
    cases = [(jpeg_scan, small, ".jpg"), (scan, replace(small, image_format="jpg"), ".jpg"),
             (jpeg_scan, replace(small, image_format="png"), ".png")]
    for number, (source, settings, suffix) in enumerate(cases):
        out = recapture(source, plan, tmp_path / f"photos_{number}", settings=settings,
                        pixels_per_metre=50)
        assert [f.image_path.suffix for f in load_scan(out).frames] == [suffix], number
        assert [p.suffix for p in (out / "images").iterdir()] == [suffix], number


def test_scan_is_a_roomrecon_scan_with_the_exact_layout(scan):
    loaded = load_scan(scan)
    assert loaded.format == "roomrecon" and len(loaded.frames) == CAPTURE.frames
    assert loaded.layout.closed and len(loaded.layout.walls) == 4
    np.testing.assert_allclose(sorted(map(tuple, loaded.layout.corners())),
                               [(0, 0), (0, 2.5), (3, 0), (3, 2.5)])
    assert [o.kind for _, o in loaded.layout.openings()] == ["door"]
    frame = loaded.frames[0]
    assert frame.image_size == (160, 120) and (frame.depth.width, frame.depth.height) == (64, 48)
    assert len({f.intrinsics.fx for f in loaded.frames}) > 1, "intrinsics vary per frame"
    assert [f.timestamp for f in loaded.frames] == sorted(f.timestamp for f in loaded.frames)


def test_ground_truth_planes_reproject_onto_the_sharp_frames(scan):
    """On pixels that see an unshadowed plane, in frames without motion blur, the GT planes
    seen through the true pose and the camera's known video softening equal the render."""
    from roomrecon_addon.core.simulation.capture import soften

    sigma = json.loads((scan / "gt" / "frames.json").read_text())["capture"]["video_softening_px"]
    room = small_room()
    geometry, frames = room_geometry(room), layout_plane_frames(room.layout())
    images = ground_truth_images(scan, frames)
    loaded = load_scan(scan)
    truth = json.loads((scan / "gt" / "frames.json").read_text())["frames"]
    sharp = [i for i, f in enumerate(truth) if np.linalg.norm(f["blur_px"]) < MIN_BLUR_PX]
    assert len(sharp) >= 2
    for index in sharp:
        frame = loaded.frames[index]
        view, plane_ids = reproject_planes(geometry, frames, images, frame.intrinsics,
                                           np.array(truth[index]["true_camera_to_world"]))
        rendered = cv2.imread(str(frame.image_path)).astype(np.float32)
        compared = (plane_ids >= 0) & (view[..., 3] == 0)
        # Pixels within the PSF's reach of furniture or shadow mix in what GT lacks.
        compared = cv2.erode(compared.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        assert compared.mean() > 0.4
        seen = soften(view[..., :3], sigma)
        assert psnr(seen / 255, rendered / 255, compared) >= 30.0, frame.name


def test_reported_poses_carry_the_configured_drift(scan):
    loaded = load_scan(scan)
    true = true_poses(scan)
    offsets = [np.linalg.norm(f.camera_center - t[:3, 3]) for f, t in zip(loaded.frames, true)]
    angles = [np.degrees(np.arccos(np.clip((np.trace(f.camera_to_world[:3, :3] @ t[:3, :3].T) - 1)
                                           / 2, -1, 1))) for f, t in zip(loaded.frames, true)]
    assert offsets[0] == pytest.approx(0.0, abs=1e-9) and angles[0] == pytest.approx(0.0, abs=1e-6)
    assert max(offsets) == pytest.approx(CAPTURE.drift_translation_m, rel=1e-6)
    assert max(angles) == pytest.approx(CAPTURE.drift_rotation_deg, rel=1e-4)


def test_depth_is_metric_noisy_and_holed_like_a_phone_lidar(scan):
    room = small_room()
    geometry = room_geometry(room)
    loaded = load_scan(scan)
    errors, holes = [], []
    from roomrecon_addon.core.simulation.capture import pixel_rays

    for frame, pose in zip(loaded.frames, true_poses(scan)):
        depth = frame.load_depth()
        k = frame.depth_camera()
        rows, columns = np.mgrid[0:k.height, 0:k.width]
        origins, directions, z_per_t = pixel_rays(k, pose, columns, rows)
        t, _ = geometry.cast(origins, directions)
        exact = (t * z_per_t).reshape(depth.shape)
        valid = depth > 0
        errors.append(np.abs(depth[valid] - exact[valid]))
        holes.append(1 - valid.mean())
    errors = np.concatenate(errors)
    assert 0.002 < np.median(errors) < 0.015
    assert 0.01 < np.mean(holes) < 0.15


def test_motion_blur_follows_the_camera_speed(scan):
    truth = json.loads((scan / "gt" / "frames.json").read_text())["frames"]
    lengths = np.array([np.linalg.norm(f["blur_px"]) for f in truth])
    images = sorted((scan / "images").glob("*.png"))
    scores = np.array([blur(cv2.imread(str(p))) for p in images])
    assert lengths.max() > 2.0 and lengths.min() < MIN_BLUR_PX
    slow, fast = scores[lengths < np.median(lengths)], scores[lengths >= np.median(lengths)]
    assert fast.mean() > slow.mean()


def test_ground_truth_masks_mark_the_furniture(scan):
    masks = {p.stem[:-5]: cv2.imread(str(p), 0) > 0
             for p in (scan / "gt" / "planes").glob("*_mask.png")}
    assert set(masks) == {"wall_00", "wall_01", "wall_02", "wall_03", "floor", "ceiling"}
    assert masks["wall_01"].mean() > 0.03  # the box stands 5 cm in front of wall 1
    assert masks["wall_03"].sum() == 0 and masks["ceiling"].sum() == 0
    assert masks["floor"].mean() == pytest.approx(0.8 * 0.5 / (3 * 2.5), abs=0.01)
    wall = cv2.imread(str(scan / "gt" / "planes" / "wall_01.png"), cv2.IMREAD_UNCHANGED)
    assert wall.shape == (1200, 1500, 4)  # 3 m x 2.4 m at 500 px/m


def test_local_ground_truth_photos_have_exact_poses(scan):
    local = load_scan(scan / "gt" / "local")
    names = [f.name for f in local.frames]
    assert "picture_00" in names and "door_01" in names and len(names) == 2 + 4
    room = small_room()
    geometry, frames = room_geometry(room), layout_plane_frames(room.layout())
    images = ground_truth_images(scan, frames)
    frame = local.frames[names.index("picture_00")]
    view, ids = reproject_planes(geometry, frames, images, frame.intrinsics, frame.camera_to_world)
    rendered = cv2.imread(str(frame.image_path)).astype(np.float32)
    compared = (ids >= 0) & (view[..., 3] == 0)
    assert psnr(view[..., :3] / 255, rendered / 255, compared) >= 30.0


def test_recapture_renders_sharp_portrait_photos_at_the_plan(scan, tmp_path):
    from roomrecon_addon.blender.simulated_scan import recapture

    plan = tmp_path / "capture_plan.json"
    plan.write_text(json.dumps({"subplanes": [
        {"position": [1.5, 1.0, 1.2], "view_direction": [0, 1, 0], "up": [0, 0, 1]},
        {"position": [1.5, 1.25, 1.2], "view_direction": [-1, 0, 0], "up": [0, 0, 1]}]}))
    settings = RecaptureSettings(width=240, height=320)
    out = recapture(scan, plan, tmp_path / "recaptured", seed=1, settings=settings)
    photos = load_scan(out)
    assert [f.image_size for f in photos.frames] == [(240, 320)] * 2
    assert [f.image_path.suffix for f in photos.frames] == [".png"] * 2, "as the keyframes"
    truth = [np.array(p) for p in
             json.loads((out / "gt" / "recaptured.json").read_text())["true_camera_to_world"]]
    for frame, true in zip(photos.frames, truth):
        assert np.linalg.norm(frame.camera_center - true[:3, 3]) == pytest.approx(0.01)
    room = small_room()
    geometry, frames = room_geometry(room), layout_plane_frames(room.layout())
    images = ground_truth_images(scan, frames)
    view, ids = reproject_planes(geometry, frames, images, photos.frames[0].intrinsics, truth[0])
    rendered = cv2.imread(str(photos.frames[0].image_path)).astype(np.float32)
    compared = (ids >= 0) & (view[..., 3] == 0)
    assert psnr(view[..., :3] / 255, rendered / 255, compared) >= 30.0


def test_a_failed_generation_writes_nothing(tmp_path, monkeypatch):
    from roomrecon_addon.blender import simulated_scan

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(simulated_scan.simulation, "render_view", broken)
    with pytest.raises(OSError, match="disk full"):
        generate(tmp_path / "broken")
    assert list(tmp_path.iterdir()) == []
    assert not any(s.name.startswith("RoomRecon simulation") for s in bpy.data.scenes)


def test_builtin_rooms_match_their_descriptions():
    sample = load_room("sample").layout()
    assert sample.closed and len(sample.walls) == 4
    assert sample.ceiling_height - sample.floor_height == pytest.approx(2.6)
    assert sorted(round(w.length, 3) for w in sample.walls) == [4, 4, 5, 5]
    lshape = load_room("lshape").layout()
    assert lshape.closed and len(lshape.walls) == 6
    opened = load_room("open").layout()
    assert not opened.closed and len(opened.walls) == 3


@pytest.mark.parametrize("change, problem", [
    (lambda d: d.update(corners=d["corners"][::-1]), "clockwise"),
    (lambda d: d["items"][0].update(u=2.5), "does not fit"),
    (lambda d: d["items"][0].update(wall=7), "on wall 7"),
    (lambda d: d["textures"].pop("floor"), "'floor'"),
])
def test_bad_room_descriptions_name_the_file_and_the_problem(tmp_path, change, problem):
    document = json.loads(json.dumps(SMALL_ROOM))
    change(document)
    path = tmp_path / "room.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ScanFormatError, match=problem) as caught:
        load_room(path)
    assert str(path) in str(caught.value)


def test_an_image_file_can_replace_any_texture(tmp_path):
    photo = (np.random.default_rng(0).random((60, 80, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "photo.png"), photo)
    s, t = np.meshgrid((np.arange(80) + 0.5) / 80 * 2.0, 1.5 - (np.arange(60) + 0.5) / 60 * 1.5)
    colours = evaluate({"image": "photo.png"}, s, t, (2.0, 1.5), tmp_path)
    np.testing.assert_allclose(colours * 255, photo[..., ::-1], atol=0.01)


def test_auto_exposure_gives_each_keyframe_and_photo_its_own_recorded_gain(scan, tmp_path):
    """Phone-like exposure: the same walk and depth, each keyframe's colours scaled by its
    recorded RGB gain (within +-30 % and +-4 %, changing slowly), and each recaptured photo
    with a gain of its own; one exposure records gains of exactly 1."""
    from dataclasses import replace

    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.simulation.capture import PHONE_EXPOSURE

    exposed = generate(tmp_path / "exposed", capture=replace(CAPTURE, **PHONE_EXPOSURE))
    gains = np.array([f["colour_gain_rgb"] for f in
                      json.loads((exposed / "gt" / "frames.json").read_text())["frames"]])
    plain = np.array([f["colour_gain_rgb"] for f in
                      json.loads((scan / "gt" / "frames.json").read_text())["frames"]])
    np.testing.assert_array_equal(plain, 1.0)
    assert gains.min() >= 1 / (1.3 * 1.04) - 1e-9 and gains.max() <= 1.3 * 1.04 + 1e-9
    assert np.ptp(gains[:, 1]) > 0.3, "the exposure moves over the walk"
    for a, b, gain in zip(load_scan(scan).frames, load_scan(exposed).frames, gains):
        np.testing.assert_array_equal(a.camera_to_world, b.camera_to_world)
        np.testing.assert_array_equal(a.load_depth(), b.load_depth())
        lit, dark = (cv2.imread(str(f.image_path)).astype(float) for f in (b, a))
        usable = (dark > 20) & (dark < 180)
        ratio = (lit[usable] / dark[usable]).reshape(-1)
        channel = np.nonzero(usable)[2]
        for c in range(3):
            assert np.median(ratio[channel == c]) == pytest.approx(gain[2 - c], rel=0.02)
    plan = tmp_path / "capture_plan.json"
    plan.write_text(json.dumps({"subplanes": [
        {"position": [1.5, 1.0, 1.2], "view_direction": [0, 1, 0], "up": [0, 0, 1]},
        {"position": [1.5, 1.5, 1.2], "view_direction": [0, -1, 0], "up": [0, 0, 1]}]}))
    photos = recapture(exposed, plan, tmp_path / "photos",
                       settings=RecaptureSettings(width=120, height=160), pixels_per_metre=50)
    photo_gains = np.array(json.loads((photos / "gt" / "recaptured.json").read_text())
                           ["colour_gain_rgb"])
    assert photo_gains.shape == (2, 3) and not np.allclose(photo_gains[0], photo_gains[1])


def test_the_auto_exposure_drifts_slowly_over_a_walk_of_120_keyframes():
    from roomrecon_addon.core.simulation.capture import auto_exposure

    gains = auto_exposure(np.linspace(0, 60, 120), 60.0, 0.3, 0.04, np.random.default_rng(0))
    assert gains.shape == (120, 3)
    assert np.abs(np.diff(gains, axis=0)).max() < 0.06
    assert 0.3 < np.ptp(gains[:, 0]) and np.abs(np.log(gains)).max() <= np.log(1.3 * 1.04)
    assert abs(np.log(gains).mean()) < 0.02, "about the right exposure"
    np.testing.assert_array_equal(auto_exposure(np.linspace(0, 60, 5), 60.0, 0.0, 0.0,
                                                np.random.default_rng(0)), 1.0)
