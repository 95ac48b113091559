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

    from roomrecon_addon.blender.plane_images import (encoded_png, image_pixels,
                                                      new_plane_image, set_image_png)

    rng = np.random.default_rng(5)
    pixels = rng.random((30, 40, 4)).astype(np.float32)
    pixels[..., 3] = rng.random((30, 40)) > 0.3
    image = new_plane_image("wall_00", np.zeros_like(pixels), 100.0)
    png, eight_bits = encoded_png(pixels)
    set_image_png(image, png, eight_bits)
    image.use_fake_user = True  # saved though no material uses it yet
    expected = np.round(pixels * 255)
    assert bytes(image.packed_file.data) == png and not image.is_dirty
    np.testing.assert_array_equal(np.round(image_pixels(image) * 255), expected)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "room.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "room.blend"))
    reopened = bpy.data.images["RR plane wall_00"]
    np.testing.assert_array_equal(np.round(image_pixels(reopened) * 255), expected)


def test_a_packed_png_gives_its_size_without_blender_decoding_it(clean_blender):
    """Plane2Image asks the atlases' sizes; Blender would decode a 4096 x 4096 atlas to say
    it, so the size of a clean packed PNG is read from its header."""
    from roomrecon_addon.blender import plane_images
    from roomrecon_addon.blender.plane_images import eight_bit_png, image_size, packed_png_image

    image = packed_png_image("RR atlas test.png", eight_bit_png(np.zeros((30, 50, 3))))
    assert not image.has_data  # not decoded
    assert image_size(image) == (50, 30)
    assert not image.has_data
    assert tuple(image.size) == (50, 30)
    image.scale(20, 10)  # now dirty: Blender's own size
    assert image_size(image) == (20, 10)
    plane_images._pack_png(image, eight_bit_png(np.zeros((7, 9, 4))))  # packed again
    assert image_size(image) == (9, 7) == tuple(image.size)


def test_the_atlases_texturing_packs_are_read_back_exactly_and_without_decoding(
        clean_blender, monkeypatch):
    """Texturing keeps the 8-bit pixels of the atlases it just packed, and Plane2Image takes
    them without decoding; an atlas edited since (dirty) is read from Blender instead."""
    import cv2

    from roomrecon_addon.blender import plane2image
    from roomrecon_addon.blender.texturing import atlas_images, emission_material

    rng = np.random.default_rng(2)
    rgb = rng.random((40, 60, 3)).astype(np.float32)
    hidden = np.zeros((40, 60), bool)
    hidden[5:15, 10:30] = True
    material = emission_material("RR atlas 00", atlas_images([rgb], [hidden])[0])
    png = material.node_tree.nodes.active.image.packed_file.data
    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded again")

    with monkeypatch.context() as patched:
        patched.setattr(plane2image.cv2, "imdecode", no_decoding)
        colour, alpha = plane2image._material_image_pixels(material)
    np.testing.assert_array_equal(colour, cv2.cvtColor(decoded, cv2.COLOR_BGRA2RGB))
    np.testing.assert_array_equal(alpha == 0, hidden)
    np.testing.assert_array_equal(colour, np.rint(rgb * 255).astype(np.uint8))
    image = material.node_tree.nodes.active.image
    image.pixels[0] = 1.0  # an edit in Blender: the image is dirty
    colour, _ = plane2image._material_image_pixels(material)
    assert colour[-1, 0, 0] == 255  # Blender's first pixel is the bottom-left one


def test_a_plane_image_just_packed_reads_back_as_blender_reads_it(clean_blender):
    """Post-texturing reads the plane images Plane2Image has just packed from the pixels it
    remembered, with exactly the values Blender's own decoding gives; loading a file forgets
    them."""
    from roomrecon_addon.blender.pipeline import forget_scene_states
    from roomrecon_addon.blender import plane_images
    from roomrecon_addon.blender.plane_images import (encoded_png, image_pixels,
                                                      packed_png_image, remember_decoded)

    rng = np.random.default_rng(4)
    pixels = rng.random((30, 50, 4)).astype(np.float32)
    png, eight_bits = encoded_png(pixels)
    image = packed_png_image("RR plane wall_00", png)
    from_blender = image_pixels(image)
    remember_decoded("plane images", [png], [eight_bits])
    held = plane_images.held_pixels(image)
    assert held.eight_bits is not None and held.floats is None
    np.testing.assert_array_equal(held.pixels(), from_blender)
    np.testing.assert_array_equal(held.untextured(), from_blender[..., 3] < 0.5)
    np.testing.assert_array_equal(image_pixels(image), from_blender)
    remember_decoded("plane images", [], [])
    assert plane_images.held_pixels(image).eight_bits is None
    remember_decoded("plane images", [png], [eight_bits])
    forget_scene_states()  # what loading a file does
    assert plane_images.remembered_pixels(png) is None


def test_an_opaque_plane_given_holes_keeps_them_through_a_reload(clean_blender):
    """An opaque plane image is packed as an RGB PNG; pixels written into it later with
    untextured rows (a replacement image with transparency) must still read as untextured
    after Blender reloads the packed file (undo, save and open, export)."""
    from roomrecon_addon.blender.plane_images import (encoded_png, new_plane_image,
                                                      set_image_pixels, set_image_png)

    opaque = np.full((20, 30, 4), 0.6, np.float32)
    opaque[..., 3] = 1.0
    image = new_plane_image("wall_00", np.zeros_like(opaque), 100.0)
    png, eight_bits = encoded_png(opaque)
    assert png[25] == 2 and eight_bits.shape[2] == 3  # colour type RGB, no alpha
    set_image_png(image, png, eight_bits)
    holes = opaque.copy()
    holes[:10, :, 3] = 0.0
    set_image_pixels(image, holes)
    image.reload()
    flat = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(flat)
    alpha = flat.reshape(20, 30, -1)[::-1, :, 3]
    np.testing.assert_array_equal(alpha < 0.5, holes[..., 3] < 0.5)


def test_remembering_one_plane_image_keeps_the_others(clean_blender):
    """Inpainting one plane (the Inpaint operator) replaces that plane's remembered pixels
    only: the other planes Plane2Image packed are still read without decoding."""
    from roomrecon_addon.blender.plane_images import (encoded_png, remember_plane_images,
                                                      remembered_pixels)

    rng = np.random.default_rng(6)
    wall, floor, wall_again = (encoded_png(rng.random((8, 9, 4)).astype(np.float32))
                               for _ in range(3))
    remember_plane_images({"RR plane wall_00": wall, "RR plane floor": floor})
    remember_plane_images({"RR plane wall_00": wall_again})
    assert remembered_pixels(floor[0]) is floor[1]
    assert remembered_pixels(wall_again[0]) is wall_again[1]
    assert remembered_pixels(wall[0]) is None
