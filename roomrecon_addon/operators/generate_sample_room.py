"""roomrecon.generate_sample_room: simulate a scan of a built-in room and import it."""

import os
from pathlib import Path

import bpy

from ..blender.scan_import import import_scan
from ..blender.simulated_scan import generate_scan
from ..core.simulation.capture import CaptureSettings
from ..core.simulation.room import BUILTIN_ROOMS
from .progress import run_step


def default_sample_folder(room: str, seed: int, frames: int) -> Path:
    """Where generated sample rooms are cached: one folder per room, seed and frame count."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "roomrecon" / "sample_rooms" / f"{room}-seed{seed}-{frames}frames"


class ROOMRECON_OT_generate_sample_room(bpy.types.Operator):
    """Simulate a phone scan of a built-in room (with exact ground truth) and import it"""

    bl_idname = "roomrecon.generate_sample_room"
    bl_label = "Generate Sample Room"
    step = "import"
    bl_options = {"REGISTER", "UNDO"}

    room: bpy.props.EnumProperty(name="Room", items=[(name, name.capitalize(), "")
                                                     for name in BUILTIN_ROOMS])
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    frames: bpy.props.IntProperty(name="Frames", default=120, min=2, max=2000)
    pixels_per_metre: bpy.props.FloatProperty(name="Ground Truth px/m", default=500.0, min=50.0)
    folder: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH",
                                     description="Where to write the scan (empty: a cache folder)")
    regenerate: bpy.props.BoolProperty(name="Regenerate", default=False,
                                       description="Simulate again even if the folder holds a scan")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        folder = Path(bpy.path.abspath(self.folder)) if self.folder else \
            default_sample_folder(self.room, self.seed, self.frames)

        def work(progress):
            if self.regenerate or not (folder / "scan.json").is_file():
                generate_scan(self.room, folder, self.seed, CaptureSettings(frames=self.frames),
                              self.pixels_per_metre, overwrite=True, progress=progress)
            return import_scan(context.scene, folder, context.scene.roomrecon.import_settings())

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        context.scene.roomrecon.scan_path = str(folder)
        context.scene.roomrecon.scan_format = result.scan.format
        self.report({"INFO"}, f"Sample room {self.room}: {len(result.scan.frames)} frames in {folder}")
        return {"FINISHED"}


classes = (ROOMRECON_OT_generate_sample_room,)
register, unregister = bpy.utils.register_classes_factory(classes)
