"""The pipeline's steps, listed once, and what a change to one does to the rest: a step that
runs again, or whose settings change, makes every later result stale.

PIPELINE is the one step list. The N-panel draws a sub-panel per step, Run All runs their
operators, and batch/run.py and the benchmarks run their work (blender/pipeline.py) in this
order."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Step:
    """One pipeline step: its name, panel label, settings section, the timings it records,
    what it needs from earlier steps and gives to later ones, and its UI operators."""

    name: str
    label: str
    settings: str
    timings: tuple[str, ...]
    needs: tuple[str, ...]
    gives: tuple[str, ...]
    operators: tuple[str, ...]


PIPELINE = (
    Step("import", "Import", "import", ("import",), (), ("scan",), ("import_scan",)),
    Step("mesh", "Mesh Processing", "mesh",
         ("fusion", "layout_estimation", "layout_fitting", "layout_parsing", "loop_check",
          "form_floor_ceiling", "mesh_processing"),
         ("scan",), ("mesh", "layout", "combined", "obstacles"), ("process_mesh",)),
    Step("capture", "Capture Plan", "capture", ("blur", "localisation", "capture_plan"),
         ("scan", "layout", "obstacles"), ("acquisition",), ("plan_capture",)),
    Step("texturing", "Texturing", "texturing", ("texturing",),
         ("scan", "layout", "combined", "acquisition"), ("textured",), ("texture",)),
    Step("plane2image", "Plane2Image", "plane2image", ("plane2image",), ("scan", "layout"),
         ("plane_images",), ("plane_to_image",)),
    Step("post_texturing", "Post-Texturing", "post", ("post_texturing",), ("plane_images",),
         ("post",), ("inpaint_all_planes",)),
    Step("export", "Export", "export", ("export",), ("scan", "layout"), ("exported",),
         ("revert_planes", "export_room")),
)

#: The steps in pipeline order, each with its panel label.
STEPS = {step.name: step.label for step in PIPELINE}
#: Every timing the steps record, in pipeline order (batch's progress lines count them).
TIMINGS = tuple(timing for step in PIPELINE for timing in step.timings)


def pipeline_step(name: str) -> Step:
    """The step called `name`."""
    return next(step for step in PIPELINE if step.name == name)

#: A step's state: not run yet, done, done but older than an earlier step or its settings,
#: or failed on its last run.
NONE, DONE, STALE, FAILED = "NONE", "DONE", "STALE", "FAILED"
STATES = (NONE, DONE, STALE, FAILED)


def after(step: str) -> list[str]:
    """The steps that come after `step`."""
    names = list(STEPS)
    return names[names.index(step) + 1:]


def finished(states: dict[str, str], step: str) -> dict[str, str]:
    """States once `step` has run: it is done, and later done steps are stale."""
    changed = dict(states, **{step: DONE})
    return _staled(changed, after(step))


def failed(states: dict[str, str], step: str) -> dict[str, str]:
    """States once `step` has failed: the earlier result, if any, is gone."""
    return dict(states, **{step: FAILED})


def settings_changed(states: dict[str, str], step: str) -> dict[str, str]:
    """States once a setting of `step` changed: its result and later ones are stale."""
    return _staled(states, [step] + after(step))


def to_run(states: dict[str, str]) -> list[str]:
    """The steps "Run all" runs: from the first one that is not done, to the end."""
    pending = [step for step in STEPS if states.get(step, NONE) != DONE]
    return after_inclusive(pending[0]) if pending else []


def after_inclusive(step: str) -> list[str]:
    """`step` and the steps after it."""
    return [step] + after(step)


def _staled(states: dict[str, str], steps: list[str]) -> dict[str, str]:
    return dict(states, **{s: STALE for s in steps if states.get(s, NONE) == DONE})
