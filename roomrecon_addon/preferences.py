"""The add-on preferences: where the user's ONNX inpainting model is.

Blender keys add-on preferences by the add-on's module name. Installed as an extension, that
is the package holding blender_manifest.toml (`bl_ext.<repository>.roomrecon`), of which this
`roomrecon_addon` is a subpackage; imported directly (tests, batch), it is `roomrecon_addon`.
"""

import bpy

_parent, _, _name = __package__.rpartition(".")
#: The module name Blender knows this add-on by.
ADDON_PACKAGE = _parent or _name


class RoomReconPreferences(bpy.types.AddonPreferences):
    """RoomRecon's preferences (Edit > Preferences > Add-ons > RoomRecon)"""

    bl_idname = ADDON_PACKAGE

    onnx_model_path: bpy.props.StringProperty(
        name="ONNX Inpainting Model", subtype="FILE_PATH",
        description="A LaMa-style .onnx file (inputs image and mask) for inpainting plane "
                    "images; OpenCV's methods need none")

    def draw(self, context):
        self.layout.prop(self, "onnx_model_path")


def onnx_model_path(context) -> str:
    """The ONNX model path from the preferences ('' when unset or the add-on is not enabled)."""
    addon = context.preferences.addons.get(ADDON_PACKAGE)
    if addon is None or addon.preferences is None:
        return ""
    return bpy.path.abspath(addon.preferences.onnx_model_path)


classes = (RoomReconPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
