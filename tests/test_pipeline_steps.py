"""The one step list, step states (done, stale after an earlier change, failed), what Run
All runs, and the pipeline state that keeps the steps' results."""

import dataclasses

import pytest

from roomrecon_addon.core.pipeline.steps import (DONE, FAILED, NONE, STALE, STEPS, failed,
                                                 finished, settings_changed, to_run)


def test_running_a_step_again_makes_the_later_results_stale():
    states = {step: DONE for step in STEPS}
    states = finished(states, "mesh")
    assert [states[s] for s in STEPS] == [DONE, DONE] + [STALE] * 5
    assert to_run(states) == ["capture", "texturing", "plane2image", "post_texturing", "export"]


def test_a_changed_setting_makes_its_step_and_the_later_ones_stale_but_not_unrun_ones():
    states = {"import": DONE, "mesh": DONE, "capture": DONE, "texturing": NONE}
    states = settings_changed(states, "capture")
    assert (states["mesh"], states["capture"], states["texturing"]) == (DONE, STALE, NONE)


def test_a_failure_is_remembered_and_run_all_starts_there():
    states = finished(finished({}, "import"), "mesh")
    states = failed(states, "capture")
    assert states["capture"] == FAILED
    assert to_run(states)[0] == "capture"
    assert to_run({step: DONE for step in STEPS}) == []


def test_each_step_needs_only_what_an_earlier_step_gives():
    from roomrecon_addon.core.pipeline.steps import PIPELINE

    given: set[str] = set()
    for step in PIPELINE:
        assert set(step.needs) <= given, step.name
        given |= set(step.gives)
    assert list(STEPS) == [step.name for step in PIPELINE]
    assert len({t for step in PIPELINE for t in step.timings}) == \
        sum(len(step.timings) for step in PIPELINE)


def test_the_blender_pipeline_works_every_step_and_keeps_every_result():
    bpy = pytest.importorskip("bpy")

    from roomrecon_addon.blender.pipeline import PREPARE, PipelineState
    from roomrecon_addon.core.pipeline.steps import PIPELINE

    assert list(PREPARE) == [step.name for step in PIPELINE]
    kept = {f.name for f in dataclasses.fields(PipelineState)}
    assert {name for step in PIPELINE for name in step.gives} <= kept
    import roomrecon_addon

    roomrecon_addon.register()
    try:
        for step in PIPELINE:
            for operator in step.operators:
                assert hasattr(bpy.types, f"ROOMRECON_OT_{operator}"), operator
    finally:
        roomrecon_addon.unregister()


def test_a_step_run_again_forgets_its_result_and_the_later_ones():
    from roomrecon_addon.blender.pipeline import PipelineState

    state = PipelineState(scan="scan", mesh="mesh", combined="combined",
                          acquisition="acquisition", textured="textured", post="post")
    state.forget(("acquisition",))
    assert (state.scan, state.mesh, state.combined) == ("scan", "mesh", "combined")
    assert (state.acquisition, state.textured, state.post) == (None, None, None)
