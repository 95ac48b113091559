"""Step states: done, stale after an earlier change, failed, and what Run all runs."""

from roomrecon_addon.core.pipeline_steps import (DONE, FAILED, NONE, STALE, STEPS, failed,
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
