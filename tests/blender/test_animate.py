"""bpy.ops.sasl.animate() (EXEC, synchronous) keys each wrist target once per processed frame, at
the mapped cells, replaces its keys when run again, and takes the scene's timing from the video.
Run: blender -b --factory-startup --python-exit-code 1 -P this.py -- VIDEO"""
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import TOL, check  # noqa: E402

video = common.args()[0]
addon = common.load_source_addon()
bridge = common.sub(addon, "bridge")
animate = common.sub(addon, "core.animate")
mapping = common.sub(addon, "core.mapping")
settings = common.sub(addon, "settings")
operators = common.sub(addon, "operators")

scene = bpy.context.scene
s = scene.sasl
right, left = common.setup_targets(addon, scene)
cube = bpy.data.objects.get("Cube")
if cube is not None and s.armature is not None:  # our avatar in the factory scene: built beside the cube
    def x_range(objs):
        xs = [(o.matrix_world @ __import__("mathutils").Vector(c)).x for o in objs for c in o.bound_box]
        return min(xs), max(xs)
    mine = [o for o in s.armature.users_collection[0].all_objects if o.type == 'MESH']
    check(x_range(mine)[0] > x_range([cube])[1], f"the avatar {x_range(mine)} overlaps the cube {x_range([cube])}")
    head = s.armature.matrix_world @ s.armature.pose.bones["head"].head
    check(abs(head.x - s.armature["sasl_face_centre"][0]) < 1e-4, "the recorded face centre did not move with the avatar")
    check(all(a.spaces[0].region_3d.view_perspective == 'CAMERA' for a in bpy.context.screen.areas
              if a.type == 'VIEW_3D'), "the viewport does not look through the avatar's camera")
s.video = video
scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end = 24, 1.0, 7, 250  # not the video's

ret = bpy.ops.sasl.animate()
check(ret == {'FINISHED'}, f"animate returned {ret}")

# The same analysis straight through the bridge (and the native module), same parameters.
model = settings.resolve_model(bpy.context, s)
check(os.path.samefile(model, bridge.default_model_path()), f"model {model} is not the bundled default")
ref = bridge.analyse(video, model, settings.param_values(s.params), s.preset, "cpu")
native = bridge.native().analyse(video, bridge.load_model(model), preset=s.preset,
                                 params=settings.param_values(s.params))
processed = [i for i in range(ref["frame_count"]) if ref["processed"][i]]
n = len(processed)
check(n > 0, "no processed frames in the test clip")
check(n == int(native["processed"].sum()) == s.result.processed,
      f"processed: panel {s.result.processed}, bridge {n}, native {int(native['processed'].sum())}")
check(np.array_equal(native["right_cell"], ref["right_cell"]) and np.array_equal(native["left_cell"], ref["left_cell"]),
      "bridge and native module disagree on the cells")
check(s.result.frames == ref["frame_count"] and s.result.video == os.path.basename(video),
      f"result {s.result.frames} frames of {s.result.video}")
check(s.result.held == ref["frames_with_held_face"] and s.result.warnings == "",
      f"result: held {s.result.held} (native {ref['frames_with_held_face']}), warnings {s.result.warnings!r}")
message = operators.apply_analysis(bpy.context, type("Inputs", (), {"video": video})(), ref)[2]
check(f"{s.result.faces} faces, {s.result.held} held," in message, f"summary line: {message}")
print(f"{ref['frame_count']} frames, {n} processed, keys expected at frames {processed[0] + 1}..{processed[-1] + 1}")

frame = animate.avatar_frame(s)
want_frames = [float(i + 1) for i in processed]


def check_keys(obj, side, cells, interpolation):
    curves = common.location_curves(addon, obj)
    check(sorted(curves) == [0, 1, 2], f"{obj.name}: location curves {sorted(curves)}")
    want = [mapping.cell_to_world(int(cells[i]), frame, side) for i in processed]
    for axis, fc in curves.items():
        kps = fc.keyframe_points
        check(len(kps) == n, f"{obj.name}[{axis}]: {len(kps)} keys, {n} processed frames")
        frames = [k.co[0] for k in kps]
        check(frames == want_frames, f"{obj.name}[{axis}]: keys at {frames[:5]}..., want {want_frames[:5]}...")
        for k, p, f in zip(kps, want, want_frames):
            check(abs(k.co[1] - p[axis]) < TOL, f"{obj.name}[{axis}] frame {f}: key {k.co[1]}, want {p[axis]}")
            check(abs(fc.evaluate(f) - p[axis]) < TOL, f"{obj.name}[{axis}] frame {f}: evaluates {fc.evaluate(f)}")
            check(k.interpolation == interpolation, f"{obj.name}: interpolation {k.interpolation}")
    # And the object itself sits on the point at a keyed frame.
    f = int(want_frames[len(want_frames) // 2])
    scene.frame_set(f)
    p = want[len(want) // 2]
    check(max(abs(a - b) for a, b in zip(obj.location, p)) < TOL, f"{obj.name} at frame {f}: {tuple(obj.location)}, want {p}")


check(all(1 <= int(ref["right_cell"][i]) <= 168 and 1 <= int(ref["left_cell"][i]) <= 168 for i in processed),
      "cells outside 1..168 on processed frames")
check_keys(right, "R", ref["right_cell"], s.interpolation)
check_keys(left, "L", ref["left_cell"], s.interpolation)

# Scene timing from the video: 29.97 frames/s -> fps 30, fps_base 1.001; frames 1..frame_count.
r = scene.render
check(r.fps == round(ref["fps"]) and abs(r.fps / r.fps_base - ref["fps"]) < 1e-4,
      f"fps {r.fps}/{r.fps_base}, video {ref['fps']}")
if abs(ref["fps"] - 29.97) < 1e-3:
    check(r.fps == 30 and abs(r.fps_base - 1.001) < 1e-3, f"29.97 frames/s gave fps {r.fps} fps_base {r.fps_base}")
check((scene.frame_start, scene.frame_end) == (1, ref["frame_count"]), f"frame range {scene.frame_start}..{scene.frame_end}")

# Again, with another interpolation: the keys are replaced, not added.
actions = len(bpy.data.actions)
s.interpolation = 'LINEAR'
right.location = (9.0, 9.0, 9.0)
ret = bpy.ops.sasl.animate()
check(ret == {'FINISHED'}, f"second animate returned {ret}")
check(len(bpy.data.actions) == actions, f"second run made new actions: {[a.name for a in bpy.data.actions]}")
check_keys(right, "R", ref["right_cell"], 'LINEAR')
check_keys(left, "L", ref["left_cell"], 'LINEAR')
for obj in (right, left):
    curves = common.sub(addon, "core.keyframes").fcurve_collection(obj, create=False)
    check(len([fc for fc in curves if fc.data_path == "location"]) == 3, f"{obj.name}: duplicated curves")
check(common.sub(addon, "core.keyframes").key_count(right) == n, "key_count disagrees")

# With the Viterbi decoder (the panel's Temporal decoder): the keys sit on the decoder's cells, the
# result says what it changed.
check(s.decoder.decoder == "none", f"the decoder's default is {s.decoder.decoder}")
s.decoder.decoder = "viterbi"
s.decoder.prior_sigma = 1.5
ret = bpy.ops.sasl.animate()
check(ret == {'FINISHED'}, f"animate with the viterbi decoder returned {ret}")
dec = bridge.analyse(video, model, settings.param_values(s.params), s.preset, "cpu",
                     decoder={"decoder": "viterbi", "prior_sigma": "1.5"})
check(np.array_equal(dec["svm_right_cell"], ref["right_cell"]), "the decoded result lost the SVMs' own cells")
changes = sum(int(dec[f"{w}_cell"][i] != ref[f"{w}_cell"][i]) for i in processed for w in ("right", "left"))
check(changes > 0, "the viterbi decoder changed no cell of the test clip")
check(s.result.decoder == "viterbi" and s.result.decoded_changes == changes,
      f"result: decoder {s.result.decoder}, changes {s.result.decoded_changes}, want {changes}")
check_keys(right, "R", dec["right_cell"], 'LINEAR')
check_keys(left, "L", dec["left_cell"], 'LINEAR')
s.decoder.decoder = "none"
print(f"viterbi decoder: keys on its cells, {changes} of {2 * n} wrist cells changed")

# Confidence: a constant-key curve per wrist target on ["sasl_confidence"] with the probability of the
# keyed cell on each processed frame, markers on the frames where either wrist is below the panel's
# threshold, re-marked when the threshold changes; the user's own markers stay.
confidence = common.sub(addon, "core.confidence")
ret = bpy.ops.sasl.animate()
check(ret == {'FINISHED'}, f"animate (confidence) returned {ret}")
user_marker = scene.timeline_markers.new("my marker", frame=3)
conf = {}
for obj, w in ((right, "right"), (left, "left")):
    got = confidence.values(obj)
    want = {i + 1: float(ref[f"{w}_prob"][i][int(ref[f"{w}_cell"][i]) - 1]) for i in processed}
    check(sorted(got) == sorted(want), f"{obj.name}: confidence keys at {sorted(got)[:5]}..., want {sorted(want)[:5]}...")
    check(all(abs(got[f] - want[f]) < 1e-5 for f in want), f"{obj.name}: confidence values differ from the result's")
    check(all(0.0 <= v <= 1.0 for v in got.values()), f"{obj.name}: confidence outside 0..1")
    fc = next(fc for fc in common.sub(addon, "core.keyframes").fcurve_collection(obj) if fc.data_path == '["sasl_confidence"]')
    check(all(k.interpolation == 'CONSTANT' for k in fc.keyframe_points), f"{obj.name}: confidence keys not constant")
    conf[w] = want


def doubtful_frames(threshold):
    return sorted(f for f in conf["right"] if min(conf["right"][f], conf["left"][f]) < threshold)


def sasl_markers():
    return sorted(m.frame for m in scene.timeline_markers if m.name.startswith("SASL?"))


want = doubtful_frames(s.doubt_threshold)
check(0 < len(want) < n, f"the test clip has {len(want)} doubtful frames of {n} at {s.doubt_threshold}")
check(sasl_markers() == want and s.result.doubtful == len(want),
      f"markers at {sasl_markers()[:8]}... (result {s.result.doubtful}), want {want[:8]}... ({len(want)})")
s.doubt_threshold = 0.9
check(sasl_markers() == doubtful_frames(0.9) and s.result.doubtful == len(doubtful_frames(0.9)),
      "the markers did not follow the threshold")
scene.frame_set(doubtful_frames(0.9)[0] - 1)
check(bpy.ops.sasl.next_doubtful() == {'FINISHED'} and scene.frame_current == doubtful_frames(0.9)[0],
      f"next doubtful frame went to {scene.frame_current}, want {doubtful_frames(0.9)[0]}")
check(bpy.ops.sasl.next_doubtful(previous=True) == {'FINISHED'} and scene.frame_current == doubtful_frames(0.9)[-1],
      f"previous doubtful frame (wrapping) went to {scene.frame_current}, want {doubtful_frames(0.9)[-1]}")
s.doubt_threshold = 0.3
print(f"confidence: curves on both targets, {len(want)} doubtful frames marked of {n} at 0.3")

# Clear animation removes the keys, the confidence curves, the add-on's markers and the result box.
check(bpy.ops.sasl.clear_animation() == {'FINISHED'}, "clear_animation failed")
check(not common.location_curves(addon, right) and not common.location_curves(addon, left), "keys left after clear")
check(not confidence.values(right) and "sasl_confidence" not in right, "confidence left after clear")
check(not sasl_markers() and "my marker" in [m.name for m in scene.timeline_markers], "markers wrong after clear")
check(s.result.frames == 0, "the result box stays after clear")
check(bpy.ops.sasl.next_doubtful() == {'CANCELLED'}, "next doubtful frame with no analysis did not cancel")
print(f"ANIMATE OK: {n} keys per target, positions within {TOL}, re-run replaced them, fps {r.fps}/{r.fps_base:.6f}")
