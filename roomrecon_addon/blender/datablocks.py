"""Track the data-blocks a step creates, so a failed step can leave the file as it was."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import bpy

# Removal order: users before what they use, scenes last.
_KINDS = ("objects", "cameras", "meshes", "materials", "images", "lights", "node_groups",
          "textures", "worlds", "collections", "scenes")


def snapshot() -> dict[str, set]:
    """The data-blocks that exist now, per kind."""
    return {kind: set(getattr(bpy.data, kind)) for kind in _KINDS}


def remove_created_since(before: dict[str, set]) -> None:
    """Remove every data-block created after `before` was taken."""
    for kind in _KINDS:
        store = getattr(bpy.data, kind)
        for block in [b for b in store if b not in before[kind]]:
            store.remove(block)


@contextmanager
def undone_on_error() -> Iterator[None]:
    """Run a block of scene edits; if it raises, remove what it created, then re-raise."""
    before = snapshot()
    try:
        yield
    except BaseException:
        remove_created_since(before)
        raise
