"""The texturing step in Blender: texture M_combined with the chosen method and show the
result, M_textured, as an object whose materials carry the atlas images."""

from __future__ import annotations

import re
from typing import Callable

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from ..core.layout import Layout
from ..core.pipeline.parallel import parallel_map
from ..core.pipeline.timing import StepClock
from ..core.scan import Frame
from ..core.settings import TexturingSettings
from ..core.texturing.atlas import TextureAtlas
from ..core.texturing.pipeline import TexturingResult, method_photos, texture_mesh
from ..core.texturing.views import RayBlocked
from ..core.triangle_mesh import TriangleMesh
from .datablocks import undone_on_error
from .mesh_io import mesh_object
from .plane_images import encoded_png, packed_png_image, remember_decoded
from .scene_building import new_collection, replace_collection, roomrecon_collection

TEXTURED_COLLECTION = "RoomRecon Textured"
TEXTURED_OBJECT = "RoomRecon Textured"
TEXTURED_OBJECTS = "RoomRecon Textured Objects"
UNTEXTURED_MATERIAL = "RR untextured"


def ray_blocker(mesh: TriangleMesh) -> RayBlocked:
    """Open3D's Embree ray caster, or Blender's BVH tree when Open3D is not installed."""
    try:
        from ..core.texturing.views import open3d_ray_blocker

        return open3d_ray_blocker(mesh)
    except ImportError:
        return bvh_ray_blocker(mesh)


def bvh_ray_blocker(mesh: TriangleMesh) -> RayBlocked:
    """Ray casts against the mesh with mathutils' BVH tree (one Python call per ray)."""
    tree = BVHTree.FromPolygons(mesh.vertices.tolist(), mesh.faces.tolist())

    def blocked(origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        return np.array([tree.ray_cast(Vector(o), Vector(d), float(n))[0] is not None
                         for o, d, n in zip(origins, directions, lengths)], dtype=bool)

    return blocked


def atlas_images(images: list[np.ndarray], hidden: list[np.ndarray | None]
                 ) -> list[bpy.types.Image]:
    """Atlases (rows top-down, RGB 0..1) as packed Blender images `RR atlas NN.png` holding
    8-bit PNGs: RGB, or RGBA with alpha 0 at the `hidden` texels (their view saw something in
    front of them). They are encoded side by side, and their pixels remembered so that
    Plane2Image need not decode them."""
    encoded = parallel_map(lambda pair: encoded_png(pair[0], _visible_alpha(pair[1])),
                           list(zip(images, hidden)))
    remember_decoded("atlases", [png for png, _ in encoded], [pixels for _, pixels in encoded])
    return [packed_png_image(f"RR atlas {index:02d}.png", png)
            for index, (png, _) in enumerate(encoded)]


def _visible_alpha(hidden: np.ndarray | None) -> np.ndarray | None:
    """An atlas's alpha: 0 at its hidden texels, 1 elsewhere; None when none is hidden."""
    if hidden is None or not hidden.any():
        return None
    return (~hidden).astype(np.float32)


def emission_material(name: str, image: bpy.types.Image | None) -> bpy.types.Material:
    """A material that shows an image as it is (emission), or black without one."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    output = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    links.new(emission.outputs["Emission"], output.inputs["Surface"])
    if image is None:
        emission.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        return material
    texture = nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.interpolation = "Linear"
    texture.extension = "EXTEND"
    links.new(texture.outputs["Color"], emission.inputs["Color"])
    nodes.active = texture
    return material


def textured_objects(mesh: TriangleMesh, atlas: TextureAtlas,
                     collection: bpy.types.Collection, wall_count: int
                     ) -> list[bpy.types.Object]:
    """M_textured split by semantic label: `RoomRecon Textured` holds the layout planes and
    `RoomRecon Textured Objects` the object faces (when there are any). Both have the UV map
    `UVMap` and share one material per atlas plus `RR untextured` (the last slot)."""
    images = atlas_images(atlas.images, atlas.hidden or [None] * len(atlas.images))
    materials = [emission_material(f"RR atlas {index:02d}", image)
                 for index, image in enumerate(images)]
    materials.append(emission_material(UNTEXTURED_MATERIAL, None))
    labels = mesh.labels if mesh.labels is not None else np.zeros(mesh.face_count, int)
    objects = []
    for name, keep in ((TEXTURED_OBJECT, labels >= 0), (TEXTURED_OBJECTS, labels < 0)):
        if keep.any():
            objects.append(_textured_part(name, mesh.subset(keep), atlas.face_atlas[keep],
                                          atlas.uvs[keep], materials, collection, wall_count))
    return objects


def _textured_part(name: str, mesh: TriangleMesh, face_atlas: np.ndarray, uvs: np.ndarray,
                   materials: list, collection: bpy.types.Collection, wall_count: int
                   ) -> bpy.types.Object:
    obj = mesh_object(name, mesh, collection, wall_count)
    data = obj.data
    data.materials.clear()
    for material in materials:
        data.materials.append(material)
    slots = np.where(face_atlas >= 0, face_atlas, len(materials) - 1)
    data.polygons.foreach_set("material_index", slots.astype(np.int32))
    uv_layer = data.uv_layers.new(name="UVMap")
    uv_layer.data.foreach_set("uv", uvs.astype(np.float32).ravel())
    return obj


def show_textures(screen: bpy.types.Screen | None) -> None:
    """Switch the 3D viewports of a screen to solid shading with texture colours."""
    if screen is None:
        return
    for area in screen.areas:
        if area.type == "VIEW_3D":
            shading = area.spaces.active.shading
            if shading.type == "WIREFRAME":
                shading.type = "SOLID"
            shading.color_type = "TEXTURE"


def _drop_earlier_atlases() -> None:
    """Remove an earlier run's mesh, atlas materials and images, now unused, and give the new
    ones their plain names."""
    for mesh in [m for m in bpy.data.meshes if m.name.startswith(TEXTURED_OBJECT)]:
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    ours = [m for m in bpy.data.materials
            if m.name.startswith("RR atlas") or m.name.startswith(UNTEXTURED_MATERIAL)]
    images = [i for i in bpy.data.images if i.name.startswith("RR atlas")]
    for block, collection in [(m, bpy.data.materials) for m in ours] + \
                             [(i, bpy.data.images) for i in images]:
        if block.users == 0:
            collection.remove(block)
    for block in list(bpy.data.materials) + list(bpy.data.images):
        if block.name.startswith(("RR atlas", UNTEXTURED_MATERIAL)):
            block.name = re.sub(r"\.\d{3}$", "", block.name)


def texturing_work(layout: Layout, combined: TriangleMesh, frames: list[Frame],
                   sampled: list[int], recaptured: list[Frame], settings: TexturingSettings,
                   clock: StepClock) -> Callable[[Callable[[float, str], None]], TexturingResult]:
    """The texturing computation, ready to run: it makes no bpy calls, so the UI can run it
    in a worker thread."""
    photos = method_photos(settings, frames, sampled, recaptured)
    references = [frames[i] for i in sampled]
    blocked = ray_blocker(combined)

    def work(progress: Callable[[float, str], None]) -> TexturingResult:
        with clock.step("texturing"):
            return texture_mesh(combined, photos, settings, layout, blocked, references,
                                progress, frames)

    return work


def show_textured(scene: bpy.types.Scene, layout: Layout, result: TexturingResult) -> None:
    """M_textured in a collection that replaces an earlier run's; on failure the scene is
    left as it was."""
    old = bpy.data.collections.get(TEXTURED_COLLECTION)
    with undone_on_error():
        collection = new_collection(scene, TEXTURED_COLLECTION, roomrecon_collection(scene))
        textured_objects(result.mesh, result.atlas, collection, len(layout.walls))
    replace_collection(old, collection, TEXTURED_COLLECTION)
    _drop_earlier_atlases()
    scene.display_settings.display_device = "sRGB"
    scene.view_settings.view_transform = "Standard"
