"""The add-on zip installs and works in a Blender that has nothing of the source tree: install,
enable, the native module comes from inside the installed add-on, the avatar, one animation.
Run with BLENDER_USER_CONFIG / BLENDER_USER_SCRIPTS pointing at a temporary folder:
    blender -b --factory-startup --python-exit-code 1 -P this.py -- ZIP VIDEO"""
import os
import sys

import addon_utils
import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402  (only helpers; it does not import the source add-on)
from common import check  # noqa: E402

zip_path, video = common.args()[:2]
PKG = "sasl_avatar"

user_scripts = os.environ.get("BLENDER_USER_SCRIPTS", "")
check(user_scripts and os.path.realpath(bpy.utils.user_resource('SCRIPTS')).startswith(os.path.realpath(user_scripts)),
      f"user scripts at {bpy.utils.user_resource('SCRIPTS')}, not in the temporary BLENDER_USER_SCRIPTS {user_scripts!r}")
check("sasl" not in sys.modules and PKG not in sys.modules and "addon" not in sys.modules, "sasl imported before the test")
check(not any(p.rstrip("/").endswith("build/python") for p in sys.path), "the source tree's build/python is on sys.path")
check("SASL_NATIVE_PATH" not in os.environ, "SASL_NATIVE_PATH is set: the test must find the module in the zip")

ret = bpy.ops.preferences.addon_install(filepath=zip_path)
check(ret == {'FINISHED'}, f"addon_install returned {ret}")
installed = os.path.join(bpy.utils.user_resource('SCRIPTS', path="addons"), PKG)
check(os.path.isfile(os.path.join(installed, "__init__.py")), f"{installed} not installed")
for rel in ("native/sasl/__init__.py", "data/default.saslmodel", "data/haarcascade_frontalface_alt2.xml",
            "blender_manifest.toml", "core/animate.py", "headless.py"):
    check(os.path.isfile(os.path.join(installed, rel)), f"{rel} missing from the installed add-on")

mod = addon_utils.enable(PKG, default_set=True)
check(mod is not None and PKG in bpy.context.preferences.addons, "addon_utils.enable failed")
check(hasattr(bpy.types.Scene, "sasl"), "Scene.sasl missing after enable")
check(mod.__file__.startswith(installed), f"the add-on came from {mod.__file__}")

bridge = common.sub(PKG, "bridge")
ok, text = bridge.status()
print("bridge status:", text)
check(ok, "native module not found: " + text)
sasl = sys.modules["sasl"]
core = sys.modules["sasl._core"]
native_dir = os.path.join(installed, "native")
check(os.path.realpath(sasl.__file__).startswith(os.path.realpath(native_dir)) and
      os.path.realpath(core.__file__).startswith(os.path.realpath(native_dir)),
      f"native module imported from {sasl.__file__} / {core.__file__}, not from {native_dir}")
settings = common.sub(PKG, "settings")
scene = bpy.context.scene
s = scene.sasl
model = settings.resolve_model(bpy.context, s)
check(os.path.realpath(model) == os.path.realpath(os.path.join(installed, "data", "default.saslmodel")),
      f"default model {model} is not the bundled one")
prefs = bpy.context.preferences.addons[PKG].preferences
check(prefs is not None and hasattr(prefs, "model_path"), "add-on preferences missing")

# The preferences' default backend applies to scenes that never chose one. This machine has no CUDA
# device, so the module's capability list is widened for this check only (the choice is under test).
bridge = common.sub(PKG, "bridge")
real_backends = bridge.available_backends
bridge.available_backends = lambda: ["cpu", "cuda"]
try:
    prefs.backend = 'cuda'
    fresh = bpy.data.scenes.new("backend_check").sasl
    check(settings.resolve_backend(None, fresh) == "cuda", "a scene without a choice ignored the preferences' backend")
    fresh.backend = 'cpu'
    check(settings.resolve_backend(None, fresh) == "cpu", "the scene's own choice lost to the preferences")
    prefs.backend = 'cpu'
finally:
    bridge.available_backends = real_backends
    bpy.data.scenes.remove(bpy.data.scenes["backend_check"])
check(settings.resolve_backend(None, s) == "cpu", "the backend is not CPU on a machine without CUDA")

right, left = common.setup_targets(PKG, scene)
if os.path.isfile(common.AVATAR_SCRIPT):
    check(os.path.isfile(os.path.join(installed, "avatar_builder.py")), "the zip lacks avatar_builder.py")
    builder = sys.modules.get(PKG + ".avatar_builder")
    check(builder is not None and builder.__file__.startswith(installed),
          f"the avatar was built by {getattr(builder, '__file__', None)}, not the installed avatar_builder.py")
s.video = video
ret = bpy.ops.sasl.animate()
check(ret == {'FINISHED'}, f"animate returned {ret}")
processed = int(sasl.analyse(video, sasl.Model.load(model))["processed"].sum())
check(processed > 0 and s.result.processed == processed, f"processed: panel {s.result.processed}, native {processed}")
for obj in (right, left):
    curves = common.location_curves(PKG, obj)
    check(sorted(curves) == [0, 1, 2] and all(len(fc.keyframe_points) == processed for fc in curves.values()),
          f"{obj.name}: keys {[len(fc.keyframe_points) for fc in curves.values()]}, processed {processed}")

addon_utils.disable(PKG, default_set=True)
check(not hasattr(bpy.types.Scene, "sasl") and PKG not in bpy.context.preferences.addons, "disable left the add-on on")
print(f"ZIP OK: installed in {installed}, native module from {os.path.dirname(core.__file__)}, "
      f"{processed} keys per target")
