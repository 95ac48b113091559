"""roomrecon.texture: texture M_combined with the chosen method and show M_textured."""

from pathlib import Path

import bpy

from ..blender.capture_planning import run_acquisition
from ..blender.scan_import import read_scan
from ..blender.scene_reading import filtered_objects, object_triangles
from ..blender.texturing import run_texturing, show_textures
from ..core.errors import RoomReconError
from ..core.timing import StepClock
from .progress import run_step


class ROOMRECON_OT_texture(bpy.types.Operator):
    """Choose a view per face, level the seams and pack the atlases of M_textured"""

    bl_idname = "roomrecon.texture"
    bl_label = "Texture"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return bool(context.scene.roomrecon.scan_path)

    def execute(self, context):
        props = context.scene.roomrecon
        settings = props.texturing.to_settings()
        clock = StepClock()

        def work(progress):
            combined = bpy.data.objects.get("M_combined")
            if combined is None:
                raise RoomReconError("Texturing needs M_combined: run Process Mesh first")
            scan = read_scan(Path(props.scan_path), props.import_settings())
            photos = Path(bpy.path.abspath(props.recaptured_path)) if props.recaptured_path \
                else None
            acquisition = run_acquisition(context.scene, scan, props.capture.to_settings(),
                                          clock, filtered_objects(), photos,
                                          lambda f, t: progress(0.2 * f, t))
            return run_texturing(context.scene, scan.layout, object_triangles(combined),
                                 scan.frames, acquisition.sampled, acquisition.recaptured,
                                 settings, clock, lambda f, t: progress(0.2 + 0.8 * f, t))

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        show_textures(context.screen)
        props.texturing_status = (f"{settings.method}: {result.views_used} of "
                                  f"{len(result.frames)} photos used, "
                                  f"{100 * result.textured_share:.0f}% of faces textured "
                                  f"({clock.timings_ms['texturing']:.0f} ms)")
        self.report({"INFO"}, props.texturing_status)
        return {"FINISHED"}


classes = (ROOMRECON_OT_texture,)
register, unregister = bpy.utils.register_classes_factory(classes)
