"""Round trips and bad input for the nerfstudio, ScanNet and 7-Scenes scan folders."""

from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from json_fuzzing import fuzzed_documents
from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.formats import (arkit_keyframes, load_scan, nerfstudio,
                                          roomrecon_scan, scannet)
from roomrecon_addon.core.scan import DepthSource, Frame, Intrinsics, Scan

SEED = 20240607
FRAME_COUNT = 5
IMAGE_SIZE = (64, 48)
DEPTH_SIZE = (32, 24)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A random rigid camera-to-world transform inside a room-sized box."""
    pose = np.eye(4)
    pose[:3, :3] = random_rotation(rng)
    pose[:3, 3] = rng.uniform(-3.0, 3.0, size=3)
    return pose


def random_intrinsics(rng: np.random.Generator) -> Intrinsics:
    """A plausible camera for the synthetic 64x48 images."""
    return Intrinsics(float(rng.uniform(40, 70)), float(rng.uniform(40, 70)),
                      float(rng.uniform(28, 36)), float(rng.uniform(20, 28)), *IMAGE_SIZE)


def make_scene(folder: Path, shared_camera: bool = True, suffix: str = ".png") -> Scan:
    """Five frames with random images, poses and metric depth (some pixels without depth)."""
    rng = np.random.default_rng(SEED)
    folder.mkdir(parents=True, exist_ok=True)
    camera = random_intrinsics(rng)
    frames = []
    for index in range(FRAME_COUNT):
        image = folder / f"shot_{index:02d}{suffix}"
        cv2.imwrite(str(image), rng.integers(0, 256, (IMAGE_SIZE[1], IMAGE_SIZE[0], 3),
                                             dtype=np.uint8))
        depth = rng.uniform(0.3, 6.0, (DEPTH_SIZE[1], DEPTH_SIZE[0])).astype(np.float32)
        depth[rng.random(depth.shape) < 0.1] = 0.0
        depth_path = folder / f"shot_{index:02d}_depth.npy"
        np.save(depth_path, depth)
        frames.append(Frame(
            name=f"shot_{index:02d}", image_path=image,
            intrinsics=camera if shared_camera else random_intrinsics(rng),
            camera_to_world=random_pose(rng), timestamp=float(index),
            depth=DepthSource(depth_path, "npy", *DEPTH_SIZE, 1.0)))
    return Scan(root=folder, format="synthetic", frames=frames)


def assert_same_frames(original: Scan, loaded: Scan) -> None:
    """Same frames in the same order: pixels, poses, cameras and depth."""
    assert len(loaded.frames) == len(original.frames)
    for before, after in zip(original.frames, loaded.frames):
        assert np.array_equal(cv2.imread(str(before.image_path)),
                              cv2.imread(str(after.image_path)))
        assert np.abs(before.camera_to_world - after.camera_to_world).max() <= 1e-6
        assert after.intrinsics == before.intrinsics
        assert after.depth_camera() == before.depth_camera()
        assert np.abs(before.load_depth() - after.load_depth()).max() <= 1e-3


WRITERS = {
    "nerfstudio": nerfstudio.write,
    "scannet": lambda scan, folder: scannet.write(scan, folder, "scannet"),
    "7scenes": lambda scan, folder: scannet.write(scan, folder, "7scenes"),
    "roomrecon": roomrecon_scan.write,
    "arkit-keyframes": arkit_keyframes.write,
}
#: Formats that store JPEG images only.
JPEG_ONLY = {"arkit-keyframes"}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_round_trip_through_each_format(tmp_path, name):
    """Writing a scan and loading it back gives the same frames, and detection finds the format."""
    scene = make_scene(tmp_path / "source", suffix=".jpg" if name in JPEG_ONLY else ".png")
    WRITERS[name](scene, tmp_path / "export")
    loaded = load_scan(tmp_path / "export")
    assert loaded.format == name
    assert_same_frames(scene, loaded)
    assert loaded.warnings == []


def test_nerfstudio_round_trip_keeps_names_timestamps_and_per_frame_cameras(tmp_path):
    """Frames with different cameras are written per frame and read back exactly."""
    scene = make_scene(tmp_path / "source", shared_camera=False)
    for frame in scene.frames:
        frame.timestamp = 10.0 + 0.25 * frame.timestamp
    nerfstudio.write(scene, tmp_path / "export")
    document = json.loads((tmp_path / "export" / "transforms.json").read_text())
    assert "fl_x" not in document and all("fl_x" in f for f in document["frames"])
    loaded = load_scan(tmp_path / "export")
    assert_same_frames(scene, loaded)
    assert [f.name for f in loaded.frames] == [f.name for f in scene.frames]
    assert [f.timestamp for f in loaded.frames] == [f.timestamp for f in scene.frames]


def test_nerfstudio_shared_camera_is_written_once(tmp_path):
    """A camera all frames share goes to the top level of transforms.json."""
    nerfstudio.write(make_scene(tmp_path / "source"), tmp_path / "export")
    document = json.loads((tmp_path / "export" / "transforms.json").read_text())
    assert {"fl_x", "fl_y", "cx", "cy", "w", "h"} <= document.keys()
    assert not any("fl_x" in f for f in document["frames"])


def write_image(path: Path, width: int = IMAGE_SIZE[0], height: int = IMAGE_SIZE[1]) -> None:
    """A grey test image of the given size."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((height, width, 3), 128, dtype=np.uint8))


def write_transforms(folder: Path, document: dict) -> None:
    """Write a transforms.json document into `folder`."""
    (folder / "transforms.json").write_text(json.dumps(document))


def test_nerfstudio_opengl_camera_becomes_opencv(tmp_path):
    """An identity OpenGL pose is an OpenCV camera with y and z flipped, looking along -z."""
    write_image(tmp_path / "a.png")
    write_transforms(tmp_path, {"fl_x": 50, "cx": 32, "cy": 24, "w": 64, "h": 48,
                                "frames": [{"file_path": "a.png",
                                            "transform_matrix": np.eye(4).tolist()}]})
    frame = load_scan(tmp_path).frames[0]
    assert np.array_equal(frame.camera_to_world, np.diag([1.0, -1.0, -1.0, 1.0]))
    assert np.array_equal(frame.view_direction, [0.0, 0.0, -1.0])


def test_nerfstudio_camera_angle_and_defaults(tmp_path):
    """camera_angle_x gives fl_x, fl_y defaults to it, and size and centre come from the image."""
    write_image(tmp_path / "train" / "r_0.png")
    write_transforms(tmp_path, {"camera_angle_x": 0.8,
                                "frames": [{"file_path": "./train/r_0",
                                            "transform_matrix": np.eye(4).tolist()}]})
    frame = load_scan(tmp_path).frames[0]
    fx = 0.5 * 64 / math.tan(0.4)
    assert frame.intrinsics == Intrinsics(fx, fx, 32.0, 24.0, 64, 48)
    assert frame.name == "r_0" and frame.timestamp == 0.0


def test_nerfstudio_per_frame_values_override_global_ones(tmp_path):
    """A frame's own camera keys win over the top level's."""
    for name in ("a", "b"):
        write_image(tmp_path / f"{name}.png")
    pose = np.eye(4).tolist()
    write_transforms(tmp_path, {
        "fl_x": 50, "fl_y": 51, "cx": 32, "cy": 24, "w": 64, "h": 48,
        "frames": [{"file_path": "a.png", "transform_matrix": pose, "timestamp": 3.5},
                   {"file_path": "b.png", "transform_matrix": pose, "fl_x": 60, "cy": 20}]})
    first, second = load_scan(tmp_path).frames
    assert first.intrinsics == Intrinsics(50.0, 51.0, 32.0, 24.0, 64, 48)
    assert second.intrinsics == Intrinsics(60.0, 51.0, 32.0, 20.0, 64, 48)
    assert (first.timestamp, second.timestamp) == (3.5, 1.0)


def test_nerfstudio_png_depth_defaults_to_millimetres(tmp_path):
    """Without depth_unit_scale_factor a 16-bit PNG depth map is read in millimetres."""
    scene = make_scene(tmp_path / "source")
    nerfstudio.write(scene, tmp_path / "export")
    path = tmp_path / "export" / "transforms.json"
    document = json.loads(path.read_text())
    del document["depth_unit_scale_factor"]
    path.write_text(json.dumps(document))
    assert_same_frames(scene, load_scan(tmp_path / "export"))


def test_nerfstudio_distortion_is_reported(tmp_path):
    """Nonzero distortion coefficients are ignored, and the scan's warnings say so."""
    write_image(tmp_path / "a.png")
    write_transforms(tmp_path, {"fl_x": 50, "cx": 32, "cy": 24, "w": 64, "h": 48, "k1": 0.1,
                                "frames": [{"file_path": "a.png",
                                            "transform_matrix": np.eye(4).tolist()}]})
    warnings = load_scan(tmp_path).warnings
    assert len(warnings) == 1 and "distortion" in warnings[0]


def test_seven_scenes_marks_missing_depth_with_65535(tmp_path):
    """Pixels without depth are stored as 65535 and read back as 0."""
    scene = make_scene(tmp_path / "source")
    scannet.write(scene, tmp_path / "export", "7scenes")
    raw = cv2.imread(str(tmp_path / "export" / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    missing = scene.frames[0].load_depth() == 0
    assert missing.any() and np.all(raw[missing] == 65535)
    assert np.all(load_scan(tmp_path / "export").frames[0].load_depth()[missing] == 0)


def test_seven_scenes_without_intrinsics_uses_kinect_camera(tmp_path):
    """Without an intrinsics file the documented 585/320/240 camera is used, with a warning."""
    scannet.write(make_scene(tmp_path / "source"), tmp_path / "export", "7scenes")
    (tmp_path / "export" / "camera-intrinsics.txt").unlink()
    loaded = load_scan(tmp_path / "export")
    expected = Intrinsics(585.0, 585.0, 320.0, 240.0, 640, 480).scaled_to(*IMAGE_SIZE)
    assert all(frame.intrinsics == expected for frame in loaded.frames)
    assert len(loaded.warnings) == 1 and "585" in loaded.warnings[0]


def test_seven_scenes_with_jpeg_colour_frames_reads_like_the_png_ones(tmp_path):
    """frame-XXXXXX.color.jpg, as several public copies of 7-Scenes ship them."""
    scene = make_scene(tmp_path / "source")
    scannet.write(scene, tmp_path / "export", "7scenes")
    for png in (tmp_path / "export").glob("frame-*.color.png"):
        cv2.imwrite(str(png.with_suffix(".jpg")), cv2.imread(str(png)),
                    [cv2.IMWRITE_JPEG_QUALITY, 100])
        png.unlink()
    loaded = load_scan(tmp_path / "export")
    assert loaded.format == "7scenes" and len(loaded.frames) == FRAME_COUNT
    assert [f.name for f in loaded.frames[:2]] == ["frame-000000", "frame-000001"]
    assert all(f.image_path.suffix == ".jpg" and f.depth is not None for f in loaded.frames)
    np.testing.assert_allclose(loaded.frames[0].camera_to_world,
                               scene.frames[0].camera_to_world, atol=1e-6)


def test_seven_scenes_scene_of_sequences(tmp_path):
    """A scene folder reads all its seq-XX folders in order, timestamps counting on."""
    scene = make_scene(tmp_path / "source")
    for sequence in ("seq-01", "seq-02"):
        scannet.write(scene, tmp_path / "chess" / sequence, "7scenes")
    shutil.copyfile(tmp_path / "chess" / "seq-01" / "camera-intrinsics.txt",
                    tmp_path / "chess" / "camera-intrinsics.txt")
    loaded = load_scan(tmp_path / "chess")
    assert loaded.format == "7scenes"
    assert [f.name for f in loaded.frames[:2]] == ["seq-01_frame-000000", "seq-01_frame-000001"]
    assert loaded.frames[FRAME_COUNT].name == "seq-02_frame-000000"
    assert [f.timestamp for f in loaded.frames] == [float(i) for i in range(2 * FRAME_COUNT)]
    assert_same_frames(Scan(scene.root, "synthetic", scene.frames * 2), loaded)


def test_scannet_frames_sorted_numerically(tmp_path):
    """ScanNet frames are ordered 0, 1, ..., 10, not as text, and their timestamp is the number."""
    scene = make_scene(tmp_path / "source")
    scene.frames = [copy.copy(scene.frames[i % FRAME_COUNT]) for i in range(11)]
    scannet.write(scene, tmp_path / "export", "scannet")
    loaded = load_scan(tmp_path / "export")
    assert [f.name for f in loaded.frames] == [str(i) for i in range(11)]
    assert [f.timestamp for f in loaded.frames] == [float(i) for i in range(11)]


def edit_transforms(folder: Path, change) -> None:
    """Apply `change` to the parsed transforms.json of `folder` and write it back."""
    path = folder / "transforms.json"
    document = json.loads(path.read_text())
    change(document)
    path.write_text(json.dumps(document))


def set_pose(folder: Path, matrix) -> Path:
    """Give frame 2 of a nerfstudio export another pose; transforms.json is to blame."""
    edit_transforms(folder, lambda d: d["frames"][2].update(transform_matrix=matrix))
    return folder / "transforms.json"


def write_pose_file(path: Path, matrix) -> Path:
    """Overwrite a ScanNet or 7-Scenes pose file with rows of the given values."""
    path.write_text("".join(" ".join(str(v) for v in row) + "\n" for row in matrix))
    return path


def scaled_pose() -> list:
    """A pose whose rotation is scaled by 1.1: not rigid."""
    pose = np.eye(4)
    pose[:3, :3] *= 1.1
    return pose.tolist()


def nan_pose() -> list:
    """A pose holding a NaN."""
    pose = np.eye(4)
    pose[0, 3] = float("nan")
    return pose.tolist()


def delete(path: Path) -> Path:
    """Delete a file of an export, which is then to blame."""
    path.unlink()
    return path


def bad_json(folder: Path) -> Path:
    """Truncate transforms.json mid-document."""
    path = folder / "transforms.json"
    path.write_text(path.read_text()[:40])
    return path


def wrong_width(folder: Path) -> Path:
    """Declare a width the images do not have; the first image is to blame."""
    edit_transforms(folder, lambda d: d.update(w=65))
    return folder / "images" / "shot_00.png"


def wrong_image_size(path: Path) -> Path:
    """Replace an image with one a pixel wider than the others."""
    write_image(path, IMAGE_SIZE[0] + 1, IMAGE_SIZE[1])
    return path


BAD_INPUT = {
    "nerfstudio missing image": ("nerfstudio", lambda f: delete(f / "images" / "shot_02.png")),
    "nerfstudio bad JSON": ("nerfstudio", bad_json),
    "nerfstudio 3x4 pose": ("nerfstudio", lambda f: set_pose(f, np.eye(4)[:3].tolist())),
    "nerfstudio NaN pose": ("nerfstudio", lambda f: set_pose(f, nan_pose())),
    "nerfstudio non-rigid pose": ("nerfstudio", lambda f: set_pose(f, scaled_pose())),
    "nerfstudio image size": ("nerfstudio", wrong_width),
    "scannet missing pose": ("scannet", lambda f: delete(f / "pose" / "2.txt")),
    "scannet missing depth": ("scannet", lambda f: delete(f / "depth" / "2.png")),
    "scannet 3x4 pose": ("scannet", lambda f: write_pose_file(f / "pose" / "2.txt",
                                                              np.eye(4)[:3])),
    "scannet lost tracking": ("scannet", lambda f: write_pose_file(f / "pose" / "2.txt",
                                                                   [["-inf"] * 4] * 4)),
    "scannet non-rigid pose": ("scannet", lambda f: write_pose_file(f / "pose" / "2.txt",
                                                                    scaled_pose())),
    "scannet image size": ("scannet", lambda f: wrong_image_size(f / "color" / "3.png")),
    "scannet no intrinsics": ("scannet",
                              lambda f: delete(f / "intrinsic" / "intrinsic_color.txt")),
    "7scenes NaN pose": ("7scenes", lambda f: write_pose_file(f / "frame-000002.pose.txt",
                                                              nan_pose())),
    "7scenes image size": ("7scenes", lambda f: wrong_image_size(f / "frame-000003.color.png")),
    "7scenes missing pose": ("7scenes", lambda f: delete(f / "frame-000001.pose.txt")),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_names_the_offending_file(tmp_path, case):
    """Each kind of broken export raises ScanFormatError naming the broken file."""
    name, breaker = BAD_INPUT[case]
    WRITERS[name](make_scene(tmp_path / "source"), tmp_path / "export")
    offending = breaker(tmp_path / "export")
    with pytest.raises(ScanFormatError) as caught:
        load_scan(tmp_path / "export")
    assert str(offending) in str(caught.value)


#: Keys the reader looks at, so that additions often hit something it interprets.
KNOWN_KEYS = ("frames", "file_path", "transform_matrix", "depth_file_path", "timestamp",
              "fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x", "camera_model",
              "k1", "p2", "depth_unit_scale_factor", "walls")
FUZZ_FRAMES = 2


def valid_document() -> dict:
    """A transforms.json that reads cleanly against the fuzz folder's files."""
    return {"camera_model": "OPENCV", "fl_x": 50.0, "fl_y": 52.0, "cx": 32.0, "cy": 24.0,
            "w": 64, "h": 48, "depth_unit_scale_factor": 0.001,
            "frames": [{"file_path": f"images/{i}.png", "depth_file_path": f"depth/{i}.png",
                        "transform_matrix": np.eye(4).tolist(), "timestamp": float(i)}
                       for i in range(FUZZ_FRAMES)]}


@pytest.fixture
def fuzz_folder(tmp_path) -> Path:
    """A nerfstudio folder with the images and depth maps valid_document() names."""
    folder = tmp_path / "scan"
    for i in range(FUZZ_FRAMES):
        write_image(folder / "images" / f"{i}.png")
        (folder / "depth").mkdir(exist_ok=True)
        cv2.imwrite(str(folder / "depth" / f"{i}.png"),
                    np.full((DEPTH_SIZE[1], DEPTH_SIZE[0]), 1500, dtype=np.uint16))
    return folder


def test_fuzz_folder_reads_cleanly(fuzz_folder):
    """The unmutated fuzz document is valid, so mutations start from a readable scan."""
    write_transforms(fuzz_folder, valid_document())
    scan = load_scan(fuzz_folder)
    assert len(scan.frames) == FUZZ_FRAMES
    assert np.allclose(scan.frames[0].load_depth(), 1.5)


@settings(max_examples=200, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(document=fuzzed_documents(valid_document, KNOWN_KEYS))
def test_fuzzed_transforms_raise_only_scan_format_errors(fuzz_folder, document):
    """Whatever transforms.json holds, reading it succeeds or raises ScanFormatError."""
    (fuzz_folder / "transforms.json").write_text(json.dumps(document))
    try:
        scan = load_scan(fuzz_folder)
        for frame in scan.frames:
            if frame.depth is not None:
                frame.load_depth()
    except ScanFormatError:
        pass


def test_a_registration_document_reads_back_as_the_same_cameras(tmp_path):
    from roomrecon_addon.core.formats.nerfstudio import registration_document

    scan = make_scene(tmp_path / "source", shared_camera=False)
    folder = tmp_path / "registration"
    folder.mkdir()
    write_transforms(folder, registration_document(scan.frames, ["photo"] * len(scan.frames)))
    again = load_scan(folder)
    assert [f.image_path.resolve() for f in again.frames] == \
        [f.image_path.resolve() for f in scan.frames]
    for before, after in zip(scan.frames, again.frames):
        assert np.allclose(before.camera_to_world, after.camera_to_world)
        assert before.intrinsics == after.intrinsics
