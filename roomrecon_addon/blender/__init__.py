"""Blender-facing halves of the pipeline steps: scene building, USD reading, baking, export.

Operators and batch/run.py both call these; the format and geometry logic stays in core.
"""
