"""roomrecon.process_mesh: M_original (scan mesh or TSDF fusion), filtering, remeshing and
M_combined with semantic labels, for the imported scan. In the UI fusion, filtering and
remeshing run in a worker thread (see modal_step)."""

import bpy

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


classes = (ROOMRECON_OT_process_mesh,)
register, unregister = bpy.utils.register_classes_factory(classes)
