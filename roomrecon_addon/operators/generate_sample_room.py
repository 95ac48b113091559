"""roomrecon.generate_sample_room: simulate a scan of a built-in room and import it. In the
UI the simulation runs a piece per timer tick (a plane's appearance, a frame rendered; see
modal_step): Blender stays live, and Esc cancels, leaving no scan folder half written and
the scene as it was."""

import os
from pathlib import Path

import bpy

from ..blender.simulated_scan import generation_step_count, scan_generation
from ..core.pipeline.background_work import SteppedWork
from ..core.pipeline.progress import no_progress
from ..core.simulation.capture import CaptureSettings
from ..core.simulation.room import BUILTIN_ROOMS, load_room
from . import register_classes_factory
from .modal_step import ModalStep, modal_wanted, start_step
from .progress import run_step
from .scan_import import pipeline_import, store_import


def default_sample_folder(room: str, seed: int, frames: int) -> Path:
    """Where generated sample rooms are cached: one folder per room, seed and frame count."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "roomrecon" / "sample_rooms" / f"{room}-seed{seed}-{frames}frames"


class ROOMRECON_OT_generate_sample_room(ModalStep, bpy.types.Operator):
    """Simulate a phone scan of a built-in room (with exact ground truth) and import it (Esc
    cancels)"""

    bl_idname = "roomrecon.generate_sample_room"
    bl_label = "Generate Sample Room"
    step = "import"
    bl_options = {"REGISTER", "UNDO"}
    blocks_edits = True  # its renders add and remove datablocks as they go

    room: bpy.props.EnumProperty(
        name="Room", description="The built-in room to scan",
        items=[(name, name.capitalize(), f"The built-in room {name!r}, with its furniture")
               for name in BUILTIN_ROOMS])
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0,
                                description="Another seed walks another path through the "
                                            "room, with other noise")
    frames: bpy.props.IntProperty(name="Frames", default=120, min=2, max=2000,
                                  description="Frames the simulated scan records")
    pixels_per_metre: bpy.props.FloatProperty(
        name="Ground Truth Resolution", default=500.0, min=50.0, max=2000.0,
        description="Pixels per meter of the ground-truth plane images")
    folder: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH",
                                     description="Where to write the scan (empty: a cache folder)")
    regenerate: bpy.props.BoolProperty(name="Regenerate", default=False,
                                       description="Simulate again even if the folder holds a scan")

    def invoke(self, context, event):
        self._from_dialog = True  # the dialog's OK calls execute, which then runs modally
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from_dialog, self._from_dialog = getattr(self, "_from_dialog", False), False
        if from_dialog and modal_wanted(context):  # not a script's call, nor a redo
            return start_step(self, context)

        def work(progress):
            job = self.start_job(context)
            while not job.done:
                job.advance()
                progress(job.fraction, job.text)
            if job.error is not None:
                raise job.error
            return job.result

        scan = run_step(self, context, work)
        if scan is None:
            return {"CANCELLED"}
        self.apply(context, scan)
        self.report_result(context, scan)
        return {"FINISHED"}

    def start_job(self, context):
        """In the UI: one piece of the simulation per timer tick, then the import."""
        return SteppedWork(self._steps(context),
                           generation_step_count(load_room(self.room), self._capture()) + 1)

    def _capture(self) -> CaptureSettings:
        return CaptureSettings(frames=self.frames)

    def _folder(self) -> Path:
        return Path(bpy.path.abspath(self.folder)) if self.folder else \
            default_sample_folder(self.room, self.seed, self.frames)

    def _steps(self, context):
        """The simulation (unless the folder holds a scan already), then the import; returns
        the imported scan."""
        folder = self._folder()
        if self.regenerate or not (folder / "scan.json").is_file():
            yield from scan_generation(self.room, folder, self.seed, self._capture(),
                                       self.pixels_per_metre, overwrite=True)
        settings = context.scene.roomrecon.import_settings()
        return pipeline_import(context.scene, settings, folder, no_progress)

    def apply(self, context, scan) -> None:
        """Remember the imported scan on the scene, as Import does."""
        store_import(context.scene.roomrecon, scan, context.scene.roomrecon.import_settings(),
                     str(self._folder()))

    def report_result(self, context, scan) -> None:
        for warning in scan.warnings:
            self.report({"WARNING"}, warning)
        self.report({"INFO"}, f"Sample room {self.room}: {len(scan.frames)} frames in "
                              f"{self._folder()}")


classes = (ROOMRECON_OT_generate_sample_room,)
register, unregister = register_classes_factory(classes)
