"""The extension validates with Blender's own tool and registers cleanly, repeatedly."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from conftest import REPO

bpy = pytest.importorskip("bpy")
BLENDER_EXT = (Path(sysconfig.get_paths()["purelib"]) / "bpy" / "5.0" / "scripts" / "addons_core"
               / "bl_pkg" / "cli" / "blender_ext.py")


def test_manifest_passes_blenders_validator():
    result = subprocess.run([sys.executable, str(BLENDER_EXT), "validate", str(REPO)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Success" in result.stdout


def test_manifest_declares_the_required_fields():
    import tomllib

    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "roomrecon"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["permissions"]["files"]
    major, minor, patch = manifest["version"].split(".")
    assert all(part.isdigit() for part in (major, minor, patch))


def test_the_bare_source_builds_a_zip_without_the_repositorys_tooling(tmp_path):
    result = subprocess.run([sys.executable, str(BLENDER_EXT), "build", "--source-dir", str(REPO),
                             "--output-dir", str(tmp_path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    [package] = list(tmp_path.glob("roomrecon-*.zip"))
    names = zipfile.ZipFile(package).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "roomrecon_addon/core/scan.py" in names
    assert not any(name.startswith(("tests/", ".venv/", "out/")) for name in names)


def _roomrecon_classes() -> set[str]:
    return {name for name in dir(bpy.types) if name.startswith(("ROOMRECON_", "RoomRecon"))}


def test_register_unregister_register_leaves_nothing_behind(clean_blender):
    import roomrecon_addon

    before = _roomrecon_classes()
    assert not hasattr(bpy.types.Scene, "roomrecon")
    roomrecon_addon.register()
    registered = _roomrecon_classes() - before
    assert {"ROOMRECON_OT_import_scan", "ROOMRECON_PT_main", "ROOMRECON_PT_import"} <= registered
    assert hasattr(bpy.types.Scene, "roomrecon")
    assert hasattr(bpy.ops.roomrecon, "import_scan")
    roomrecon_addon.unregister()
    assert _roomrecon_classes() == before
    assert not hasattr(bpy.types.Scene, "roomrecon")
    roomrecon_addon.register()
    assert _roomrecon_classes() - before == registered
    roomrecon_addon.unregister()
    assert _roomrecon_classes() == before


def test_core_imports_without_bpy():
    code = ("import sys; sys.modules['bpy'] = None; "
            "import roomrecon_addon.core.formats as f; f.load_scan; "
            "import roomrecon_addon.core.formats.layout_assembly, "
            "roomrecon_addon.core.formats.blender_lens")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_registering_imports_no_heavy_module():
    """cv2, scipy, open3d, skimage and onnxruntime load when a step first needs them."""
    code = ("import sys, bpy, roomrecon_addon; roomrecon_addon.register(); "
            "print([m for m in ('cv2', 'scipy', 'open3d', 'skimage', 'onnxruntime') "
            "if m in sys.modules])")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]"


def test_a_lazy_module_imports_on_first_use_and_names_what_to_install():
    from roomrecon_addon.core.errors import MissingDependencyError
    from roomrecon_addon.core.pipeline.lazy_import import lazy_module

    colorsys = lazy_module("colorsys", "the standard library")
    assert colorsys.rgb_to_hsv(1.0, 0.0, 0.0) == (0.0, 1.0, 1.0)
    assert "rgb_to_hsv" in vars(colorsys)
    absent = lazy_module("roomrecon_no_such_module", "roomrecon-no-such-package")
    with pytest.raises(MissingDependencyError, match="install roomrecon-no-such-package"):
        absent.anything
