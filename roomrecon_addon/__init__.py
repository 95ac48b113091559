"""RoomRecon: textured room layouts from indoor RGB-D scans. register() and unregister() only.

bpy is imported only inside register(), so `roomrecon_addon.core` stays importable without it.
"""

from __future__ import annotations

import importlib

# Registration order: preferences and properties first (operators and panels read them),
# then the operators, then the panels in pipeline order (that is their order in the sidebar).
_MODULES = ("preferences", "properties", "operators.modal_step",
            "operators.scan_import", "operators.generate_sample_room", "operators.process_mesh",
            "operators.capture_plan", "operators.texturing", "operators.plane2image",
            "operators.post_texturing", "operators.export", "operators.run_all",
            "panels.main_panel", "panels.plane2image_panel", "panels.post_texturing_panel",
            "panels.export_panel")


def _modules():
    return [importlib.import_module(f"{__name__}.{name}") for name in _MODULES]


def register() -> None:
    """Register every class of the add-on, module by module."""
    for module in _modules():
        module.register()


def unregister() -> None:
    """Unregister in reverse order, leaving no class or Scene property behind."""
    for module in reversed(_modules()):
        module.unregister()
