"""Calibrating to one signer through the operators, end to end: analyse, next frame to correct, move
the wrist targets onto the hands (the clip's labels play the user), accept, undo an accept, save and
reopen the .blend, train the signer model and animate again with it.
Run: blender -b --factory-startup --python-exit-code 1 -P this.py -- VIDEO LABELS TMPDIR"""
import csv
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402

video, labels_csv, tmp = (os.path.abspath(a) for a in common.args()[:3])
addon = common.load_source_addon()
bridge = common.sub(addon, "bridge")
animate = common.sub(addon, "core.animate")
mapping = common.sub(addon, "core.mapping")
confidence = common.sub(addon, "core.confidence")
settings = common.sub(addon, "settings")

scene = bpy.context.scene
s = scene.sasl
right, left = common.setup_targets(addon, scene)
s.video = video
blend = os.path.join(tmp, "calib.blend")



def refused(op, words, **kw):
    """The operator reports an error (a RuntimeError from Python) naming `words`, and changes nothing."""
    try:
        ret = op(**kw)
    except RuntimeError as e:
        check(words in str(e), f"{op.idname()}: message {e}, want one naming '{words}'")
        return
    check(False, f"{op.idname()} returned {ret} instead of refusing")


# Errors before there is anything to correct.
refused(bpy.ops.sasl.accept_frame, "analyse the video first")
refused(bpy.ops.sasl.next_correction, "analyse the video first")

check(bpy.ops.sasl.animate() == {'FINISHED'}, "animate failed")
model = bridge.default_model_path()
base = bridge.native().analyse(video, bridge.load_model(model), params=settings.param_values(s.params))
n = int(base["frame_count"])
processed = np.flatnonzero(base["processed"])
frame = animate.avatar_frame(s)

truth = {}
for row in csv.DictReader(open(labels_csv)):
    f = int(row["frame"])
    box = tuple(float(v) for v in base["faces_used"][f])
    truth[f] = tuple(int(bridge.native().pixel_to_cell(float(row[f"{w}_x"]), float(row[f"{w}_y"]), box))
                     for w in ("right", "left"))


def keyed_cells(obj, side):
    """{Blender frame: cell} of obj's location keys."""
    curves = {fc.array_index: fc for fc in common.sub(addon, "core.keyframes").fcurve_collection(obj)
              if fc.data_path == "location"}
    out = {}
    for i, k in enumerate(curves[0].keyframe_points):
        p = (k.co[1], curves[1].keyframe_points[i].co[1], curves[2].keyframe_points[i].co[1])
        out[int(k.co[0])] = mapping.world_to_cell(p, frame)
    return out


before = {"R": keyed_cells(right, "R"), "L": keyed_cells(left, "L")}

# The user: next frame, targets onto the hands, accept; three times.
picked = []
for _ in range(3):
    check(bpy.ops.sasl.next_correction() == {'FINISHED'}, "next frame to correct failed")
    f = scene.frame_current
    check(1 <= f <= n and base["processed"][f - 1] and f not in picked, f"next frame {f}: not a new analysed frame")
    rc, lc = truth[f - 1]
    right.location = mapping.cell_to_world(rc, frame)
    left.location = mapping.cell_to_world(lc, frame)
    bpy.context.view_layer.update()
    bpy.ops.ed.undo_push(message="moved the targets")
    check(bpy.ops.sasl.accept_frame('EXEC_DEFAULT', True) == {'FINISHED'}, f"accept at {f} failed")
    c = s.corrections[s.corrections_index]
    check((c.frame, c.right_cell, c.left_cell) == (f, rc, lc),
          f"correction at {f}: {(c.frame, c.right_cell, c.left_cell)}, want {(f, rc, lc)}")
    picked.append(f)
check(sorted(c.frame for c in s.corrections) == sorted(picked), "corrections not listed in frame order")
print(f"corrected frames {picked}")

# Ctrl-Z undoes the last accept; redo brings it back.
check(bpy.ops.ed.undo() == {'FINISHED'}, "undo failed")
s = bpy.context.scene.sasl
check(len(s.corrections) == 2 and picked[-1] not in [c.frame for c in s.corrections], "undo did not remove the accept")
check(bpy.ops.ed.redo() == {'FINISHED'}, "redo failed")
s = bpy.context.scene.sasl
check(len(s.corrections) == 3, "redo did not bring the accept back")
scene = bpy.context.scene
right, left = s.target_right, s.target_left

# Refused: a frame the video does not have, a target outside the grid, training an unsaved file.
scene.frame_set(n + 10)
refused(bpy.ops.sasl.accept_frame, "not a frame of the analysed video")
scene.frame_set(picked[0])
right.location = (50.0, 0.0, 0.0)
bpy.context.view_layer.update()
refused(bpy.ops.sasl.accept_frame, "outside the grid")
check(len(s.corrections) == 3, "a refused accept changed the corrections")
refused(bpy.ops.sasl.train_signer, "save the .blend file first")

# Saved and reopened: the corrections are still there.
bpy.ops.wm.save_as_mainfile(filepath=blend)
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
s = scene.sasl
right, left = s.target_right, s.target_left
check([(c.frame, c.right_cell, c.left_cell) for c in s.corrections] ==
      sorted((f, *truth[f - 1]) for f in picked), "corrections lost on saving and reopening")

# Train: the signer model beside the .blend, the scene's model, the keys on its cells.
check(bpy.ops.sasl.train_signer() == {'FINISHED'}, "train signer model failed")
out = os.path.join(tmp, f"calib_{os.path.splitext(os.path.basename(video))[0]}.saslmodel")
check(os.path.isfile(out), f"no signer model at {out}")
check(os.path.samefile(bpy.path.abspath(s.model), out), f"the scene's model is {s.model}, not {out}")
signer_model = bridge.native().Model.load(out)
check(signer_model.signer_exemplars == 3, f"{signer_model.signer_exemplars} exemplars, want 3")
again = bridge.native().analyse(video, signer_model, params=settings.param_values(s.params))
after = {"R": keyed_cells(right, "R"), "L": keyed_cells(left, "L")}
for side, w in (("R", "right"), ("L", "left")):
    want = {int(i) + 1: int(again[f"{w}_cell"][i]) for i in np.flatnonzero(again["processed"])}
    check(after[side] == want, f"{side}: keys are not the signer model's cells")
    for f in picked:
        check(after[side][f] == truth[f - 1][0 if side == "R" else 1], f"{side} at corrected frame {f}: "
              f"{after[side][f]}, corrected {truth[f - 1]}")
changed = sorted(f for side in after for f in after[side] if after[side][f] != before[side].get(f))
unchanged = sum(1 for side in after for f in after[side] if after[side][f] == before[side].get(f))
check(changed and unchanged, f"changed {len(changed)} wrist keys, unchanged {unchanged}")
check(len(confidence.values(right)) == len(after["R"]), "the confidence curve does not follow the new keys")
print(f"CALIBRATE OK: {len(picked)} corrected frames, signer model {os.path.basename(out)}, "
      f"{len(changed)} wrist keys changed, {unchanged} kept")
