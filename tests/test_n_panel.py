"""The N-panel as a designer expects it: essentials open and advanced groups folded, settings
that do not apply greyed with the reason, labels in plain words, every menu item and field
explained by its tooltip, one export path whose extension follows the format, read-only
figures as text, and undo where a click changes the scene."""

from __future__ import annotations

import json
import re
import shutil

import pytest

bpy = pytest.importorskip("bpy")

from recording_layout import draw, draw_items  # noqa: E402

#: The paper's symbols and code names that must not reach the UI's text.
PAPER_SYMBOLS = re.compile(r"\b[CMX]_[A-Za-z]+|MBB|X\*|ours-\*|\b(?:ours-)?(?:mvstex|"
                           r"seamlesstex|colormapopt|planeopt)\b")
#: British spellings (the UI is US English, as Blender's is).
BRITISH = re.compile(r"colour|metre|centre|neighbour|optimis|behaviour", re.IGNORECASE)
#: Words a Title Case label keeps lower case.
SMALL_WORDS = {"a", "an", "and", "as", "at", "by", "for", "from", "in", "of", "on", "or",
               "per", "the", "to", "when", "with", "glTF"}


def sub_panels() -> list:
    return [cls for cls in bpy.types.Panel.__subclasses__()
            if getattr(cls, "bl_parent_id", "") == "ROOMRECON_PT_main"]


def operator_types() -> list:
    """The RNA type of every RoomRecon operator."""
    return [getattr(bpy.ops.roomrecon, name).get_rna_type() for name in dir(bpy.ops.roomrecon)]


def property_groups(group) -> list:
    """A property group and the groups it points to, recursively."""
    groups = [group]
    for prop in group.bl_rna.properties:
        if prop.identifier != "rna_type" and prop.type == "POINTER" and isinstance(
                getattr(group, prop.identifier), bpy.types.PropertyGroup):
            groups += property_groups(getattr(group, prop.identifier))
    return groups


def roomrecon_properties() -> list:
    """(owner, property) of every property RoomRecon registers that a user sees: the Scene's
    groups and every operator's (hidden ones left out)."""
    scene = bpy.context.scene
    owners = [(g.bl_rna.identifier, g.bl_rna) for g in
              property_groups(scene.roomrecon) + property_groups(scene.roomrecon_post_texturing)]
    owners += [(op.identifier, op) for op in operator_types()]
    return [(owner, prop) for owner, rna in owners for prop in rna.properties
            if prop.identifier != "rna_type" and not prop.is_hidden]


def title_case_problem(label: str) -> str:
    """Why `label` is not a plain-words Title Case label ("" when it is)."""
    if "_" in label:
        return "has an underscore"
    if re.search(r" (M|Deg|Px)$", label):
        return "ends with a unit suffix"
    if PAPER_SYMBOLS.search(label) or BRITISH.search(label):
        return "names a paper symbol or is not US English"
    for word in re.sub(r"\(.*?\)", "", label).replace("/", " ").split():
        if word not in SMALL_WORDS and word[0].isalpha() and not word[0].isupper():
            return f"{word!r} is not capitalised"
    return ""


def test_no_label_has_an_underscore_a_unit_suffix_or_a_paper_symbol(addon):
    labels = [prop.name for owner, prop in roomrecon_properties()]
    labels += [op.name for op in operator_types()] + [p.bl_label for p in sub_panels()]
    labels += [item.name for owner, prop in roomrecon_properties() if prop.type == "ENUM"
               for item in prop.enum_items]
    labels += [item.text for panel in sub_panels()
               for item in draw_items(panel, bpy.context).items if item.kind == "section"]
    assert len(labels) > 150
    problems = {label: title_case_problem(label) for label in labels
                if title_case_problem(label)}
    assert problems == {}
    for name in ("min_subplane_m", "eye_height_m", "seam_strip_px", "full_floor_ceiling"):
        owner = bpy.context.scene.roomrecon.capture if hasattr(
            bpy.context.scene.roomrecon.capture, name) else bpy.context.scene.roomrecon.texturing
        assert owner.bl_rna.properties[name].name in (
            "Smallest Sub-Plane", "Camera Height", "Seam Blend Width",
            "Cover Floor and Ceiling Fully"), name


def test_no_tooltip_poll_message_or_panel_text_names_a_paper_symbol(addon, small_sample_scan,
                                                                      tmp_path):
    """What a designer reads: tooltips, greyed buttons' reasons, and the panels' texts
    (before import, after a failed import and after import) speak in plain words."""
    texts = [prop.description for owner, prop in roomrecon_properties()]
    texts += [item.description for owner, prop in roomrecon_properties()
              if prop.type == "ENUM" for item in prop.enum_items]
    texts += [op.description for op in operator_types()]

    def refusals() -> list[str]:
        found = []
        for name in dir(bpy.ops.roomrecon):
            operator = getattr(bpy.ops.roomrecon, name)
            if not operator.poll():
                with pytest.raises(RuntimeError) as refused:
                    operator()
                found.append(str(refused.value))
        return found

    def panel_texts() -> list[str]:
        panels = [bpy.types.ROOMRECON_PT_main, *sub_panels()]
        return [item.text for panel in panels for item in draw_items(panel, bpy.context).items]

    texts += refusals() + panel_texts()
    with pytest.raises(RuntimeError):
        bpy.ops.roomrecon.import_scan(filepath=str(tmp_path / "missing"))
    texts += panel_texts()
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    texts += refusals() + panel_texts()
    assert any("Process Mesh first" in text for text in texts)
    assert [text for text in texts if PAPER_SYMBOLS.search(text) or BRITISH.search(text)] == []
    assert all("\n" not in op.description for op in operator_types())


def test_every_menu_item_has_a_label_and_a_description(addon):
    enums = [(owner, prop) for owner, prop in roomrecon_properties() if prop.type == "ENUM"]
    assert {prop.identifier for owner, prop in enums} >= {
        "method", "data_term", "pose_refinement", "engine", "inpaint_method", "sample_source",
        "file_format", "image_format", "room"}
    for owner, prop in enums:
        for item in prop.enum_items:
            assert item.name and item.name != item.identifier.lower(), (owner, prop.identifier)
            assert item.description, (owner, prop.identifier, item.identifier)
    method = bpy.context.scene.roomrecon.texturing.bl_rna.properties["method"]
    assert method.enum_items["ours-mvstex"].name == "Recaptured, MVS-Texturing"


def test_every_field_a_user_sees_has_a_tooltip(addon):
    missing = [(owner, prop.identifier) for owner, prop in roomrecon_properties()
               if not prop.description and prop.type != "POINTER"]
    assert missing == []
    generate = bpy.ops.roomrecon.generate_sample_room.get_rna_type().properties
    export = bpy.ops.roomrecon.export_room.get_rna_type().properties
    assert all(generate[name].description for name in ("room", "seed", "frames"))
    assert all(export[name].description for name in ("file_format", "image_format"))


def test_essentials_are_open_and_advanced_groups_folded(addon):
    """As Blender's glTF exporter folds its groups: each step's advanced settings sit in
    sections (layout.panel) that start closed, and settings are drawn with property split.
    Import starts open; the later steps' sub-panels start closed, their state in the
    header."""
    opened = {panel.bl_idname for panel in sub_panels()
              if "DEFAULT_CLOSED" not in getattr(panel, "bl_options", set())}
    assert opened == {"ROOMRECON_PT_import"}
    mesh = draw_items(bpy.types.ROOMRECON_PT_mesh_processing, bpy.context, open_panels=False)
    assert mesh.use_property_split and not mesh.use_property_decorate
    sections = {item.text: item.open for item in mesh.items if item.kind == "section"}
    assert sections == {"Layout Fitting": False, "Fusion": False, "Filtering": False,
                        "Remeshing": False}
    assert {"estimate_layout", "fit_layout", "roomrecon.process_mesh"} <= set(mesh.drawn)
    assert "voxel_size" not in mesh.drawn  # folded away
    assert "voxel_size" in draw(bpy.types.ROOMRECON_PT_mesh_processing, bpy.context)
    texturing = draw(bpy.types.ROOMRECON_PT_texturing, bpy.context, open_panels=False)
    assert "method" in texturing and "seam_strip_px" not in texturing
    capture = draw(bpy.types.ROOMRECON_PT_capture_plan, bpy.context)
    assert {"max_blocked", "cover_share", "cover_angle_deg"} <= set(capture)


def _scan_with_its_own_mesh(small_sample_scan, folder):
    """The small sample scan, copied with a mesh of its own (one triangle) named in
    scan.json."""
    shutil.copytree(small_sample_scan, folder)
    (folder / "mesh.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\n"
                                     "property float x\nproperty float y\nproperty float z\n"
                                     "element face 1\nproperty list uchar int vertex_indices\n"
                                     "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    document = json.loads((folder / "scan.json").read_text())
    document["mesh"] = "mesh.ply"
    (folder / "scan.json").write_text(json.dumps(document))
    return folder


def _greyed(panel) -> dict[str, bool]:
    """Each property a panel draws, and whether it shows greyed."""
    return {item.name: not item.active for item in draw_items(panel, bpy.context).items
            if item.kind == "prop"}


def test_fusion_settings_are_greyed_when_the_scan_brings_its_own_mesh(
        addon, small_sample_scan, tmp_path):
    panel = bpy.types.ROOMRECON_PT_mesh_processing
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert not bpy.context.scene.roomrecon.scan_has_mesh
    assert not _greyed(panel)["voxel_size"]
    assert "The scan brings its own mesh" not in draw(panel, bpy.context)
    meshed = _scan_with_its_own_mesh(small_sample_scan, tmp_path / "meshed")
    assert bpy.ops.roomrecon.import_scan(filepath=str(meshed)) == {"FINISHED"}
    assert bpy.context.scene.roomrecon.scan_has_mesh
    greyed = _greyed(panel)
    assert all(greyed[name] for name in ("voxel_size", "truncation_voxels", "depth_max",
                                         "min_views", "simplify_ratio"))
    assert not greyed["filter_distance"] and not greyed["estimate_layout"]
    assert "The scan brings its own mesh" in draw(panel, bpy.context)


def test_settings_the_texturing_method_ignores_are_greyed(addon):
    settings = bpy.context.scene.roomrecon.texturing
    settings.method = "mvstex"
    greyed = _greyed(bpy.types.ROOMRECON_PT_texturing)
    assert greyed["fill_from_scan"] and greyed["chart_search_px"] and not greyed["method"]
    settings.method, settings.local_leveling = "ours-seamlesstex", False
    greyed = _greyed(bpy.types.ROOMRECON_PT_texturing)
    assert not greyed["fill_from_scan"] and not greyed["chart_search_px"]
    assert greyed["seam_strip_px"]


def test_floor_and_ceiling_heights_are_text_not_fields(addon, small_sample_scan):
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    drawn = draw(bpy.types.ROOMRECON_PT_import, bpy.context)
    assert "floor_height" not in drawn and "ceiling_height" not in drawn
    assert "Floor 0 m, ceiling 2.6 m" in drawn


def test_inpaint_all_shows_its_method_before_a_plane_is_picked(addon):
    settings = bpy.context.scene.roomrecon_post_texturing
    assert settings.plane is None
    drawn = draw(bpy.types.ROOMRECON_PT_post_texturing, bpy.context)
    assert drawn.index("inpaint_method") < drawn.index("roomrecon.inpaint_all_planes")


def test_run_all_and_the_guides_toggle_are_undoable(addon):
    """Blender pushes one undo step when an operator with UNDO finishes (for a modal one,
    when its loop ends); the operators Run All calls push none of their own."""
    for name in ("run_all", "toggle_capture_guides", "plan_capture", "generate_sample_room"):
        assert "UNDO" in getattr(bpy.types, f"ROOMRECON_OT_{name}").bl_options, name


def test_export_writes_to_the_one_path_whose_extension_follows_the_format(
        addon, small_sample_scan, tmp_path):
    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    from roomrecon_addon.properties import export_file_path

    assert export_file_path(bpy.context.scene) == \
        small_sample_scan.parent / f"{small_sample_scan.name}_roomrecon" / "room.glb"
    props.export_path = str(tmp_path / "out" / "room.glb")
    props.export.file_format = "GLTF_SEPARATE"
    assert props.export_path == str(tmp_path / "out" / "room.gltf")
    with pytest.raises(RuntimeError, match="no reverted planes: run Revert Planes first$"):
        bpy.ops.roomrecon.export_room()  # greyed out, saying why
    assert bpy.ops.roomrecon.revert_planes() == {"FINISHED"}
    assert bpy.ops.roomrecon.export_room() == {"FINISHED"}
    assert (tmp_path / "out" / "room.gltf").is_file() and (tmp_path / "out" / "room.bin").is_file()
    assert not (tmp_path / "out" / "room.glb").exists()
    assert props.export_path.endswith("room.gltf") and props.steps.export == "DONE"
    props.export.file_format = "GLB"
    assert props.export_path == str(tmp_path / "out" / "room.glb")
    assert bpy.ops.roomrecon.export_room(filepath=str(tmp_path / "other" / "mine.glb"),
                                         file_format="GLTF_SEPARATE") == {"FINISHED"}
    assert (tmp_path / "other" / "mine.gltf").is_file()
    assert props.export_path == str(tmp_path / "other" / "mine.gltf")  # Run All's next
    assert props.export.file_format == "GLTF_SEPARATE"
    browsed = type("ExportInTheFileBrowser", (), {"filepath": str(tmp_path / "x.glb"),
                                                   "file_format": "GLTF_SEPARATE"})()
    assert bpy.types.ROOMRECON_OT_export_room.check(browsed, bpy.context)
    assert browsed.filepath == str(tmp_path / "x.gltf")  # the file browser's name follows
    drawn = draw(bpy.types.ROOMRECON_PT_export, bpy.context)
    assert {"file_format", "image_format", "export_path", "roomrecon.export_room"} <= set(drawn)
    assert "export_path" in draw(bpy.types.ROOMRECON_PT_main, bpy.context)
