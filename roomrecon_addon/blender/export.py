"""The export step: reverted layout planes (and optionally the object mesh) as one glTF file.

`room.glb` (or `room.gltf` + `room.bin`) and `planes/<name>.png` (or `.jpg`) are written by
Blender's glTF exporter in metres, +Y up, in the scan's world frame (no re-centring). Each
plane image is encoded once, into `planes/`, and the exporter embeds (GLB) or references
(.gltf) those very files, so nothing is encoded twice. Everything is built in a staging
folder and moved into place at the end: an export is written whole or not at all.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from contextlib import ExitStack, contextmanager, redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import bmesh
import bpy

from ..core.errors import RoomReconError
from ..core.export.plane_geometry import overlapping_rooms
from ..core.mesh_processing.process import OBJECT_LABEL
from .revert import RoomPlanes, plane_image_node, revert_rooms
from .texturing import TEXTURED_OBJECT, TEXTURED_OBJECTS

FILE_FORMATS = {"GLB": (".glb",), "GLTF_SEPARATE": (".gltf", ".bin")}
IMAGE_FORMATS = {"PNG": ".png", "JPEG": ".jpg"}
_MAGIC = {"PNG": b"\x89PNG", "JPEG": b"\xff\xd8\xff"}
PLANES_FOLDER = "planes"
#: The export's temporary copy of the textured mesh's object faces.
OBJECTS_NAME = "RR objects"
JPEG_QUALITY = 90


@dataclass
class ExportResult:
    """Where an export went: the glTF file, each plane's image, and every file written."""

    path: Path
    plane_images: dict[str, Path]
    files: list[Path]
    warnings: list[str] = field(default_factory=list)


def export_room(scene: bpy.types.Scene, objects: list[bpy.types.Object], out_dir: str | Path,
                file_format: str = "GLB", image_format: str = "PNG",
                include_objects: bool = False, object_mesh: bpy.types.Object | None = None,
                name: str = "room") -> ExportResult:
    """Export reverted plane objects (and the textured mesh's object faces) into `out_dir`."""
    if file_format not in FILE_FORMATS or image_format not in IMAGE_FORMATS:
        raise RoomReconError(f"unknown export format {file_format!r} / {image_format!r}")
    out_dir = Path(out_dir)
    files = [f"{name}{suffix}" for suffix in FILE_FORMATS[file_format]]
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".roomrecon-export-", dir=out_dir))
    try:
        planes = write_plane_images(objects, staging / PLANES_FOLDER, image_format)
        extra = [_object_faces(scene, object_mesh)] if include_objects else []
        try:
            _run_exporter(scene, objects + extra, planes, staging / files[0], file_format)
        finally:
            for obj in extra:
                _remove_object(obj)
        written = _publish(staging, out_dir, files)
    except BaseException:
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    published = {plane: out_dir / path.relative_to(staging) for plane, path in planes.items()}
    return ExportResult(out_dir / files[0], published, written)


def export_rooms(scene: bpy.types.Scene, rooms: list[RoomPlanes], out_dir: str | Path,
                 file_format: str = "GLB", image_format: str = "PNG") -> ExportResult:
    """Several rooms scanned in one world frame (paper A.3) reverted and exported as one file.

    Rooms are not moved: their shared frame already places them. Rooms whose floors overlap
    are reported, since that means one scan is not in the shared frame.
    """
    objects = revert_rooms(scene, rooms)
    result = export_room(scene, objects, out_dir, file_format, image_format)
    result.warnings += [f"rooms {i} and {j} overlap: are both scans in one world frame?"
                        for i, j in overlapping_rooms([room.layout for room in rooms])]
    return result


def write_plane_images(objects: list[bpy.types.Object], folder: Path, image_format: str
                       ) -> dict[str, Path]:
    """Each textured plane's image as `folder/<plane name>.png|.jpg`."""
    paths = {}
    for obj in objects:
        node = plane_image_node(obj)
        if node is None or "rr_plane" not in obj:
            continue
        path = folder / f"{obj['rr_plane']}{IMAGE_FORMATS[image_format]}"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_image(node.image, path, image_format)
        paths[obj["rr_plane"]] = path
    return paths


def save_image(image: bpy.types.Image, path: Path, image_format: str) -> None:
    """Write an image as PNG or JPEG, copying its file's bytes when they already are that."""
    encoded = _encoded_as(image, image_format)
    if encoded is not None:
        path.write_bytes(encoded)
        return
    previous = image.file_format
    image.file_format = image_format
    try:
        image.save(filepath=str(path), quality=JPEG_QUALITY, save_copy=True)
    finally:
        image.file_format = previous
    if not path.is_file():
        raise RoomReconError(f"{path}: Blender did not write image {image.name!r}")


def _encoded_as(image: bpy.types.Image, image_format: str) -> bytes | None:
    """The bytes of the unmodified file an image came from, if that file is in `image_format`
    (the glTF exporter then embeds them as they are)."""
    encoded = _file_bytes(image)
    return encoded if encoded is not None and encoded.startswith(_MAGIC[image_format]) else None


def _file_bytes(image: bpy.types.Image) -> bytes | None:
    """The encoded bytes an unmodified file image came from, if any."""
    if image.source != "FILE" or image.is_dirty:
        return None
    if image.packed_file is not None:
        return bytes(image.packed_file.data)
    source = Path(bpy.path.abspath(image.filepath_raw))
    return source.read_bytes() if source.is_file() else None


def _run_exporter(scene: bpy.types.Scene, objects: list[bpy.types.Object],
                  planes: dict[str, Path], path: Path, file_format: str) -> None:
    """Blender's glTF exporter on exactly `objects`, their textures read from `planes`; its
    progress lines (INFO, on stdout) are dropped, its errors still reach stderr."""
    with ExitStack() as stack:
        stack.enter_context(redirect_stdout(io.StringIO()))
        stack.enter_context(_textures_from_files(objects, planes, file_format))
        stack.enter_context(_selection(scene, objects))
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            bpy.ops.export_scene.gltf(
                filepath=str(path), export_format=file_format, use_selection=True,
                use_active_scene=True, export_yup=True, export_apply=False,
                export_materials="EXPORT", export_image_format="AUTO",
                export_keep_originals=file_format == "GLTF_SEPARATE", export_extras=True,
                export_cameras=False, export_lights=False, export_animations=False)
    if not path.is_file():
        raise RoomReconError(f"{path}: the glTF exporter wrote no file")


@contextmanager
def _textures_from_files(objects: list[bpy.types.Object], planes: dict[str, Path],
                         file_format: str) -> Iterator[None]:
    """Point each plane's Image Texture at its written file for the export, then back.

    A .gltf must reference the files in planes/; a GLB embeds their bytes, so an image that
    already is such a file is kept (reading the copy back would decode it once more).
    """
    swapped = []
    try:
        for obj in objects:
            node = plane_image_node(obj)
            path = planes.get(obj.get("rr_plane"))
            if node is None or path is None or (
                    file_format == "GLB" and _encoded_as(node.image, _format_of(path)) is not None):
                continue
            exported = bpy.data.images.load(str(path), check_existing=False)
            swapped.append((node, node.image, exported))
            node.image = exported
        yield
    finally:
        for node, original, exported in swapped:
            node.image = original
            bpy.data.images.remove(exported)


def _format_of(path: Path) -> str:
    return next(kind for kind, suffix in IMAGE_FORMATS.items() if suffix == path.suffix)


@contextmanager
def _selection(scene: bpy.types.Scene, objects: list[bpy.types.Object]) -> Iterator[None]:
    """Select exactly `objects` in the scene's view layer, restoring the selection after."""
    view_layer = scene.view_layers[0]
    view_layer.update()
    before = [obj for obj in view_layer.objects if obj.select_get(view_layer=view_layer)]
    missing = [obj.name for obj in objects if view_layer.objects.get(obj.name) is None]
    if missing:
        raise RoomReconError(f"cannot export objects outside the scene: {', '.join(missing)}")
    try:
        for obj in before:
            obj.select_set(False, view_layer=view_layer)
        for obj in objects:
            obj.select_set(True, view_layer=view_layer)
        yield
    finally:
        for obj in objects:
            if view_layer.objects.get(obj.name) is not None:
                obj.select_set(False, view_layer=view_layer)
        for obj in before:
            obj.select_set(True, view_layer=view_layer)


def _object_faces(scene: bpy.types.Scene, textured: bpy.types.Object | None) -> bpy.types.Object:
    """A temporary copy of the textured objects (M_textured's faces with rr_semantic -1)."""
    textured = textured or bpy.data.objects.get(TEXTURED_OBJECTS) \
        or bpy.data.objects.get(TEXTURED_OBJECT)
    if textured is None or textured.type != "MESH":
        raise RoomReconError(f"no textured objects {TEXTURED_OBJECTS!r} to export")
    mesh = textured.data.copy()
    mesh.name = OBJECTS_NAME
    labels = mesh.attributes.get("rr_semantic")
    if labels is not None:
        faces = bmesh.new()
        faces.from_mesh(mesh)
        layer = faces.faces.layers.int.get("rr_semantic")
        bmesh.ops.delete(faces, geom=[f for f in faces.faces if f[layer] != OBJECT_LABEL],
                         context="FACES")
        faces.to_mesh(mesh)
        faces.free()
    obj = bpy.data.objects.new(OBJECTS_NAME, mesh)
    obj.matrix_world = textured.matrix_world
    scene.collection.objects.link(obj)
    return obj


def _remove_object(obj: bpy.types.Object) -> None:
    mesh = obj.data
    bpy.data.objects.remove(obj)
    bpy.data.meshes.remove(mesh)


def _publish(staging: Path, out_dir: Path, files: list[str]) -> list[Path]:
    """Move the staged files and `planes/` into `out_dir`, replacing an earlier export."""
    moved = []
    for name in files:
        if (staging / name).exists():
            os.replace(staging / name, out_dir / name)
            moved.append(out_dir / name)
    if (staging / PLANES_FOLDER).exists():
        if (out_dir / PLANES_FOLDER).exists():
            os.replace(out_dir / PLANES_FOLDER, staging / f"{PLANES_FOLDER}.old")
        os.replace(staging / PLANES_FOLDER, out_dir / PLANES_FOLDER)
        moved += sorted(p for p in (out_dir / PLANES_FOLDER).rglob("*") if p.is_file())
    return moved
