"""A stand-in for Blender's UILayout that records what a panel's draw() puts in it, and checks
that every property, operator and icon it names exists. Besides the names drawn (`drawn`), it
keeps each item with what a designer would see (`items`): its text, whether it is greyed,
and how deep in boxes and folded sections it sits; batch/panel_mockup.py renders those."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import bpy

ICONS = {i.identifier for i in
         bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}


@dataclass
class Item:
    """One drawn thing: a "prop", "operator", "label" or folded "section" (`name`: its
    property, operator or section id), what it shows, and where."""

    kind: str
    name: str
    text: str
    depth: int
    active: bool = True
    enabled: bool = True
    icon: str = "NONE"
    open: bool = True
    #: Items drawn in the same row share this number (None: a line of its own).
    row: int | None = None


class RecordingLayout:
    """Records drawn property names, operator ids and label texts, in order. Folded sections
    (`panel`) are drawn open unless `open_panels` is False: then as Blender first shows
    them (closed when default_closed)."""

    def __init__(self, drawn: list | None = None, open_panels: bool = True,
                 parent: RecordingLayout | None = None, depth: int = 0,
                 items: list | None = None, row: int | None = None):
        self.drawn = [] if drawn is None else drawn
        self.items = [] if items is None else items
        self.open_panels, self.parent, self.depth, self._row = open_panels, parent, depth, row
        self.active = self.enabled = True
        self.use_property_split, self.use_property_decorate = False, True
        self.alignment, self.scale_x, self.scale_y = "EXPAND", 1.0, 1.0

    def _child(self, depth: int, row: int | None = None) -> RecordingLayout:
        child = RecordingLayout(self.drawn, self.open_panels, self, depth, self.items, row)
        child.use_property_split = self.use_property_split
        child.use_property_decorate = self.use_property_decorate
        return child

    @property
    def shown_active(self) -> bool:
        """Whether items drawn here show active (not greyed): this and every parent."""
        return self.active and (self.parent is None or self.parent.shown_active)

    @property
    def shown_enabled(self) -> bool:
        return self.enabled and (self.parent is None or self.parent.shown_enabled)

    def _record(self, kind: str, name: str, text: str, icon: str = "NONE") -> Item:
        item = Item(kind, name, text, self.depth, self.shown_active, self.shown_enabled, icon,
                    row=self._row)
        self.items.append(item)
        return item

    def prop(self, data, name, **options):
        assert name in data.bl_rna.properties, name
        assert options.get("icon", "NONE") in ICONS, options["icon"]
        self.drawn.append(name)
        self._record("prop", name, shown_property(data, name, **options),
                     options.get("icon", "NONE"))

    def operator(self, idname, icon="NONE", text=None, **options):
        group, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, group), name), idname
        assert icon in ICONS, icon
        self.drawn.append(idname)
        label = getattr(getattr(bpy.ops, group), name).get_rna_type().name
        self._record("operator", idname, label if text is None else text, icon)
        return type("OperatorProperties", (), {})()

    def label(self, text="", icon="NONE"):
        assert icon in ICONS, icon
        self.drawn.append(text)
        self._record("label", "", text, icon)

    def panel(self, idname, default_closed=False):
        """A folded section as Blender 4.1+ draws it: (header, body), body None when closed."""
        item = self._record("section", idname, "")
        item.open = self.open_panels or not default_closed
        return (_SectionHeader(self, item),
                self._child(self.depth + 1) if item.open else None)

    def box(self):
        return self._child(self.depth + 1)

    def separator(self, **options):
        return None

    def row(self, **options):
        return self._child(self.depth, self._row or next(_ROWS))

    def column(self, **options):
        return self._child(self.depth, self._row)

    split = column


_ROWS = itertools.count(1)


class _SectionHeader(RecordingLayout):
    """The header of a folded section: its label is the section's title."""

    def __init__(self, layout: RecordingLayout, item: Item):
        super().__init__(layout.drawn, layout.open_panels, layout, layout.depth, [],
                         layout._row)
        self._item = item

    def label(self, text="", icon="NONE"):
        assert icon in ICONS, icon
        self.drawn.append(text)
        self._item.text = text


def shown_property(data, name: str, text: str | None = None, placeholder: str = "",
                   **options) -> str:
    """A property as the sidebar shows it: its label (unless hidden) and its value."""
    prop = data.bl_rna.properties[name]
    value = getattr(data, name)
    if prop.type == "ENUM":
        shown = prop.enum_items[value].name if value in prop.enum_items.keys() else value
        if options.get("expand"):
            shown = " | ".join(f"({item.name})" if item.identifier == value else item.name
                               for item in prop.enum_items)
    elif prop.type == "BOOLEAN":
        return f"[{'x' if value else ' '}] {prop.name if text is None else text}"
    elif prop.type == "POINTER":
        shown = value.name if value is not None else "(none)"
    elif prop.type == "STRING":
        shown = value or (f"({placeholder})" if placeholder else "(empty)")
    elif prop.type == "FLOAT" and getattr(prop, "array_length", 0):
        shown = "(" + ", ".join(f"{v:.2f}" for v in value) + ")"
    elif prop.type == "FLOAT":
        shown = bpy.utils.units.to_string("METRIC", "LENGTH", value, precision=3) \
            if prop.unit == "LENGTH" else f"{value:.3g}"
    else:
        shown = str(value)
    label = prop.name if text is None else text
    return f"{label}: {shown}" if label else shown


def draw(panel_class, context, open_panels: bool = True) -> list:
    """What a panel class draws in `context` (names, ids and texts)."""
    return draw_items(panel_class, context, open_panels).drawn


def draw_items(panel_class, context, open_panels: bool = True,
               method: str = "draw") -> RecordingLayout:
    """The layout a panel class draws into in `context` (its `draw`, or `draw_header`), with
    its items."""
    layout = RecordingLayout(open_panels=open_panels)
    stand_in = type("PanelStandIn", (), {"layout": layout,
                                         "step": getattr(panel_class, "step", "")})()
    getattr(panel_class, method)(stand_in, context)
    return layout
