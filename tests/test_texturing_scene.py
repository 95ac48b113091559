"""View selection on the simulated sample room, against the simulator's exact geometry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.texturing.mrf import NONE, energy, solve_lbp, refine_icm
from roomrecon_addon.core.texturing.view_selection import select_face_views
from roomrecon_addon.core.texturing.views import open3d_ray_blocker

bpy = pytest.importorskip("bpy")
pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def selection_and_truth(small_sample_scan):
    from roomrecon_addon.blender.mesh_processing import mathutils_cdt
    from roomrecon_addon.core.fusion import fused_mesh
    from roomrecon_addon.core.mesh_processing import MeshProcessingSettings, process_mesh
    from roomrecon_addon.core.simulation.geometry import room_geometry
    from roomrecon_addon.core.simulation.room import room_from_document
    from roomrecon_addon.core.timing import StepClock

    scan = load_scan(small_sample_scan)
    processed = process_mesh(scan.layout, fused_mesh(scan.frames), MeshProcessingSettings(),
                             mathutils_cdt, StepClock())
    combined = processed.combined
    selection = select_face_views(combined, scan.frames, open3d_ray_blocker(combined))
    room = room_from_document(json.loads((small_sample_scan / "gt" / "room.json").read_text()))
    truth = [np.array(f["true_camera_to_world"]) for f in
             json.loads((small_sample_scan / "gt" / "frames.json").read_text())["frames"]]
    return scan, combined, selection, room_geometry(room), truth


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
