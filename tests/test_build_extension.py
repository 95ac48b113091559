"""batch/build_extension.py: which wheels each platform's zip carries, and its manifest."""

from __future__ import annotations

import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "batch"))
import build_extension  # noqa: E402
from build_extension import (PLATFORMS, BuildError, check_pure_wheels_agree,  # noqa: E402
                             manifest_with_wheels, needed_wheels, pinned_versions,
                             platform_requirements, read_wheels)


def fake_wheel(folder: Path, name: str, version: str, requires: list[str],
               tag: str = "py3-none-any") -> Path:
    """A minimal wheel file: its METADATA with Requires-Dist lines."""
    path = folder / f"{name}-{version}-{tag}.whl"
    metadata = f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n" + "".join(
        f"Requires-Dist: {line}\n" for line in requires)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(f"{name}-{version}.dist-info/METADATA", metadata)
    return path


@pytest.fixture
def wheel_folder(tmp_path):
    fake_wheel(tmp_path, "open3d_cpu", "0.20.0",
               ["numpy>=1.18", "dash>=2.6", "ipywidgets>=8", "nbformat>=5.7",
                "pywinpty==2.0.2; sys_platform == 'win32'", "addict; extra == 'ml'"],
               tag="cp311-cp311-manylinux_2_35_x86_64")
    fake_wheel(tmp_path, "dash", "4.5.2", ["plotly>=5", "requests"])
    fake_wheel(tmp_path, "plotly", "7.2.0", ["narwhals"])
    fake_wheel(tmp_path, "narwhals", "2.31.0", [])
    fake_wheel(tmp_path, "ipywidgets", "8.1.0", ["ipython"])
    fake_wheel(tmp_path, "nbformat", "5.10.0", [])
    fake_wheel(tmp_path, "numpy", "1.26.4", [], tag="cp311-cp311-manylinux_2_17_x86_64")
    return tmp_path


def test_the_closure_follows_markers_and_leaves_out_blender_and_unused_packages(wheel_folder):
    wheels = needed_wheels(PLATFORMS["linux-x64"], ["open3d-cpu==0.20.0"],
                           read_wheels(wheel_folder))
    assert [wheel.name for wheel in wheels] == ["dash", "narwhals", "open3d-cpu", "plotly"]


def test_a_required_wheel_that_pip_did_not_download_is_an_error(wheel_folder):
    (wheel_folder / "plotly-7.2.0-py3-none-any.whl").unlink()
    with pytest.raises(BuildError, match="plotly"):
        needed_wheels(PLATFORMS["linux-x64"], ["open3d-cpu"], read_wheels(wheel_folder))


def test_two_versions_of_one_pure_wheel_across_platforms_are_refused(tmp_path):
    linux, windows = tmp_path / "linux", tmp_path / "windows"
    linux.mkdir(), windows.mkdir()
    fake_wheel(linux, "plotly", "7.2.0", [])
    fake_wheel(windows, "plotly", "7.1.0", [])
    chosen = {"linux-x64": list(read_wheels(linux).values()),
              "windows-x64": list(read_wheels(windows).values())}
    with pytest.raises(BuildError, match="plotly"):
        check_pure_wheels_agree(chosen)


def test_the_generated_manifest_lists_platforms_and_wheels_at_top_level():
    manifest = (REPO / "blender_manifest.toml").read_text()
    generated = tomllib.loads(manifest_with_wheels(
        manifest, ["linux-x64"], ["scipy-1.15.3-cp311-cp311-manylinux_2_17_x86_64.whl"]))
    assert generated["platforms"] == ["linux-x64"]
    assert generated["wheels"] == ["./wheels/scipy-1.15.3-cp311-cp311-manylinux_2_17_x86_64.whl"]
    assert generated["permissions"] == tomllib.loads(manifest)["permissions"]


def test_linux_takes_the_cpu_build_of_open3d_at_the_pinned_versions():
    pins = pinned_versions(REPO / "requirements.txt")
    linux = platform_requirements(PLATFORMS["linux-x64"], pins)
    windows = platform_requirements(PLATFORMS["windows-x64"], pins)
    assert f"open3d-cpu=={pins['open3d']}" in linux and f"open3d=={pins['open3d']}" in windows
    assert f"numpy=={pins['numpy']}" in linux
    assert len(linux) == len(build_extension.ADDON_PACKAGES) + 1
