"""The extension as a designer gets it: its zip installed into a Blender whose Python holds
only what Blender bundles, enabled, and the whole workflow run through its operators on the
real iPhone scan; then disabled, enabled again and uninstalled.

`make test` builds what this needs first: the linux-x64 zip (batch/build_extension.py) and
.cache/bpy-only/, a virtual environment with nothing but `pip install bpy` in it, which holds
what a real Blender's Python holds. Each Blender session runs in a subprocess with a scratch
HOME, so the user's own Blender configuration is never touched.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from conftest import REPO, khronos_report, realdata_path
from test_post_texturing import mean_fill_model

BPY_ONLY_PYTHON = REPO / ".cache" / "bpy-only" / "bin" / "python"
SESSION_SCRIPT = REPO / "tests" / "extension_session.py"
#: What the sessions set in the UI end-to-end test too: 4 cm fusion, 100 px/m, no refinement.
QUICK_SETTINGS = {"mesh": {"voxel_size": 0.04}, "plane2image": {"pixels_per_metre": 100.0},
                  "texturing": {"pose_refinement": "off"}}


def linux_zip() -> Path:
    """The linux-x64 zip of the manifest's version, or a skip saying how to build it."""
    version = tomllib.loads((REPO / "blender_manifest.toml").read_text())["version"]
    path = REPO / "dist" / f"roomrecon-{version}-linux_x64.zip"
    if not path.is_file():
        pytest.skip(f"{path} is absent: `make test` builds it (batch/build_extension.py)")
    return path


def bpy_only_environment(home: Path, **extra: str) -> dict:
    """The environment of a Blender session: a scratch HOME, and none of this venv's paths."""
    environment = {key: value for key, value in os.environ.items()
                   if not key.startswith(("PYTHON", "BLENDER_USER", "VIRTUAL_ENV"))}
    return dict(environment, HOME=str(home), **extra)


def run_session(home: Path, *arguments: str) -> dict:
    """Run extension_session.py in the bpy-only Python; the JSON it printed last."""
    result = subprocess.run([str(BPY_ONLY_PYTHON), str(SESSION_SCRIPT), *arguments],
                            env=bpy_only_environment(home), capture_output=True, text=True,
                            timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def extension_site_packages(home: Path) -> Path:
    """Where Blender put the extension's wheels."""
    [folder] = (home / ".config" / "blender").glob(
        "*/extensions/.local/lib/python3.11/site-packages")
    return folder


@pytest.fixture(scope="module")
def designer_session(tmp_path_factory):
    """Install and Run All; batch/run.py through the installed wheels; a fresh start-up that
    enables the extension, then its uninstall. What each found."""
    if not BPY_ONLY_PYTHON.is_file():
        pytest.skip(f"{BPY_ONLY_PYTHON} is absent: `make test` builds it")
    package, scan = linux_zip(), realdata_path("roomscanalpha")
    home, out = tmp_path_factory.mktemp("home"), tmp_path_factory.mktemp("out")
    model = mean_fill_model(out / "mean_fill.onnx")
    found = {"ui": run_session(home, "install", str(package), str(scan), str(out / "ui.glb"),
                               str(model))}
    found["site_packages"] = extension_site_packages(home)
    found["batch"] = run_batch(home, found["site_packages"], scan, out / "batch")
    found["startup"] = run_session(home, "enable")
    found["out"], found["home"] = out, home
    return found


def run_batch(home: Path, site_packages: Path, scan: Path, out: Path):
    """batch/run.py in the bpy-only Python, the installed extension's wheels on its path."""
    config = out.parent / "quick.json"
    config.write_text(json.dumps(QUICK_SETTINGS))
    return subprocess.run([str(BPY_ONLY_PYTHON), str(REPO / "batch" / "run.py"), "--scan",
                           str(scan), "--out", str(out), "--config", str(config)],
                          env=bpy_only_environment(home, PYTHONPATH=str(site_packages)),
                          capture_output=True, text=True, timeout=900)


def test_the_zip_carries_the_wheels_blender_lacks_and_not_those_it_bundles():
    names = zipfile.ZipFile(linux_zip()).namelist()
    wheels = {Path(name).name.split("-")[0].lower() for name in names
              if name.startswith("wheels/")}
    assert {"open3d_cpu", "opencv_python_headless", "scipy", "scikit_image",
            "onnxruntime", "plotly", "dash"} <= wheels
    assert not wheels & {"numpy", "requests", "open3d", "ipywidgets", "sympy"}
    assert "roomrecon_addon/core/scan.py" in names and "blender_manifest.toml" in names
    assert not any(name.startswith(("tests/", "batch/", ".cache/")) for name in names)


def test_the_zip_installs_and_enables_without_loading_heavy_modules(designer_session):
    ui = designer_session["ui"]
    assert ui["registered"]
    assert ui["heavy_after_enable"] == []
    assert ui["onnx_inpainting"]
    site_packages = str(designer_session["site_packages"])
    assert all(path.startswith(site_packages) for path in ui["module_files"].values())


def test_run_all_in_a_bare_blender_exports_a_room_the_validator_accepts(designer_session):
    from roomrecon_addon.core.export.gltf_check import summarize

    room = designer_session["out"] / "ui.glb"
    assert summarize(room).mesh_count == 8
    assert "% of faces textured" in designer_session["ui"]["texturing_status"]
    assert khronos_report(room)["issues"]["numErrors"] == 0


def test_enabling_at_start_up_takes_under_a_second_and_uninstall_removes_it(designer_session):
    startup = designer_session["startup"]
    assert designer_session["ui"]["toggled"]
    assert startup["registered"] and startup["heavy_after_enable"] == []
    print(f"enabled at start-up in {startup['enable_seconds']:.2f} s")
    assert startup["enable_seconds"] < 1.0
    assert startup["uninstalled"]
    assert not list((designer_session["home"] / ".config" / "blender").glob(
        "*/extensions/user_default/roomrecon"))


def test_batch_run_finds_its_modules_in_the_installed_extension(designer_session):
    result = designer_session["batch"]
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    report = json.loads((designer_session["out"] / "batch" / "report.json").read_text())
    assert report["texturing"]["views_used"] > 0
    assert (designer_session["out"] / "batch" / "room.glb").is_file()


def test_the_bpy_only_python_lacks_what_the_extension_brings():
    """The stand-in for Blender's Python must not already hold the add-on's packages."""
    if not BPY_ONLY_PYTHON.is_file():
        pytest.skip(f"{BPY_ONLY_PYTHON} is absent: `make test` builds it")
    code = ("import importlib.util as u; print([m for m in ('cv2', 'open3d', 'scipy', "
            "'skimage', 'onnxruntime') if u.find_spec(m)])")
    result = subprocess.run([str(BPY_ONLY_PYTHON), "-c", code], capture_output=True, text=True,
                            env=bpy_only_environment(Path("/nonexistent")), check=True)
    assert result.stdout.strip() == "[]"
    assert sys.executable != str(BPY_ONLY_PYTHON)
