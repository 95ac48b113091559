"""Post-texturing operators (paper section 3.8). ImageMode: replace a plane image with a file,
inpaint its untextured pixels, open it for touch-up, reload it after an external edit.
SampleMode: tile a sample (a file, or a rectangle of a plane image) over a plane."""

import bpy
from bpy_extras.io_utils import ImportHelper

from ..blender.datablocks import undone_on_error
from ..blender.plane_images import (find_plane_image, plane_images, read_image_file,
                                    reload_undone_images)
from ..blender.post_texturing import (apply_sample, estimated_tile, inpaint_plane_image,
                                      inpaint_planes,
                                      inpainted_notes, planes_to_inpaint, reload_plane_image,
                                      replace_plane_image, sample_from_plane, write_inpainted)
from ..core.errors import RoomReconError
from ..preferences import onnx_model_path
from ..properties import INPAINT_METHODS, SAMPLE_SOURCES, SampleParameters
from . import register_classes_factory
from .modal_step import ModalStep
from .progress import run_step

_NO_PLANES = ("NONE", "No plane images", "Run Plane2Image first")
# Blender reads dynamic enum items after the callback returns: keep them referenced here,
# and keep the same strings while the plane images stay the same.
_plane_items: list[tuple[str, str, str]] = []


def plane_items(self, context):
    """The enum items of every `RR plane *` image."""
    items = [(i.name, str(i.get("rr_plane", i.name)), f"Plane image {i.name}")
             for i in plane_images()] or [_NO_PLANES]
    if items != _plane_items:
        _plane_items[:] = items
    return _plane_items


def _plane_property(name: str = "Plane"):
    return bpy.props.EnumProperty(name=name, items=plane_items,
                                  description="A plane image made by Plane2Image")


def _run(operator, context, work) -> set:
    """Run one step on the scene; CANCELLED with its error, and nothing changed, on failure."""
    def guarded(progress):
        with undone_on_error():
            return work(progress)

    message = run_step(operator, context, guarded)
    if message is None:
        return {"CANCELLED"}
    operator.report({"INFO"}, message)
    return {"FINISHED"}


class ROOMRECON_OT_replace_plane_image(bpy.types.Operator, ImportHelper):
    """Replace a plane image with an image file, resampled to the plane's size"""

    bl_idname = "roomrecon.replace_plane_image"
    bl_label = "Replace Image"
    step = "post_texturing"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: bpy.props.StringProperty(
        default="*.png;*.jpg;*.jpeg;*.tif;*.tiff;*.exr;*.bmp;*.tga;*.webp", options={"HIDDEN"})
    plane: _plane_property()

    def execute(self, context):
        def work(progress):
            image = find_plane_image(self.plane)
            progress(0.0, f"Replacing {image.name}")
            replace_plane_image(image, bpy.path.abspath(self.filepath))
            return f"{image.name} replaced by {self.filepath}"

        return _run(self, context, work)


class ROOMRECON_OT_inpaint_plane(bpy.types.Operator):
    """Fill the untextured pixels of a plane image"""

    bl_idname = "roomrecon.inpaint_plane"
    bl_label = "Inpaint"
    step = "post_texturing"
    bl_options = {"REGISTER", "UNDO"}

    plane: _plane_property()
    method: bpy.props.EnumProperty(name="Method", default="exemplar", items=INPAINT_METHODS,
                                   description="How the untextured pixels are filled")
    radius: bpy.props.FloatProperty(name="Radius", default=3.0, min=1.0, max=50.0,
                                    description="OpenCV's neighborhood radius (pixels)")
    model_path: bpy.props.StringProperty(
        name="Model", subtype="FILE_PATH",
        description="ONNX model file; empty takes the one in the add-on preferences")

    def execute(self, context):
        model = bpy.path.abspath(self.model_path) if self.model_path else onnx_model_path(context)

        def work(progress):
            image = find_plane_image(self.plane)
            progress(0.0, f"Inpainting {image.name}")
            filled = inpaint_plane_image(image, self.method, model or None, self.radius)
            return f"{image.name}: {filled} untextured pixels filled ({self.method})"

        return _run(self, context, work)


class ROOMRECON_OT_inpaint_all_planes(ModalStep, bpy.types.Operator):
    """Fill the untextured pixels of every plane image (planes with no texture at all are
    left for SampleMode; Esc cancels)"""

    bl_idname = "roomrecon.inpaint_all_planes"
    bl_label = "Inpaint All"
    bl_options = {"REGISTER", "UNDO"}
    step = "post_texturing"

    method: bpy.props.EnumProperty(name="Method", default="exemplar", items=INPAINT_METHODS,
                                   description="How the untextured pixels are filled")
    radius: bpy.props.FloatProperty(name="Radius", default=3.0, min=1.0, max=50.0,
                                    description="Neighborhood of each filled pixel, in pixels "
                                                "(Telea and Navier-Stokes)")

    @classmethod
    def poll(cls, context):
        if plane_images():
            return True
        cls.poll_message_set("There are no plane images: run Plane2Image first")
        return False

    def prepare(self, context, progress):
        """Read every plane image with something to inpaint from (main thread)."""
        model, method, radius = onnx_model_path(context) or None, self.method, self.radius
        self._pending, self._notes = planes_to_inpaint()
        pending = self._pending
        return lambda report: inpaint_planes(pending, method, model, radius, report)

    def apply(self, context, result) -> None:
        write_inpainted(result)

    def report_result(self, context, result) -> None:
        notes = self._notes | inpainted_notes(result, self.method)
        for name, note in self._notes.items():
            self.report({"WARNING"}, f"{name}: {note}")
        self.report({"INFO"}, f"{len(result)} of {len(notes)} plane images inpainted "
                              f"({self.method})")


class ROOMRECON_OT_edit_plane_image(bpy.types.Operator):
    """Open a plane image in an Image Editor, in paint mode, for touch-up"""

    bl_idname = "roomrecon.edit_plane_image"
    bl_label = "Edit Image"

    plane: _plane_property()

    def execute(self, context):
        if bpy.app.background or context.window is None:
            self.report({"ERROR"}, "Editing an image needs Blender's UI (running in background)")
            return {"CANCELLED"}
        try:
            image = find_plane_image(self.plane)
        except RoomReconError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        space = _image_editor(context)
        space.image = image
        space.ui_mode = "PAINT"
        return {"FINISHED"}


def _image_editor(context):
    """An Image Editor space: an open one, else the largest area of a new window."""
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "IMAGE_EDITOR":
                return area.spaces.active
    bpy.ops.wm.window_new()
    area = max(context.window_manager.windows[-1].screen.areas, key=lambda a: a.width * a.height)
    area.type = "IMAGE_EDITOR"
    return area.spaces.active


class ROOMRECON_OT_reload_plane_image(bpy.types.Operator):
    """Read a plane image back from its file, after editing it in another program"""

    bl_idname = "roomrecon.reload_plane_image"
    bl_label = "Reload Image"
    bl_options = {"REGISTER", "UNDO"}

    plane: _plane_property()

    def execute(self, context):
        def work(progress):
            image = find_plane_image(self.plane)
            reload_plane_image(image)
            return f"{image.name} reloaded from {image.filepath_raw}"

        return _run(self, context, work)


class ROOMRECON_OT_apply_sample_mode(SampleParameters, bpy.types.Operator):
    """Tile a sample (an image file, or a rectangle of a plane image) over a plane"""

    bl_idname = "roomrecon.apply_sample_mode"
    bl_label = "Apply SampleMode"
    step = "post_texturing"
    bl_options = {"REGISTER", "UNDO"}

    plane: _plane_property()
    source: bpy.props.EnumProperty(name="Sample From", items=SAMPLE_SOURCES, default="FILE",
                                   description="Where the sample comes from")
    filepath: bpy.props.StringProperty(name="Sample File", subtype="FILE_PATH",
                                       description="The image to tile (Sample From: File)")
    source_plane: _plane_property("Sample Plane")

    def execute(self, context):
        def work(progress):
            image = find_plane_image(self.plane)
            progress(0.0, f"Tiling {image.name}")
            sample = self._sample()
            apply_sample(image, sample, self.sample_settings())
            untextured = int((sample[..., 3] < 0.5).sum())
            if untextured:
                self.report({"WARNING"}, f"The sample holds {untextured} untextured pixels")
            return f"{image.name} tiled with {self.width_m:g} x {self.height_m:g} m samples"

        return _run(self, context, work)

    def _sample(self):
        if self.source == "PLANE":
            return sample_from_plane(find_plane_image(self.source_plane), *self.cut_rectangle())
        return read_image_file(bpy.path.abspath(self.filepath))


class ROOMRECON_OT_use_estimated_tile(bpy.types.Operator):
    """Set SampleMode's width, height and angle to the repeating tile that exemplar
    inpainting found in this plane image"""

    bl_idname = "roomrecon.use_estimated_tile"
    bl_label = "Use Found Tile"
    bl_options = {"REGISTER", "UNDO"}

    plane: _plane_property()

    @classmethod
    def poll(cls, context):
        plane = context.scene.roomrecon_post_texturing.plane
        if plane is not None and estimated_tile(plane) is not None:
            return True
        cls.poll_message_set("No repeating tile found in this plane: inpaint it with the "
                             "Exemplar method first")
        return False

    def execute(self, context):
        tile = estimated_tile(find_plane_image(self.plane))
        if tile is None:
            self.report({"ERROR"}, f"{self.plane}: no repeating tile found")
            return {"CANCELLED"}
        settings = context.scene.roomrecon_post_texturing
        for name, value in tile.items():
            setattr(settings, name, value)
        return {"FINISHED"}


classes = (ROOMRECON_OT_replace_plane_image, ROOMRECON_OT_inpaint_plane,
           ROOMRECON_OT_inpaint_all_planes, ROOMRECON_OT_edit_plane_image, ROOMRECON_OT_reload_plane_image,
           ROOMRECON_OT_apply_sample_mode, ROOMRECON_OT_use_estimated_tile)
_register_classes, _unregister_classes = register_classes_factory(classes)
_UNDO_HANDLERS = (bpy.app.handlers.undo_post, bpy.app.handlers.redo_post)


def register() -> None:
    """Register the operators, and reload plane images whose edits an undo or redo reverts."""
    _register_classes()
    for handlers in _UNDO_HANDLERS:
        handlers.append(reload_undone_images)


def unregister() -> None:
    """Remove the undo handlers and the operators."""
    for handlers in _UNDO_HANDLERS:
        if reload_undone_images in handlers:
            handlers.remove(reload_undone_images)
    _unregister_classes()
