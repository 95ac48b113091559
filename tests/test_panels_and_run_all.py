"""The N-panel: one sub-panel per step in pipeline order, each with its state; settings that
make later steps stale; and Run All, which runs the remaining steps through their operators."""

from __future__ import annotations

import time

import pytest

bpy = pytest.importorskip("bpy")
pytest.importorskip("open3d")

from recording_layout import draw  # noqa: E402


def sub_panels() -> list:
    """The registered RoomRecon sub-panels, in registration (= sidebar) order."""
    return [cls for cls in bpy.types.Panel.__subclasses__()
            if getattr(cls, "bl_parent_id", "") == "ROOMRECON_PT_main"]


def test_one_sub_panel_per_step_in_pipeline_order(addon):
    from roomrecon_addon.core.pipeline.steps import STEPS

    assert [panel.bl_label for panel in sub_panels()] == list(STEPS.values())
    main = draw(bpy.types.ROOMRECON_PT_main, bpy.context)
    assert "roomrecon.run_all" in main and "export_path" in main
    for panel in sub_panels():
        assert "Not run yet" in draw(panel, bpy.context), panel.bl_label


def test_states_follow_runs_failures_and_setting_changes(addon, small_sample_scan):
    steps = bpy.context.scene.roomrecon.steps
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert (getattr(steps, "import"), steps.mesh) == ("DONE", "NONE")
    with pytest.raises(RuntimeError, match="Process Mesh first"):
        bpy.ops.roomrecon.texture()
    assert steps.texturing == "NONE"  # greyed out, not failed
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    assert steps.mesh == "DONE" and steps.texturing == "NONE"
    drawn = draw(bpy.types.ROOMRECON_PT_mesh_processing, bpy.context)
    assert "Done" in drawn and any("kept" in text for text in drawn)
    bpy.context.scene.roomrecon.mesh.voxel_size = 0.03
    assert steps.mesh == "STALE" and getattr(steps, "import") == "DONE"
    bpy.context.scene.roomrecon.layout_path = str(small_sample_scan / "layout.json")
    assert getattr(steps, "import") == "STALE"


def test_run_all_runs_the_remaining_steps_and_exports_the_room(addon, small_sample_scan,
                                                                tmp_path):
    from roomrecon_addon.core.export.gltf_check import summarize

    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    props.mesh.voxel_size = 0.04  # a quarter of the faces: the batch test fuses at 2 cm
    props.plane2image.pixels_per_metre = 100.0
    props.texturing.pose_refinement = "off"
    props.export_path = str(tmp_path / "out" / "room.glb")
    assert bpy.ops.roomrecon.run_all() == {"FINISHED"}
    assert {getattr(props.steps, step) for step in
            ("import", "mesh", "capture", "texturing", "plane2image", "post_texturing",
             "export")} == {"DONE"}
    assert summarize(tmp_path / "out" / "room.glb").mesh_count == 6
    props.texturing.smoothness = 0.5
    assert (props.steps.capture, props.steps.texturing, props.steps.export) == \
        ("DONE", "STALE", "STALE")
    drawn = draw(bpy.types.ROOMRECON_PT_texturing, bpy.context)
    assert any(text.startswith("Stale") for text in drawn)


def test_the_real_scan_runs_end_to_end_through_the_ui_operators(addon, tmp_path):
    from conftest import realdata_path
    from roomrecon_addon.core.export.gltf_check import summarize

    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(
        filepath=str(realdata_path("roomscanalpha"))) == {"FINISHED"}
    props.mesh.voxel_size = 0.04  # a quarter of the faces: the batch test fuses at 2 cm
    props.plane2image.pixels_per_metre = 100.0
    props.texturing.pose_refinement = "off"
    props.export_path = str(tmp_path / "real" / "room.glb")
    assert bpy.ops.roomrecon.run_all() == {"FINISHED"}
    room = summarize(tmp_path / "real" / "room.glb")
    assert room.mesh_count == 8
    assert "RoomRecon Textured" in bpy.data.objects
    assert "% of faces textured" in props.texturing_status


def test_while_a_step_runs_in_the_background_no_other_starts(addon, small_sample_scan,
                                                             monkeypatch):
    """In the UI a step's work runs in a worker thread and changes the scene when it ends:
    while one runs, invoking another step or Run All is refused with a message and changes
    nothing. Loading a file (which ends modal operators) forgets the running one.

    Background Blender has no window, so bpy.ops never invokes: the invoke methods are
    called here directly, on an object that records the operator's reports."""
    from types import SimpleNamespace

    from roomrecon_addon.operators import modal_step, run_all

    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    for module in (modal_step, run_all):
        monkeypatch.setattr(module, "modal_wanted", lambda context: True)
    monkeypatch.setattr(modal_step, "_running", ["Texture"])
    reports = []
    operator = SimpleNamespace(report=lambda kind, text: reports.append((kind, text)))
    objects, steps = sorted(bpy.data.objects.keys()), bpy.context.scene.roomrecon.steps
    states = [steps.mesh, steps.texturing]
    for invoke in (bpy.types.ROOMRECON_OT_process_mesh.invoke,
                   bpy.types.ROOMRECON_OT_plane_to_image.invoke,
                   bpy.types.ROOMRECON_OT_run_all.invoke):
        assert invoke(operator, bpy.context, None) == {"CANCELLED"}
    assert reports == [({"ERROR"}, "Texture is still running: wait for it, or press Esc to "
                                   "cancel it")] * 3
    assert sorted(bpy.data.objects.keys()) == objects and [steps.mesh, steps.texturing] == states
    bpy.ops.wm.read_homefile(use_empty=True)
    assert modal_step.running_operator() is None


def test_the_modal_loop_advances_on_timer_ticks_and_esc_cancels(addon, monkeypatch):
    """modal_tick, which the long steps, Plane2Image and Run All all run on: each timer tick
    advances the job and shows its progress; Esc cancels it and stops the loop."""
    from types import SimpleNamespace

    from roomrecon_addon.core.pipeline.background_work import SteppedWork
    from roomrecon_addon.operators import modal_step

    stopped, shown, reports = [], [], []
    monkeypatch.setattr(modal_step, "stop_modal", lambda op, context: stopped.append(op))
    context = SimpleNamespace(
        window_manager=SimpleNamespace(progress_update=lambda value: shown.append(value)),
        workspace=SimpleNamespace(status_text_set=lambda text: shown.append(text)))
    operator = SimpleNamespace(bl_label="Run All",
                               report=lambda kind, text: reports.append(text))
    timer, esc = SimpleNamespace(type="TIMER"), SimpleNamespace(type="ESC")

    def steps():
        yield "Import done"
        yield "Mesh Processing done"
        return "all done"

    job = SteppedWork(steps(), 2)
    assert modal_step.modal_tick(operator, context, timer, job) == "RUNNING"
    assert shown == [50, "RoomRecon Run All: Import done (Esc cancels)"]
    assert [modal_step.modal_tick(operator, context, timer, job) for _ in range(2)] == \
        ["RUNNING", "DONE"]
    assert job.result == "all done" and stopped == [operator]
    job = SteppedWork(steps(), 2)
    modal_step.modal_tick(operator, context, timer, job)
    assert modal_step.modal_tick(operator, context, esc, job) == "CANCELLED"
    assert reports == ["Run All cancelled: the step that was running changed nothing"]


def test_steps_that_need_a_scan_are_greyed_out_with_the_reason_before_import(addon):
    for name in ("process_mesh", "plan_capture", "assign_photos", "texture", "revert_planes",
                 "run_all"):
        operator = getattr(bpy.ops.roomrecon, name)
        assert not operator.poll(), name
        with pytest.raises(RuntimeError, match="Import a scan first"):
            operator()


#: Between timer ticks, as Run All's timer waits in the UI: a loop of ticks without a pause
#: holds the interpreter and starves the step's worker thread.
TICK_S = 0.05


class _UIContext:
    """bpy.context with a stand-in status bar: background Blender has no window, so the
    modal loop's progress and status text are recorded here."""

    def __init__(self, shown: list):
        self.window_manager = type("WindowManager", (), {
            "progress_update": staticmethod(lambda value: None),
            "invoke_props_dialog": staticmethod(lambda operator: {"RUNNING_MODAL"}),
            "fileselect_add": staticmethod(lambda operator: None)})()
        self.workspace = type("Workspace", (), {
            "status_text_set": staticmethod(lambda text: shown.append(text))})()

    def __getattr__(self, name):
        return getattr(bpy.context, name)


def _run_all_in_the_ui(monkeypatch):
    """Run All invoked as a click in the UI (its invoke and modal methods, on an object that
    records its reports), with the status bar recorded: (operator, context, status texts)."""
    from types import SimpleNamespace

    from roomrecon_addon.operators import modal_step, run_all

    monkeypatch.setattr(run_all, "modal_wanted", lambda context: True)
    monkeypatch.setattr(run_all, "start_modal", lambda op, context, interval: {"RUNNING_MODAL"})
    monkeypatch.setattr(modal_step, "stop_modal", lambda op, context: None)
    cls, reports, shown = bpy.types.ROOMRECON_OT_run_all, [], []
    operator = SimpleNamespace(bl_label="Run All", report=lambda kind, text: reports.append(text))
    operator._finish = lambda job: cls._finish(operator, job)
    context = _UIContext(shown)
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}
    return operator, context, shown, reports


def test_run_all_in_the_ui_runs_each_long_step_in_a_worker_thread(addon, small_sample_scan,
                                                                   tmp_path, monkeypatch):
    """In the UI Run All keeps Blender live: a long step's work runs in a worker thread while
    the timer ticks (each tick returns at once), and its result reaches the scene when it
    ends; every step is done after the last tick."""
    from roomrecon_addon.core.pipeline.background_work import BackgroundWork

    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    props.mesh.voxel_size, props.plane2image.pixels_per_metre = 0.04, 100.0
    props.texturing.pose_refinement = "off"
    props.export_path = str(tmp_path / "out" / "room.glb")
    operator, context, shown, reports = _run_all_in_the_ui(monkeypatch)
    cls, timer = bpy.types.ROOMRECON_OT_run_all, type("Event", (), {"type": "TIMER"})()
    in_threads, outcome = set(), {"RUNNING_MODAL"}
    while outcome == {"RUNNING_MODAL"}:
        time.sleep(TICK_S)
        outcome = cls.modal(operator, context, timer)
        job = operator._job._job
        if isinstance(job, BackgroundWork) and not job.done:
            in_threads.add(operator._job.step)
    assert outcome == {"FINISHED"}, reports
    assert {"mesh", "texturing", "post_texturing"} <= in_threads
    assert {getattr(props.steps, step) for step in
            ("mesh", "capture", "texturing", "plane2image", "post_texturing", "export")} == \
        {"DONE"}
    assert (tmp_path / "out" / "room.glb").is_file()
    assert any(text.startswith("RoomRecon Run All: Texturing: ") for text in shown)


def test_esc_during_a_step_of_run_all_cancels_it_and_leaves_the_scene_unchanged(
        addon, small_sample_scan, monkeypatch):
    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    props.mesh.voxel_size = 0.04
    operator, context, shown, reports = _run_all_in_the_ui(monkeypatch)
    cls = bpy.types.ROOMRECON_OT_run_all
    timer, esc = (type("Event", (), {"type": kind})() for kind in ("TIMER", "ESC"))
    while operator._job.step != "texturing" or operator._job._job is None:
        time.sleep(TICK_S)
        assert cls.modal(operator, context, timer) == {"RUNNING_MODAL"}, reports
    objects = sorted(bpy.data.objects.keys())
    assert cls.modal(operator, context, esc) == {"PASS_THROUGH"}
    outcome = {"RUNNING_MODAL"}
    while outcome == {"RUNNING_MODAL"}:
        time.sleep(TICK_S)
        outcome = cls.modal(operator, context, timer)
    assert outcome == {"CANCELLED"}
    assert reports == ["Run All cancelled: the step that was running changed nothing"]
    assert (props.steps.mesh, props.steps.capture) == ("DONE", "DONE")
    assert props.steps.texturing != "DONE"
    assert sorted(bpy.data.objects.keys()) == objects


def test_importing_again_replaces_the_room_instead_of_adding_a_second(addon, small_sample_scan):
    def ours() -> list[str]:
        return sorted(c.name for c in bpy.context.scene.collection.children
                      if c.name.startswith("RoomRecon"))

    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    first = sorted(bpy.data.objects.keys())
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    assert len(bpy.data.objects) > len(first)
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert ours() == ["RoomRecon"]
    assert sorted(bpy.data.objects.keys()) == first
    assert "Mesh Processing" not in bpy.data.collections


def test_each_step_whose_prerequisite_is_missing_is_greyed_out_and_says_why(
        addon, small_sample_scan):
    """Blender shows an operator's poll message in its greyed-out button's tooltip; bpy.ops
    raises it."""
    def refused(name: str) -> str:
        operator = getattr(bpy.ops.roomrecon, name)
        assert not operator.poll(), name
        with pytest.raises(RuntimeError) as raised:
            operator()
        return str(raised.value).strip().splitlines()[-1]

    for name in ("process_mesh", "texture", "plane_to_image", "plan_capture", "run_all"):
        assert refused(name).endswith("Import a scan first (Import Scan, or Sample Room)"), name
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    assert refused("texture").endswith("Run Process Mesh first: Texture textures the mesh "
                                       "it makes")
    assert refused("plane_to_image").endswith("Run Texture first: Plane2Image renders the "
                                              "textured room")
    assert refused("mark_captured").endswith("Run Plan Capture first: it places the capture "
                                             "targets")
    assert refused("inpaint_all_planes").endswith("There are no plane images: run "
                                                  "Plane2Image first")
    steps = bpy.context.scene.roomrecon.steps
    assert (steps.texturing, steps.plane2image) == ("NONE", "NONE")


def test_a_failed_step_shows_why_under_its_state_until_it_runs_again(addon, small_sample_scan,
                                                                     tmp_path):
    steps = bpy.context.scene.roomrecon.steps
    missing = tmp_path / "no_such_scan"
    with pytest.raises(RuntimeError):
        bpy.ops.roomrecon.import_scan(filepath=str(missing))
    assert getattr(steps, "import") == "FAILED"
    drawn = draw(bpy.types.ROOMRECON_PT_import, bpy.context)
    assert "Failed" in drawn and " ".join(drawn).endswith("scan path does not exist")
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    drawn = draw(bpy.types.ROOMRECON_PT_import, bpy.context)
    assert "Failed" not in drawn and "does not exist" not in " ".join(drawn)
    assert "Next to run" in draw(bpy.types.ROOMRECON_PT_mesh_processing, bpy.context)
    assert "Next to run" not in draw(bpy.types.ROOMRECON_PT_texturing, bpy.context)


def _step_in_the_ui(monkeypatch, name: str):
    """A long step's operator clicked in the UI: its class's invoke, execute and modal methods
    on a StepRunner (its properties at their defaults, its reports recorded), with the modal
    loop's timer and status bar stood in for. (operator class, operator, context, status)."""
    from roomrecon_addon.operators import capture_plan, generate_sample_room, modal_step
    from roomrecon_addon.operators.run_all import StepRunner

    for module in (modal_step, generate_sample_room, capture_plan):
        monkeypatch.setattr(module, "modal_wanted", lambda context: True)
    monkeypatch.setattr(modal_step, "start_modal", lambda op, context, interval:
                        {"RUNNING_MODAL"})
    monkeypatch.setattr(modal_step, "stop_modal", lambda op, context: None)
    shown = []
    return getattr(bpy.types, f"ROOMRECON_OT_{name}"), StepRunner(name), _UIContext(shown), \
        shown


def _ticks(cls, operator, context, event_type: str = "TIMER") -> set:
    """Timer ticks (a pause before each, as Blender's timer waits) until the loop ends."""
    event, outcome = type("Event", (), {"type": event_type})(), {"RUNNING_MODAL"}
    while outcome in ({"RUNNING_MODAL"}, {"PASS_THROUGH"}):
        time.sleep(TICK_S)
        outcome = cls.modal(operator, context, event)
        event = type("Event", (), {"type": "TIMER"})()
    return outcome


def test_plan_capture_in_the_ui_runs_in_a_worker_thread_and_esc_cancels_it(
        addon, small_sample_scan, monkeypatch):
    """Plan Capture keeps Blender live: its work runs in a worker thread while the timer
    ticks, its guides reach the scene when it ends; Esc while it runs changes nothing."""
    import threading

    from roomrecon_addon.core.pipeline.background_work import BackgroundWork

    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    props.mesh.voxel_size = 0.04
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    cls, operator, context, shown = _step_in_the_ui(monkeypatch, "plan_capture")
    release, real_prepare = threading.Event(), operator.prepare

    def held_prepare(context, progress):
        """The step's work, held until the test releases it: Esc comes while it runs."""
        work = real_prepare(context, progress)

        def held(report):
            release.wait(30)
            report(0.0, "Released")
            return work(report)
        return held

    operator.prepare = held_prepare
    objects = sorted(bpy.data.objects.keys())
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}
    assert isinstance(operator._job, BackgroundWork) and not operator._job.done
    assert cls.modal(operator, context, type("Event", (), {"type": "ESC"})()) == \
        {"PASS_THROUGH"}
    release.set()
    assert _ticks(cls, operator, context) == {"CANCELLED"}
    assert operator.reports == [({"WARNING"}, "Plan Capture cancelled: the step that was "
                                              "running changed nothing")]
    assert sorted(bpy.data.objects.keys()) == objects and props.steps.capture == "NONE"

    operator.prepare = real_prepare
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}
    assert not operator._job.done  # invoke returned while the worker plans
    assert _ticks(cls, operator, context) == {"FINISHED"}
    assert props.steps.capture == "DONE" and "sub-planes" in props.capture_status
    assert any(name.startswith("Target_") for name in bpy.data.objects.keys())


def test_assign_photos_from_the_file_browser_runs_in_a_worker_thread(addon, small_sample_scan,
                                                                     monkeypatch):
    """Placing a folder of photos takes seconds: after the file browser's Accept the step
    runs in a worker thread while the timer ticks; a script's call runs straight through."""
    from roomrecon_addon.core.pipeline.background_work import BackgroundWork

    props = bpy.context.scene.roomrecon
    assert bpy.ops.roomrecon.import_scan(filepath=str(small_sample_scan)) == {"FINISHED"}
    props.mesh.voxel_size = 0.04
    assert bpy.ops.roomrecon.process_mesh() == {"FINISHED"}
    cls, operator, context, _ = _step_in_the_ui(monkeypatch, "assign_photos")
    operator.directory = str(small_sample_scan)  # a scan folder's frames as the photos
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}  # the file browser
    assert cls.execute(operator, context) == {"RUNNING_MODAL"}  # its Accept
    assert isinstance(operator._job, BackgroundWork)  # the work runs in a worker thread
    assert _ticks(cls, operator, context) == {"FINISHED"}
    assert props.steps.capture == "DONE" and props.recaptured_path == str(small_sample_scan)
    assert cls.execute(operator, bpy.context) == {"FINISHED"}  # again, as a script calls it


def test_generate_sample_room_in_the_ui_renders_a_frame_per_tick_and_esc_cancels_it(
        addon, tmp_path, monkeypatch):
    """Generate Sample Room's dialog OK starts the modal loop: one piece of the simulation
    per timer tick (a plane's appearance, a frame rendered), shown in the status bar, then
    the import. Esc leaves
    no scan folder and the scene as it was."""
    from roomrecon_addon.core.pipeline.background_work import SteppedWork

    cls, operator, context, shown = _step_in_the_ui(monkeypatch, "generate_sample_room")
    operator.frames, operator.pixels_per_metre = 3, 50.0
    operator.folder = str(tmp_path / "cancelled")
    objects = sorted(bpy.data.objects.keys())
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}  # the dialog
    assert cls.execute(operator, context) == {"RUNNING_MODAL"}  # its OK
    assert isinstance(operator._job, SteppedWork)
    assert not operator._from_dialog  # a redo of the last operation runs straight through
    for _ in range(2):
        assert cls.modal(operator, context, type("Event", (), {"type": "TIMER"})()) == \
            {"RUNNING_MODAL"}
    assert shown == [f"RoomRecon Generate Sample Room: Computed the {plane} appearance (Esc "
                     "cancels)" for plane in ("wall_00", "wall_01")]
    assert _ticks(cls, operator, context, "ESC") == {"CANCELLED"}
    assert not (tmp_path / "cancelled").exists() and list(tmp_path.iterdir()) == []
    assert sorted(bpy.data.objects.keys()) == objects
    assert not bpy.context.scene.roomrecon.scan_path

    operator.folder = str(tmp_path / "sample")
    assert cls.invoke(operator, context, None) == {"RUNNING_MODAL"}
    assert cls.execute(operator, context) == {"RUNNING_MODAL"}
    assert _ticks(cls, operator, context) == {"FINISHED"}
    props = bpy.context.scene.roomrecon
    assert props.scan_path == str(tmp_path / "sample") and props.frame_count == 3
    assert getattr(props.steps, "import") == "DONE" and props.wall_count == 4
    assert any("Rendered frame_0002 (3 of 3)" in text for text in shown)
