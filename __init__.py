"""Blender extension entry point: Blender loads the folder holding blender_manifest.toml."""

from .roomrecon_addon import register, unregister

__all__ = ["register", "unregister"]
