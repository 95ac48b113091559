"""Read a RoomPlan USDZ through Blender's USD importer, leaving the user's file untouched.

The import runs in a temporary scene; every data-block it creates is removed afterwards, so
only numpy arrays (`UsdMesh` records for core.formats.roomplan) come out.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core.errors import ScanFormatError
from ..core.formats.roomplan import UsdMesh
from .datablocks import remove_created_since, snapshot


def read_usdz_meshes(path: Path) -> list[UsdMesh]:
    """World-space vertices of every mesh in a USDZ (Blender's world, +Z up, metres)."""
    if not Path(path).is_file():
        raise ScanFormatError(path, "USDZ file is missing")
    before = snapshot()
    scene = bpy.data.scenes.new("RoomRecon USD import")
    try:
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            try:
                result = bpy.ops.wm.usd_import(filepath=str(path), import_cameras=False,
                                               import_lights=False, import_materials=False)
            except RuntimeError as error:  # an empty, cut or foreign file: no stage opens
                raise ScanFormatError(path, "Blender's USD importer cannot open it as USD "
                                            "(empty, cut short, or not a USDZ)") from error
        if "FINISHED" not in result:
            raise ScanFormatError(path, "Blender's USD importer could not read the file")
        return [_mesh_record(obj) for obj in scene.objects if obj.type == "MESH"]
    finally:
        remove_created_since(before)


def _mesh_record(obj) -> UsdMesh:
    count = len(obj.data.vertices)
    local = np.empty(count * 3)
    obj.data.vertices.foreach_get("co", local)
    matrix = np.array(obj.matrix_world)
    world = local.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    groups, parent = [], obj.parent
    while parent is not None:
        groups.append(parent.name)
        parent = parent.parent
    return UsdMesh(obj.name, tuple(groups), world)
