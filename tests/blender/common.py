"""Shared by the Blender-tier scripts (run as `blender -b --factory-startup --python-exit-code 1 -P X.py -- ARGS`).

Each script does `sys.path.insert(0, os.path.dirname(__file__)); import common`. Failures are
AssertionErrors, which --python-exit-code 1 turns into a failing run.
"""
import importlib
import os
import sys

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
AVATAR_SCRIPT = os.path.join(ROOT, "avatar", "build_avatar.py")
SHORT_CLIP_FRAMES = 41  # asl_soup_320x240.mp4
TOL = 1e-5


def args():
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []


def check(cond, message):
    if not cond:
        raise AssertionError(message)


def load_source_addon():
    """The add-on from the source tree, as headless.py imports it: package `addon`, registered."""
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    addon = importlib.import_module("addon")
    addon.register()
    return addon


def sub(pkg, name):
    """A submodule of the add-on package (`addon` from the source tree, `sasl_avatar` installed)."""
    return importlib.import_module(f"{pkg.__name__ if hasattr(pkg, '__name__') else pkg}.{name}")


def have_avatar(pkg):
    """Whether our avatar can be built: the installed zip ships avatar_builder.py, the source tree
    has avatar/build_avatar.py."""
    folder = os.path.dirname(sub(pkg, "bridge").__file__)
    return os.path.isfile(os.path.join(folder, "avatar_builder.py")) or os.path.isfile(AVATAR_SCRIPT)


def setup_targets(pkg, scene=None):
    """Our avatar (bpy.ops.sasl.add_avatar) when its builder exists, else two plain empties named as
    its wrist targets. Returns (right, left); scene.sasl points at them either way."""
    scene = scene or bpy.context.scene
    s = scene.sasl
    if have_avatar(pkg):
        ret = bpy.ops.sasl.add_avatar()
        check(ret == {'FINISHED'}, f"add_avatar returned {ret}")
        check(s.armature is not None and s.target_right is not None and s.target_left is not None,
              "add_avatar did not set the armature and both wrist targets")
        print(f"targets: our avatar ({s.armature.name}, {s.target_right.name}, {s.target_left.name})")
        return s.target_right, s.target_left
    made = []
    for name in ("IK_wrist.R", "IK_wrist.L"):
        obj = bpy.data.objects.new(name, None)
        scene.collection.objects.link(obj)
        made.append(obj)
    s.target_right, s.target_left = made
    print("targets: plain empties (avatar/build_avatar.py not there yet)")
    return made[0], made[1]


def location_curves(pkg, obj):
    """The object's location f-curves by axis (works for legacy and 4.4+ layered actions)."""
    curves = sub(pkg, "core.keyframes").fcurve_collection(obj, create=False)
    if curves is None:
        return {}
    out = {}
    for fc in curves:
        if fc.data_path == "location":
            check(fc.array_index not in out, f"{obj.name}: two location[{fc.array_index}] curves")
            out[fc.array_index] = fc
    return out


def all_curves_state(pkg, obj):
    """Everything about an object's keys, for exact before/after comparisons."""
    curves = sub(pkg, "core.keyframes").fcurve_collection(obj, create=False)
    if curves is None:
        return None
    state = []
    for fc in curves:
        keys = [(tuple(k.co), tuple(k.handle_left), tuple(k.handle_right), k.interpolation, k.handle_left_type,
                 k.handle_right_type) for k in fc.keyframe_points]
        state.append((fc.data_path, fc.array_index, keys))
    return sorted(state)


def scene_state(pkg, scene=None):
    """A snapshot of what an analysis may change: keys, locations, timing, the result, clips."""
    scene = scene or bpy.context.scene
    s = scene.sasl
    objs = {}
    for obj in (s.target_right, s.target_left):
        if obj is not None:
            objs[obj.name] = {"location": tuple(obj.location), "rotation": tuple(obj.rotation_euler),
                              "action": obj.animation_data.action.name if obj.animation_data and obj.animation_data.action else None,
                              "curves": all_curves_state(pkg, obj)}
    r = s.result
    cam = scene.camera
    return {
        "objects": objs,
        "frame_range": (scene.frame_start, scene.frame_end, scene.frame_current),
        "fps": (scene.render.fps, scene.render.fps_base),
        "result": (r.video, r.frames, r.processed, r.faces, r.fps),
        "actions": sorted(a.name for a in bpy.data.actions),
        "movieclips": sorted(c.name for c in bpy.data.movieclips),
        "camera_backgrounds": len(cam.data.background_images) if cam is not None and cam.type == 'CAMERA' else None,
    }


def diff_states(a, b):
    return [k for k in a if a[k] != b[k]]


def run_in_window(steps, report, out_path, before_quit=None):
    """Drives a window test (not background mode): `steps` is a generator whose every value is the
    time to wait in Blender's event loop before its next step (modal operators and drawing run only
    while the loop does). An exception is recorded in report["errors"]. At the end the report is
    written to out_path as JSON (atomically) and Blender quits; Blender's exit code is 1 after any
    Esc press, so the file, not the exit code, carries the result."""
    import json
    import traceback

    def run():
        try:
            return next(steps)
        except StopIteration:
            pass
        except Exception:
            report["errors"].append(traceback.format_exc())
        tmp = out_path + ".part"
        with open(tmp, "w") as f:
            json.dump(report, f, indent=1)
        os.replace(tmp, out_path)
        if before_quit is not None:
            before_quit()
        bpy.ops.wm.quit_blender()
        return None
    bpy.app.timers.register(run, first_interval=2.0)
