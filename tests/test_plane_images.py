"""Plane images in Blender: a new Plane2Image run updates the images the reverted planes use."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("bpy")


def test_making_a_plane_image_again_updates_it_in_place(clean_blender):
    from roomrecon_addon.blender.plane_images import image_pixels, new_plane_image

    bpy = clean_blender
    first = new_plane_image("wall_00", np.zeros((20, 30, 4), np.float32), 100.0)
    material = bpy.data.materials.new("RR plane wall_00")
    material.use_nodes = True
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = first
    again = np.full((40, 60, 4), 0.5, np.float32)
    second = new_plane_image("wall_00", again, 200.0)
    assert node.image == second and second.name == "RR plane wall_00"
    assert tuple(second.size) == (60, 40) and second["rr_pixels_per_metre"] == 200.0
    np.testing.assert_allclose(image_pixels(second), again, atol=1 / 255)
