"""A stand-in for Blender's UILayout that records what a panel's draw() puts in it, and checks
that every property, operator and icon it names exists."""

from __future__ import annotations

import bpy

ICONS = {i.identifier for i in
         bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}


class RecordingLayout:
    """Records drawn property names, operator ids and label texts, in order."""

    def __init__(self, drawn: list | None = None):
        self.drawn = [] if drawn is None else drawn

    def prop(self, data, name, **options):
        assert name in data.bl_rna.properties, name
        assert options.get("icon", "NONE") in ICONS, options["icon"]
        self.drawn.append(name)

    def operator(self, idname, icon="NONE", **options):
        group, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, group), name), idname
        assert icon in ICONS, icon
        self.drawn.append(idname)
        return type("OperatorProperties", (), {})()

    def label(self, text="", icon="NONE"):
        assert icon in ICONS, icon
        self.drawn.append(text)

    def box(self):
        return self

    def separator(self, **options):
        return None

    row = column = split = lambda self, **options: self


def draw(panel_class, context) -> list:
    """What a panel class draws in `context`."""
    layout = RecordingLayout()
    panel_class.draw(type("PanelStandIn", (), {"layout": layout})(), context)
    return layout.drawn
