"""Build Blender objects from the core data model: layout planes, cameras, the scan mesh."""

from __future__ import annotations

import re
from pathlib import Path

import bpy
import numpy as np

from ..core import conventions
from ..core.formats.blender_lens import blender_camera_settings
from ..core.layout import Layout, Wall
from ..core.layout_geometry import floor_outline
from ..core.scan import Frame
from .mesh_io import mesh_object, read_mesh_file

COLLECTION_NAME = "RoomRecon"
#: The rr_plane tags of the layout's own objects.
LAYOUT_PLANES = ("wall", "floor", "ceiling")


def new_collection(scene: bpy.types.Scene, name: str,
                   parent: bpy.types.Collection | None = None) -> bpy.types.Collection:
    """A new collection linked under `parent` (default: the scene's master collection)."""
    collection = bpy.data.collections.new(name)
    (parent or scene.collection).children.link(collection)
    return collection


def roomrecon_collection(scene: bpy.types.Scene) -> bpy.types.Collection:
    """The scene's newest RoomRecon collection (one per import), or a new one."""
    ours = [c for c in scene.collection.children if c.name.split(".")[0] == COLLECTION_NAME]
    return ours[-1] if ours else new_collection(scene, COLLECTION_NAME)


def replace_earlier_imports(scene: bpy.types.Scene, new: bpy.types.Collection) -> None:
    """Remove the scene's earlier RoomRecon collections (an earlier import and what the steps
    built under it) with their objects, and give the new collection and its objects plain
    names: importing again replaces the room, it does not add a second one."""
    for collection in [c for c in scene.collection.children
                       if c != new and c.name.split(".")[0] == COLLECTION_NAME]:
        _remove_tree(collection)
    new.name = COLLECTION_NAME
    for obj in new.all_objects:  # "Wall_00.001.door.0" was named after "Wall_00.001"
        obj.name = re.sub(r"\.\d{3}(?=$|\.)", "", obj.name)


def _remove_tree(collection: bpy.types.Collection) -> None:
    """A collection, its child collections and the objects in them."""
    for child in list(collection.children):
        _remove_tree(child)
    for obj in list(collection.objects):
        bpy.data.objects.remove(obj)
    bpy.data.collections.remove(collection)


def replace_collection(old: bpy.types.Collection | None, new: bpy.types.Collection,
                       name: str) -> None:
    """Remove an earlier run's collection and its objects; give the new ones plain names."""
    if old is None:
        return
    for obj in list(old.objects):
        bpy.data.objects.remove(obj)
    bpy.data.collections.remove(old)
    new.name = name
    for obj in new.objects:
        obj.name = re.sub(r"\.\d{3}$", "", obj.name)


def _mesh_object(name: str, vertices: np.ndarray, faces: list[list[int]],
                 collection: bpy.types.Collection) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in vertices], [], faces)
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def wall_object(wall: Wall, index: int, collection: bpy.types.Collection) -> bpy.types.Object:
    """A wall as one quad facing into the room, its openings as wireframe children."""
    obj = _mesh_object(f"Wall_{index:02d}", wall.corners_3d(), [[0, 1, 2, 3]], collection)
    obj["rr_plane"] = "wall"
    obj["rr_wall_index"] = index
    for number, opening in enumerate(wall.openings):
        corners = _opening_corners(wall, opening.u0, opening.u1, opening.z0, opening.z1)
        child = _mesh_object(f"{obj.name}.{opening.kind}.{number}", corners, [[0, 1, 2, 3]],
                             collection)
        child.parent = obj
        child.display_type = "WIRE"
        child["rr_opening"] = opening.kind
    return obj


def _opening_corners(wall: Wall, u0: float, u1: float, z0: float, z1: float) -> np.ndarray:
    a, b = wall.start + wall.direction * u0, wall.start + wall.direction * u1
    return np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]])


def layout_objects(layout: Layout, collection: bpy.types.Collection) -> list[bpy.types.Object]:
    """One object per plane: Wall_00..., Floor (facing up) and Ceiling (facing down)."""
    objects = [wall_object(w, i, collection) for i, w in enumerate(layout.walls)]
    outline = floor_outline(layout)
    count = len(outline)
    floor = _mesh_object("Floor", np.c_[outline, np.full(count, layout.floor_height)],
                         [list(range(count))[::-1]], collection)
    ceiling = _mesh_object("Ceiling", np.c_[outline, np.full(count, layout.ceiling_height)],
                           [list(range(count))], collection)
    floor["rr_plane"], ceiling["rr_plane"] = "floor", "ceiling"
    return objects + [floor, ceiling]


def camera_object(frame: Frame, collection: bpy.types.Collection) -> bpy.types.Object:
    """A Blender camera with the frame's pose and intrinsics."""
    settings = blender_camera_settings(frame.intrinsics)
    data = bpy.data.cameras.new(frame.name)
    data.lens = settings.lens
    data.sensor_fit = settings.sensor_fit
    data.sensor_width, data.sensor_height = settings.sensor_width, settings.sensor_height
    data.shift_x, data.shift_y = settings.shift_x, settings.shift_y
    data.display_size = 0.1
    obj = bpy.data.objects.new(f"Cam_{frame.name}", data)
    obj.matrix_world = conventions.opencv_to_opengl_camera(frame.camera_to_world).T.tolist()
    obj["rr_image"] = str(frame.image_path)
    collection.objects.link(obj)
    return obj


def scan_mesh_object(path: Path, y_up: bool, collection: bpy.types.Collection) -> bpy.types.Object:
    """The scan's own mesh as an object, converted into Blender's world."""
    obj = mesh_object("ScanMesh", read_mesh_file(path, y_up), collection)
    obj["rr_plane"] = "scan_mesh"
    return obj


def replace_layout_objects(scene: bpy.types.Scene, layout: Layout) -> None:
    """The RoomRecon collection's plane objects (walls with their openings, floor, ceiling)
    rebuilt for `layout`, e.g. once it has been fitted to the scan or estimated from it; the
    scan's own mesh and the cameras stay."""
    collection = roomrecon_collection(scene)
    for obj in list(collection.objects):
        if obj.get("rr_plane") in LAYOUT_PLANES or "rr_opening" in obj:
            bpy.data.objects.remove(obj)
    for obj in layout_objects(layout, collection):
        obj.name = re.sub(r"\.\d{3}$", "", obj.name)
