"""Opens a .blend written by headless.py (without the add-on) and checks its wrist keys against the
CSV written beside it: one key per processed frame on IK_wrist.R and IK_wrist.L, at frame + 1.
Run: blender -b --factory-startup FILE.blend --python-exit-code 1 -P this.py -- FILE.csv"""
import csv
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402

rows = list(csv.DictReader(open(common.args()[0])))
processed = [int(r["frame"]) for r in rows if r["processed"] in ("1", "true", "True")]
check(processed, "the csv has no processed frames")
want = [float(f + 1) for f in processed]


def location_curves(obj):
    ad = obj.animation_data
    check(ad is not None and ad.action is not None, f"{obj.name}: no action")
    curves = ad.action.fcurves if hasattr(ad.action, "fcurves") else ad.action.layers[0].strips[0].channelbag(ad.action_slot).fcurves
    return sorted((fc for fc in curves if fc.data_path == "location"), key=lambda fc: fc.array_index)


counts = []
for name in ("IK_wrist.R", "IK_wrist.L"):
    obj = bpy.data.objects.get(name)
    check(obj is not None, f"{name} missing from {bpy.data.filepath}")
    curves = location_curves(obj)
    check([fc.array_index for fc in curves] == [0, 1, 2], f"{name}: location curves {[fc.array_index for fc in curves]}")
    for fc in curves:
        frames = [k.co[0] for k in fc.keyframe_points]
        check(frames == want, f"{name}[{fc.array_index}]: {len(frames)} keys, csv has {len(want)} processed frames")
    counts.append(len(curves[0].keyframe_points))
scene = bpy.context.scene
check((scene.frame_start, scene.frame_end) == (1, len(rows)), f"frame range {scene.frame_start}..{scene.frame_end}, {len(rows)} rows")
print(f"KEYS {counts[0]} {counts[1]} PROCESSED {len(processed)}")
