"""Cancelling an analysis leaves the scene exactly as it was: without keys, with keys of an
earlier run, and with hand-made keys. Run: blender -b --factory-startup --python-exit-code 1 -P this.py -- VIDEO"""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402

video = common.args()[0]
addon = common.load_source_addon()
scene = bpy.context.scene
s = scene.sasl
right, left = common.setup_targets(addon, scene)
s.video = video


def cancel_and_compare(label):
    before = common.scene_state(addon, scene)
    ret = bpy.ops.sasl.animate(cancel_after=5)  # the native progress callback says stop at frame 5
    check(ret == {'CANCELLED'}, f"{label}: cancelled animate returned {ret}")
    after = common.scene_state(addon, scene)
    changed = common.diff_states(before, after)
    check(not changed, f"{label}: cancel changed {changed}: " +
          "; ".join(f"{k}: {before[k]} -> {after[k]}" for k in changed))
    check(not s.running, f"{label}: still marked running")
    print(f"cancel {label}: unchanged ({len(before['objects'])} targets, frames {before['frame_range']}, fps {before['fps']})")


# 1. No keys at all, odd timing and positions.
scene.frame_start, scene.frame_end, scene.frame_current = 5, 77, 12
scene.render.fps, scene.render.fps_base = 25, 1.0
right.location, left.location = (0.1, -0.2, 1.3), (-0.4, -0.5, 1.1)
check(common.all_curves_state(addon, right) in (None, []), "targets have keys before the test")
cancel_and_compare("without keys")
check(common.all_curves_state(addon, right) in (None, []), "cancel created curves")

# 2. Keys of a finished run (which also set the timing and the result), then cancel.
check(bpy.ops.sasl.animate() == {'FINISHED'}, "the full run failed")
keys = common.all_curves_state(addon, right)
check(keys and all(len(k[2]) == s.result.processed for k in keys), "the full run did not key the target")
scene.frame_set(20)  # evaluated, so the targets' locations are frame 20's before the snapshot
cancel_and_compare("after a full run")

# 3. Hand-made keys on location and rotation, other timing.
for obj in (right, left):
    obj.animation_data_clear()
    for f, x in ((3, 0.5), (9, -0.25), (15, 0.75)):
        obj.location = (x, -0.3, 1.2 + x)
        obj.keyframe_insert("location", frame=f)
    obj.rotation_euler = (0.1, 0.2, 0.3)
    obj.keyframe_insert("rotation_euler", frame=4)
scene.frame_start, scene.frame_end, scene.frame_current = 2, 40, 9
scene.render.fps, scene.render.fps_base = 24, 1.001
scene.frame_set(9)
cancel_and_compare("with hand-made keys")
print("CANCEL OK")
