"""View selection on the simulated sample room, against the simulator's exact geometry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.texturing.mrf import NONE, energy, solve_lbp, refine_icm
from roomrecon_addon.core.texturing.view_selection import select_face_views
from roomrecon_addon.core.texturing.views import ViewSettings, open3d_ray_blocker, view_candidates

bpy = pytest.importorskip("bpy")
pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def processed(small_sample_processed):
    """The small sample scan and its mesh processing result."""
    return small_sample_processed


@pytest.fixture(scope="module")
def selection_and_truth(small_sample_scan, processed):
    from roomrecon_addon.core.simulation.geometry import room_geometry
    from roomrecon_addon.core.simulation.room import room_from_document

    scan, result = processed
    combined = result.combined
    selection = select_face_views(combined, scan.frames, open3d_ray_blocker(combined))
    room = room_from_document(json.loads((small_sample_scan / "gt" / "room.json").read_text()))
    truth = [np.array(f["true_camera_to_world"]) for f in
             json.loads((small_sample_scan / "gt" / "frames.json").read_text())["frames"]]
    return scan, combined, selection, room_geometry(room), truth


@pytest.fixture(scope="module")
def exact_photos(small_sample_scan, processed, tmp_path_factory):
    """One sharp photo per planned sub-plane, with exact poses (placement noise only),
    rendered from textures at 200 px/m (finer than the scan's 100 px/m truth)."""
    from roomrecon_addon.blender.capture_plan import bvh_line_of_sight
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.capture_plan.plan import plan_capture, write_plan
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    scan, result = processed
    folder = tmp_path_factory.mktemp("exact")
    plan = plan_capture(scan.layout, scan.k_average(),
                        line_of_sight=bvh_line_of_sight(result.filtered))
    write_plan(plan, folder / "plan.json")
    photos = recapture(small_sample_scan, folder / "plan.json", folder / "photos",
                       settings=RecaptureSettings(width=480, height=640, pose_error_m=0.0,
                                                  pose_error_deg=0.0),
                       pixels_per_metre=200)
    return load_scan(photos).frames


def test_faces_behind_furniture_get_no_texture_from_views_it_hides_them_in(selection_and_truth):
    scan, combined, selection, geometry, truth = selection_and_truth
    centroids = combined.face_centroids()
    walls = combined.labels >= 0
    chosen = np.nonzero(walls & (selection.labels != NONE))[0]
    hidden = 0
    for face in chosen:
        camera = truth[selection.labels[face] - 1][:3, 3]
        towards = centroids[face] - camera
        distance = np.linalg.norm(towards)
        t, _ = geometry.cast(camera[None], (towards / distance)[None], planes=False, boxes=True)
        hidden += t[0] < distance - 0.05
    assert hidden / len(chosen) < 0.005, f"{hidden} of {len(chosen)} layout faces textured " \
                                         "from a view in which furniture hides them"


def test_most_of_the_walls_are_textured(selection_and_truth):
    """Walls within 45 degrees of some frame; floor and ceiling, seen obliquely by a handheld
    walk, are left to SampleMode as in the paper."""
    scan, combined, selection, _, _ = selection_and_truth
    walls = (combined.labels >= 0) & (combined.labels < len(scan.layout.walls))
    assert np.mean(selection.labels[walls] != NONE) > 0.75


def test_the_labelling_energy_is_within_1_percent_of_a_long_run(selection_and_truth):
    _, _, selection, _, _ = selection_and_truth
    long_run = refine_icm(selection.problem, solve_lbp(selection.problem, iterations=300),
                          sweeps=50)
    reference = energy(selection.problem, long_run)
    assert selection.energy <= reference * 1.01


def test_with_exact_poses_and_a_sharp_photo_per_wall_each_wall_reproduces_its_truth(
        small_sample_scan, processed, exact_photos):
    """The acceptance of texturing: ours-mvstex, pose refinement off (the poses are exact),
    seam leveling on; every wall's plane image against gt/planes, masked where the
    simulator says furniture stands close in front of it."""
    import cv2

    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh
    from roomrecon_addon.core.texturing.plane_lookup import plane_image

    scan, result = processed
    combined = result.combined
    textured = texture_mesh(combined, exact_photos, TexturingSettings(pose_refinement="off"),
                            scan.layout, open3d_ray_blocker(combined))
    assert textured.views_used == len(exact_photos)
    planes = small_sample_scan / "gt" / "planes"
    for index, frame in enumerate(layout_plane_frames(scan.layout)[:len(scan.layout.walls)]):
        image, seen = plane_image(frame, combined, textured.atlas,
                                  np.nonzero(combined.labels == index)[0], 100)
        truth = cv2.cvtColor(cv2.imread(str(planes / f"{frame.name}.png")), cv2.COLOR_BGR2RGB)
        hidden = cv2.imread(str(planes / f"{frame.name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
        compared = seen & ~hidden
        assert compared.mean() > 0.6, frame.name
        assert psnr(image, truth / 255.0, compared) >= 30.0, frame.name


def test_mvstex_from_the_scan_frames_keeps_each_planes_colour_and_invents_no_exposure(
        processed):
    """Many views, many seams: leveling leaves every plane's mean colour within 3 levels of
    its photos' (report.json's mean_colours), and exposure compensation finds the one
    exposure the simulator used (every gain within 3 % of 1)."""
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh

    scan, result = processed
    combined = result.combined
    textured = texture_mesh(combined, scan.frames[::3], TexturingSettings(method="mvstex"),
                            scan.layout, open3d_ray_blocker(combined))
    summary = textured.summary()
    colours = summary["seam_leveling"]["mean_colours"]
    assert {"wall_00", "floor", "objects"} <= set(colours)
    for name, colour in colours.items():
        assert np.abs(np.subtract(colour["after"], colour["before"])).max() <= 3.0, name
    gains = np.array(list(summary["exposure"]["gains"].values()))
    assert np.abs(gains - 1.0).max() < 0.03, gains.round(3)


def test_scan_frames_texture_what_the_photos_miss_and_photos_win_where_they_see(
        small_sample_scan, processed, exact_photos):
    """Photos of one wall only (a user who took few): the other walls, the floor and the
    ceiling are textured from the scan frames wherever any frame sees them (report.json's
    sources), every face a photo sees keeps a photo, and a wall textured from the scan
    still resembles its truth."""
    import cv2

    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh
    from roomrecon_addon.core.texturing.plane_lookup import plane_image

    scan, result = processed
    combined = result.combined
    frames = layout_plane_frames(scan.layout)
    looks_at_wall_0 = [p for p in exact_photos
                       if np.dot(p.view_direction, -frames[0].normal) > 0.9]
    assert looks_at_wall_0
    blocked = open3d_ray_blocker(combined)
    textured = texture_mesh(combined, looks_at_wall_0, TexturingSettings(pose_refinement="off"),
                            scan.layout, blocked, scan.frames[::3], scan_frames=scan.frames)
    summary = textured.summary()
    sources = summary["sources"]
    assert summary["photos"] == len(looks_at_wall_0) and summary["fill_frames"]
    assert sources["wall_00"]["photo"] > 0.8, sources["wall_00"]
    anywhere = view_candidates(combined, scan.frames, blocked, ViewSettings(max_angle_deg=75))
    seen_by_scan = np.zeros(combined.face_count, bool)
    seen_by_scan[anywhere.faces] = True
    areas = combined.face_areas()
    for label, name in enumerate(("wall_01", "wall_02", "wall_03", "floor", "ceiling"), 1):
        part = combined.labels == label
        seen_share = areas[part & seen_by_scan].sum() / areas[part].sum()
        assert sources[name]["photo"] < 0.1, (name, sources[name])
        assert sources[name]["scan"] >= seen_share - 0.03, (name, sources[name], seen_share)
    assert all(entry["used"] for entry in summary["photo_usage"])
    selection = textured.selection
    photo_faces = np.unique(selection.candidates.faces[selection.candidates.views
                                                       < len(looks_at_wall_0)])
    assert np.all(selection.labels[photo_faces] - 1 < len(looks_at_wall_0))
    planes = small_sample_scan / "gt" / "planes"
    image, seen = plane_image(frames[2], combined, textured.atlas,
                              np.nonzero(combined.labels == 2)[0], 100)
    truth = cv2.cvtColor(cv2.imread(str(planes / f"{frames[2].name}.png")), cv2.COLOR_BGR2RGB)
    hidden = cv2.imread(str(planes / f"{frames[2].name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert (seen & ~hidden).mean() > 0.6
    assert psnr(image, truth / 255.0, seen & ~hidden) >= 20.0


def test_photos_without_depth_report_the_faces_the_scan_contradicted(processed, exact_photos):
    """Exact photos stripped of their depth are checked against the scan's colours: each
    reports how many of its faces the scan contradicted, and on this room, whose photos are
    exact, few (the table's and the box's faces the photos see past, at most a tenth)."""
    from dataclasses import replace

    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh

    scan, result = processed
    plain = [replace(photo, depth=None, depth_intrinsics=None) for photo in exact_photos]
    textured = texture_mesh(result.combined, plain, TexturingSettings(pose_refinement="off"),
                            scan.layout, open3d_ray_blocker(result.combined), scan.frames[::3],
                            scan_frames=scan.frames)
    usage = textured.summary()["photo_usage"]
    assert len(usage) == len(plain)
    for entry in usage:
        assert 0 <= entry["faces_contradicted_by_scan"] <= 0.1 * max(entry["faces_seen"], 1), \
            entry
    with_depth = texture_mesh(result.combined, exact_photos[:1],
                              TexturingSettings(pose_refinement="off"), scan.layout,
                              open3d_ray_blocker(result.combined), scan.frames[::3],
                              scan_frames=scan.frames)
    assert "faces_contradicted_by_scan" not in with_depth.summary()["photo_usage"][0]
