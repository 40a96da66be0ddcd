"""Each wrist's per-frame confidence where animators look: an F-curve on a custom property of each
wrist target (the Graph Editor shows it beside the location curves) and timeline markers on the
doubtful frames. No UI here; animate.py writes them with the keys, the panel's threshold re-marks."""
from . import keyframes

PROPERTY = "sasl_confidence"
DATA_PATH = f'["{PROPERTY}"]'
MARKER_PREFIX = "SASL?"   # markers the add-on owns; others are the user's and stay


def keyed_confidence(result, wrist, processed):
    """Per processed frame, the confidence of the keyed cell: the SVMs' probability of that cell
    where the result has per-cell probabilities (so a decoder's cell gets its own probability, not
    the SVMs' best one), else the result's confidence of the SVMs' own cell."""
    cells = result[f"{wrist}_cell"]
    prob = result.get(f"{wrist}_prob")
    if prob is not None and len(prob) == len(cells) and getattr(prob, "ndim", 2) == 2 and prob.shape[1] > 0:
        return [float(prob[i][int(cells[i]) - 1]) if 1 <= int(cells[i]) <= prob.shape[1] else 0.0 for i in processed]
    conf = result.get(f"{wrist}_conf")
    if conf is None:
        return [1.0] * len(processed)
    return [float(conf[i]) for i in processed]


def _ensure_property(obj):
    if PROPERTY not in obj:
        obj[PROPERTY] = 1.0
    ui = obj.id_properties_ui(PROPERTY)
    ui.update(min=0.0, max=1.0, soft_min=0.0, soft_max=1.0,
              description="SASL: how sure the classifier is of this wrist's cell on each analysed frame (0-1)")


def write(obj, frames, values):
    """Replaces obj's confidence curve with one constant key per frame (a value holds until the next
    analysed frame, as the pose does between keys)."""
    _ensure_property(obj)
    keyframes.write_scalar_keys(obj, DATA_PATH, frames, values, "CONSTANT")


def remove(obj):
    keyframes.remove_fcurves(obj, DATA_PATH)
    if PROPERTY in obj:
        del obj[PROPERTY]


def values(obj):
    """{frame: confidence} from obj's confidence curve (empty without one)."""
    curves = keyframes.fcurve_collection(obj, create=False)
    if curves is None:
        return {}
    for fc in curves:
        if fc.data_path == DATA_PATH:
            return {int(round(k.co[0])): float(k.co[1]) for k in fc.keyframe_points}
    return {}


def doubtful(right, left, threshold):
    """Sorted (frame, min confidence, 'R'/'L'/'RL') of the frames where either wrist is below threshold."""
    r, l = values(right), values(left)
    out = []
    for f in sorted(set(r) | set(l)):
        low = "".join(side for side, v in (("R", r.get(f, 1.0)), ("L", l.get(f, 1.0))) if v < threshold)
        if low:
            out.append((f, min(r.get(f, 1.0), l.get(f, 1.0)), low))
    return out


def clear_markers(scene):
    for m in [m for m in scene.timeline_markers if m.name.startswith(MARKER_PREFIX)]:
        scene.timeline_markers.remove(m)


def mark(scene, right, left, threshold):
    """Replaces the add-on's markers with one per doubtful frame ('SASL? R', 'SASL? L' or 'SASL? RL').
    Returns how many."""
    clear_markers(scene)
    found = doubtful(right, left, threshold)
    for f, _, sides in found:
        scene.timeline_markers.new(f"{MARKER_PREFIX} {sides}", frame=f)
    return len(found)


def remark_scene(scene):
    """The panel's threshold changed: markers again from the curves already there."""
    s = scene.sasl
    right, left = s.target_right, s.target_left
    if right is None or left is None:
        return 0
    if not values(right) and not values(left):
        clear_markers(scene)
        return 0
    return mark(scene, right, left, s.doubt_threshold)

