"""Scene properties: the panel's inputs, every extraction parameter and the temporal decoder's
(built from the native module's parameter tables, so a parameter added in C++ appears here by
itself), and the result."""
import os

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty,
                       PointerProperty, StringProperty)

from . import bridge
from .core.keyframes import INTERPOLATIONS
from .core.preview import schedule_live_preview
from .settings import DECODER_TABLE, PARAM_TABLE, resolve_model, set_param_values

PRESETS = [("default", "Default", "The thesis's `mod` plus the adjustments real footage needs"),
           ("mod", "Mod (Brown)", "The thesis's modified method, literally"),
           ("orig", "Orig (Achmed)", "The thesis's original method, literally")]


# Fixed values, stored in the file: a file saved where CUDA works keeps CUDA (1), which reads as ''
# where it does not (resolve_backend then warns and uses the CPU). Blender needs the items' strings
# kept alive by Python, hence the cache.
BACKEND_VALUES = {"cpu": 0, "cuda": 1}
_backend_items_cache = {}


def backend_items(backends):
    key = tuple(backends)
    if key not in _backend_items_cache:
        _backend_items_cache[key] = [(b, b.upper(), f"Run the native work on the {b.upper()}",
                                      BACKEND_VALUES.get(b, 2 + i)) for i, b in enumerate(key)]
    return _backend_items_cache[key]


def _backend_items(self, context):
    return backend_items(bridge.available_backends())


def _schedule_preview(self, context):
    schedule_live_preview()


def _load_preset(self, context):
    try:
        values = bridge.preset_params(self.preset)
    except bridge.NativeError:
        return
    set_param_values(self.params, values)
    self.params_from = f"preset {self.preset}"
    _schedule_preview(self, context)


def _is_armature(self, obj):
    return obj.type == 'ARMATURE'


def _load_model_params(self, context):
    """A model carries the parameters it was trained with (the bundled one looks 6 frames back, not
    the preset's 2): choosing a model puts them in the panel. A model that cannot be read is left
    to the analysis to report."""
    try:
        path = resolve_model(context, self)
        values = bridge.model_header_params(path)
    except bridge.NativeError:
        return
    set_param_values(self.params, values)
    self.params_from = os.path.basename(path)
    _schedule_preview(self, context)


def _param_annotations():
    """One Blender property per native parameter, defaults from the bundled model (the parameters it
    was trained with), else from the `default` preset."""
    try:
        defaults = bridge.preset_params("default")
        try:
            defaults.update(bridge.model_header_params(bridge.default_model_path()))
        except bridge.NativeError:
            pass
        return _table_annotations(bridge.param_table(), defaults, _schedule_preview)
    except bridge.NativeError:
        return {}, []


def _decoder_annotations():
    """One Blender property per decoder parameter, with the core's defaults (the decoder does not
    change the stage images, so no preview refresh)."""
    try:
        return _table_annotations(bridge.decoder_param_table(), bridge.decoder_defaults(), None)
    except bridge.NativeError:
        return {}, []


# Names and tooltips of the native tables' enum values, as Blender's own menus give them.
ENUM_ITEMS = {
    "none": ("None", "Each frame's own SVM cell (the thesis's method)"),
    "viterbi": ("Viterbi", "The most likely path of cells through the video under a motion prior"),
    "posterior": ("Posterior", "Each frame's most likely cell given the whole video under the motion prior"),
    "smooth": ("Smooth", "A majority filter over neighbouring processed frames (keeps holds)"),
    "diff": ("Frame differencing", "Pixels that changed against the frame diff_span back (mod)"),
    "mog2": ("Gaussian mixture", "OpenCV's MOG2 background model (orig)"),
}


def _enum_items(choices):
    return [(c, *ENUM_ITEMS.get(c, (c.capitalize(), c))) for c in choices.split(",")]


def _table_annotations(table, defaults, update):
    ann = {}
    for p in table:
        name, kind, desc = p["name"], p["kind"], f'{p["help"]}' + (f' [{p["unit"]}]' if p["unit"] else "")
        value = defaults[name]
        common = dict(name=name.replace("_", " ").capitalize(), description=desc)
        if update is not None:
            common["update"] = update
        if kind == "bool":
            ann[name] = BoolProperty(default=value == "true", **common)
        elif kind == "int":
            ann[name] = IntProperty(default=int(value), min=int(p["min"]), max=int(min(p["max"], 2**31 - 1)), **common)
        elif kind == "float":
            ann[name] = FloatProperty(default=float(value), min=p["min"], max=min(p["max"], 1e9), precision=4, **common)
        elif kind == "enum":
            items = _enum_items(p["choices"])
            ann[name] = EnumProperty(items=items, default=value, **common)
        else:
            ann[name] = StringProperty(default=value, subtype='FILE_PATH', **common)
    return ann, table


# The layout of the settings a .blend file stores. A file saved before the number was stored reads
# 0. MIGRATIONS[n] takes one scene's settings from version n to n + 1 (it may read the old values
# from settings.get(name), the raw stored ID properties, where a property was renamed or removed).
SETTINGS_VERSION = 1
MIGRATIONS = {
    0: lambda settings: None,  # version 0 stored the same properties as version 1
}


def migrate(settings):
    """Brings one scene's stored settings to SETTINGS_VERSION; True where anything was done. Settings
    from a newer add-on are left as they are."""
    version = settings.data_version
    if version >= SETTINGS_VERSION:
        return False
    while version < SETTINGS_VERSION:
        MIGRATIONS[version](settings)
        version += 1
    settings.data_version = SETTINGS_VERSION
    return True


@bpy.app.handlers.persistent
def _migrate_loaded_file(*_args):
    """load_post: every scene of the file just loaded to the current settings version."""
    for scene in bpy.data.scenes:
        settings = getattr(scene, "sasl", None)
        if settings is not None:
            migrate(settings)


@bpy.app.handlers.persistent
def _stamp_settings_version(*_args):
    """save_pre: scenes made since the file was loaded (version 0, their values already current)
    are saved with the current version, so that loading them again migrates nothing."""
    for scene in bpy.data.scenes:
        settings = getattr(scene, "sasl", None)
        if settings is not None and settings.data_version == 0:
            settings.data_version = SETTINGS_VERSION


_HANDLERS = (("load_post", _migrate_loaded_file), ("save_pre", _stamp_settings_version))


def _remark_doubtful(settings, context):
    from .core import confidence
    settings.result.doubtful = confidence.remark_scene(settings.id_data)


class SASL_PG_correction(bpy.types.PropertyGroup):
    """One corrected frame: where the user put the wrist targets, and the cells that makes."""
    frame: IntProperty(name="Frame", description="Blender frame (frame 1 shows video frame 0)")
    right_cell: IntProperty(name="Right cell", min=0, max=168)
    left_cell: IntProperty(name="Left cell", min=0, max=168)
    right: FloatVectorProperty(name="Right wrist", subtype='TRANSLATION', size=3)
    left: FloatVectorProperty(name="Left wrist", subtype='TRANSLATION', size=3)


class SASL_PG_result(bpy.types.PropertyGroup):
    video: StringProperty(name="Video")
    frames: IntProperty(name="Frames")
    processed: IntProperty(name="Processed frames")
    faces: IntProperty(name="Faces found")
    held: IntProperty(name="Held faces", description="Frames without a detected face that were given the last face found")
    fps: FloatProperty(name="Frames per second")
    warnings: StringProperty(name="Warnings", description="What the backend changed to carry on, one per line")
    decoder: StringProperty(name="Decoder", description="What chose the keyed cells: none (the SVMs' own) or a decoder")
    doubtful: IntProperty(name="Doubtful frames",
                          description="Analysed frames where either wrist's confidence is below the threshold")
    decoded_changes: IntProperty(name="Cells the decoder changed",
                                 description="Wrist cells (both wrists, all processed frames) where the decoder's "
                                             "differ from the SVMs' own")


SASL_PG_params = None  # built in register(), from the native parameter table (settings.PARAM_TABLE)
SASL_PG_decoder = None  # the same from the temporal decoder's table (settings.DECODER_TABLE)


class SASL_PG_settings(bpy.types.PropertyGroup):
    video: StringProperty(name="Video", subtype='FILE_PATH', description="The sign video to analyse",
                          update=_schedule_preview)
    model: StringProperty(name="Model", subtype='FILE_PATH', update=_load_model_params,
                          description="Model (.saslmodel); empty = the add-on preferences' model or the bundled default. "
                                      "Choosing one loads the parameters it was trained with")
    preset: EnumProperty(name="Preset", items=PRESETS, default="default", update=_load_preset,
                         description="Loads a preset's values into the parameters below")
    backend: EnumProperty(name="Backend", items=_backend_items, description="CPU, or CUDA where available")
    armature: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                              description="The rig (our avatar records its face size; other rigs use the values below)")
    target_right: PointerProperty(name="Right wrist target", type=bpy.types.Object,
                                  description="Object the signer's right wrist drives (IK_wrist.R on our avatar)")
    target_left: PointerProperty(name="Left wrist target", type=bpy.types.Object,
                                 description="Object the signer's left wrist drives (IK_wrist.L on our avatar)")
    face_centre: FloatVectorProperty(name="Face centre", subtype='TRANSLATION', default=(0.0, 0.0, 1.6),
                                     description="World position of the rig's face centre (rigs without SASL measurements)")
    face_width: FloatProperty(name="Face width", default=0.2, min=0.01, unit='LENGTH',
                              description="The grid face width on the rig: the face detector's box on a person of the rig's build, "
                                          "about 1.3 head widths; grid cells are half of it (rigs without SASL measurements)")
    depth: FloatProperty(name="Depth", default=0.12, min=0.0, unit='LENGTH',
                         description="How far in front of the face the wrist plane stands")
    clamp_reach: BoolProperty(name="Keep within reach", default=True,
                              description="Pull cells beyond the arm's reach back onto it (our avatar)")
    interpolation: EnumProperty(name="Interpolation", items=INTERPOLATIONS, default="BEZIER")
    show_video: BoolProperty(name="Show video behind the avatar", default=True,
                             description="The input video as the camera's background, in sync with the animation")
    live_source: StringProperty(name="Live source", default="0",
                                description="What Go live analyses: a camera number (0 is the first camera), a stream "
                                            "URL (rtsp://..., http://...), or a video file played at its own rate")
    live_record: BoolProperty(name="Record", default=True,
                              description="Key the live poses at the frames they were captured when the take ends "
                                          "(replacing the targets' location keys), to replay, edit and render it")
    live_preview: BoolProperty(name="Live preview", default=False,
                               description="Refresh the stage images when a parameter or the frame changes")
    preview_stage: IntProperty(name="Stage", default=0, min=0, max=5)
    preview_note: StringProperty(name="Preview note", description="Why the previewed frame was or was not processed")
    progress: FloatProperty(name="Progress", subtype='PERCENTAGE', min=0, max=100)
    params_from: StringProperty(name="Parameters from", default="default.saslmodel",
                                description="Where the parameters' values came from: a model (those it was trained "
                                            "with) or a preset")
    progress_text: StringProperty(name="Progress text", description="What the running analysis is doing")
    doubt_threshold: FloatProperty(name="Doubtful below", default=0.3, min=0.0, max=1.0, update=_remark_doubtful,
                                   description="A wrist whose confidence (the classifier's probability of its cell) "
                                               "is below this on a frame marks the frame on the timeline")
    running: BoolProperty(name="Running", default=False)
    result: PointerProperty(type=SASL_PG_result)
    corrections: CollectionProperty(type=SASL_PG_correction, name="Corrected frames",
                                    description="Frames whose wrist positions were set by hand, for the signer model")
    corrections_index: IntProperty(name="Corrected frame", default=0, min=0)
    data_version: IntProperty(name="Settings version", default=0, min=0, options={'HIDDEN'},
                              description="The layout these settings were saved in (see SETTINGS_VERSION)")


def register():
    global SASL_PG_params, SASL_PG_decoder
    ann, table = _param_annotations()
    PARAM_TABLE[:] = table
    SASL_PG_params = type("SASL_PG_params", (bpy.types.PropertyGroup,), {"__annotations__": ann})
    bpy.utils.register_class(SASL_PG_params)
    SASL_PG_settings.__annotations__["params"] = PointerProperty(type=SASL_PG_params)
    ann, table = _decoder_annotations()
    DECODER_TABLE[:] = table
    SASL_PG_decoder = type("SASL_PG_decoder", (bpy.types.PropertyGroup,), {"__annotations__": ann})
    bpy.utils.register_class(SASL_PG_decoder)
    SASL_PG_settings.__annotations__["decoder"] = PointerProperty(type=SASL_PG_decoder)
    bpy.utils.register_class(SASL_PG_result)
    bpy.utils.register_class(SASL_PG_correction)
    bpy.utils.register_class(SASL_PG_settings)
    bpy.types.Scene.sasl = PointerProperty(type=SASL_PG_settings)
    for name, fn in _HANDLERS:
        getattr(bpy.app.handlers, name).append(fn)


def unregister():
    for name, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while fn in handlers:
            handlers.remove(fn)
    del bpy.types.Scene.sasl
    bpy.utils.unregister_class(SASL_PG_settings)
    bpy.utils.unregister_class(SASL_PG_correction)
    bpy.utils.unregister_class(SASL_PG_result)
    bpy.utils.unregister_class(SASL_PG_decoder)
    bpy.utils.unregister_class(SASL_PG_params)
    SASL_PG_settings.__annotations__.pop("params", None)
    SASL_PG_settings.__annotations__.pop("decoder", None)
