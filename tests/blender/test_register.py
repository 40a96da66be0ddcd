"""register() then unregister() leaves no trace (Scene.sasl, SASL classes, handlers), and
registering again works. Run: blender -b --factory-startup --python-exit-code 1 -P this.py"""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402


def sasl_types():
    return sorted(n for n in dir(bpy.types) if n.startswith("SASL"))


def addon_classes(addon):
    """Every Blender class the add-on defines (operators, panels, property groups, preferences)."""
    props = common.sub(addon, "properties")
    found = []
    for mod in ("operators", "panels", "preferences", "properties"):
        m = common.sub(addon, mod)
        found += list(getattr(m, "classes", ()))
        found += [v for v in vars(m).values()
                  if isinstance(v, type) and issubclass(v, bpy.types.bpy_struct) and v.__module__ == m.__name__]
    if props.SASL_PG_params is not None:
        found.append(props.SASL_PG_params)
    return list(dict.fromkeys(found))


def handler_names():
    out = []
    for name in dir(bpy.app.handlers):
        lst = getattr(bpy.app.handlers, name)
        if isinstance(lst, list):
            out += [f"{name}:{getattr(h, '__name__', h)}" for h in lst
                    if getattr(h, "__module__", "").startswith("addon")]
    return out


before_types, before_handlers = sasl_types(), handler_names()
check(not before_types and not hasattr(bpy.types.Scene, "sasl"), "SASL already registered before the test")

addon = common.load_source_addon()
classes = addon_classes(addon)
check(hasattr(bpy.types.Scene, "sasl"), "Scene.sasl missing after register()")
check(all(c.is_registered for c in classes), "not registered: " + ", ".join(c.__name__ for c in classes if not c.is_registered))
check("SASL_OT_animate" in sasl_types() and "SASL_PT_main" in sasl_types(), f"types after register: {sasl_types()}")
check(handler_names(), "no frame-change handler after register()")
registered_handlers = handler_names()
check(len(set(registered_handlers)) == len(registered_handlers), f"a handler registered twice: {registered_handlers}")
check(bpy.context.scene.sasl.params.skin_threshold > 0, "parameters not built from the native table")

# The panel starts with the bundled model's parameters (it was trained with them), and choosing a
# model loads its own; the header reader agrees with the native loader.
bridge, props, settings = common.sub(addon, "bridge"), common.sub(addon, "properties"), common.sub(addon, "settings")
bundled = bridge.default_model_path()
header, native = bridge.model_header_params(bundled), bridge.model_params(bundled)
check(header == native, f"header parameters differ from the loaded model's: "
      f"{ {k: (v, native.get(k)) for k, v in header.items() if native.get(k) != v} }")
s = bpy.context.scene.sasl
panel = settings.param_values(s.params)
def same(panel_value, model_value):
    try:  # Blender keeps floats in single precision
        a, b = float(panel_value), float(model_value)
        return abs(a - b) <= 1e-6 * max(1.0, abs(b))
    except ValueError:
        return str(panel_value).lower() == model_value.lower()


differ = {k: (panel[k], v) for k, v in native.items() if k in panel and not same(panel[k], v)}
check(s.params.diff_span == int(native["diff_span"]) and not differ, f"panel defaults are not the bundled model's: {differ}")
import gzip, tempfile  # noqa: E401,E402
other = os.path.join(tempfile.mkdtemp(), "other.saslmodel")
with gzip.open(bundled, "rt") as f, open(other, "w") as g:
    g.write(f.read().replace(f"extraction.diff_span={native['diff_span']}\n", "extraction.diff_span=3\n", 1))
check(s.params_from == "default.saslmodel", f"the panel says its values are from {s.params_from!r}")
s.model = other
check(s.params.diff_span == 3, f"choosing a model did not load its parameters: diff_span {s.params.diff_span}")
check(s.params_from == "other.saslmodel", f"after choosing a model the panel says {s.params_from!r}")
s.preset = "mod"
check(s.params_from == "preset mod" and s.params.diff_span == 1, f"after a preset: {s.params_from!r}")
s.preset = "default"
s.model = ""
check(s.params.diff_span == int(native["diff_span"]), f"back to the bundled model: diff_span {s.params.diff_span}")
check(s.params_from == "default.saslmodel", f"back to the bundled model the panel says {s.params_from!r}")
print(f"model parameters: bundled diff_span {native['diff_span']}, another model's loaded on choosing it")
print(f"registered: {len(classes)} classes, handlers {handler_names()}")

for round_ in (1, 2):
    addon.unregister()
    check(not hasattr(bpy.types.Scene, "sasl"), f"round {round_}: Scene.sasl left after unregister()")
    check(sasl_types() == before_types, f"round {round_}: SASL types left: {sasl_types()}")
    left = [c.__name__ for c in addon_classes(addon) if c.is_registered]
    check(not left, f"round {round_}: classes still registered: {left}")
    check(handler_names() == before_handlers, f"round {round_}: handlers left: {handler_names()}")
    try:
        bpy.ops.sasl.animate.get_rna_type()
        check(False, f"round {round_}: bpy.ops.sasl.animate still there")
    except KeyError:
        pass
    addon.register()  # again: must work, and the parameters must come back
    s = bpy.context.scene.sasl
    check(hasattr(bpy.types.Scene, "sasl") and s.params.dilate_size > 0, f"round {round_}: register() again failed")
    check(handler_names() == registered_handlers, f"round {round_}: handlers {handler_names()}, first time {registered_handlers}")
    check(bpy.ops.sasl.reset_params() == {'FINISHED'}, f"round {round_}: operator after re-register failed")
    s.params.erode_size = 3
    check(s.params.erode_size == 3, "parameter not settable after re-register")

addon.unregister()
check(not hasattr(bpy.types.Scene, "sasl") and sasl_types() == before_types and handler_names() == before_handlers,
      "trace left after the last unregister()")
print("REGISTER OK: register/unregister x3, no trace left")
