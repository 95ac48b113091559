"""roomrecon.process_mesh: M_original (scan mesh or TSDF fusion), filtering, remeshing and
M_combined with semantic labels, for the imported scan."""

from pathlib import Path

import bpy

from ..blender.mesh_processing import run_mesh_processing
from ..blender.scan_import import read_scan
from ..core.timing import StepClock
from .progress import run_step


class ROOMRECON_OT_process_mesh(bpy.types.Operator):
    """Fuse or load the scan mesh, filter it against the layout and remesh the layout"""

    bl_idname = "roomrecon.process_mesh"
    bl_label = "Process Mesh"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return bool(context.scene.roomrecon.scan_path)

    def execute(self, context):
        props = context.scene.roomrecon
        settings = props.mesh.to_settings()
        clock = StepClock()

        def work(progress):
            scan = read_scan(Path(props.scan_path), props.import_settings())
            return run_mesh_processing(context.scene, scan, settings.processing(), clock,
                                       settings.separate_objects, progress)

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        counts = result.filter_counts
        props.mesh_status = (f"{result.original.face_count} faces -> {counts['kept']} kept, "
                             f"layout {result.layout_mesh.face_count} faces "
                             f"({clock.timings_ms['mesh_processing']:.0f} ms)")
        for warning in result.warnings:
            self.report({"WARNING"}, warning)
        self.report({"INFO"}, props.mesh_status)
        return {"FINISHED"}


classes = (ROOMRECON_OT_process_mesh,)
register, unregister = bpy.utils.register_classes_factory(classes)
