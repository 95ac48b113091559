"""A text mock-up of RoomRecon's N-panel, drawn by the panels' own draw() code into the tests'
recording layout: before import, after import and after Process Mesh.

    python batch/panel_mockup.py [--scan DIR] [--out FILE]

Without --scan it simulates the small sample scan the tests use (60 frames at 320 x 240)
into a temporary folder: nothing is downloaded. Sub-panels and folded sections are shown as
Blender first shows them (closed ones as a header only), except the step a designer opens
next; greyed settings and buttons are marked.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import REPO, script_arguments  # noqa: E402  (repository on sys.path)

sys.path.insert(0, str(REPO / "tests"))

#: How the mock-up shows the icons that carry meaning in the panel.
ICON_TEXT = {"CHECKMARK": "✓", "CANCEL": "✗", "TIME": "◷", "TRIA_RIGHT": "▶", "DOT": "·",
             "INFO": "ⓘ", "ERROR": "⚠", "FILE_FOLDER": "▤"}
INDENT = "    "


def sub_panels(bpy) -> list:
    """RoomRecon's sub-panels, in sidebar order."""
    return [cls for cls in bpy.types.Panel.__subclasses__()
            if getattr(cls, "bl_parent_id", "") == "ROOMRECON_PT_main"]


def item_text(bpy, item) -> str:
    """One drawn item as a line of text."""
    icon = ICON_TEXT.get(item.icon, "")
    if item.kind == "section":
        return f"{'▾' if item.open else '▸'} {item.text}"
    if item.kind == "operator":
        group, name = item.name.split(".")
        greyed = not item.enabled or not getattr(getattr(bpy.ops, group), name).poll()
        return f"[ {item.text} ]" + (" (greyed)" if greyed else "")
    text = f"{icon} {item.text}".strip()
    return text + (" (greyed)" if not item.active else "")


def panel_lines(bpy, context, panel, depth: int, is_open: bool) -> list[str]:
    """A panel's header line (with its state icon), and its body when it is open."""
    from recording_layout import draw_items

    header = ""
    if hasattr(panel, "draw_header"):
        header = " " + "".join(ICON_TEXT.get(item.icon, "") for item in
                               draw_items(panel, context, method="draw_header").items)
    lines = [f"{INDENT * depth}{'▾' if is_open else '▸'} {panel.bl_label}{header}"]
    if not is_open:
        return lines
    rows: dict = {}
    for item in draw_items(panel, context, open_panels=False).items:
        text = item_text(bpy, item)
        if item.row is not None and item.row in rows:
            lines[rows[item.row]] += "  " + text
            continue
        lines.append(INDENT * (depth + 1 + item.depth) + text)
        if item.row is not None:
            rows[item.row] = len(lines) - 1
    return lines


def sidebar(bpy, context, unfolded: set[str]) -> list[str]:
    """The RoomRecon tab: the main panel open, each sub-panel open as Blender first shows it
    or when its id is in `unfolded`."""
    lines = panel_lines(bpy, context, bpy.types.ROOMRECON_PT_main, 0, True)
    for panel in sub_panels(bpy):
        is_open = "DEFAULT_CLOSED" not in getattr(panel, "bl_options", set()) \
            or panel.bl_idname in unfolded
        lines += panel_lines(bpy, context, panel, 1, is_open)
    return lines


def small_sample_scan(folder: Path) -> Path:
    """The small sample scan of the tests (tests/conftest.py), simulated into `folder`."""
    from roomrecon_addon.blender.simulated_scan import generate_scan
    from roomrecon_addon.core.simulation.capture import CaptureSettings

    return generate_scan("sample", folder / "scan", seed=0,
                         capture=CaptureSettings(frames=60, width=320, height=240),
                         pixels_per_metre=100)


def mockup(scan: Path | None) -> str:
    """The three states of the N-panel, as text."""
    import bpy

    import roomrecon_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    with tempfile.TemporaryDirectory() as scratch:
        scan = scan or small_sample_scan(Path(scratch))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        roomrecon_addon.register()
        try:
            context = bpy.context
            states = [("Before import", set())]
            text = [f"## {states[0][0]}", *sidebar(bpy, context, set())]
            bpy.ops.roomrecon.import_scan(filepath=str(scan))
            text += ["", "## After import (Mesh Processing unfolded)",
                     *sidebar(bpy, context, {"ROOMRECON_PT_mesh_processing"})]
            bpy.ops.roomrecon.process_mesh()
            text += ["", "## After Process Mesh (Capture Plan unfolded)",
                     *sidebar(bpy, context, {"ROOMRECON_PT_capture_plan"})]
        finally:
            roomrecon_addon.unregister()
    return "\n".join(line.replace(str(scan), "<scan>") for line in text) + "\n"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="batch/panel_mockup.py", description=__doc__.split(
        "\n")[0])
    parser.add_argument("--scan", type=Path, help="scan folder to import (default: simulate "
                                                  "the tests' small sample scan)")
    parser.add_argument("--out", type=Path, help="write the mock-up here (default: stdout)")
    args = parser.parse_args(script_arguments(argv))
    sys.stdout.flush()
    stdout = os.dup(1)
    os.dup2(2, 1)  # Blender prints the operators' reports on stdout: send them to stderr
    try:
        text = mockup(args.scan)
    finally:
        sys.stdout.flush()
        os.dup2(stdout, 1)
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
