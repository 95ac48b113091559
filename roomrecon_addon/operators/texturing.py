"""roomrecon.texture: texture M_combined with the chosen method and show M_textured. In the
UI the texturing runs in a worker thread (see modal_step)."""

from pathlib import Path

import bpy

from ..blender.capture_planning import acquire_images
from ..blender.scan_import import read_scan
from ..blender.scene_reading import object_faces, object_triangles
from ..blender.texturing import show_textured, show_textures, texturing_work
from ..core.errors import RoomReconError
from ..core.timing import StepClock
from .modal_step import ModalStep


class ROOMRECON_OT_texture(ModalStep, bpy.types.Operator):
    """Choose a view per face, level the seams and pack the atlases of M_textured (Esc
    cancels)"""

    bl_idname = "roomrecon.texture"
    bl_label = "Texture"
    bl_options = {"REGISTER", "UNDO"}
    step = "texturing"

    @classmethod
    def poll(cls, context):
        return bool(context.scene.roomrecon.scan_path)

    def prepare(self, context, progress):
        """Read the scan, M_combined and the photos' folder (main thread); the work to run:
        image acquisition again (without touching the scene's guides), then texturing."""
        props = context.scene.roomrecon
        combined = bpy.data.objects.get("M_combined")
        if combined is None:
            raise RoomReconError("Texturing needs M_combined: run Process Mesh first")
        scan = read_scan(Path(props.scan_path), props.import_settings())
        photos = Path(bpy.path.abspath(props.recaptured_path)) if props.recaptured_path \
            else None
        self._clock, self._layout = StepClock(), scan.layout
        capture, texturing = props.capture.to_settings(), props.texturing.to_settings()
        mesh = object_triangles(combined)
        obstacles = object_faces(mesh)

        def work(report):
            acquisition = acquire_images(scan, capture, self._clock, obstacles, photos,
                                         lambda f, t: report(0.2 * f, t))
            texture = texturing_work(scan.layout, mesh, scan.frames, acquisition.sampled,
                                     acquisition.recaptured, texturing, self._clock)
            return texture(lambda f, t: report(0.2 + 0.8 * f, t))

        return work

    def apply(self, context, result) -> None:
        show_textured(context.scene, self._layout, result)

    def report_result(self, context, result) -> None:
        props = context.scene.roomrecon
        show_textures(context.screen)
        props.texturing_status = (f"{result.method}: {result.views_used} of "
                                  f"{len(result.frames)} photos used, "
                                  f"{100 * result.textured_share:.0f}% of faces textured "
                                  f"({self._clock.timings_ms['texturing']:.0f} ms)")
        self.report({"INFO"}, props.texturing_status)


classes = (ROOMRECON_OT_texture,)
register, unregister = bpy.utils.register_classes_factory(classes)
