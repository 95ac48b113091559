"""RoomRecon: textured room layouts from indoor RGB-D scans. register() and unregister() only.

bpy is imported only inside register(), so `roomrecon_addon.core` stays importable without it.
"""

from __future__ import annotations

import importlib

# Registration order: properties first (operators and panels read them), panels last.
_MODULES = ("panels.properties", "operators.import_scan", "operators.generate_sample_room",
            "operators.process_mesh", "operators.capture_plan", "operators.texturing",
            "panels.main_panel")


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
