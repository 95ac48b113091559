"""roomrecon.texture: texture M_combined with the chosen method and show M_textured. In the
UI the texturing runs in a worker thread (see modal_step)."""

import bpy

from ..blender.texturing import show_textures
from ..core.settings import TEXTURING_METHOD_CHOICES
from ..core.texturing.texture_sources import source_lines
from . import register_classes_factory
from .modal_step import ModalStep
from .progress import NeedsScan


class ROOMRECON_OT_texture(NeedsScan, ModalStep, bpy.types.Operator):
    """Choose a view per face, level the seams and pack the textured room's atlases (Esc
    cancels)"""

    bl_idname = "roomrecon.texture"
    bl_label = "Texture"
    bl_options = {"REGISTER", "UNDO"}
    step = "texturing"

    @classmethod
    def poll(cls, context):
        if not NeedsScan.poll.__func__(cls, context):
            return False
        if bpy.data.objects.get("M_combined") is None:
            cls.poll_message_set("Run Process Mesh first: Texture textures the mesh it makes")
            return False
        return True

    def report_result(self, context, result) -> None:
        result = result[1]
        props = context.scene.roomrecon
        show_textures(context.screen)
        photos = len(result.photos)
        filled = len(result.frames) - photos
        method = TEXTURING_METHOD_CHOICES.get(result.method, (result.method,))[0]
        props.texturing_status = (f"{method}: {result.views_used} views of "
                                  f"{photos} photos" + (f" and {filled} scan frames" if filled
                                                        else "") + ", "
                                  f"{100 * result.textured_share:.0f}% of faces textured "
                                  f"({self._clock.timings_ms['texturing']:.0f} ms)")
        props.texture_sources = "\n".join(source_lines(result.sources))
        self.report({"INFO"}, props.texturing_status)


classes = (ROOMRECON_OT_texture,)
register, unregister = register_classes_factory(classes)
