"""Shared fixtures: the real captures in ../shared/realdata, and a clean Blender session."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
REALDATA = REPO.parent / "shared" / "realdata"
VALIDATOR_SCRIPT = REPO / "tests" / "gltf_validate.js"
VALIDATOR_DIR = REPO / ".cache" / "node" / "node_modules" / "gltf-validator"


def realdata_path(*parts: str) -> Path:
    """A path inside ../shared/realdata, skipping the test when the captures are absent."""
    path = REALDATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real capture {path} is absent (../shared/realdata is not beside the repo)")
    return path


def khronos_report(path: Path) -> dict:
    """The Khronos glTF Validator's report on a file, or a skip when it is not installed."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed; the Khronos glTF Validator runs on node")
    if not VALIDATOR_DIR.is_dir():
        pytest.skip(f"{VALIDATOR_DIR} is absent: run batch/install_gltf_validator.sh")
    run = subprocess.run([node, str(VALIDATOR_SCRIPT), str(path), str(VALIDATOR_DIR)],
                         capture_output=True, text=True, timeout=60, check=True)
    return json.loads(run.stdout)


@pytest.fixture
def roomscanalpha() -> Path:
    """The real iPhone LiDAR scan (ARKit keyframes)."""
    return realdata_path("roomscanalpha")


@pytest.fixture
def libroom() -> Path:
    """The real RoomPlan CapturedRoom export (Room.json + Room.usdz)."""
    return realdata_path("roomplan", "libroom")


@pytest.fixture
def clean_blender():
    """bpy with an empty factory scene."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy


@pytest.fixture(scope="session")
def small_sample_scan(tmp_path_factory) -> Path:
    """The built-in sample room, simulated once per session with fewer and smaller frames
    than the demo (60 frames at 320x240, ground truth at 100 px/m)."""
    bpy = pytest.importorskip("bpy")
    from roomrecon_addon.blender.simulated_scan import generate_scan
    from roomrecon_addon.core.simulation.capture import CaptureSettings

    bpy.ops.wm.read_factory_settings(use_empty=True)
    return generate_scan("sample", tmp_path_factory.mktemp("sample") / "scan", seed=0,
                         capture=CaptureSettings(frames=60, width=320, height=240),
                         pixels_per_metre=100)


@pytest.fixture(scope="session")
def small_sample_fused(small_sample_scan):
    """The small sample scan loaded, and M_original fused from its depth maps (shared: the
    tests must not change it)."""
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh

    scan = load_scan(small_sample_scan)
    return scan, fused_mesh(scan.frames)


@pytest.fixture(scope="session")
def small_sample_processed(small_sample_fused):
    """The small sample scan and its mesh processing result (M_combined and the rest)."""
    from roomrecon_addon.blender.mesh_processing import mathutils_cdt
    from roomrecon_addon.core.mesh_processing.process import MeshProcessingSettings, process_mesh
    from roomrecon_addon.core.pipeline.timing import StepClock

    scan, original = small_sample_fused
    return scan, process_mesh(scan.layout, original, MeshProcessingSettings(), mathutils_cdt,
                              StepClock())


@pytest.fixture
def addon(clean_blender):
    """The add-on registered in a clean Blender session, unregistered afterwards."""
    import roomrecon_addon

    roomrecon_addon.register()
    yield clean_blender
    roomrecon_addon.unregister()


def pytest_configure(config):
    """Keep Hypothesis's files (example database, caches) out of the repository."""
    import tempfile

    from hypothesis import settings
    from hypothesis.configuration import set_hypothesis_home_dir

    set_hypothesis_home_dir(tempfile.mkdtemp(prefix="roomrecon-hypothesis-"))
    settings.register_profile("roomrecon", database=None, deadline=None)
    settings.load_profile("roomrecon")
