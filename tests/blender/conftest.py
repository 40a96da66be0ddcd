"""The scripts here run inside Blender (`blender -b ... -P script.py`), started by
tests/python/test_blender.py; pytest must not collect them itself (they import bpy)."""
collect_ignore_glob = ["*.py"]
