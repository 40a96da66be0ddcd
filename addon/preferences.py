import textwrap

import bpy
from bpy.props import EnumProperty, StringProperty

from . import bridge
from .properties import backend_items


def _backend_items(self, context):
    return backend_items(bridge.available_backends())


class SASL_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    model_path: StringProperty(name="Default model", subtype='FILE_PATH',
                               description="Model used when the panel names none (empty: the bundled default)")
    backend: EnumProperty(name="Default backend", items=_backend_items,
                          description="Backend for scenes that have not chosen one in the panel")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "model_path")
        layout.label(text="Bundled default: " + (bridge.default_model_path() or "none"))
        layout.prop(self, "backend")
        ok, text = bridge.status()
        box = layout.box()
        box.label(text="Native module: " + ("found" if ok else "missing"), icon='CHECKMARK' if ok else 'ERROR')
        # One row per fact ("; "-separated), wrapped at word boundaries: a cut at a fixed width split
        # words ("...CUDA devices: no" / "ne").
        for part in text.split("; "):
            for line in textwrap.wrap(part, 80) or [""]:
                box.label(text=line)


def register():
    bpy.utils.register_class(SASL_AddonPreferences)


def unregister():
    bpy.utils.unregister_class(SASL_AddonPreferences)
