"""What the scene's SASL settings mean to the work: the panel's paths as absolute paths, the model
and backend that apply (the scene's, else the add-on preferences'), and the native parameters as
the text values the native module takes.

Imported by properties.py (update callbacks), operators.py and panels.py; it imports only bpy and
bridge.py, so the add-on's imports point one way: panels/operators -> properties -> settings -> bridge.
"""
import os

import bpy

from . import bridge

ADDON_ID = __package__

# The native parameter tables (bridge.param_table(), bridge.decoder_param_table()), filled in place
# by properties.register() when it builds the property groups from them.
PARAM_TABLE = []
DECODER_TABLE = []


def prefs(context):
    addon = context.preferences.addons.get(ADDON_ID)
    return addon.preferences if addon else None


def resolve_path(path, what):
    """A panel path as an absolute path. '//' paths are relative to the .blend file: in a file that
    was never saved they have no folder (bpy.path.abspath would quietly make them relative to
    Blender's working folder), so they are refused with a message instead."""
    if not path:
        return ""
    if path.startswith("//") and not bpy.data.filepath:
        raise bridge.NativeError(f"the {what} '{path}' is relative to the .blend file, which has not been saved "
                                 f"yet: save the file first or choose the {what} with an absolute path")
    return os.path.normpath(bpy.path.abspath(path))


def resolve_model(context, settings):
    if settings.model:
        return resolve_path(settings.model, "model")
    p = prefs(context)
    if p is not None and p.model_path:
        return resolve_path(p.model_path, "model")
    return bridge.default_model_path()


def chosen_backend(settings, preferences):
    """The scene's backend; where the scene never chose one, the add-on preferences' default."""
    if preferences is not None and not settings.is_property_set("backend"):
        return preferences.backend
    return settings.backend


def resolve_backend(operator, settings):
    """The chosen backend, or CPU with a warning where it cannot run here. The list offers only the
    backends the module reports; a file saved where CUDA worked keeps CUDA's value, which reads as
    '' on a machine without a CUDA device."""
    backend = chosen_backend(settings, prefs(bpy.context))
    if backend in bridge.available_backends():
        return backend
    if operator:
        what = f"backend {backend.upper()}" if backend else "the backend saved in this file (CUDA)"
        operator.report({'WARNING'}, f"{what} is not available here ({bridge.cuda_missing_reason()}): using CPU")
    return "cpu"


def live_source(settings):
    """The Live source field as the module takes it: a camera number or URL as typed, a file path
    resolved (// is relative to the .blend)."""
    text = settings.live_source.strip()
    if not text or text.isdigit() or "://" in text:
        return text
    return resolve_path(text, "live source")


def param_values(params, table=None):
    """The panel's parameters (or the decoder's, with DECODER_TABLE) as the text values the native
    module takes."""
    out = {}
    for p in PARAM_TABLE if table is None else table:
        v = getattr(params, p["name"])
        out[p["name"]] = ("true" if v else "false") if p["kind"] == "bool" else repr(v) if p["kind"] == "float" else str(v)
    return out


def decoder_values(decoder):
    return param_values(decoder, DECODER_TABLE)


def set_param_values(params, values, table=None):
    for p in PARAM_TABLE if table is None else table:
        if p["name"] not in values:
            continue
        v = values[p["name"]]
        kind = p["kind"]
        setattr(params, p["name"], v == "true" if kind == "bool" else int(v) if kind == "int"
                else float(v) if kind == "float" else v)
