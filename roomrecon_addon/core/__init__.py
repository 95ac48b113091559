"""RoomRecon core: the pipeline's data model and steps as plain Python and numpy.

Nothing in this package imports bpy, so it is importable and testable with plain python.
"""
