"""A designer's session in a Blender that holds only what Blender bundles, run as a script.

    PYTHON extension_session.py install ZIP SCAN OUT_GLB ONNX_MODEL
    PYTHON extension_session.py enable

`install` installs the extension zip the way Blender's "Install from Disk" does (enabled on
install, preferences saved), runs the whole workflow through the operators (Run All) on SCAN
to OUT_GLB, inpaints through onnxruntime with ONNX_MODEL, then disables and re-enables it. `enable`, in a fresh process, loads the saved
preferences as Blender does when it starts, which enables the extension (timed), then
uninstalls it. Each prints one JSON line, last.
"""

from __future__ import annotations

import importlib
import json
import sys
import time

import bpy
import numpy as np

MODULE = "bl_ext.user_default.roomrecon"
HEAVY_MODULES = ("cv2", "open3d", "scipy", "skimage", "onnxruntime")


def install(zip_path: str) -> float:
    """Install and enable the zip, wheels and all; the seconds it took."""
    start = time.perf_counter()
    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                      enable_on_install=True)
    assert result == {"FINISHED"}, result
    seconds = time.perf_counter() - start
    assert bpy.ops.wm.save_userpref() == {"FINISHED"}
    return seconds


def run_all(scan: str, out_glb: str) -> str:
    """Import the scan and Run All with the settings of the UI end-to-end test."""
    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=scan) == {"FINISHED"}
    props.mesh.voxel_size = 0.04
    props.plane2image.pixels_per_metre = 100.0
    props.texturing.pose_refinement = "off"
    props.export_path = out_glb
    assert bpy.ops.roomrecon.run_all() == {"FINISHED"}
    return props.texturing_status


def onnx_inpainting_fills(model: str) -> bool:
    """Whether the extension's ONNX inpainting fills a hole through its bundled onnxruntime."""
    inpainting = importlib.import_module(f"{MODULE}.roomrecon_addon.core.post_texturing."
                                         "inpainting")
    image = np.full((16, 16, 4), 0.5, np.float32)
    image[..., 3] = 1.0
    image[4:8, 4:8, 3] = 0.0
    filled = inpainting.inpaint(image, method="onnx", model_path=model)
    return bool(np.allclose(filled[4:8, 4:8, :3], 0.5) and (filled[..., 3] == 1).all())


def user_default_index() -> int:
    """The index of the user_default extension repository in the preferences."""
    repos = bpy.context.preferences.extensions.repos
    return next(index for index, repo in enumerate(repos) if repo.module == "user_default")


def disable_and_enable() -> bool:
    """Disable (the operators go) and enable again (they come back)."""
    assert bpy.ops.preferences.addon_disable(module=MODULE) == {"FINISHED"}
    gone = not hasattr(bpy.types, "ROOMRECON_OT_run_all")
    assert bpy.ops.preferences.addon_enable(module=MODULE) == {"FINISHED"}
    return gone and hasattr(bpy.types, "ROOMRECON_OT_run_all")


def install_and_run(zip_path: str, scan: str, out_glb: str, onnx_model: str) -> dict:
    """Install, check what enabling imported, Run All, and toggle the add-on."""
    install_seconds = install(zip_path)
    found = {"install_seconds": install_seconds,
             "heavy_after_enable": [name for name in HEAVY_MODULES if name in sys.modules],
             "registered": hasattr(bpy.types, "ROOMRECON_OT_run_all")}
    found["texturing_status"] = run_all(scan, out_glb)
    import cv2
    import open3d
    found["onnx_inpainting"] = onnx_inpainting_fills(onnx_model)
    import onnxruntime
    found["module_files"] = {"cv2": cv2.__file__, "open3d": open3d.__file__,
                             "onnxruntime": onnxruntime.__file__}
    found["toggled"] = disable_and_enable()
    return found


def enable_and_uninstall() -> dict:
    """Time Blender's start-up enabling of the installed extension, then uninstall it."""
    start = time.perf_counter()
    assert bpy.ops.wm.read_userpref() == {"FINISHED"}
    found = {"enable_seconds": time.perf_counter() - start,
             "registered": hasattr(bpy.types, "ROOMRECON_OT_run_all"),
             "heavy_after_enable": [name for name in HEAVY_MODULES if name in sys.modules]}
    assert bpy.ops.extensions.package_uninstall(repo_index=user_default_index(),
                                                pkg_id="roomrecon") == {"FINISHED"}
    found["uninstalled"] = not hasattr(bpy.types, "ROOMRECON_OT_run_all")
    return found


def main(argv: list[str]) -> None:
    if argv[0] == "install":
        bpy.ops.wm.read_factory_settings(use_empty=True)
        found = install_and_run(*argv[1:5])
    else:
        found = enable_and_uninstall()
    print(json.dumps(found))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
