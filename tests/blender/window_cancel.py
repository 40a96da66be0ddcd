"""Esc in a real Blender window (not background mode): *Analyse and animate* started as a click
starts it, Esc pressed with xdotool at several moments (at once, while the model loads; early in
the analysis; later in it), and the scene compared before and after. Also what the camera view
shows once a run has finished with the video shown behind the avatar: the camera frame's pixels in a
screenshot, against the video frame and against the same view with the video hidden.

Run under a display with xdotool: blender --factory-startup -P this.py -- VIDEO OUT.json
Writes OUT.json ({"trials": [...], "camera_view": {...}, "errors": [...]}); the pytest side judges it.
Blender's own exit code is 1 after any Esc press (it remembers the key as a break request), so the
file, not the exit code, carries the result."""
import os
import sys
import time

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

video, out_path = common.args()[:2]
DELAYS = (0.0, 0.4, 2.0)  # s after the click: the model loading, early, later in the analysis
report = {"trials": [], "camera_view": None, "errors": []}
addon = None
esc_seen = []  # when the running operator received each Esc (the key's way through X is not ours)
bpy.context.preferences.view.show_splash = False


def window_area(kind='VIEW_3D'):
    win = bpy.context.window_manager.windows[0]
    return win, next(a for a in win.screen.areas if a.type == kind)


def press_esc():
    win, area = window_area()
    os.system(f"xdotool mousemove {area.x + area.width // 2} {win.height - area.y - area.height // 2} key Escape")


def invoke_animate():
    win, area = window_area()
    with bpy.context.temp_override(window=win, area=area):
        return bpy.ops.sasl.animate('INVOKE_DEFAULT')


def trial(delay):
    """A generator: each value it yields is the time to wait, in Blender's event loop, before the
    next step (the modal operator runs only while the loop does)."""
    scene, s = bpy.context.scene, bpy.context.scene.sasl
    before = common.scene_state(addon, scene)
    ret = invoke_animate()
    if delay:
        yield delay
    progress_at_esc = s.progress
    esc_seen.clear()
    press_esc()
    pressed = time.monotonic()
    while s.running and time.monotonic() - pressed < 60:
        yield 0.01
    ended = time.monotonic()
    changed = common.diff_states(before, common.scene_state(addon, scene))
    report["trials"].append({"delay_s": delay, "invoke": sorted(ret), "progress_at_esc": progress_at_esc,
                             "ended": not s.running, "esc_seen": bool(esc_seen),
                             "esc_returned": esc_seen[0][1] if esc_seen else None,
                             "running_after_esc": esc_seen[0][2] if esc_seen else None,
                             "esc_to_end_s": ended - esc_seen[0][0] if esc_seen else None,
                             "changed": sorted(changed)})
    yield 3.0  # the abandoned worker ends meanwhile


def camera_frame_rect():
    """The camera frame's pixel rectangle in the window (the 3D view looks through the camera)."""
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    win, area = window_area()
    region = next(r for r in area.regions if r.type == 'WINDOW')
    scene = bpy.context.scene
    cam = scene.camera
    corners = [cam.matrix_world @ v for v in cam.data.view_frame(scene=scene)]
    pts = [location_3d_to_region_2d(region, area.spaces[0].region_3d, c) for c in corners]
    xs, ys = [p.x for p in pts], [p.y for p in pts]
    # Window coordinates from the bottom left; a screenshot's rows from the top.
    x0, x1 = region.x + min(xs), region.x + max(xs)
    y0, y1 = region.y + min(ys), region.y + max(ys)
    return int(x0), int(win.height - y1), int(x1), int(win.height - y0)


def screenshot_pixels(path):
    win, area = window_area()
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screenshot(filepath=path)
    img = bpy.data.images.load(path)
    w, h = img.size
    px = list(img.pixels)
    bpy.data.images.remove(img)
    return w, h, px


def camera_view_check():
    scene, s = bpy.context.scene, bpy.context.scene.sasl
    bpy.ops.sasl.animate()  # the whole video, keyed: the view as a user sees it afterwards
    scene.frame_set(40)
    folder = os.path.dirname(os.path.abspath(out_path))
    shots = {}
    win, area = window_area()
    for shown in (True, False):
        scene.camera.data.show_background_images = shown
        area.tag_redraw()
        yield 2.0  # drawn, the clip's frame decoded
        w, h, px = screenshot_pixels(os.path.join(folder, f"camera_view_{'video' if shown else 'no_video'}.png"))
        shots[shown] = np.array(px, dtype=np.float32).reshape(h, w, 4)[::-1, :, :3]  # rows from the top
    scene.camera.data.show_background_images = True
    x0, y0, x1, y1 = camera_frame_rect()
    # The video's own frame 40 (the scene's frame 40 is video frame 40: the clip starts at frame 1).
    import cv2
    cap = cv2.VideoCapture(video)
    cap.set(cv2.CAP_PROP_POS_FRAMES, 39)
    ok, frame = cap.read()
    inset = 4  # keep clear of the camera frame's drawn border
    with_video = shots[True][y0 + inset:y1 - inset, x0 + inset:x1 - inset]
    without = shots[False][y0 + inset:y1 - inset, x0 + inset:x1 - inset]
    result = {"rect": [x0, y0, x1, y1], "window": [int(shots[True].shape[1]), int(shots[True].shape[0])],
              "mean_abs_difference": float(np.abs(with_video - without).mean())}
    if ok and with_video.size:
        ref = cv2.resize(frame, (with_video.shape[1], with_video.shape[0]), interpolation=cv2.INTER_AREA)
        ref = ref[:, :, ::-1].astype(np.float32) / 255.0  # BGR -> RGB, 0..1 like the screenshot
        # What the video adds to the view (zero where the avatar covers it) follows the video frame.
        added = (with_video - without).mean(axis=2).ravel()
        grey = ref.mean(axis=2).ravel()
        a, b = added - added.mean(), grey - grey.mean()
        d = float(np.sqrt((a * a).sum() * (b * b).sum()))
        result["corr_added_video"] = float((a * b).sum() / d) if d > 0 else 0.0
    report["camera_view"] = result


def steps():
    global addon
    addon = common.load_source_addon()
    for area in bpy.context.screen.areas:
        if area.type == 'VIEW_3D':
            area.spaces[0].show_region_ui = True
    win, area = window_area()
    with bpy.context.temp_override(window=win, area=area):
        assert bpy.ops.sasl.add_avatar() == {'FINISHED'}
    bpy.context.scene.sasl.video = video
    ops = common.sub(addon, "operators")
    modal = ops.JobModal.modal

    def timed_modal(self, context, event):
        ret = modal(self, context, event)
        if event.type == 'ESC':
            esc_seen.append((time.monotonic(), sorted(ret), bpy.context.scene.sasl.running))
        return ret
    ops.JobModal.modal = timed_modal
    yield 1.0
    for delay in DELAYS:
        yield from trial(delay)
    yield from camera_view_check()


common.run_in_window(steps(), report, out_path)
