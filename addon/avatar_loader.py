"""Our avatar's builder: shipped inside the add-on zip as avatar_builder.py, or read from the
source tree's avatar/build_avatar.py during development."""
import importlib.util
import os

import bpy
from mathutils import Vector

from . import bridge


def _load():
    try:
        from . import avatar_builder  # the installed zip
        return avatar_builder
    except ImportError:
        path = os.path.join(bridge.SOURCE_ROOT, "avatar", "build_avatar.py")
        spec = importlib.util.spec_from_file_location("sasl_avatar_builder", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module


def build_avatar(scene=None):
    return _load().build_avatar(scene)


# The armature's recorded world positions (avatar/README.md), moved with the avatar.
_RECORDED_POINTS = ("sasl_face_centre", "sasl_shoulder_R", "sasl_shoulder_L", "sasl_wrist_rest_R", "sasl_wrist_rest_L")


def _x_range(objects):
    xs = [(o.matrix_world @ Vector(c)).x for o in objects for c in o.bound_box]
    return (min(xs), max(xs)) if xs else None


def place_clear_of_scene(scene, info, margin=0.5):
    """Moves the freshly built avatar (its whole collection: rig, targets, camera, lights, backdrop)
    along +X until it stands clear of the scene's other visible meshes (the default cube stands where
    the avatar is built, and hides all of it but the head). Nothing of the user's moves. Returns the
    shift in metres (0: already clear)."""
    arm = info["armature"]
    ours = set(arm.users_collection[0].all_objects)
    others = [o for o in scene.objects if o.type == 'MESH' and o not in ours and o.visible_get()]
    mine = [o for o in ours if o.type == 'MESH']
    a, b = _x_range(others), _x_range(mine)
    if a is None or b is None or b[0] >= a[1] + margin or b[1] <= a[0] - margin:
        return 0.0
    shift = Vector((a[1] + margin - b[0], 0.0, 0.0))
    for obj in ours:
        if obj.parent is None:
            obj.location += shift
    for key in _RECORDED_POINTS:
        if key in arm:
            arm[key] = list(Vector(arm[key]) + shift)
    bpy.context.view_layer.update()
    return shift.x
