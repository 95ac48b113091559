"""What the batch scripts share: the repository on sys.path, Blender-style arguments."""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def script_arguments(argv: list[str]) -> list[str]:
    """The script's own arguments: those after `--` when Blender runs it, else all of them."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv


def empty_scene(bpy) -> None:
    """An empty factory scene that keeps the user's preferences. `read_factory_settings` would
    reset them too, which disables installed extensions, and Blender then deletes their wheels
    (RoomRecon's OpenCV, Open3D, ...) from its site-packages while this script still needs them."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
