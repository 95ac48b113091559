"""Read a RoomPlan USDZ through Blender's USD importer, leaving the user's file untouched.

The import runs in a temporary scene; every data-block it creates is removed afterwards, so
only numpy arrays (`UsdMesh` records for core.formats.roomplan) come out.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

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
            failure = None
            with captured_stderr() as usd_messages:
                try:
                    result = bpy.ops.wm.usd_import(filepath=str(path), import_cameras=False,
                                                   import_lights=False, import_materials=False)
                except RuntimeError as error:  # a damaged layer inside: no stage opens
                    usd_messages.keep, failure = False, error
        if failure is not None:
            raise ScanFormatError(path, "Blender's USD importer cannot open it"
                                        f"{_first_usd_error(usd_messages.text)}") from failure
        if "FINISHED" not in result:
            raise ScanFormatError(path, "Blender's USD importer could not read the file")
        return [_mesh_record(obj) for obj in scene.objects if obj.type == "MESH"]
    finally:
        remove_created_since(before)


class _CapturedText:
    """What was written to stderr inside `captured_stderr`, and whether to pass it on."""

    def __init__(self) -> None:
        self.text = ""
        self.keep = True


@contextmanager
def captured_stderr() -> Iterator[_CapturedText]:
    """Hold back what the USD library's C++ code writes to the process's stderr (several
    lines per damaged file), so that a refusal stays one line; passed on unless dropped."""
    captured = _CapturedText()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as buffer:
        os.dup2(buffer.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            buffer.seek(0)
            captured.text = buffer.read().decode("utf-8", "replace")
            if captured.keep and captured.text:
                sys.stderr.write(captured.text)


def _first_usd_error(text: str) -> str:
    """The USD library's first error reason, after " -- " in its "Runtime Error" lines."""
    for line in text.splitlines():
        if line.startswith("Runtime Error") and " -- " in line:
            return ": " + line.split(" -- ", 1)[1].strip()
    return ""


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
