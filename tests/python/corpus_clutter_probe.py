"""Run by test_corpus.py inside Blender: builds the scenes of render_sign.py (no rendering) and writes,
per video, the nearest point of its background objects and of the avatar's body towards the camera.
    blender -b --factory-startup -P corpus_clutter_probe.py -- OUT.json subject,sign,seed ..."""
import json
import os
import shutil
import sys
import tempfile

import bpy

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "corpus"))
sys.path.insert(0, os.path.join(ROOT, "avatar"))
import render_sign  # noqa: E402


def world_y_range(obj):
    ys = [(obj.matrix_world @ v.co).y for v in obj.data.vertices]
    return min(ys), max(ys)


argv = sys.argv[sys.argv.index("--") + 1:]
result = {}
for job in argv[1:]:
    subject, sign, seed = job.split(",")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    args = render_sign.parse_args(["--subject", subject, "--sign", sign, "--seed", seed, "--out", "unused"])
    workdir = tempfile.mkdtemp()
    try:
        scene = render_sign.build_scene(args, workdir)
    finally:
        shutil.rmtree(workdir)
    bpy.context.view_layer.update()
    clutter = [o for o in bpy.data.objects if o.name.startswith("Corpus_Clutter")]
    result[job] = {
        "clutter_front": [world_y_range(o)[0] for o in clutter],
        "body_back": world_y_range(scene.body)[1],
        "wall": scene.params["background"]["wall_distance"],
        "refitted": scene.params["background"]["objects_refitted"],
    }
with open(argv[0], "w") as fh:
    json.dump(result, fh)
