"""Operators: thin adapters from Blender's UI to the pipeline steps in core and blender."""
