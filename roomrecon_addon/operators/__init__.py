"""Operators: thin adapters from Blender's UI to the pipeline steps in core and blender."""

import bpy


def register_classes_factory(classes: tuple) -> tuple:
    """bpy.utils.register_classes_factory, with each operator's docstring made one line
    first: Blender shows the docstring as the tooltip, line breaks and indentation too."""
    for cls in classes:
        if cls.__doc__ and "bl_description" not in cls.__dict__:
            cls.bl_description = " ".join(cls.__doc__.split())
    return bpy.utils.register_classes_factory(classes)
