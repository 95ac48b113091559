"""Each pipeline step's state (done, stale, failed) kept on the scene for the N-panel."""

from __future__ import annotations

import bpy

from ..core.pipeline import steps as pipeline_steps
from ..core.pipeline.steps import STEPS


def step_states(scene: bpy.types.Scene) -> dict[str, str]:
    """The state of every step, by step name."""
    group = scene.roomrecon.steps
    return {step: getattr(group, step) for step in STEPS}


def _store(scene: bpy.types.Scene, states: dict[str, str]) -> None:
    group = scene.roomrecon.steps
    for step, state in states.items():
        if getattr(group, step) != state:
            setattr(group, step, state)


def mark_finished(scene: bpy.types.Scene, step: str) -> None:
    """`step` ran: it is done and the later results are stale."""
    _store(scene, pipeline_steps.finished(step_states(scene), step))
    setattr(scene.roomrecon.steps, f"{step}_failure", "")


def mark_failed(scene: bpy.types.Scene, step: str, reason: str = "") -> None:
    """`step` failed on its last run, and why (shown under its state until it runs again)."""
    _store(scene, pipeline_steps.failed(step_states(scene), step))
    setattr(scene.roomrecon.steps, f"{step}_failure", reason)


def step_failure(scene: bpy.types.Scene, step: str) -> str:
    """Why `step` failed on its last run ("" when it did not)."""
    return getattr(scene.roomrecon.steps, f"{step}_failure")


def mark_settings_changed(scene: bpy.types.Scene, step: str) -> None:
    """A setting of `step` changed: its result and the later ones are stale."""
    _store(scene, pipeline_steps.settings_changed(step_states(scene), step))
