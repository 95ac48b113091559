"""Photos without poses: EXIF focal lengths, plain image folders, localisation against the scan
and the refinement of their poses and focal lengths, on a simulated room whose true poses are
known and on the real iPhone scan."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.capture_plan.photo_localisation import (
    LocalisationSettings, localisation_lines, localise_photos, photo_image,
    photometric_agreement, reference_features)
from roomrecon_addon.core.errors import RoomReconError, ScanFormatError
from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.formats.exif import (FILM_DIAGONAL_MM, exif_segment,
                                               read_exif_camera, with_exif)
from roomrecon_addon.core.formats.plain_photos import is_plain_photo_folder, read_plain_photos
from roomrecon_addon.core.texturing.pose_refinement import PoseRefinementSettings, refine_poses
from test_pose_refinement import pose_error, recaptured  # noqa: F401  (the shared fixture)


def write_jpeg(path: Path, image: np.ndarray, focal_px: float | None) -> None:
    """`image` as a JPEG, with a phone's EXIF (FocalLength and the rounded 35 mm equivalent)
    when `focal_px` is given."""
    encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    if focal_px is not None:
        height, width = image.shape[:2]
        equivalent = round(focal_px * FILM_DIAGONAL_MM / np.hypot(width, height))
        encoded = with_exif(encoded, exif_segment(5.1, equivalent))
    path.write_bytes(encoded)


def plain_folder(photos, folder: Path, exif: bool) -> Path:
    """The photos' images alone, as a camera app leaves them (no poses, no depth)."""
    folder.mkdir()
    for photo in photos:
        image = cv2.imread(str(photo.image_path))
        write_jpeg(folder / f"{photo.name}.jpg", image, photo.intrinsics.fx if exif else None)
    return folder


def test_exif_written_by_pillow_is_read(tmp_path):
    """Pillow writes floats as DOUBLE; the orientation tag turns the shown image."""
    image = pytest.importorskip("PIL.Image")
    exif = image.Exif()
    exif[0x0112] = 6
    details = exif.get_ifd(0x8769)
    details[0x920A], details[0xA405], details[0xA20E], details[0xA210] = 4.25, 26, 1000.0, 3
    image.new("RGB", (40, 30)).save(tmp_path / "photo.jpg", exif=exif)
    camera = read_exif_camera(tmp_path / "photo.jpg")
    assert camera.orientation == 6 and camera.swaps_axes
    assert camera.focal_mm == pytest.approx(4.25) and camera.focal_35mm == 26
    assert camera.focal_plane_px_per_mm == pytest.approx(100.0)
    assert camera.focal_pixels(30, 40)[0] == pytest.approx(425.0)
    photo = read_plain_photos(tmp_path)[0]
    assert (photo.width, photo.height) == (30, 40)


def test_the_simulators_exif_is_what_pillow_reads(tmp_path):
    image = pytest.importorskip("PIL.Image")
    write_jpeg(tmp_path / "photo.jpg", np.zeros((1920, 1440, 3), np.uint8), 1536.0)
    details = image.open(tmp_path / "photo.jpg").getexif().get_ifd(0x8769)
    assert float(details[0x920A]) == pytest.approx(5.1) and details[0xA405] == 28
    focal, source = read_exif_camera(tmp_path / "photo.jpg").focal_pixels(1440, 1920)
    assert focal == pytest.approx(1536.0, rel=0.02) and "35 mm" in source


def test_photos_without_exif_or_with_a_broken_block_have_no_focal(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    encoded = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    (tmp_path / "b.jpg").write_bytes(with_exif(encoded, b"\xff\xe1\x00\x10Exif\x00\x00MM\x00*"
                                               b"\xff\xff\xff\xff"))
    for name in ("a.png", "b.jpg"):
        assert read_exif_camera(tmp_path / name).focal_pixels(8, 8) is None


def test_photos_share_a_camera_when_their_size_and_exif_focal_tags_do(tmp_path):
    """A turned photo is the same camera; another focal length (a zoom) is not; without an
    EXIF focal length nothing says two photos share a camera."""
    image = np.zeros((64, 48, 3), np.uint8)
    write_jpeg(tmp_path / "a.jpg", image, 50.0)
    write_jpeg(tmp_path / "b.jpg", image.transpose(1, 0, 2).copy(), 50.0)
    write_jpeg(tmp_path / "c.jpg", image, 100.0)
    write_jpeg(tmp_path / "d.jpg", image, None)
    write_jpeg(tmp_path / "e.jpg", image, None)
    ids = {photo.name: photo.camera_id() for photo in read_plain_photos(tmp_path)}
    assert ids["a"] == ids["b"] != ids["c"] and ids["a"]
    assert ids["d"] == ids["e"] == ""


def test_a_folder_of_images_is_plain_photos_and_a_scan_is_not(small_sample_scan, tmp_path):
    assert not is_plain_photo_folder(small_sample_scan)
    assert not is_plain_photo_folder(tmp_path)
    shutil.copy(next((small_sample_scan / "images").iterdir()), tmp_path / "photo.png")
    assert is_plain_photo_folder(tmp_path)


@pytest.fixture(scope="module")
def localised(recaptured, tmp_path_factory):  # noqa: F811
    """The recaptured photos as JPEGs with EXIF, localised against the small scan's frames."""
    scan, photos, truth = recaptured
    folder = plain_folder(photos, tmp_path_factory.mktemp("plain") / "photos", exif=True)
    return scan, photos, truth, localise_photos(read_plain_photos(folder), scan.frames)


def test_plain_photos_are_placed_within_centimetres(localised):
    """Measured: 4 of 4 placed, within 4.1-5.9 cm and 0.2-1.4 degrees (this small scan's
    320x240 frames lift the features by their depth a few centimetres off; the demo's 640x480
    scan places its photos within 2-5.5 cm)."""
    scan, photos, truth, localisations = localised
    placed = [(entry, true) for entry, true in zip(localisations, truth) if entry.frame]
    assert len(placed) >= 3, localisation_lines(localisations)
    for entry, true in placed:
        distance, angle = pose_error(entry.frame.camera_to_world, true)
        assert distance < 0.08 and angle < 2.0, (entry.photo.name, distance, angle)
        assert entry.inliers >= 30 and entry.frame.focal_uncertainty > 0
        assert entry.frame.depth is None and entry.frame.image_path == entry.photo.image_path
        assert entry.frame.image_size == (entry.photo.width, entry.photo.height)


def test_refinement_makes_the_placed_photos_sharp_and_solves_their_focal_length(localised):
    """The EXIF focal length is 1-2 % off (the 35 mm equivalent is rounded); the refinement
    solves it with the pose. Measured: from 1.1 % off to 0.003-0.4 %, and within 2.1-15 mm
    and 0.03-0.09 degrees: on a wall seen face-on the focal length and the distance trade
    against each other, and the photo that keeps 0.4 % of focal error is 15 mm off."""
    scan, photos, truth, localisations = localised
    placed = [(entry.frame, true, photo) for entry, true, photo
              in zip(localisations, truth, photos) if entry.frame]
    results = refine_poses([frame for frame, _, _ in placed], scan.layout, scan.frames)
    assert all(result.moved for result in results), [result.reason for result in results]
    for result, (frame, true, photo) in zip(results, placed):
        distance, angle = pose_error(result.frame.camera_to_world, true)
        assert distance < 0.025 and angle < 0.15, (frame.name, distance, angle)
        before = abs(frame.intrinsics.fx / photo.intrinsics.fx - 1)
        after = abs(result.frame.intrinsics.fx / photo.intrinsics.fx - 1)
        assert after < 0.008 and after < before + 0.002, (frame.name, before, after)


def test_photos_of_one_camera_are_refined_with_one_focal_length(localised):
    """Photos with the same EXIF focal tags and image size come from one camera: alone, each
    photo trades its focal length against its distance to the wall it faces; their focal
    lengths pooled (weighted by how well each photo pins its own) are sharper. Measured on
    the sample room's six placed photos: 1.3-7.1 mm off alone, 0.4-1.9 mm shared; this small
    scan's four: 2.1-15.2 mm alone, 1.4-5.3 mm shared."""
    scan, photos, truth, localisations = localised
    placed = [(entry.frame, true, photo) for entry, true, photo
              in zip(localisations, truth, photos) if entry.frame]
    frames = [frame for frame, _, _ in placed]
    assert len({frame.camera_id for frame in frames}) == 1 and frames[0].camera_id
    alone = refine_poses(frames, scan.layout, scan.frames,
                         PoseRefinementSettings(share_focal_length=False))
    shared = refine_poses(frames, scan.layout, scan.frames)
    assert all(result.moved for result in shared), [result.reason for result in shared]
    focals = {result.frame.intrinsics.fx for result in shared}
    assert len(focals) == 1, focals
    assert abs(focals.pop() / photos[0].intrinsics.fx - 1) < 0.002
    errors = {name: [pose_error(result.frame.camera_to_world, true)[0] for result, (_, true, _)
                     in zip(results, placed)] for name, results in (("alone", alone),
                                                                    ("shared", shared))}
    print({name: np.round(np.array(values) * 1000, 1) for name, values in errors.items()})
    assert max(errors["shared"]) < max(errors["alone"]) and max(errors["shared"]) < 0.01
    assert all("shared by the" in result.reason for result in shared)


def test_photos_of_different_cameras_keep_their_own_focal_lengths(localised):
    """Without a common camera id (other EXIF, or none) nothing is pooled."""
    from dataclasses import replace

    scan, _, _, localisations = localised
    frames = [replace(entry.frame, camera_id=f"camera {number}")
              for number, entry in enumerate(localisations) if entry.frame]
    results = refine_poses(frames[:2], scan.layout, scan.frames)
    assert len({result.frame.intrinsics.fx for result in results}) == 2
    assert not any("shared" in result.reason for result in results)


def test_a_calibrated_photo_keeps_its_focal_length(recaptured):  # noqa: F811
    scan, photos, truth = recaptured
    results = refine_poses(photos[:2], scan.layout, scan.frames)
    for result, photo in zip(results, photos):
        assert result.frame.intrinsics == photo.intrinsics


def test_a_photo_of_something_else_is_left_out_with_the_reason(recaptured, tmp_path):  # noqa: F811
    scan, _, _ = recaptured
    noise = np.random.default_rng(0).integers(0, 255, (400, 300, 3), dtype=np.uint8)
    write_jpeg(tmp_path / "elsewhere.jpg", cv2.GaussianBlur(noise, (0, 0), 2.0), 300.0)
    (entry,) = localise_photos(read_plain_photos(tmp_path), scan.frames)
    assert entry.frame is None and entry.reason
    assert localisation_lines([entry])[1].startswith("elsewhere left out: ")


def test_acquisition_uses_the_placed_photos_and_refuses_a_folder_it_cannot_place(
        recaptured, localised, tmp_path):  # noqa: F811
    from roomrecon_addon.blender.capture_plan import acquire_images
    from roomrecon_addon.core.pipeline.timing import StepClock
    from roomrecon_addon.core.settings import AcquisitionSettings

    scan, photos, _ = recaptured
    folder = plain_folder(photos, tmp_path / "photos", exif=False)
    result = acquire_images(scan, AcquisitionSettings(), StepClock(), photos=folder)
    summary = result.localisation_summary()
    assert [entry["photo"] for entry in summary] == [photo.name for photo in photos]
    assert len(result.recaptured) == sum(entry["localised"] for entry in summary) >= 3
    assert all(entry["focal_source"] == "estimated"
               or entry["focal_source"].startswith("shared by") for entry in summary)
    noise = np.random.default_rng(1).integers(0, 255, (400, 300, 3), dtype=np.uint8)
    (tmp_path / "other").mkdir()
    write_jpeg(tmp_path / "other" / "a.jpg", noise, None)
    with pytest.raises(ScanFormatError, match="none of its 1 photos could be placed"):
        acquire_images(scan, AcquisitionSettings(), StepClock(), photos=tmp_path / "other")


def test_held_out_real_keyframes_are_placed_against_the_rest(roomscanalpha, tmp_path):
    """Three keyframes of the real iPhone scan, as plain JPEGs (their EXIF has no focal
    length), placed against every other keyframe of the rest. Measured: 2.4-7.5 cm,
    0.3-0.7 degrees; focal length estimated 1.5-5 % above ARKit's."""
    scan = load_scan(roomscanalpha)
    held = [3, 23, 43]
    for index in held:
        shutil.copy(scan.frames[index].image_path, tmp_path)
    others = [frame for index, frame in enumerate(scan.frames) if index not in held][::2]
    localisations = localise_photos(read_plain_photos(tmp_path), others)
    for entry, index in zip(localisations, held):
        truth = scan.frames[index]
        assert entry.frame is not None, entry.reason
        distance, angle = pose_error(entry.frame.camera_to_world, truth.camera_to_world)
        assert distance < 0.12 and angle < 2.0, (entry.photo.name, distance, angle)
        assert entry.frame.intrinsics.fx == pytest.approx(truth.intrinsics.fx, rel=0.08)
        assert entry.focal_source == "estimated"



def test_a_placed_photo_whose_refinement_fails_is_left_out_with_the_reason(recaptured):  # noqa: F811
    """A localised pose is centimetres off: unrefined, its texture would land that far off. A
    photo with a pose of its own (focal uncertainty 0) is kept whatever its refinement did."""
    from dataclasses import replace

    from roomrecon_addon.core.texturing.pipeline import _placed

    _, photos, _ = recaptured
    placed = [replace(photo, focal_uncertainty=0.02) for photo in photos[:2]]
    changes = [{"photo": placed[0].name, "status": "refined", "reason": ""},
               {"photo": placed[1].name, "status": "kept", "reason": "only 3 matches"},
               {"photo": photos[2].name, "status": "kept", "reason": "only 4 matches"}]
    kept, images, unplaced = _placed(placed + [photos[2]], ["a", "b", "c"], changes)
    assert [photo.name for photo in kept] == [placed[0].name, photos[2].name]
    assert images == ["a", "c"]
    assert unplaced == [{"photo": placed[1].name, "faces_seen": 0, "faces_textured": 0,
                         "used": False, "pose_refinement": "kept",
                         "reason": "its pose from localisation could not be refined: "
                                   "only 3 matches"}]
    with pytest.raises(RoomReconError, match="none of the 1 photos placed by localisation"):
        _placed(placed[1:], None, changes)


def _shifted(camera_to_world: np.ndarray, metres: float) -> np.ndarray:
    """The pose moved `metres` along its camera's x axis (sideways in the picture)."""
    moved = np.array(camera_to_world, dtype=float)
    moved[:3, 3] += metres * moved[:3, 0]
    return moved


@pytest.fixture(scope="module")
def references(recaptured):  # noqa: F811
    """The small scan's frames as localisation's references (features and depth samples)."""
    scan, _, _ = recaptured
    return reference_features(scan.frames, LocalisationSettings())


def test_a_pose_that_does_not_look_like_the_scan_there_is_told_apart(recaptured,  # noqa: F811
                                                                      references):
    """Through the scan frames' depth, each photo at its true pose correlates with their
    pictures; 0.4 m to its side it does not, however many matches a repeated pattern lends
    it. Measured: these photos 0.79-0.92 at their true poses, 0.21-0.62 0.4 m aside; placed
    photos of the demo and L-shaped rooms 0.75-0.92 (2-6 cm off), one of a tiled gravel wall
    placed 0.8 m off 0.47; held-out real keyframes 0.81-0.92."""
    _, photos, truth = recaptured
    settings = LocalisationSettings()
    for photo, true in zip(photos, truth):
        image = photo_image(photo.image_path, max(photo.image_size), settings)
        right = photometric_agreement(image, photo.intrinsics, np.array(true), references,
                                      settings)
        wrong = photometric_agreement(image, photo.intrinsics, _shifted(true, 0.4),
                                      references, settings)
        assert right > settings.min_agreement, (photo.name, right)
        assert wrong is None or wrong < right - settings.agreement_margin, (photo.name, wrong)



def test_of_two_far_apart_poses_the_one_that_looks_like_the_scan_is_taken(
        recaptured, references):  # noqa: F811
    """A repeated pattern can lend a wrong pose as many matches as the right one: the
    pictures decide; a wrong pose alone is left out."""
    from roomrecon_addon.core.capture_plan.photo_localisation import _pictured, _Pose

    def candidate(camera_to_world, inliers: int) -> _Pose:
        rotation = np.asarray(camera_to_world)[:3, :3].T
        translation = -rotation @ np.asarray(camera_to_world)[:3, 3]
        return _Pose(cv2.Rodrigues(rotation)[0], translation.reshape(3, 1),
                     np.arange(400) < inliers)

    _, photos, truth = recaptured
    settings = LocalisationSettings()
    photo, true = photos[0], np.array(truth[0])
    image = photo_image(photo.image_path, max(photo.image_size), settings)
    wrong, right = candidate(_shifted(true, 0.5), 300), candidate(true, 280)
    chosen, agreement, reason = _pictured([wrong, right], photo.intrinsics, image, references,
                                          settings)
    assert chosen is right and agreement > settings.min_agreement and not reason
    chosen, agreement, reason = _pictured([wrong], photo.intrinsics, image, references,
                                          settings)
    assert chosen is None and agreement < settings.min_agreement
    assert reason.startswith("its placement does not look like the scan there")


def test_the_features_of_a_photos_halvings_are_where_they_lie_in_the_photo():
    """A retry matches a close-up photo's coarse detail too: features found in its halvings
    are given in the decoded photo's pixels. Dark blobs of known centres, large and small:
    the halvings add features, one at the centre of each large blob, as the photo's own
    features are at the centre of each blob."""
    from roomrecon_addon.core.capture_plan.photo_localisation import _photo_features

    columns, rows = np.meshgrid(np.arange(80, 640, 160), np.arange(80, 480, 160))
    centres = np.stack([columns.ravel(), rows.ravel()], axis=1) \
        + np.random.default_rng(1).uniform(-10, 10, (12, 2))
    sigmas = np.where(np.arange(12) % 2, 12.0, 3.0)
    rows, columns = np.mgrid[0:480, 0:640]
    image = np.full((480, 640), 200.0)
    for (x, y), sigma in zip(centres, sigmas):
        image -= 120 * np.exp(-((columns - x) ** 2 + (rows - y) ** 2) / (2 * sigma ** 2))
    grey = np.clip(image, 0, 255).astype(np.uint8)
    settings = LocalisationSettings()
    alone, _ = _photo_features(grey, settings)
    pixels, descriptors = _photo_features(grey, settings.retry())
    assert len(pixels) == len(descriptors) > len(alone) > 0
    halvings = pixels[len(alone):]
    assert np.all((halvings >= 0) & (halvings < [640, 480]))
    nearest = np.linalg.norm(centres[sigmas == 12.0][:, None] - halvings[None], axis=-1)
    assert np.all(nearest.min(axis=1) < 0.15), nearest.min(axis=1)
    nearest = np.linalg.norm(centres[:, None] - alone[None], axis=-1)
    assert np.all(nearest.min(axis=1) < 0.15), nearest.min(axis=1)


def _pose_at(position, inliers: np.ndarray):
    """A localisation candidate looking along +y from `position` with these inliers."""
    from roomrecon_addon.core.capture_plan.photo_localisation import _Pose

    camera_to_world = np.eye(4)
    camera_to_world[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    camera_to_world[:3, 3] = position
    rotation = camera_to_world[:3, :3].T
    return _Pose(cv2.Rodrigues(rotation)[0], (-rotation @ np.asarray(position, float))
                 .reshape(3, 1), inliers)


def test_rivals_stand_apart_from_the_best_and_from_each_other():
    """A tiled wall lends a pose one tile period off more matches than the right one: the
    right one must still be a rival (half the best's inliers of its own), once, however many
    hypotheses converged on it."""
    from roomrecon_addon.core.capture_plan.photo_localisation import _rivals

    def inliers(start: int, stop: int) -> np.ndarray:
        return (np.arange(1000) >= start) & (np.arange(1000) < stop)

    best = _pose_at([0, 0, 1.3], inliers(0, 400))
    right = _pose_at([0.8, 0, 1.3], inliers(400, 650))
    again = _pose_at([0.81, 0, 1.3], inliers(400, 640))
    weak = _pose_at([-0.8, 0, 1.3], inliers(650, 800))
    near = _pose_at([0.05, 0, 1.3], inliers(300, 700))
    assert _rivals([best, right, again, weak, near], LocalisationSettings()) == [right]


def test_a_rival_that_does_not_look_like_the_scan_makes_no_ambiguity(monkeypatch):
    """Of two far-apart poses, the one that looks like the scan is taken unless the other
    looks nearly as much like it and passes the check itself: a tile period off, the tiled
    gravel wall's photo scored 0.47, its right pose 0.66."""
    import roomrecon_addon.core.capture_plan.photo_localisation as localisation

    settings = LocalisationSettings()
    camera = localisation.Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    first = _pose_at([0, 0, 1.3], np.ones(10, bool))
    second = _pose_at([0.8, 0, 1.3], np.ones(10, bool))
    for scores, taken in (((0.47, 0.66), second), ((0.62, 0.66), None), ((0.66, 0.3), first)):
        by_x = {0.0: scores[0], 0.8: scores[1]}
        monkeypatch.setattr(localisation, "photometric_agreement",
                            lambda image, camera, pose, references, settings:
                            by_x[round(float(pose[0, 3]), 1)])
        chosen, agreement, reason = localisation._pictured([first, second], camera, None, [],
                                                           settings)
        assert chosen is taken, (scores, reason)
        assert (reason == "") == (taken is not None)
        assert taken is not None or reason.startswith("ambiguous")


def test_photos_without_exif_of_one_size_are_tried_again_at_their_shared_focal_length(
        monkeypatch):
    """Facing a wall, a wrong focal length and distance fit the matches and the pictures
    nearly as well (measured without EXIF on the L-shaped room: three of 13 placed photos
    at 1049-1253 px, 0.4-0.9 m off, the rest at 1503-1528 px; true 1536 px). The photos of
    one size share the median of their focal lengths: the outlier and the photo left out
    are tried with it, and the outlier's new placement is kept where it is about as good.
    A photo of another size keeps its own."""
    import roomrecon_addon.core.capture_plan.photo_localisation as localisation
    from roomrecon_addon.core.formats.exif import ExifCamera
    from roomrecon_addon.core.formats.plain_photos import PlainPhoto
    from roomrecon_addon.core.scan import Frame, Intrinsics

    def placed(photo: PlainPhoto, fx: float, inliers: int, agreement: float, source: str):
        camera = Intrinsics(fx, fx, (photo.width - 1) / 2, (photo.height - 1) / 2,
                            photo.width, photo.height)
        frame = Frame(photo.name, photo.image_path, camera, np.eye(4), 0.0)
        return localisation.Localisation(photo, frame, inliers, 500, source,
                                         agreement=agreement)

    photos = [PlainPhoto(f"photo_{i}", Path(f"photo_{i}.jpg"), 1920, 1440, ExifCamera())
              for i in range(6)] + [PlainPhoto("other", Path("other.jpg"), 800, 600,
                                               ExifCamera())]
    first = [placed(photos[0], 1510, 300, 0.9, "estimated"),
             placed(photos[1], 1520, 300, 0.9, "estimated"),
             placed(photos[2], 1500, 300, 0.9, "estimated"),
             placed(photos[3], 1050, 300, 0.93, "estimated"),
             localisation.Localisation(photos[4], None, 20, 500, "estimated", "too few"),
             placed(photos[5], 1250, 300, 0.95, "estimated"),
             placed(photos[6], 500, 300, 0.9, "estimated")]
    tried = []

    def again(photo, features, settings, focal):
        tried.append((photo.name, focal[0]))
        agreement = {"photo_3": 0.92, "photo_4": 0.8, "photo_5": 0.7}[photo.name]
        return placed(photo, focal[0], 290, agreement, focal[1])

    monkeypatch.setattr(localisation, "localise_photo", again)
    result = localisation._with_shared_focals(first, [], LocalisationSettings())
    assert sorted(tried) == [("photo_3", 1500.0), ("photo_4", 1500.0), ("photo_5", 1500.0)]
    assert [entry.frame.intrinsics.fx for entry in result] == \
        [1510, 1520, 1500, 1500, 1500, 1250, 500]
    assert result[3].focal_source == "shared by 5 photos of this size"
