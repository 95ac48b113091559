"""Pose refinement of texture photos against the layout, checked on a simulated room whose
true poses are known."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.texturing.pose_refinement import refine_poses, register_to_planes

#: Capture-plan cameras facing two walls and the floor of the sample room (5 x 4 x 2.6 m).
PLAN = [([0.31, 2.0, 1.3], [1.0, 0.0, 0.0]), ([1.25, 2.93, 1.3], [0.0, -1.0, 0.0]),
        ([3.75, 2.93, 1.3], [0.0, -1.0, 0.0]), ([3.75, 1.07, 1.3], [0.0, 1.0, 0.0])]


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (degrees) between two camera-to-world poses."""
    cosine = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return (float(np.linalg.norm(a[:3, 3] - b[:3, 3])),
            float(np.degrees(np.arccos(np.clip(cosine, -1, 1)))))


def texture_resolution(scan_folder: Path) -> int:
    """The pixels per metre a simulated scan's plane textures were rendered from (the size of
    its ground-truth plane images)."""
    import cv2

    from roomrecon_addon.core.plane_frames import layout_plane_frames

    frame = layout_plane_frames(load_scan(scan_folder).layout)[0]
    image = cv2.imread(str(Path(scan_folder) / "gt" / "planes" / f"{frame.name}.png"),
                       cv2.IMREAD_UNCHANGED)
    return round(image.shape[1] / frame.width)


@pytest.fixture(scope="module")
def recaptured(small_sample_scan, tmp_path_factory):
    """Photos at the plan's cameras, reported 2 cm and 0.4 degrees off their true poses (no
    depth, as a phone's still photos), lossless like the scan's keyframes: from JPEG photos
    the frontal photo of the far wall ends at 3.4 mm and 0.08 degrees instead of 0.6 mm and
    0.02 (its references see that wall alone: a pan of the camera and a slide along the wall
    look alike).

    The photos are rendered from the planes' textures at the scan's resolution (100 px/m).
    The simulator samples a texture at its texel centres, unfiltered, so at another
    resolution the pictures' details, plank seams and grout land up to half a scan texel
    (5 mm) elsewhere: another room, at the scale the matches work at (200 px/m averaged down
    to 100 px/m, the worst 1 % of a wall's or the floor's texels are 6 to 22 grey levels
    off, some over 100). From 200 px/m textures the exact poses were pulled 1.4 to 3.8 mm
    off (up to 1 px of the photos' view; up to 10 mm over recapture seeds 3 to 9) instead of
    0.7 to 1.5 mm (0.3 px; up to 5 mm)."""
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    folder = tmp_path_factory.mktemp("pose_refinement")
    plan = folder / "capture_plan.json"
    plan.write_text(json.dumps({"subplanes": [
        {"position": p, "view_direction": d, "up": [0, 0, 1]} for p, d in PLAN]}))
    settings = RecaptureSettings(width=600, height=800, pose_error_m=0.02, pose_error_deg=0.4)
    out = recapture(small_sample_scan, plan, folder / "photos", seed=3, settings=settings,
                    pixels_per_metre=texture_resolution(small_sample_scan))
    truth = json.loads((out / "gt" / "recaptured.json").read_text())["true_camera_to_world"]
    photos = [replace(p, depth=None) for p in load_scan(out).frames]
    return load_scan(small_sample_scan), photos, [np.array(t) for t in truth]


def test_refined_photo_poses_are_much_closer_to_the_truth(recaptured):
    """On this small scan (320x240 frames) the references' registrations are good to a few
    millimetres; the full-size sample room does better (see the module's measurements)."""
    scan, photos, truth = recaptured
    results = refine_poses(photos, scan.layout, scan.frames)
    refined = [r for r in results if r.moved]
    assert len(refined) >= 3, [r.reason for r in results]
    for result, photo, true_pose in zip(results, photos, truth):
        before = pose_error(photo.camera_to_world, true_pose)
        after = pose_error(result.frame.camera_to_world, true_pose)
        if result.moved:
            assert after[0] < 0.5 * before[0] and after[1] < 0.5 * before[1], (before, after)
            assert after[0] < 0.01 and after[1] < 0.15, after
            assert result.translation_m > 0 and result.inliers >= 25
        assert photo.camera_to_world is not result.frame.camera_to_world


def test_a_photo_far_off_is_tracked_again_from_its_first_solve(recaptured):
    """7 cm and 2 degrees off, the plane warps start many pixels wrong: the corners are
    tracked again from the first solve. Tracked once, the worst photo stayed 4.4 mm and 0.10
    degrees off; tracked again, every photo is within 3.2 mm and 0.06 degrees."""
    from roomrecon_addon.core.simulation.capture import perturb_pose
    from roomrecon_addon.core.texturing.pose_refinement import PoseRefinementSettings

    scan, photos, truth = recaptured
    rng = np.random.default_rng(7)

    def unit() -> np.ndarray:
        vector = rng.normal(size=3)
        return vector / np.linalg.norm(vector)

    far = [replace(p, camera_to_world=perturb_pose(t, 0.07 * unit(), np.radians(2.0) * unit()))
           for p, t in zip(photos, truth)]
    errors = {}
    for rounds in (1, 2):
        results = refine_poses(far, scan.layout, scan.frames,
                               replace(PoseRefinementSettings(), rounds=rounds))
        assert all(r.moved for r in results), [r.reason for r in results]
        errors[rounds] = np.array([pose_error(r.frame.camera_to_world, t)
                                   for r, t in zip(results, truth)])
    assert errors[2][:, 0].max() < 0.006 and errors[2][:, 1].max() < 0.12, errors[2]
    assert np.all(errors[2].mean(axis=0) < errors[1].mean(axis=0)), errors
    assert errors[2][:, 0].max() < errors[1][:, 0].max(), errors


def test_an_exact_photo_pose_stays_put(recaptured):
    """It moves no further than the method's own error on this scan, and lands where the
    refinement from the perturbed pose lands.

    Not on the very spot: the two pick their references and track their corners from
    different poses, and differ mostly along the slide-and-turn that a photo of one wall
    hardly sees (the joint solve's spread there is 3 to 5 mm; a 3.2 mm gap moved the photo's
    view of the room by 0.1 px, median). Here the gaps are at most 1.65 mm and 0.033 degrees
    (at most 1.9 mm and 0.035 degrees over recapture seeds 3 to 9). A run repeats to the bit
    on one machine (threads or not), but not across CPUs: OpenCV's CPU-dispatched code (IPP,
    SIMD) turns a few of the simulated photos' pixels by one grey level and the tracks' last
    bits; with IPP or OpenCV's optimisations off the gaps moved by up to 0.06 mm. Photos from
    textures finer than the scan's (see `recaptured`) had a 3.2 mm gap, which those flips
    moved by 0.4 mm: it failed on AMD EPYC and passed on Intel Xeon."""
    scan, photos, truth = recaptured
    exact = [replace(p, camera_to_world=t) for p, t in zip(photos, truth)]
    from_exact = refine_poses(exact, scan.layout, scan.frames)
    from_perturbed = refine_poses(photos, scan.layout, scan.frames)
    for result, other in zip(from_exact, from_perturbed):
        assert result.translation_m < 0.01 and result.rotation_deg < 0.15, result
        if result.moved and other.moved:
            gap = pose_error(result.frame.camera_to_world, other.frame.camera_to_world)
            assert gap[0] < 0.003 and gap[1] < 0.05, gap


def test_faint_paint_keeps_its_tracks(recaptured):
    """Lucas-Kanade gives up on windows of faint texture below an eigenvalue threshold:
    OpenCV's default dropped most corners of the painted walls. Measured here: 2738 of the
    four photos' tracks agree with the solve at OpenCV's 1e-4, 5572 at ours (the two photos of
    the painted wall 807 -> 2426 and 441 -> 1528), every photo within 2.9 mm either way; on the
    L-shaped room's plaster walls, photos refined from their true poses to 6.6-7.3 mm with
    64-139 tracks and to 1.6-4.5 mm with 465-1128."""
    from roomrecon_addon.core.texturing.pose_refinement import PoseRefinementSettings

    scan, photos, truth = recaptured
    inliers = {}
    for threshold in (1e-4, PoseRefinementSettings().track_min_eigenvalue):
        settings = replace(PoseRefinementSettings(), track_min_eigenvalue=threshold)
        results = refine_poses(photos, scan.layout, scan.frames, settings)
        assert all(r.moved for r in results), [r.reason for r in results]
        for result, true_pose in zip(results, truth):
            assert pose_error(result.frame.camera_to_world, true_pose)[0] < 0.005
        inliers[threshold] = np.array([r.inliers for r in results])
    faint, ours = inliers[1e-4], inliers[PoseRefinementSettings().track_min_eigenvalue]
    assert ours.sum() > 1.6 * faint.sum(), (faint, ours)


def test_a_photo_with_nothing_to_match_keeps_its_pose(recaptured, tmp_path):
    import cv2

    scan, photos, _ = recaptured
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((800, 600, 3), 128, np.uint8))
    photo = replace(photos[0], image_path=blank)
    result = refine_poses([photo], scan.layout, scan.frames)[0]
    assert not result.moved and result.translation_m == 0 and result.rotation_deg == 0
    assert "match" in result.reason
    np.testing.assert_array_equal(result.frame.camera_to_world, photo.camera_to_world)


def test_scan_frames_register_to_the_planes_they_see(small_sample_scan):
    scan = load_scan(small_sample_scan)
    truth = json.loads((Path(small_sample_scan) / "gt" / "frames.json").read_text())["frames"]
    before, after = [], []
    for frame, true in zip(scan.frames, truth):
        result, anchored = register_to_planes(frame, scan.layout)
        if anchored:
            before.append(pose_error(frame.camera_to_world, np.array(true["true_camera_to_world"])))
            after.append(pose_error(result.frame.camera_to_world,
                                    np.array(true["true_camera_to_world"])))
    assert len(after) >= 5
    assert np.median(np.array(after)[:, 0]) < 0.004
    assert np.median(np.array(after)[:, 0]) < 0.5 * np.median(np.array(before)[:, 0])



def test_scan_frames_refined_as_photos_get_closer_to_the_truth(small_sample_scan):
    """The C_sampled case: frames with depth start from their registration to the planes and
    are then tracked into the other frames."""
    scan = load_scan(small_sample_scan)
    truth = json.loads((Path(small_sample_scan) / "gt" / "frames.json").read_text())["frames"]
    true_poses = {t["name"]: np.array(t["true_camera_to_world"]) for t in truth}
    frames = scan.frames[::6]
    results = refine_poses(frames, scan.layout, scan.frames)
    before = np.array([pose_error(f.camera_to_world, true_poses[f.name]) for f in frames])
    after = np.array([pose_error(r.frame.camera_to_world, true_poses[r.frame.name])
                      for r in results])
    assert sum(r.moved for r in results) >= 0.8 * len(frames)
    assert np.median(after[:, 0]) < 0.5 * np.median(before[:, 0])
    assert np.median(after[:, 1]) < 0.5 * np.median(before[:, 1])


def test_registrations_are_shared_between_pose_refinement_and_gap_filling(recaptured):
    """Gap filling registers frames pose refinement registered as references: given the
    same PlaneRegistrations, those are looked up, not worked out again, and come out the
    same as registered afresh; registrations made with other settings are refused."""
    from dataclasses import replace as changed

    import roomrecon_addon.core.texturing.pose_refinement.registration as registration
    from roomrecon_addon.core.texturing.pose_refinement import (PlaneRegistrations,
                                                                PoseRefinementSettings,
                                                                register_frames)

    scan, photos, _ = recaptured
    shared = PlaneRegistrations(scan.layout)
    refine_poses(photos[:2], scan.layout, scan.frames, registrations=shared)
    known = [frame for frame in scan.frames if frame in shared]
    assert known
    calls, original = [], registration.register
    registration.register = lambda *args: calls.append(args[0].name) or original(*args)
    try:
        reused = register_frames(known, scan.layout, registrations=shared)
    finally:
        registration.register = original
    assert calls == []
    for again, fresh in zip(reused, register_frames(known, scan.layout)):
        np.testing.assert_array_equal(again.frame.camera_to_world, fresh.frame.camera_to_world)
    with pytest.raises(ValueError, match="other pose refinement settings"):
        register_frames(known, scan.layout, changed(PoseRefinementSettings(), rounds=1), shared)


def test_images_given_as_a_function_are_fetched_once_and_refine_alike(recaptured):
    """The texturing step decodes the photos while the references are registered: refine_poses
    then takes a function that returns them."""
    from roomrecon_addon.core.texturing.views import read_rgb8_images

    scan, photos, _ = recaptured
    images, calls = read_rgb8_images(photos[:2]), []

    def fetch():
        calls.append(1)
        return images

    from_function = refine_poses(photos[:2], scan.layout, scan.frames, images=fetch)
    from_list = refine_poses(photos[:2], scan.layout, scan.frames, images=images)
    assert calls == [1]
    for a, b in zip(from_function, from_list):
        np.testing.assert_allclose(a.frame.camera_to_world, b.frame.camera_to_world, atol=1e-9)
        assert a.status == b.status


def test_floor_and_ceiling_samples_register_to_the_issue_target(small_sample_scan, tmp_path):
    """No scan frame sees the middle of a ceiling, so the plan takes the floor and ceiling
    samples in a corner: their depth then pins every direction of the pose to the floor or
    ceiling and the two walls. From the default drift (1 cm, 0.2 degrees) they land within
    3 mm and 0.05 degrees of the truth."""
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.capture_plan.plan import plan_capture, write_plan
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    scan = load_scan(small_sample_scan)
    plan = plan_capture(scan.layout, scan.k_average())
    plan.subplanes = [s for s in plan.subplanes if "sample" in s.flags]
    write_plan(plan, tmp_path / "capture_plan.json")
    out = recapture(small_sample_scan, tmp_path / "capture_plan.json", tmp_path / "photos",
                    seed=5, settings=RecaptureSettings(width=600, height=800),
                    pixels_per_metre=100)
    truth = json.loads((out / "gt" / "recaptured.json").read_text())["true_camera_to_world"]
    photos = load_scan(out).frames
    for result, photo, true_pose in zip(refine_poses(photos, scan.layout, scan.frames), photos,
                                        truth):
        plane = "floor" if photo.camera_to_world[2, 2] < 0 else "ceiling"
        registration, anchored = register_to_planes(photo, scan.layout)
        assert anchored and set(registration.references) == {"wall_00", "wall_03", plane}
        assert "pins every direction" in result.reason, result.reason
        before = pose_error(photo.camera_to_world, np.array(true_pose))
        after = pose_error(result.frame.camera_to_world, np.array(true_pose))
        assert before[0] > 0.005 and after[0] <= 0.003 and after[1] <= 0.05, (before, after)


def test_a_sliver_of_a_plane_does_not_count_as_seen():
    """A plane holding under 2 % of the depth points (seen edge-on, or points misassigned
    near a corner) must not anchor the direction along it: those points are dropped."""
    from roomrecon_addon.core.texturing.pose_refinement.registration import _well_supported

    index = np.array([0] * 990 + [1] * 10 + [2] * 60)
    on_plane = np.ones(len(index), bool)
    on_plane[:5] = False
    kept = _well_supported(index, on_plane)
    assert not kept[:5].any() and kept[5:990].all()
    assert not kept[990:1000].any() and kept[1000:].all()


def test_a_large_jpeg_is_decoded_reduced_to_the_matching_scale(tmp_path):
    """A 1920x1440 JPEG is matched at 960x720: decoded at half size (several times quicker
    than decoding it whole), the same image as the whole one scaled down."""
    import cv2

    from roomrecon_addon.core.scan import Frame, Intrinsics
    from roomrecon_addon.core.texturing.pose_refinement.images import grey_image

    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (1440, 1920)).astype(np.uint8), (0, 0), 3)
    path = tmp_path / "frame.jpg"
    cv2.imwrite(str(path), texture, [cv2.IMWRITE_JPEG_QUALITY, 95])
    frame = Frame("frame", path, Intrinsics(1400, 1400, 959.5, 719.5, 1920, 1440), np.eye(4), 0)
    grey, scale = grey_image(frame, 960)
    whole = cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (960, 720),
                       interpolation=cv2.INTER_AREA)
    assert grey.shape == (720, 960) and scale == 0.5
    assert np.abs(grey.astype(float) - whole).mean() < 1.0
    small, small_scale = grey_image(frame, 700)
    assert small.shape == (525, 700) and small_scale == pytest.approx(700 / 1920)


def test_a_jpegs_grey_is_its_own_luma_even_when_its_rgb_is_at_hand(tmp_path):
    """Pose refinement tracks a JPEG photo in the luma its decoder gives, not in grey made
    again from the decoded RGB (rounded and clipped on the way); a PNG's decoded RGB is
    used as it is given."""
    import cv2

    from roomrecon_addon.core.scan import Frame, Intrinsics
    from roomrecon_addon.core.texturing.pose_refinement.images import grey_image

    rng = np.random.default_rng(1)
    colour = cv2.GaussianBlur(rng.uniform(0, 255, (480, 640, 3)).astype(np.uint8), (0, 0), 2)
    camera = Intrinsics(500, 500, 319.5, 239.5, 640, 480)
    for name in ("photo.jpg", "photo.png"):
        cv2.imwrite(str(tmp_path / name), colour)
        frame = Frame("photo", tmp_path / name, camera, np.eye(4), 0)
        given = np.full((480, 640, 3), 7, np.uint8)
        grey, _ = grey_image(frame, 640, given)
        if name.endswith(".jpg"):
            luma = cv2.imread(str(tmp_path / name), cv2.IMREAD_GRAYSCALE)
            np.testing.assert_array_equal(grey, luma)
        else:
            assert np.all(grey == 7)
