"""The layout planes reverted to light objects textured by their plane images (paper 3.7).

One object per plane (`RR plane wall_00` ... in collection `RoomRecon Planes`): walls are
two-triangle quads, floor and ceiling their outline polygon, each with UV map `UVMap` and
a material `RR plane <name>` whose Image Texture feeds a Principled BSDF's Base Color, the
input the glTF exporter writes as baseColorTexture and its importer reads back unchanged.
The image's alpha is left out: untextured pixels are to be inpainted, not holes in a wall,
and JPEG export needs an opaque material.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..core.export.plane_geometry import PlaneGeometry, layout_plane_geometry, room_plane_name
from ..core.layout import Layout
from ..core.mesh_processing.mbb import MinimumBoundingBox
from ..core.plane_frames import layout_plane_frames
from .datablocks import undone_on_error
from .mesh_processing import mathutils_cdt
from .plane_images import image_size, plane_image_name, plane_pixels_per_metre
from .scene_building import new_collection, replace_collection, roomrecon_collection

PLANES_COLLECTION = "RoomRecon Planes"
UV_MAP = "UVMap"
#: A plane without an image shows this base colour.
UNTEXTURED_COLOUR = (0.5, 0.5, 0.5, 1.0)


@dataclass
class RoomPlanes:
    """One room to revert: its layout, MBB (default: the layout's) and plane images."""

    layout: Layout
    mbb: MinimumBoundingBox | None = None
    images: dict[str, bpy.types.Image] | None = None


def scene_plane_images(layout: Layout) -> dict[str, bpy.types.Image]:
    """The plane images already in the file (`RR plane <name>`) for a layout's planes."""
    names = [frame.name for frame in layout_plane_frames(layout)]
    return {name: bpy.data.images[plane_image_name(name)] for name in names
            if plane_image_name(name) in bpy.data.images}


def load_plane_images(paths: dict[str, Path], pixels_per_metre: float
                      ) -> dict[str, bpy.types.Image]:
    """Plane images read from files, named and tagged as Plane2Image names its own."""
    images = {}
    for plane, path in paths.items():
        image = bpy.data.images.load(str(path), check_existing=False)
        image.name = plane_image_name(plane)
        image["rr_plane"], image["rr_pixels_per_metre"] = plane, float(pixels_per_metre)
        images[plane] = image
    return images


def revert_layout(scene: bpy.types.Scene, layout: Layout, mbb: MinimumBoundingBox | None = None,
                  plane_images: dict[str, bpy.types.Image] | None = None
                  ) -> list[bpy.types.Object]:
    """One room's planes as light textured objects, replacing an earlier revert."""
    return revert_rooms(scene, [RoomPlanes(layout, mbb, plane_images)])


def revert_rooms(scene: bpy.types.Scene, rooms: list[RoomPlanes]) -> list[bpy.types.Object]:
    """The planes of rooms scanned in one world frame, in one `RoomRecon Planes` collection.

    With several rooms each plane is named after its room (room_00/wall_00 ...). On failure
    the scene is left as it was.
    """
    old = bpy.data.collections.get(PLANES_COLLECTION)
    with undone_on_error():
        collection = new_collection(scene, PLANES_COLLECTION, roomrecon_collection(scene))
        objects = []
        for index, room in enumerate(rooms):
            images = room.images or {}
            for plane in _room_geometry(room, images):
                name = room_plane_name(index, plane.name) if len(rooms) > 1 else plane.name
                objects.append(plane_object(name, plane, images.get(plane.name), collection))
    replace_collection(old, collection, PLANES_COLLECTION)
    for obj in objects:
        _claim_name(bpy.data.meshes, obj.data, obj.name)
        _claim_name(bpy.data.materials, obj.active_material, obj.name)
    return objects


def _room_geometry(room: RoomPlanes, images: dict[str, bpy.types.Image]) -> list[PlaneGeometry]:
    sizes = {name: image_size(image) for name, image in images.items()}
    densities = {name: plane_pixels_per_metre(image) for name, image in images.items()}
    return layout_plane_geometry(room.layout, mathutils_cdt, room.mbb, sizes, densities)


def _claim_name(store, block, name: str) -> None:
    """Give `block` its plain name, removing an unused namesake left by an earlier run."""
    if block is None or block.name == name:
        return
    namesake = store.get(name)
    if namesake is not None and namesake.users == 0:
        store.remove(namesake)
    if re.sub(r"\.\d{3}$", "", block.name) == name:
        block.name = name


def plane_object(plane: str, geometry: PlaneGeometry, image: bpy.types.Image | None,
                 collection: bpy.types.Collection) -> bpy.types.Object:
    """One plane as a mesh object with its UVs and material, tagged `rr_plane`."""
    name = plane_image_name(plane)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in geometry.vertices], [],
                     [tuple(t) for t in geometry.triangles])
    uv_layer = mesh.uv_layers.new(name=UV_MAP)
    corner_vertices = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corner_vertices)
    uv_layer.data.foreach_set("uv", geometry.uvs[corner_vertices].astype(np.float32).ravel())
    mesh.materials.append(plane_material(name, image))
    obj = bpy.data.objects.new(name, mesh)
    obj["rr_plane"] = plane
    collection.objects.link(obj)
    return obj


def plane_material(name: str, image: bpy.types.Image | None) -> bpy.types.Material:
    """A one-sided Principled BSDF material whose Base Color is the plane image, clamped at
    its edges (one-sided, so a room seen from outside shows its inside)."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    material.use_backface_culling = True
    shader = material.node_tree.nodes["Principled BSDF"]
    shader.inputs["Roughness"].default_value = 1.0
    if image is None:
        shader.inputs["Base Color"].default_value = UNTEXTURED_COLOUR
        return material
    texture = material.node_tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.extension = "EXTEND"
    texture.location = (-300.0, 300.0)
    material.node_tree.links.new(texture.outputs["Color"], shader.inputs["Base Color"])
    return material


def plane_image_node(obj: bpy.types.Object) -> bpy.types.ShaderNodeTexImage | None:
    """The Image Texture node of a reverted plane's material, if it has one."""
    material = obj.active_material
    if material is None or material.node_tree is None:
        return None
    return next((node for node in material.node_tree.nodes
                 if node.type == "TEX_IMAGE" and node.image is not None), None)
