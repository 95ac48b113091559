"""roomrecon.process_mesh: M_original (scan mesh or TSDF fusion), filtering, remeshing and
M_combined with semantic labels, for the imported scan. In the UI fusion, filtering and
remeshing run in a worker thread (see modal_step)."""

import bpy

from ..blender.pipeline import apply_layout_edits
from ..core.errors import RoomReconError
from . import register_classes_factory
from .modal_step import ModalStep
from .progress import NeedsScan


class ROOMRECON_OT_process_mesh(NeedsScan, ModalStep, bpy.types.Operator):
    """Fuse or load the scan mesh, filter it against the layout and remesh the layout (Esc
    cancels)"""

    bl_idname = "roomrecon.process_mesh"
    bl_label = "Process Mesh"
    bl_options = {"REGISTER", "UNDO"}
    step = "mesh"

    def report_result(self, context, result) -> None:
        props = context.scene.roomrecon
        counts = result.filter_counts
        props.mesh_status = (f"{result.original.face_count} faces -> {counts['kept']} kept, "
                             f"layout {result.layout_mesh.face_count} faces "
                             f"({self._clock.timings_ms['mesh_processing']:.0f} ms)")
        for warning in result.warnings:
            self.report({"WARNING"}, warning)
        self.report({"INFO"}, props.mesh_status)


class ROOMRECON_OT_apply_layout_edits(NeedsScan, bpy.types.Operator):
    """Take the layout from its wall, floor and ceiling objects as you moved them: moved
    walls drag their corners along, and Process Mesh uses this layout from now on (layout
    fitting and estimation are turned off so that your edits stay)"""

    bl_idname = "roomrecon.apply_layout_edits"
    bl_label = "Apply Layout Edits"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            layout = apply_layout_edits(context.scene)
        except RoomReconError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Layout of {len(layout.walls)} walls applied; run Process Mesh")
        return {"FINISHED"}


classes = (ROOMRECON_OT_process_mesh, ROOMRECON_OT_apply_layout_edits)
register, unregister = register_classes_factory(classes)
