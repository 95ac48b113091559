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


def test_pixels_packed_from_their_own_png_survive_a_save_and_reload(clean_blender, tmp_path):
    """Inpainting packs the PNG it encoded itself: the image holds exactly its 8-bit pixels,
    in memory and after the .blend is saved and opened again."""
    import bpy

    from roomrecon_addon.blender.plane_images import (eight_bit_png, image_pixels,
                                                      new_plane_image, set_image_pixels)

    rng = np.random.default_rng(5)
    pixels = rng.random((30, 40, 4)).astype(np.float32)
    pixels[..., 3] = rng.random((30, 40)) > 0.3
    image = new_plane_image("wall_00", np.zeros_like(pixels), 100.0)
    png = eight_bit_png(pixels)
    set_image_pixels(image, pixels, png=png)
    image.use_fake_user = True  # saved though no material uses it yet
    expected = np.round(pixels * 255)
    assert bytes(image.packed_file.data) == png and not image.is_dirty
    np.testing.assert_array_equal(np.round(image_pixels(image) * 255), expected)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "room.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "room.blend"))
    reopened = bpy.data.images["RR plane wall_00"]
    np.testing.assert_array_equal(np.round(image_pixels(reopened) * 255), expected)
