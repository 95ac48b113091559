"""The pipeline's steps at work, the same for the operators, Run All, batch/run.py and the
benchmarks, with their results kept in one PipelineState for the later steps.

`core.pipeline.steps.PIPELINE` lists the steps; here each gets a `prepare` that reads what
it needs from the state on the main thread and returns a StepWork: `work(progress)` computes
(with no bpy calls for mesh, capture and texturing, whose operators run it in a worker
thread), and `apply(result)` shows the result in the scene and keeps it in the state. What a
step needs and the state lacks (a file reloaded, a step run on its own) is read back from
the scene or the scan, never silently made up.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, NamedTuple

import bpy

from ..core.errors import RoomReconError
from ..core.formats.layout_file import layout_from_document, layout_to_document
from ..core.layout_edits import edited_layout
from ..core.pipeline.progress import Progress, no_progress
from ..core.pipeline.report import capture_summary, mesh_summary, scan_summary
from ..core.pipeline.steps import PIPELINE, pipeline_step
from ..core.pipeline.timing import StepClock
from ..core.settings import Settings
from .capture_plan import acquire_images, mark_captured, show_guides
from .mesh_processing import mesh_processing_work, show_mesh_processing
from .plane_images import forget_packed
from .scan_import import import_scan, read_scan, resolve_scan_path
from .scene_building import replace_layout_objects
from .scene_reading import layout_object_edits, object_faces, object_triangles
from .texturing import show_textured, texturing_work


#: The scene property that keeps the layout mesh processing fitted (a layout.json document).
FITTED_LAYOUT = "roomrecon_fitted_layout"
#: The scene property that keeps the layout as the user corrected it (Apply Layout Edits),
#: which then stands for the scan's own.
EDITED_LAYOUT = "roomrecon_edited_layout"


@dataclass
class RunOptions:
    """What a run takes besides the settings: the scan, the user's photos, where outputs go."""

    scan_path: Path
    photos: Path | None = None
    out_dir: Path | None = None
    #: The layout mesh processing fitted, as a layout.json document (the UI keeps it on the
    #: scene, since the scan read again holds the layout as given).
    fitted_layout: dict | None = None
    #: The layout the user corrected in the scene, in place of the scan's (a document).
    edited_layout: dict | None = None


@dataclass
class PipelineState:
    """The steps' results so far: one per scene in the UI, one per run in batch."""

    scan: Any = None
    mesh: Any = None
    layout: Any = None
    combined: Any = None
    obstacles: Any = None
    acquisition: Any = None
    textured: Any = None
    plane_images: Any = None
    post: Any = None
    exported: Any = None
    report: dict = field(default_factory=dict)

    def forget(self, names: tuple[str, ...]) -> None:
        """Drop results that a step about to run again will replace, and what follows it."""
        later = False
        for step in PIPELINE:
            later = later or bool(set(step.gives) & set(names))
            if later:
                for name in step.gives:
                    setattr(self, name, None)


class StepWork(NamedTuple):
    """A prepared step: the computation and what shows its result."""

    work: Callable[[Progress], Any]
    apply: Callable[[Any], None]


def _scan(state: PipelineState, settings: Settings, options: RunOptions):
    """The scan, read again when the state has none (the UI after loading a file)."""
    if state.scan is None:
        state.scan = read_scan(resolve_scan_path(options.scan_path), settings.import_)
        if options.edited_layout is not None:
            state.scan.layout = layout_from_document(options.edited_layout, options.scan_path)
    return state.scan


def _layout(state: PipelineState, settings: Settings, options: RunOptions):
    """The layout the steps after mesh processing use: the fitted or estimated one, else
    the scan's (or an error saying it has none)."""
    if state.layout is None:
        scan = _scan(state, settings, options)
        if options.fitted_layout is not None:
            fitted = layout_from_document(options.fitted_layout, options.scan_path)
            state.layout = fitted if scan.layout is None else replace(
                scan.layout, walls=fitted.walls, floor_height=fitted.floor_height,
                ceiling_height=fitted.ceiling_height)
        elif scan.layout is None:
            raise RoomReconError(f"{options.scan_path}: the scan has no layout: run Process "
                                 "Mesh to estimate one")
        else:
            state.layout = scan.layout
    return state.layout


def _scan_on_layout(state: PipelineState, settings: Settings, options: RunOptions):
    """The scan with the layout the later steps use in place of its own."""
    return replace(_scan(state, settings, options), layout=_layout(state, settings, options))


def _combined(state: PipelineState):
    """M_combined, read back from the scene when the state has none."""
    if state.combined is None:
        obj = bpy.data.objects.get("M_combined")
        if obj is None:
            raise RoomReconError("Texturing needs the processed mesh: run Process Mesh "
                                 "first")
        state.combined = object_triangles(obj)
        state.obstacles = object_faces(state.combined)
    return state.combined


def _obstacles(state: PipelineState):
    """M_filtered, the object faces that block the capture plan's lines of sight, if any."""
    if state.obstacles is None and bpy.data.objects.get("M_combined") is not None:
        _combined(state)
    return state.obstacles


def prepare_import(scene, state, settings, clock, options) -> StepWork:
    """Read the scan and build its layout objects (main thread: RoomPlan USDZ needs bpy)."""
    def work(progress: Progress):
        with clock.step("import"):
            return import_scan(scene, options.scan_path, settings.import_, progress).scan

    def apply(scan) -> None:
        state.scan = scan
        state.report["scan"] = scan_summary(scan)
        for name in (FITTED_LAYOUT, EDITED_LAYOUT):
            if name in scene:
                del scene[name]

    return StepWork(work, apply)


def prepare_mesh(scene, state, settings, clock, options) -> StepWork:
    """M_original, filtering, remeshing; M_combined shown in the scene."""
    scan = _scan(state, settings, options)
    work = mesh_processing_work(scan, settings.mesh.processing(), clock)

    def apply(result) -> None:
        with clock.step("mesh_processing", "showing the result"):
            show_mesh_processing(scene, scan, result, settings.mesh.separate_objects)
        state.mesh, state.combined, state.obstacles = result, result.combined, result.filtered
        state.layout = result.layout
        if result.layout is not scan.layout:
            replace_layout_objects(scene, result.layout)
        scene[FITTED_LAYOUT] = json.dumps(layout_to_document(result.layout))
        state.report["mesh"] = mesh_summary(result, scan.layout)

    return StepWork(work, apply)


def prepare_capture(scene, state, settings, clock, options) -> StepWork:
    """Blurriness, C_sampled, the capture plan and C_recaptured; the plan's guides shown."""
    scan = _scan_on_layout(state, settings, options)
    obstacles = _obstacles(state)

    def work(progress: Progress):
        return acquire_images(scan, settings.capture, clock, obstacles, options.photos,
                              progress)

    def apply(result) -> None:
        show_guides(scene, result.plan)
        if options.photos is not None:
            for assignment in result.assignments:
                target = bpy.data.objects.get(f"Target_{assignment.subplane:02d}")
                if target is not None and assignment.frame is not None:
                    mark_captured(target)
        state.acquisition = result
        state.report["capture"] = capture_summary(result, len(scan.frames),
                                                  clock.timings_ms.get("blur", 0.0))

    return StepWork(work, apply)


def prepare_texturing(scene, state, settings, clock, options) -> StepWork:
    """Texture M_combined with the chosen method; M_textured shown in the scene. Without the
    capture step's result in the state, image acquisition runs again first (no guides)."""
    scan, layout, combined = _scan_on_layout(state, settings, options), \
        _layout(state, settings, options), _combined(state)
    acquisition = state.acquisition

    def work(progress: Progress):
        found = acquisition or acquire_images(scan, settings.capture, clock, state.obstacles,
                                              options.photos, lambda f, t: progress(0.2 * f, t))
        texture = texturing_work(layout, combined, scan.frames, found.sampled, found.recaptured,
                                 settings.texturing, clock)
        return found, texture(lambda f, t: progress(0.2 + 0.8 * f, t))

    def apply(result) -> None:
        state.acquisition, state.textured = result
        with clock.step("texturing", "showing the result"):  # the atlases' PNGs are encoded
            show_textured(scene, layout, state.textured)
        state.report["texturing"] = state.textured.summary()

    return StepWork(work, apply)


def prepare_plane2image(scene, state, settings, clock, options) -> StepWork:
    """One image per plane of M_textured (renders: main thread)."""
    from .plane2image import run_plane2image

    layout = _layout(state, settings, options)
    out = options.out_dir / "plane2image" if options.out_dir else None

    def work(progress: Progress):
        return run_plane2image(layout, settings.plane2image.engine,
                               settings.plane2image.pixels_per_metre, clock, progress,
                               out_dir=out)

    def apply(images) -> None:
        state.plane_images = images
        if out is not None:
            state.report.setdefault("outputs", {})["plane2image"] = str(out)

    return StepWork(work, apply)


def prepare_post_texturing(scene, state, settings, clock, options) -> StepWork:
    """SampleMode with the settings' sample files, then inpainting of every plane image."""
    from ..core.post_texturing.sample_mode import SampleSettings
    from .post_texturing import post_texture_planes

    post = settings.post
    samples = {plane: path for plane, path in (("floor", post.floor_sample),
                                               ("ceiling", post.ceiling_sample)) if path}

    def work(progress: Progress):
        with clock.step("post_texturing"):
            return post_texture_planes(
                None if post.inpaint_method == "none" else post.inpaint_method,
                post.onnx_model_path or None, post.inpaint_radius, samples,
                SampleSettings(post.sample_width_m, post.sample_height_m, post.sample_offset_m,
                               post.sample_angle_deg))

    def apply(notes) -> None:
        state.post = notes
        state.report["post_texturing"] = notes

    return StepWork(work, apply)


def prepare_export(scene, state, settings, clock, options) -> StepWork:
    """The planes reverted to light quads and polygons with their images, and room.glb."""
    from .export import export_room
    from .revert import revert_layout, scene_plane_images

    layout, export = _layout(state, settings, options), settings.export
    if options.out_dir is None:
        raise RoomReconError("export needs an output folder")

    def work(progress: Progress):
        objects = revert_layout(scene, layout, None, scene_plane_images(layout))
        with clock.step("export"):
            return export_room(scene, objects, options.out_dir, export.file_format,
                               export.image_format, export.include_objects)

    def apply(exported) -> None:
        state.exported = exported
        state.report.setdefault("outputs", {}).update(
            {"room": str(exported.path),
             "planes": {name: str(path) for name, path in exported.plane_images.items()}})

    return StepWork(work, apply)


#: Each step's prepare, by the names in core.pipeline.steps.PIPELINE.
PREPARE = {"import": prepare_import, "mesh": prepare_mesh, "capture": prepare_capture,
           "texturing": prepare_texturing, "plane2image": prepare_plane2image,
           "post_texturing": prepare_post_texturing, "export": prepare_export}


def prepare_step(name: str, scene: bpy.types.Scene, state: PipelineState, settings: Settings,
                 clock: StepClock, options: RunOptions) -> StepWork:
    """Step `name` ready to run; its earlier result and the later ones are forgotten when it
    is applied."""
    step = pipeline_step(name)
    prepared = PREPARE[name](scene, state, settings, clock, options)

    def apply(result) -> None:
        state.forget(step.gives)
        prepared.apply(result)

    return StepWork(prepared.work, apply)


def run_steps(names: list[str], scene: bpy.types.Scene, state: PipelineState,
              settings: Settings, clock: StepClock, options: RunOptions,
              progress: Progress = no_progress) -> PipelineState:
    """Run the named steps in pipeline order, straight through (batch mode, benchmarks)."""
    for step in PIPELINE:
        if step.name in names:
            prepared = prepare_step(step.name, scene, state, settings, clock, options)
            prepared.apply(prepared.work(progress))
    return state


_scene_states: dict[int, PipelineState] = {}


def scene_state(scene: bpy.types.Scene) -> PipelineState:
    """The UI's pipeline state of a scene (kept in memory while Blender runs)."""
    return _scene_states.setdefault(scene.as_pointer(), PipelineState())


def forget_scene_states() -> None:
    """Forget every scene's results and the plane images' remembered pixels (a file was
    loaded: they belong to the old one)."""
    _scene_states.clear()
    forget_packed()


def scene_settings(scene: bpy.types.Scene) -> Settings:
    """The settings the N-panel holds (post-texturing and export: their own operators')."""
    props = scene.roomrecon
    return Settings(import_=props.import_settings(), mesh=props.mesh.to_settings(),
                    capture=props.capture.to_settings(), texturing=props.texturing.to_settings(),
                    plane2image=props.plane2image.to_settings())


def scene_options(scene: bpy.types.Scene) -> RunOptions:
    """The imported scan and the assigned photos' folder of the N-panel."""
    props = scene.roomrecon
    photos = Path(bpy.path.abspath(props.recaptured_path)) if props.recaptured_path else None
    fitted = json.loads(scene[FITTED_LAYOUT]) if FITTED_LAYOUT in scene else None
    edited = json.loads(scene[EDITED_LAYOUT]) if EDITED_LAYOUT in scene else None
    return RunOptions(Path(bpy.path.abspath(props.scan_path)), photos, fitted_layout=fitted,
                      edited_layout=edited)


def scene_layout(scene: bpy.types.Scene):
    """The layout the scene's later steps use: fitted or estimated by Process Mesh, else
    the imported scan's."""
    if not scene.roomrecon.scan_path:
        raise RoomReconError("import a scan first")
    return _layout(scene_state(scene), scene_settings(scene), scene_options(scene))


def apply_layout_edits(scene: bpy.types.Scene):
    """The layout as the user moved its plane objects, in place of the scan's from now on:
    walls re-met at their corners, the objects rebuilt, fitting and estimation turned off
    so that Process Mesh (stale now) keeps the edits. Returns the edited layout."""
    from .step_status import mark_settings_changed

    layout = scene_layout(scene)
    bottoms, floor, ceiling = layout_object_edits(scene, layout)
    edited = edited_layout(layout, bottoms, floor, ceiling, "the layout objects")
    document = json.dumps(layout_to_document(edited))
    scene[EDITED_LAYOUT] = scene[FITTED_LAYOUT] = document
    state = scene_state(scene)
    if state.scan is not None:
        state.scan.layout = edited
    state.layout = edited
    replace_layout_objects(scene, edited)
    scene.roomrecon.mesh.fit_layout = scene.roomrecon.mesh.estimate_layout = False
    mark_settings_changed(scene, "mesh")
    return edited


def prepare_scene_step(name: str, scene: bpy.types.Scene, clock: StepClock) -> StepWork:
    """Step `name` prepared with the N-panel's settings, on the scene's pipeline state less
    the results of steps that are not done (stale: their settings or inputs changed)."""
    from .step_status import step_states

    state, states = scene_state(scene), step_states(scene)
    for step in PIPELINE:
        if states.get(step.name) != "DONE":
            for result in step.gives:
                setattr(state, result, None)
    return prepare_step(name, scene, state, scene_settings(scene), clock,
                        scene_options(scene))
