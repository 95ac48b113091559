"""The Texture operator: M_textured with its atlas materials, and a clean failure."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytest.importorskip("open3d")


def test_texture_operator_builds_m_textured_with_atlas_materials(addon, small_sample_scan):
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    assert bpy.ops.roomrecon.plan_capture() == {"FINISHED"}
    from roomrecon_addon.blender.capture_plan import guides_collection, mark_captured

    guides = guides_collection()
    mark_captured(bpy.data.objects["Target_00"])
    props = bpy.context.scene.roomrecon
    props.texturing.method = "mvstex"
    props.texturing.local_leveling = False
    assert bpy.ops.roomrecon.texture() == {"FINISHED"}
    # Texturing runs image acquisition again but leaves the guides and their marks alone.
    assert guides_collection() == guides and bpy.data.objects["Target_00"]["rr_captured"]
    textured = bpy.data.objects["RoomRecon Textured"]
    materials = [m.name for m in textured.data.materials]
    assert materials[-1] == "RR untextured" and materials[0] == "RR atlas 00"
    atlas = materials[0]
    image = bpy.data.materials[atlas].node_tree.nodes.active.image
    assert all(side & (side - 1) == 0 for side in image.size)  # powers of two
    assert "UVMap" in textured.data.uv_layers
    slots = np.empty(len(textured.data.polygons), dtype=np.int32)
    textured.data.polygons.foreach_get("material_index", slots)
    assert 0.2 < np.mean(slots < len(materials) - 1) <= 1.0
    assert props.texturing_status.startswith("MVS-Texturing:")  # the method's label
    assert props.texture_sources.startswith("wall_00: photos ")
    assert "floor: photos" in props.texture_sources and "objects" not in props.texture_sources
    for name, is_object in (("RoomRecon Textured", False), ("RoomRecon Textured Objects", True)):
        part = bpy.data.objects[name].data
        labels = np.empty(len(part.polygons), dtype=np.int32)
        part.attributes["rr_semantic"].data.foreach_get("value", labels)
        assert len(labels) and np.all((labels == -1) == is_object), name
    assert bpy.ops.roomrecon.texture() == {"FINISHED"}  # a re-run replaces the first
    assert [m.name for m in bpy.data.materials if m.name.startswith("RR atlas")] == \
        [f"RR atlas {i:02d}" for i in range(len(materials) - 1)]


def test_texture_operator_without_m_combined_cancels_and_leaves_the_scene(addon,
                                                                          small_sample_scan):
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    before = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(RuntimeError, match="Process Mesh first"):
        bpy.ops.roomrecon.texture()
    assert sorted(o.name for o in bpy.data.objects) == before
