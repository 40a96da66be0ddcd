"""Go live in a real Blender window (not background mode: its timer needs the event loop), the
viewport drawing the avatar in its camera view with the sidebar's Live panel open:

1. a video file played live with every frame analysed (realtime off) and Record on: the take's
   keys against the offline analysis of the same frames (the lead-in off, as live);
2. the same file at its own frame rate: frames/s and the latency from capture to the targets' move;
3. a take still running when Blender quits (the last step): the take ends and Blender exits.

Run under a display: blender --factory-startup -P this.py -- VIDEO OUT.json
Writes OUT.json before the quit; the pytest side judges it and Blender's exit."""
import os
import sys
import time

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

video, out_path = common.args()[:2]
bpy.context.preferences.view.show_splash = False
report = {"takes": [], "errors": []}
addon = None


def window_area():
    win = bpy.context.window_manager.windows[0]
    return win, next(a for a in win.screen.areas if a.type == 'VIEW_3D')


def go_live(realtime):
    win, area = window_area()
    with bpy.context.temp_override(window=win, area=area):
        return bpy.ops.sasl.go_live('INVOKE_DEFAULT', realtime=realtime)


def take(realtime, record):
    s = bpy.context.scene.sasl
    s.live_source, s.live_record = video, record
    ret = go_live(realtime)
    live = common.sub(addon, "core.live")
    started = time.monotonic()
    while live.live_take(bpy.context.scene) is not None and time.monotonic() - started < 120:
        yield 0.05
    report["takes"][-1].update(invoke=sorted(ret), realtime=realtime, seconds=time.monotonic() - started)


def offline_cells():
    bridge = common.sub(addon, "bridge")
    settings = common.sub(addon, "settings")
    s = bpy.context.scene.sasl
    params = dict(settings.param_values(s.params), lead_in="false")
    r = bridge.analyse(video, settings.resolve_model(bpy.context, s), params, s.preset)
    return r


def compare_keys(r):
    """The recorded keys against the offline cells, frame by frame."""
    live = common.sub(addon, "core.live")
    anim = common.sub(addon, "core.animate")
    s = bpy.context.scene.sasl
    frame = anim.avatar_frame(s)
    keyed, equal = 0, 0
    curves = {side: common.location_curves(addon, obj) for side, obj in (("R", s.target_right), ("L", s.target_left))}
    keys = {side: {int(k.co[0]): k.co[1] for k in c[0].keyframe_points} for side, c in curves.items()}
    for f in range(r["frame_count"]):
        if not r["processed"][f]:
            continue
        for side, cell in (("R", int(r["right_cell"][f])), ("L", int(r["left_cell"][f]))):
            want = live.cell_to_world(cell, frame, side)[0]
            got = keys[side].get(f + 1)
            keyed += got is not None
            equal += got is not None and abs(got - want) < 1e-5
    return {"offline_processed": int(sum(bool(p) for p in r["processed"])), "keys_right": len(keys["R"]),
            "keys_left": len(keys["L"]), "keyed_checked": keyed, "equal": equal}


def steps():
    global addon
    addon = common.load_source_addon()
    win, area = window_area()
    area.spaces[0].show_region_ui = True
    with bpy.context.temp_override(window=win, area=area):
        assert bpy.ops.sasl.add_avatar() == {'FINISHED'}
    panels = common.sub(addon, "panels")
    bpy.utils.unregister_class(panels.SASL_PT_live)  # open, as after a click on its header
    panels.SASL_PT_live.bl_options = set()
    bpy.utils.register_class(panels.SASL_PT_live)
    live = common.sub(addon, "core.live")
    finish = live.LiveTake.finish

    def recorded_finish(self):
        stats, keyed = finish(self)
        report["takes"].append({"stats": stats, "keyed": keyed, "latencies_ms": [1e3 * x for x in self.latencies],
                                "rows": len(self.rows)})
        return stats, keyed
    live.LiveTake.finish = recorded_finish
    yield 1.0
    yield from take(realtime=False, record=True)
    report["takes"][-1]["compare"] = compare_keys(offline_cells())
    yield from take(realtime=True, record=True)
    report["takes"][-1]["compare"] = compare_keys(offline_cells())
    # 3: a take left running when Blender quits.
    bpy.context.scene.sasl.live_source = video
    report["quit_take_invoke"] = sorted(go_live(True))
    yield 1.0


common.run_in_window(steps(), report, out_path,
                     before_quit=lambda: print("window_live: quitting with a take running", flush=True))
