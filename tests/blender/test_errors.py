"""User errors come back as reports on a cancelled operator, never as tracebacks, and change
nothing. Run: blender -b --factory-startup --python-exit-code 1 -P this.py -- GOOD_VIDEO TMPDIR

An operator that reports an ERROR makes bpy.ops raise RuntimeError("Error: <report>") in Blender's
Python; an exception escaping the operator's code instead reads "Error: Python: Traceback ...".
"""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402

video, tmp = common.args()[:2]
addon = common.load_source_addon()
bridge = common.sub(addon, "bridge")
scene = bpy.context.scene
s = scene.sasl
right, left = common.setup_targets(addon, scene)

not_a_video = os.path.join(tmp, "not_a_video.mp4")
with open(not_a_video, "w") as f:
    f.write("this is not a video\n")
empty_video = os.path.join(tmp, "empty.mp4")
open(empty_video, "w").close()
with open(bridge.default_model_path(), "rb") as f:
    model_bytes = bytearray(f.read())
truncated_model = os.path.join(tmp, "truncated.saslmodel")
with open(truncated_model, "wb") as f:  # a real model's start, cut short
    f.write(model_bytes[:4096])
corrupt_model = os.path.join(tmp, "corrupt.saslmodel")
mid = len(model_bytes) // 2
model_bytes[mid:mid + 2000] = b"x" * 2000  # full length, support vectors scrambled in the middle
with open(corrupt_model, "wb") as f:
    f.write(model_bytes)
garbage_model = os.path.join(tmp, "garbage.saslmodel")
with open(garbage_model, "w") as f:
    f.write("garbage\n")

reports = []


def refused(label, want, op=None, **kwargs):
    """The operator must be cancelled with an error report containing `want`, the scene unchanged."""
    op = op or bpy.ops.sasl.animate
    before = common.scene_state(addon, scene)
    try:
        ret = op(**kwargs)
        message = None
    except RuntimeError as e:
        ret, message = {'CANCELLED'}, str(e)
    except Exception as e:  # anything else escaped Blender's operator machinery
        raise AssertionError(f"{label}: {type(e).__name__} escaped: {e}") from None
    check(ret == {'CANCELLED'}, f"{label}: returned {ret}")
    check(message is not None, f"{label}: cancelled without an error report")
    check(message.startswith("Error: ") and "Traceback" not in message and "Python:" not in message,
          f"{label}: not a clean report: {message!r}")
    check(want in message, f"{label}: report {message!r} does not say {want!r}")
    after = common.scene_state(addon, scene)
    check(before == after, f"{label}: the scene changed: {common.diff_states(before, after)}")
    reports.append(f"{label}: {message.strip()}")


s.video = ""
refused("no video", "no video chosen")
s.video = os.path.join(tmp, "missing.mp4")
refused("missing video", "not found")
s.video = not_a_video
refused("not a video", "not_a_video.mp4")
s.video = empty_video
refused("empty video", "empty.mp4")

s.video = video
s.target_right = None
refused("no right target", "no target rig")
s.target_right, s.target_left = right, None
refused("no left target", "no target rig")
s.target_left = right
refused("same target twice", "different")
s.target_left = left

s.model = os.path.join(tmp, "missing.saslmodel")
refused("missing model", "not found")
s.model = garbage_model
refused("garbage model", "garbage.saslmodel")
s.model = truncated_model
refused("truncated model", "truncated.saslmodel")
s.model = corrupt_model
refused("corrupt model", "corrupt.saslmodel")
refused("model parameters of a corrupt model", "corrupt.saslmodel", op=bpy.ops.sasl.load_model_params)

s.model, s.video = "", os.path.join(tmp, "missing.mp4")
refused("preview of a missing video", "not found", op=bpy.ops.sasl.preview)
s.video = video
scene.frame_current = scene.frame_start + 5000
refused("preview past the video's end", "frames", op=bpy.ops.sasl.preview)
scene.frame_current = scene.frame_start

# And after all that, a good run still works (nothing was left half-set).
s.video = video
check(bpy.ops.sasl.animate() == {'FINISHED'}, "animate after the errors failed")
check(common.location_curves(addon, right), "no keys after the good run")
print("reports:\n  " + "\n  ".join(reports))
print(f"ERRORS OK: {len(reports)} refusals reported cleanly")
