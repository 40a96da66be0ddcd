"""Stage images of one frame as Blender images, with the wrist grid and predicted cells drawn, and
their refresh after a parameter or frame change (Live preview)."""
import os

import bpy
import numpy as np

from .. import bridge
from ..settings import param_values, resolve_backend, resolve_model, resolve_path
from .mapping import COLS, ORIGIN_LEFT, ORIGIN_UP, ROWS

STAGES = [("face", "1 face"), ("skin", "2 skin"), ("motion", "3 motion"), ("moving_skin", "4 moving skin"),
          ("cleaned", "5 cleaned"), ("features", "6 features 40x30")]
PREFIX = "SASL "


def draw_grid(rgb, face_box, right_cell=0, left_cell=0):
    """Grid lines around the face and the predicted cells filled (right red, left blue), in place."""
    x, y, w, h = face_box
    if w <= 0:
        return rgb
    s = w / 2
    x0, y0 = x + w / 2 - ORIGIN_LEFT * s, y + h / 2 - ORIGIN_UP * s
    H, W = rgb.shape[:2]

    def fill(cell, colour):
        if cell <= 0:
            return
        c, r = (cell - 1) % COLS, (cell - 1) // COLS
        xa, ya = int(round(x0 + c * s)), int(round(y0 + r * s))
        xb, yb = int(round(xa + s)), int(round(ya + s))
        xa, ya, xb, yb = max(xa, 0), max(ya, 0), min(xb, W), min(yb, H)
        if xa < xb and ya < yb:
            rgb[ya:yb, xa:xb] = (0.5 * rgb[ya:yb, xa:xb] + 0.5 * np.array(colour)).astype(rgb.dtype)

    fill(right_cell, (0, 0, 255))  # BGR: red
    fill(left_cell, (255, 0, 0))   # blue
    for c in range(COLS + 1):
        xi = int(round(x0 + c * s))
        if 0 <= xi < W:
            rgb[max(int(y0), 0):min(int(y0 + ROWS * s), H), xi] = (255, 255, 0)
    for r in range(ROWS + 1):
        yi = int(round(y0 + r * s))
        if 0 <= yi < H:
            rgb[yi, max(int(x0), 0):min(int(x0 + COLS * s), W)] = (255, 255, 0)
    return rgb


def to_blender_image(name, array):
    """An 8-bit grey or BGR array as a Blender image (RGBA floats, rows bottom-up)."""
    if array.ndim == 2:
        rgb = np.repeat(array[:, :, None], 3, axis=2)
    else:
        rgb = array[:, :, ::-1]  # BGR -> RGB
    h, w = rgb.shape[:2]
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[:, :, :3] = rgb.astype(np.float32) / 255.0
    img = bpy.data.images.get(name)
    if img is None or tuple(img.size) != (w, h):
        if img is not None:
            bpy.data.images.remove(img)
        img = bpy.data.images.new(name, w, h, alpha=False)
    img.pixels.foreach_set(rgba[::-1].ravel())
    img.update()
    if img.preview is not None:  # the panel's thumbnail is a cached preview: make it follow
        img.preview.reload()
    return img


def show_stages(stages):
    """Creates or refreshes one image per stage; returns them in stage order."""
    face = stages["face"].copy()
    draw_grid(face, stages["face_box"], stages["right_cell"], stages["left_cell"])
    images = []
    for key, label in STAGES:
        arr = face if key == "face" else stages[key]
        if arr is None or arr.size == 0:
            continue
        images.append(to_blender_image(PREFIX + label, arr))
    return images


def remove_images():
    for img in [i for i in bpy.data.images if i.name.startswith(PREFIX)]:
        bpy.data.images.remove(img)


def explain(stages, params, frame):
    """Why the previewed frame was or was not processed, in a sentence the panel keeps showing.
    params: the panel's parameter values (text); frame: the video frame (0-based)."""
    if stages["processed"]:
        return f"Processed: right cell {stages['right_cell']}, left cell {stages['left_cell']}."
    box = stages.get("face_box") or (0, 0, 0, 0)
    if box[2] <= 0:
        return "Not processed: no face found yet (the grid and the skin colour come from the face)."
    span = int(params.get("diff_span", "1")) if params.get("motion", "diff") == "diff" else 0
    if span and frame < span:
        return (f"Not processed here: frame {frame + 1} has no frame {span} back to compare with. The analysis "
                f"compares it with the frame {span} later instead (lead-in)." if params.get("lead_in") == "true"
                else f"Not processed: frame {frame + 1} has no frame {span} back to compare with.")
    return (f"Not processed: {stages['moving_pixels']} moving pixels, too few for the motion gate "
            f"(min_motion_pixels); the avatar holds the last processed frame's pose.")


def run_preview(context, operator=None):
    """The current frame's stage images for the scene's settings: (images, stages). operator, where
    given, is told when the chosen backend cannot run here."""
    s = context.scene.sasl
    video = resolve_path(s.video, "video")
    model = resolve_model(context, s)
    frame = max(0, context.scene.frame_current - context.scene.frame_start)
    params = param_values(s.params)
    stages = bridge.stage_images(video, frame, params, s.preset, model if os.path.isfile(model) else "",
                                 resolve_backend(operator, s))
    s.preview_note = explain(stages, params, frame)
    return show_stages(stages), stages


_preview_pending = False


def schedule_live_preview():
    """Debounced refresh after a parameter change (each slider step would otherwise re-run it)."""
    global _preview_pending
    ctx = bpy.context
    scene = getattr(ctx, "scene", None)
    if scene is None or not hasattr(scene, "sasl") or not scene.sasl.live_preview or _preview_pending:
        return
    _preview_pending = True

    def refresh():
        global _preview_pending
        _preview_pending = False
        try:
            run_preview(bpy.context)
        except bridge.NativeError as e:
            print("sasl preview:", e)
        return None

    bpy.app.timers.register(refresh, first_interval=0.3)
