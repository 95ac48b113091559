"""The pipeline's steps as the N-panel shows them, and what a change to one does to the rest:
a step that runs again, or whose settings change, makes every later result stale."""

from __future__ import annotations

#: The steps in pipeline order, each with its panel label.
STEPS = {"import": "Import", "mesh": "Mesh Processing", "capture": "Capture Plan",
         "texturing": "Texturing", "plane2image": "Plane2Image",
         "post_texturing": "Post-Texturing", "export": "Export"}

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
