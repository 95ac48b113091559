"""batch/run.py: exit codes, one-line errors, and the report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, realdata_path
from roomrecon_addon.core.pipeline.steps import TIMINGS

pytest.importorskip("bpy")


def run_batch(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), *args],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def test_real_scan_runs_end_to_end_and_writes_the_room_and_the_report(tmp_path):
    from roomrecon_addon.core.export.gltf_check import summarize

    out = tmp_path / "real"
    config = tmp_path / "settings.json"
    config.write_text(json.dumps({"plane2image": {"pixels_per_metre": 150.0},
                                  "texturing": {"pose_refinement": "off"}}))
    result = run_batch("--scan", str(realdata_path("roomscanalpha")), "--out", str(out),
                       "--config", str(config))
    assert result.returncode == 0, result.stderr
    assert list(TIMINGS) == ["import", "fusion", "layout_estimation", "layout_fitting",
                             "layout_parsing", "loop_check", "form_floor_ceiling",
                             "mesh_processing", "blur", "localisation", "capture_plan",
                             "texturing", "plane2image", "post_texturing", "export"]
    # It has a layout, and no photos without poses to localise.
    steps = [step for step in TIMINGS if step not in ("layout_estimation", "localisation")]
    for step in steps:
        assert f"[{TIMINGS.index(step) + 1}/{len(TIMINGS)}] {step} done in" in result.stdout
    texturing = TIMINGS.index("texturing") + 1
    assert f"[{texturing}/{len(TIMINGS)}] texturing: showing the result done in" in result.stdout
    assert "layout_estimation" not in result.stdout and "localisation" not in result.stdout
    report = json.loads((out / "report.json").read_text())
    scan = report["scan"]
    assert (scan["format"], scan["frames"], scan["walls"], scan["closed"]) == \
        ("arkit-keyframes", 60, 6, True)
    assert scan["floor_height"] == pytest.approx(-1.33, abs=0.03)
    assert scan["ceiling_height"] == pytest.approx(1.67, abs=0.02)
    assert report["timings_ms"]["import"] > 0
    assert set(report["timings_ms"]) == set(steps) | {"total"}
    mesh = report["mesh"]
    assert mesh["closed"] and mesh["original_faces"] > 100_000
    assert 0 < mesh["filtering"]["kept"] < mesh["original_faces"]
    assert report["counts"]["faces"] == mesh["combined_faces"]
    capture = report["capture"]
    assert capture["source"] == "scan frames" and capture["sampled"] > 0
    assert {f"wall_{i:02d}" for i in range(6)} <= set(capture["coverage"])
    assert all(p["covered"] == p["total"] for p in capture["coverage"].values())
    plan = json.loads((out / "capture_plan.json").read_text())
    assert len(plan["subplanes"]) == capture["subplanes"]
    texturing = report["texturing"]
    assert texturing["method"] == "ours-mvstex" and texturing["views_used"] > 0
    assert 0.2 < texturing["textured_share"] <= 1.0
    for name, shares in texturing["sources"].items():
        assert shares["photo"] + shares["scan"] + shares["untextured"] == \
            pytest.approx(1.0, abs=1e-3), name
    assert texturing["sources"]["floor"]["scan"] > 0.3, "scan frames fill what photos miss"
    for name, colour in texturing["seam_leveling"]["mean_colours"].items():
        shift = np.abs(np.subtract(colour["after"], colour["before"])).max()
        assert shift <= 3.0, f"leveling moved {name}'s mean colour {shift:.1f} levels"
    assert len(texturing["photo_usage"]) == texturing["photos"]
    registration = json.loads((out / "refined_transforms.json").read_text())
    assert len(registration["frames"]) == texturing["photos"] + len(texturing["fill_frames"])
    assert all(Path(entry["file_path"]).is_file() for entry in registration["frames"])
    room = summarize(out / "room.glb")
    assert room.mesh_count == 8 and len(room.images) == 8
    planes = {Path(path).stem for path in report["outputs"]["planes"].values()}
    assert planes == {f"wall_{i:02d}" for i in range(6)} | {"floor", "ceiling"}
    assert all((out / "planes" / f"{name}.png").is_file() for name in planes)
    assert all((out / "plane2image" / f"{name}.png").is_file() for name in planes)
    assert mesh["layout_source"] == "given"


def test_a_real_scan_without_a_layout_gets_one_estimated_and_runs_to_the_room(tmp_path):
    """The iPhone scan with its corner annotation removed (the scan's files linked, never
    written): a closed layout estimated from the fused mesh, and the whole pipeline."""
    from roomrecon_addon.core.export.gltf_check import summarize

    source = realdata_path("roomscanalpha")
    scan = tmp_path / "scan"
    scan.mkdir()
    for name in ("images", "depth", "poses"):
        (scan / name).symlink_to(source / name)
    metadata = json.loads((source / "metadata.json").read_text())
    del metadata["corner_annotation"]
    (scan / "metadata.json").write_text(json.dumps(metadata))
    config = tmp_path / "settings.json"
    config.write_text(json.dumps({"plane2image": {"pixels_per_metre": 100.0},
                                  "texturing": {"pose_refinement": "off"}}))
    out = tmp_path / "out"
    result = run_batch("--scan", str(scan), "--out", str(out), "--config", str(config))
    assert result.returncode == 0, result.stderr
    assert "the scan has no layout: mesh processing estimates one" in result.stdout
    assert f"[3/{len(TIMINGS)}] layout_estimation done in" in result.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["scan"]["walls"] == 0
    mesh = report["mesh"]
    assert mesh["layout_source"] == "estimated" and mesh["closed"]
    walls = mesh["layout_walls"]
    assert walls >= 4
    layout = json.loads((out / "layout.json").read_text())
    assert layout["closed"] and len(layout["corners"]) == walls
    room = summarize(out / "room.glb")
    assert room.mesh_count == walls + 2 and len(room.images) == walls + 2


def test_runs_the_way_blender_runs_it(tmp_path):
    """`blender -b -P batch/run.py -- ...`: argv holds Blender's own arguments, and the
    script's folder is not on sys.path."""
    scan = realdata_path("roomplan", "libroom", "Room.usdz")
    code = ("import runpy, sys; "
            f"sys.argv = ['blender', '-b', '-P', 'batch/run.py', '--', '--scan', {str(scan)!r}, "
            f"'--out', {str(tmp_path)!r}]; "
            "runpy.run_path('batch/run.py', run_name='__main__')")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=300)
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "report.json").read_text())["scan"]["walls"] == 7


def test_help_describes_the_options():
    result = run_batch("--help")
    assert result.returncode == 0 and "--scan" in result.stdout and "--out" in result.stdout


def test_bad_input_exits_non_zero_with_one_line_naming_the_file(tmp_path):
    scan = tmp_path / "scan"
    scan.mkdir()
    (scan / "scan.json").write_text('{"format": "roomrecon-scan", "frames": [{}]}')
    result = run_batch("--scan", str(scan), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "scan.json" in lines[0]
    assert not (tmp_path / "out" / "report.json").exists()


def _tree(folder: Path) -> dict:
    """Every file under a folder with its bytes."""
    return {path: path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.mark.parametrize("scan, out", [
    (("roomplan", "libroom"), "out"),
    (("roomplan", "libroom", "Room.json"), "out"),         # a file, read with its folder
    (("roomscanalpha", "metadata.json"), "out"),
    (("roomscanalpha", "metadata.json"), "images/out"),
])
def test_output_inside_the_scan_folder_is_refused_and_the_scan_is_untouched(scan, out):
    path = realdata_path(*scan)
    folder = path.parent if path.is_file() else path
    before = _tree(folder)
    result = run_batch("--scan", str(path), "--out", str(folder / out),
                       "--stop-after", "capture_plan")
    assert result.returncode == 2, result.stderr
    assert "the output folder must lie outside the scan folder" in \
        result.stderr.strip().splitlines()[-1]
    assert _tree(folder) == before


def test_output_inside_the_photos_folder_is_refused(tmp_path, small_sample_scan):
    photos = tmp_path / "photos"
    photos.mkdir()
    result = run_batch("--scan", str(small_sample_scan), "--recaptured", str(photos),
                       "--out", str(photos / "out"))
    assert result.returncode == 2
    assert "outside the photos folder" in result.stderr.strip().splitlines()[-1]
    assert list(photos.iterdir()) == []


def test_config_file_settings_reach_the_report(tmp_path):
    config = tmp_path / "settings.json"
    config.write_text(json.dumps({"import": {"create_cameras": True}}))
    result = run_batch("--scan", str(realdata_path("roomplan", "libroom")), "--out",
                       str(tmp_path / "out"), "--config", str(config))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["settings"]["import"]["create_cameras"] is True
    config.write_text(json.dumps({"import": {"no_such_setting": 1}}))
    result = run_batch("--scan", str(realdata_path("roomplan", "libroom")), "--out",
                       str(tmp_path / "out2"), "--config", str(config))
    assert result.returncode == 2 and "unknown setting import.no_such_setting" in result.stderr


def test_many_scans_run_in_parallel_workers_and_a_failure_is_reported(tmp_path):
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "scan.json").write_text('{"format": "roomrecon-scan", "frames": [{}]}')
    json_file = realdata_path("roomplan", "libroom", "Room.json")
    usdz_file = realdata_path("roomplan", "libroom", "Room.usdz")
    result = run_batch("--scans", str(json_file), str(usdz_file), str(bad), "--jobs", "2",
                       "--out", str(tmp_path / "out"), "--save-blend")
    assert result.returncode == 2
    assert "Room.json: done" in result.stdout and "broken: FAILED: error: " in result.stdout
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [s["exit_code"] for s in summary["scans"]] == [0, 0, 2]
    for name in ("Room.json", "Room.usdz"):
        report = json.loads((tmp_path / "out" / name / "report.json").read_text())
        assert report["scan"]["walls"] == 7
        assert (tmp_path / "out" / name / "room.blend").is_file()


def test_a_layout_file_replaces_the_scans_own_layout(tmp_path):
    result = run_batch("--scan", str(realdata_path("roomplan", "libroom", "Room.usdz")),
                       "--layout", str(realdata_path("roomplan", "libroom", "Room.json")),
                       "--out", str(tmp_path), "--stop-after", "capture_plan")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["settings"]["import"]["layout_path"].endswith("Room.json")
    assert any("layout taken from" in w for w in report["scan"]["warnings"])


def test_a_simulated_scan_reports_its_metrics_against_the_ground_truth(tmp_path,
                                                                       small_sample_scan):
    config = tmp_path / "settings.json"
    config.write_text(json.dumps({"plane2image": {"pixels_per_metre": 100.0},
                                  "texturing": {"method": "mvstex"}}))
    result = run_batch("--scan", str(small_sample_scan), "--out", str(tmp_path / "out"),
                       "--config", str(config))
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "out" / "report.json").read_text())["metrics"]
    assert set(metrics["plane2image"]["planes"]) == {"wall_00", "wall_01", "wall_02",
                                                     "wall_03", "floor", "ceiling"}
    assert metrics["plane2image"]["mean"]["psnr"] > 20.0
    assert 0.0 < metrics["final"]["mean"]["ssim"] <= 1.0
    # Finished, the floor and ceiling read as their material (issue 6/9). Measured on this
    # small scan at 100 px/m: exemplar inpainting 0.050 and 0.032, Telea 0.31 and 0.25.
    final = metrics["final"]["planes"]
    for name in ("floor", "ceiling"):
        assert final[name]["lbp_chi_square"] <= 0.08, (name, final[name])


def test_ctrl_c_ends_a_run_with_one_line_and_exit_130(tmp_path, small_sample_scan):
    """SIGINT (Ctrl-C) and SIGTERM: one line, "interrupted", exit 130, no traceback, and OUT
    as it was: the run was written into a staging folder, which is removed."""
    import signal
    import time

    for sent in (signal.SIGINT, signal.SIGTERM):
        out = tmp_path / f"out_{sent.name}"
        process = subprocess.Popen(
            [sys.executable, str(REPO / "batch" / "run.py"), "--scan", str(small_sample_scan),
             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=REPO)
        for line in process.stdout:
            if "fusion done" in line:  # well into the run
                break
        time.sleep(0.5)
        process.send_signal(sent)
        _, stderr = process.communicate(timeout=120)
        assert process.returncode == 130, stderr
        assert stderr.strip().splitlines()[-1] == "interrupted"
        assert "Traceback" not in stderr
        assert not out.exists(), "an interrupted run must leave OUT as it was (absent)"
        assert [path.name for path in tmp_path.iterdir()
                if path.name.startswith(f".{out.name}.")] == [], "staging folder left behind"


def test_a_scan_folder_whose_name_is_not_utf8_runs(tmp_path, small_sample_scan):
    """Linux allows any bytes in a name: OpenCV's file reading crashed on such a path (SIGSEGV
    in fusion), so images are read by Python and decoded by OpenCV."""
    import os
    import shutil

    scan = tmp_path / os.fsdecode(b"scan\xff")
    shutil.copytree(small_sample_scan, scan)
    result = run_batch("--scan", str(scan), "--out", str(tmp_path / "out"),
                       "--stop-after", "capture_plan")
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "out" / "capture_plan.json").read_text())["subplanes"]


def _damaged_copy(source: Path, folder: Path, frames: int | None = None,
                  far_depth: bool = False) -> Path:
    """A copy of a scan with only its first `frames` frames, or with every depth map beyond
    any fused range (a depth scale 1000 times too large)."""
    import shutil

    shutil.copytree(source, folder)
    document = json.loads((folder / "scan.json").read_text())
    if frames is not None:
        document["frames"] = document["frames"][:frames]
    if far_depth:
        for frame in document["frames"]:
            frame["depth"]["scale"] *= 1000.0
    (folder / "scan.json").write_text(json.dumps(document))
    return folder


@pytest.mark.parametrize("damage, message", [
    ({"far_depth": True}, "TSDF fusion: no frame has depth within 4 m (mesh.depth_max)"),
    ({"frames": 1}, "TSDF fusion produced no surface"),
])
def test_a_scan_that_fuses_to_nothing_exits_2_with_one_line(tmp_path, small_sample_scan,
                                                            damage, message):
    """Open3D raised ("No block is touched") before the pipeline's own check, and the last
    line on stderr was an ANSI reset."""
    scan = _damaged_copy(small_sample_scan, tmp_path / "scan", **damage)
    result = run_batch("--scan", str(scan), "--out", str(tmp_path / "out"),
                       "--stop-after", "capture_plan")
    assert result.returncode == 2, result.stderr
    assert message in result.stderr.strip().splitlines()[-1]


def test_interrupted_scans_write_the_summary_of_what_finished(tmp_path, small_sample_scan):
    """SIGTERM to a --scans batch: its workers are stopped, summary.json names the scan that
    finished and marks the other interrupted, whose OUT was never published."""
    import signal

    room = realdata_path("roomplan", "libroom", "Room.json")
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, str(REPO / "batch" / "run.py"), "--scans", str(room),
         str(small_sample_scan), "--jobs", "2", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    for line in process.stdout:
        if line.startswith("Room.json: "):
            break
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "interrupted"
    summary = json.loads((out / "summary.json").read_text())["scans"]
    assert [(s["exit_code"], s["error"]) for s in summary] == [(0, ""), (130, "interrupted")]
    assert (out / "Room.json" / "report.json").is_file()
    assert not (out / small_sample_scan.name).exists()


def _usdz_of_a_damaged_layer() -> bytes:
    """A whole USDZ archive whose one layer is not valid USD."""
    import io
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr("Room.usda", "#usda 1.0\n(((garbage\n")
    return buffer.getvalue()


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 not a zip", "cut", "damaged layer"])
def test_a_corrupt_usdz_exits_2_with_one_line_naming_it(tmp_path, content):
    room = realdata_path("roomplan", "libroom", "Room.usdz")
    if content == "cut":
        content = room.read_bytes()[:3000]
    if content == "damaged layer":
        content = _usdz_of_a_damaged_layer()
    usdz = tmp_path / "scan" / "Room.usdz"
    usdz.parent.mkdir()
    usdz.write_bytes(content)
    result = run_batch("--scan", str(usdz), "--out", str(tmp_path / "out"),
                       "--stop-after", "capture_plan")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {usdz}: "), lines
    assert not (tmp_path / "out").exists()


def _layout_run(out: Path, *options: str) -> subprocess.CompletedProcess:
    """The RoomPlan file's quick run (no frames: import, layout and plan)."""
    return run_batch("--scan", str(realdata_path("roomplan", "libroom", "Room.json")),
                     "--out", str(out), *options)


def test_a_failed_rerun_leaves_the_earlier_run_exactly_as_it_was(tmp_path):
    out = tmp_path / "out"
    assert _layout_run(out, "--save-blend").returncode == 0
    before = _tree(out)
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "roomrecon-layout", "corners": [[0, 0]')
    result = _layout_run(out, "--layout", str(broken))
    assert result.returncode == 2 and "broken.json" in result.stderr
    assert _tree(out) == before
    assert sorted(path.name for path in tmp_path.iterdir()) == ["broken.json", "out"]


def test_a_successful_rerun_replaces_the_earlier_run_whole(tmp_path):
    out = tmp_path / "out"
    assert _layout_run(out, "--save-blend").returncode == 0
    assert (out / "room.blend").is_file()
    result = _layout_run(out)
    assert result.returncode == 0, result.stderr
    assert not (out / "room.blend").exists(), "the earlier run's files must not linger"
    report = json.loads((out / "report.json").read_text())
    assert "blend" not in report["outputs"]


def test_an_output_folder_of_other_files_is_refused_and_untouched(tmp_path):
    out = tmp_path / "Desktop"
    out.mkdir()
    (out / "holiday.jpg").write_bytes(b"a photo")
    result = _layout_run(out)
    assert result.returncode == 2
    assert "holds files that are not a RoomRecon run's" in result.stderr
    assert _tree(out) == {out / "holiday.jpg": b"a photo"}


def test_an_output_folder_holding_the_scan_is_refused(tmp_path, small_sample_scan):
    import shutil

    scan = tmp_path / "work" / "scan"
    shutil.copytree(small_sample_scan, scan)
    (tmp_path / "work" / "report.json").write_text("{}")  # even an earlier run's folder
    before = _tree(scan)
    result = run_batch("--scan", str(scan), "--out", str(tmp_path / "work"))
    assert result.returncode == 2
    assert "must not hold the scan folder" in result.stderr
    assert _tree(scan) == before


@pytest.fixture
def tiny_disk(tmp_path):
    """A 16 KB file system (tmpfs), as a full disk; skipped where mounting is not allowed."""
    mount_point = tmp_path / "tiny"
    mount_point.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs",
                              str(mount_point)], capture_output=True)
    if mounted.returncode:
        pytest.skip("mounting a small tmpfs needs root and a system that allows it")
    yield mount_point
    subprocess.run(["umount", str(mount_point)], check=True)


def test_a_full_disk_exits_2_naming_the_file_and_leaves_nothing(tiny_disk, small_sample_scan):
    result = run_batch("--scan", str(small_sample_scan), "--out", str(tiny_disk / "out"))
    assert result.returncode == 2, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: {tiny_disk}") and "could not" in last, last
    assert list(tiny_disk.iterdir()) == []
