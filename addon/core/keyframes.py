"""Bulk keyframe writing (keyframe_points.add + foreach_set), for legacy actions (Blender < 4.4)
and layered, slotted actions (4.4+, where Action.fcurves is gone from 5.0)."""
import bpy

INTERPOLATIONS = [("CONSTANT", "Constant", "Hold each cell until the next processed frame"),
                  ("LINEAR", "Linear", "Straight lines between processed frames"),
                  ("BEZIER", "Bezier", "Smooth curves between processed frames (Blender's default)")]


def _layered():
    return bpy.app.version >= (4, 4, 0) and hasattr(bpy.types.Action, "slots")


def _channelbag(action, obj):
    """The f-curve container of a 4.4+ action for this object (slot, layer and strip made as needed)."""
    ad = obj.animation_data
    slot = ad.action_slot
    if slot is None:
        slot = action.slots.new(id_type='OBJECT', name=obj.name)
        ad.action_slot = slot
    if not action.layers:
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        layer.strips.new(type='KEYFRAME')
    return layer.strips[0].channelbag(slot, ensure=True)


def fcurve_collection(obj, create=True):
    """The collection holding obj's f-curves (action.fcurves or its channelbag's), or None."""
    ad = obj.animation_data
    if ad is None:
        if not create:
            return None
        ad = obj.animation_data_create()
    if ad.action is None:
        if not create:
            return None
        ad.action = bpy.data.actions.new(obj.name + "Action")
    if _layered():
        return _channelbag(ad.action, obj)
    return ad.action.fcurves


def remove_fcurves(obj, data_path):
    curves = fcurve_collection(obj, create=False)
    if curves is None:
        return
    for fc in [fc for fc in curves if fc.data_path == data_path]:
        curves.remove(fc)


def write_vector_keys(obj, data_path, frames, vectors, interpolation="BEZIER"):
    """Replaces obj's keys on data_path (a 3-vector property) with one key per frame."""
    remove_fcurves(obj, data_path)
    curves = fcurve_collection(obj)
    n = len(frames)
    for axis in range(3):
        fc = curves.new(data_path, index=axis, action_group="SASL")
        if n == 0:
            continue
        fc.keyframe_points.add(n)
        co = [0.0] * (2 * n)
        co[0::2] = [float(f) for f in frames]
        co[1::2] = [float(v[axis]) for v in vectors]
        fc.keyframe_points.foreach_set("co", co)
        for kp in fc.keyframe_points:  # enum properties have no foreach_set in 3.x
            kp.interpolation = interpolation
        fc.update()


def write_scalar_keys(obj, data_path, frames, values, interpolation="CONSTANT"):
    """Replaces obj's keys on data_path (a single float property) with one key per frame."""
    remove_fcurves(obj, data_path)
    curves = fcurve_collection(obj)
    fc = curves.new(data_path, action_group="SASL")
    n = len(frames)
    if n:
        fc.keyframe_points.add(n)
        co = [0.0] * (2 * n)
        co[0::2] = [float(f) for f in frames]
        co[1::2] = [float(v) for v in values]
        fc.keyframe_points.foreach_set("co", co)
        for kp in fc.keyframe_points:
            kp.interpolation = interpolation
    fc.update()


def key_count(obj, data_path="location"):
    curves = fcurve_collection(obj, create=False)
    if curves is None:
        return 0
    counts = [len(fc.keyframe_points) for fc in curves if fc.data_path == data_path]
    return max(counts) if counts else 0
