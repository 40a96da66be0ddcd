"""Calibrating the model to one signer in the scene: corrected frames (the wrist targets moved onto
the signer's hands over the video, then accepted) stored in the scene, and the signer model built
from them. No UI here; the Calibrate panel's operators call this and report its errors."""
import os

import bpy
import numpy as np

from .. import bridge
from . import calibrate, confidence
from .animate import avatar_frame, targets
from .mapping import world_to_cell


class CalibrationError(Exception):
    """Something the user must fix (shown in Blender's UI)."""


def _world_location(obj):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return tuple(obj.evaluated_get(depsgraph).matrix_world.translation)


def video_frames(settings):
    if not settings.result.frames:
        raise CalibrationError("analyse the video first (Analyse and animate): corrections belong to its frames")
    return settings.result.frames


def target_cells(settings):
    """((right cell, left cell), (right position, left position)) of the wrist targets as they stand."""
    right, left = targets(settings)
    frame = avatar_frame(settings)
    out, where = [], []
    for side, obj in (("right", right), ("left", left)):
        p = _world_location(obj)
        cell = world_to_cell(p, frame)
        if cell is None:
            raise CalibrationError(f"the {side} wrist target '{obj.name}' is outside the grid: move it onto the "
                                   f"signer's {side} hand over the video")
        out.append(cell)
        where.append(p)
    return tuple(out), tuple(where)


def find(settings, frame):
    return next((i for i, c in enumerate(settings.corrections) if c.frame == frame), None)


def accept(settings, frame):
    """Stores the targets' cells at this Blender frame (replacing an earlier correction of it).
    Returns (the correction, whether it replaced one)."""
    n = video_frames(settings)
    if not 1 <= frame <= n:
        raise CalibrationError(f"frame {frame} is not a frame of the analysed video (1 to {n})")
    (rc, lc), (rp, lp) = target_cells(settings)
    i = find(settings, frame)
    c = settings.corrections[i] if i is not None else settings.corrections.add()
    c.frame, c.right_cell, c.left_cell, c.right, c.left = frame, rc, lc, rp, lp
    items = sorted(((x.frame, x.right_cell, x.left_cell, tuple(x.right), tuple(x.left)) for x in settings.corrections))
    for x, (f, r, l, a, b) in zip(settings.corrections, items):  # kept in frame order for the list
        x.frame, x.right_cell, x.left_cell, x.right, x.left = f, r, l, a, b
    settings.corrections_index = find(settings, frame)
    return settings.corrections[settings.corrections_index], i is not None


def remove(settings, index):
    if not 0 <= index < len(settings.corrections):
        raise CalibrationError("no correction selected")
    settings.corrections.remove(index)
    settings.corrections_index = min(index, len(settings.corrections) - 1)


def next_frame(settings):
    """The frame the add-on suggests correcting next (calibrate.next_frame over the analysed frames'
    confidences), or None."""
    right, left = targets(settings)
    r, l = confidence.values(right), confidence.values(left)
    conf = {f: min(r.get(f, 1.0), l.get(f, 1.0)) for f in set(r) | set(l)}
    if not conf:
        raise CalibrationError("analyse the video first (Analyse and animate): the suggestion uses its confidences")
    return calibrate.next_frame(conf, [c.frame for c in settings.corrections])


def model_path(video):
    """Where the signer model goes: beside the .blend, <blend name>_<video name>.saslmodel."""
    if not bpy.data.filepath:
        raise CalibrationError("save the .blend file first: the signer model is written beside it")
    blend = bpy.path.abspath("//")
    stem = os.path.splitext(os.path.basename(bpy.data.filepath))[0]
    return os.path.join(blend, f"{stem}_{os.path.splitext(os.path.basename(video))[0]}.saslmodel")


def corrections_of(settings):
    """(frames as video frame indices, right cells, left cells) of the scene's corrections."""
    if not settings.corrections:
        raise CalibrationError("no corrected frames: move the wrist targets onto the hands and Accept frame first")
    n = video_frames(settings)
    frames, rc, lc = [], [], []
    for c in settings.corrections:
        if not 1 <= c.frame <= n:
            raise CalibrationError(f"the correction at frame {c.frame} is not a frame of the analysed video (1 to {n})")
        frames.append(c.frame - 1)
        rc.append(c.right_cell)
        lc.append(c.left_cell)
    return frames, rc, lc


def build(base_path, video, corrections, out_path, backend="cpu", progress=None):
    """Worker-thread part: the corrected frames' features from one extraction with the base model's
    settings, then the signer model saved to out_path. Returns (out_path, used, skipped frames)."""
    frames, rc, lc = corrections
    model = bridge.load_model(base_path)
    params = {k: v for k, v in model.params.items() if k != "preset"}
    r = bridge.frame_features(video, base_path, params, model.preset, backend, progress)
    feats, right, left, skipped = [], [], [], []
    for f, a, b in zip(frames, rc, lc):
        if f >= len(r["features"]) or r["features"][f] is None:
            skipped.append(f + 1)  # too little motion there: no features to learn from
            continue
        feats.append(np.asarray(r["features"][f], np.float32).ravel() / 255.0)
        right.append(a)
        left.append(b)
    if not feats:
        raise CalibrationError("none of the corrected frames was processed (too little motion on each): "
                               "correct frames where the signer moves")
    if progress is not None and progress(len(r["features"]), len(r["features"])) is False:
        raise bridge.Cancelled()  # cancelled after the last frame: nothing is written
    info = (f"signer model: {os.path.basename(base_path)} calibrated on {len(feats)} corrected frames of "
            f"{os.path.basename(video)}")
    bridge.calibrated_model(base_path, np.stack(feats), np.asarray(right, np.int32), np.asarray(left, np.int32),
                            out_path, info)
    return out_path, len(feats), skipped
