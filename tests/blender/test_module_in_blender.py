"""Runs inside `blender -b --factory-startup --python-exit-code 1 -P this.py -- BUILD_PYTHON_DIR CLIP`:
the native module imports in Blender's own Python and analyses a clip."""
import sys

import bpy  # noqa: F401 (proves we are inside Blender)

argv = sys.argv[sys.argv.index("--") + 1:]
sys.path.insert(0, argv[0])
import sasl  # noqa: E402

r = sasl.analyse(argv[1])
processed = int(r["processed"].sum())
print(f"BLENDER {bpy.app.version_string} python {sys.version.split()[0]}: sasl {sasl.__version__}, "
      f"{r['frame_count']} frames, faces {int(r['face_found'].sum())}, processed {processed}")
assert r["frame_count"] > 0 and r["face_found"].sum() > 0 and processed > 0
