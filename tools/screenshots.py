"""Screenshots of the add-on in a real Blender window (run under a display, e.g. Xvfb; see
tools/make_screenshots.sh): the default layout and sidebar width, the add-on loaded from the source
tree, the bundled avatar analysing the bundled demo clip.

    blender --factory-startup -P tools/screenshots.py -- OUT_DIR

Writes OUT_DIR/calibrate_panel.png (3D viewport with the SASL sidebar: the Confidence and Calibrate
panels open, two corrected frames listed, the doubtful-frame markers on the timeline) and
OUT_DIR/confidence_graph.png (the Graph Editor showing the right wrist target's sasl_confidence
curve). With "cancel": cancel_running.png (a run in progress on the demo clip played 20 times over:
the progress bar and "Esc cancels") and cancel_done.png (2 s after Esc: the scene as it was). With
the argument "panels" after OUT_DIR: OUT_DIR/panels.png (the other panels open). With
"start": the getting-started pictures, from a fresh scene: start_1_panel.png (the SASL tab before
anything), start_2_avatar.png (after Add SASL avatar: its camera view), start_3_animated.png (after
Analyse and animate: the video behind the avatar, the result), start_4_preview.png (the Preview
panel's stage images of frame 30). Panels that start closed are opened as a click on their header
would."""
import os
import shutil
import sys
import tempfile

import bpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.abspath(sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else "docs/images")
VIDEO = os.path.join(ROOT, "examples", "demo_signer.mp4")
SHOTS = [a for a in (sys.argv[sys.argv.index("--") + 2:] if "--" in sys.argv else []) if a] or ["calibrate"]
OPEN = {"calibrate": ("SASL_PT_confidence", "SASL_PT_calibrate"),
        "panels": ("SASL_PT_rig", "SASL_PT_preview", "SASL_PT_decoder", "SASL_PT_params", "SASL_PT_params_face"),
        "start": ("SASL_PT_preview",), "thumbs": ("SASL_PT_preview",), "prefs": (), "cancel": (),
        "live": ("SASL_PT_live",)}[SHOTS[0]]

bpy.context.preferences.view.show_splash = False
if SHOTS[0] != "prefs":  # "prefs" installs the zip instead, as a user does
    sys.path.insert(0, ROOT)
    import addon  # noqa: E402

    addon.register()
    panels = sys.modules["addon.panels"]
    for name in OPEN:  # as after a click on the header: the same panel, open
        cls = getattr(panels, name, None) or next(c for c in panels.classes if c.__name__ == name)
        bpy.utils.unregister_class(cls)
        cls.bl_options = set()
        bpy.utils.register_class(cls)


def use_saved_clip(loops=1):
    """A saved file beside a copy of the demo clip (played `loops` times): the panel shows the path as
    a user's would be, "//clip"."""
    folder = tempfile.mkdtemp(prefix="sasl_screenshots_")
    name = os.path.basename(VIDEO) if loops == 1 else f"demo_signer_x{loops}.mp4"
    if loops == 1:
        shutil.copy(VIDEO, folder)
    else:
        os.system(f"ffmpeg -v error -y -stream_loop {loops - 1} -i '{VIDEO}' -c copy '{os.path.join(folder, name)}'")
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(folder, "signer.blend"))
    bpy.context.scene.sasl.video = "//" + name


def setup():
    assert bpy.ops.sasl.add_avatar() == {'FINISHED'}
    use_saved_clip()
    assert bpy.ops.sasl.animate() == {'FINISHED'}
    for _ in range(2):  # two frames accepted as the targets stand
        bpy.ops.sasl.next_correction()
        bpy.ops.sasl.accept_frame()
    bpy.ops.sasl.next_doubtful()
    for area in bpy.context.screen.areas:  # the 3D view stays as Add SASL avatar leaves it: its camera
        region = next(r for r in area.regions if r.type == 'WINDOW')
        if area.type == 'VIEW_3D':
            area.spaces[0].show_region_ui = True
        if area.type == 'DOPESHEET_EDITOR':  # the timeline: the video's frames
            with bpy.context.temp_override(area=area, region=region):
                bpy.ops.action.view_all()


def shot(name):
    path = os.path.join(OUT, name)
    win = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=win, area=win.screen.areas[0]):
        bpy.ops.screen.screenshot(filepath=path)
    print(f"screenshots: wrote {path}")


def sidebar_tab():
    """The sidebar opens on its Item tab: click the SASL tab, as a person would."""
    area = next(a for a in bpy.context.screen.areas if a.type == 'VIEW_3D')
    ui = next(r for r in area.regions if r.type == 'UI')
    win = bpy.context.window_manager.windows[0]
    # The tabs run down the region's right edge (Item, Tool, View, SASL), the fourth 160 px below its top at the
    # default scale.
    x = ui.x + ui.width - 14
    y = win.height - (ui.y + ui.height) + 160
    os.system(f"xdotool mousemove {x} {y} click 1")


def graph_editor():
    s = bpy.context.scene.sasl
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj == s.target_right)
    bpy.context.view_layer.objects.active = s.target_right
    area = next(a for a in bpy.context.screen.areas if a.type == 'VIEW_3D')
    area.type = 'GRAPH_EDITOR'
    curves = s.target_right.animation_data.action.fcurves
    for fc in curves:
        fc.hide = fc.data_path != '["sasl_confidence"]'
        fc.select = not fc.hide
    region = next(r for r in area.regions if r.type == 'WINDOW')
    with bpy.context.temp_override(area=area, region=region):
        bpy.ops.graph.view_all()


def start_avatar():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    with bpy.context.temp_override(window=win, area=area):
        assert bpy.ops.sasl.add_avatar() == {'FINISHED'}


def start_animate():
    use_saved_clip()
    assert bpy.ops.sasl.animate() == {'FINISHED'}
    bpy.context.scene.frame_set(30)


def open_sidebar():
    for area in bpy.context.screen.areas:
        if area.type == 'VIEW_3D':
            area.spaces[0].show_region_ui = True


def preview_at(frame):
    def run():
        bpy.context.scene.frame_set(frame)
        bpy.ops.sasl.preview()
    return run


def install_zip():
    """Edit > Preferences > Add-ons > Install..., the zip, the tick: what a user does first."""
    import glob
    zips = sorted(glob.glob(os.path.join(ROOT, "dist", "sasl_avatar-*.zip")))
    assert zips, "no dist/sasl_avatar-*.zip: run build_addon.py first"
    assert bpy.ops.preferences.addon_install(filepath=zips[-1], overwrite=True) == {'FINISHED'}
    assert bpy.ops.preferences.addon_enable(module="sasl_avatar") == {'FINISHED'}
    bpy.context.preferences.active_section = 'ADDONS'
    bpy.context.window_manager.addon_search = "SASL"
    bpy.ops.preferences.addon_expand(module="sasl_avatar")
    bpy.ops.screen.userpref_show()


def screen_shot(name):
    """The whole display (the Preferences open in a window of their own)."""
    path = os.path.join(OUT, name)
    os.system(f"import -window root '{path}'")
    print(f"screenshots: wrote {path}")


def start_long_run():
    """Analyse and animate as a click starts it, on a video long enough to catch it running."""
    start_avatar()
    use_saved_clip(loops=20)
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.sasl.animate('INVOKE_DEFAULT')


def press_esc():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    os.system(f"xdotool mousemove {area.x + area.width // 2} {win.height - area.y - area.height // 2} key Escape")


def start_live():
    """Go live on the demo clip played at its own rate, Record on."""
    start_avatar()
    use_saved_clip()
    s = bpy.context.scene.sasl
    s.live_source, s.live_record = s.video, True  # "//demo_signer.mp4", beside the saved file
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.sasl.go_live('INVOKE_DEFAULT')


if SHOTS[0] == "live":  # live_panel.png: a take running, the frame behind the avatar, the figures
    steps = [open_sidebar, sidebar_tab, start_live, lambda: shot("live_panel.png"), lambda: bpy.ops.wm.quit_blender()]
elif SHOTS[0] == "cancel":
    steps = [open_sidebar, sidebar_tab, start_long_run, lambda: (shot("cancel_running.png"), press_esc()),
             lambda: shot("cancel_done.png"), lambda: bpy.ops.wm.quit_blender()]
elif SHOTS[0] == "prefs":
    steps = [install_zip, lambda: screen_shot("start_0_install.png"), lambda: bpy.ops.wm.quit_blender()]
elif SHOTS[0] == "thumbs":  # the Preview panel's thumbnail after previewing frame 10, then frame 70
    steps = [open_sidebar, sidebar_tab, start_avatar, start_animate, preview_at(10), lambda: shot("thumbs_10.png"),
             preview_at(70), lambda: shot("thumbs_70.png"), lambda: bpy.ops.wm.quit_blender()]
elif SHOTS[0] == "start":
    steps = [open_sidebar, sidebar_tab, lambda: shot("start_1_panel.png"), start_avatar,
             lambda: shot("start_2_avatar.png"), start_animate, lambda: shot("start_3_animated.png"),
             preview_at(30), lambda: shot("start_4_preview.png"), lambda: bpy.ops.wm.quit_blender()]
elif SHOTS == ["calibrate"]:
    steps = [sidebar_tab, lambda: shot("calibrate_panel.png"), graph_editor, lambda: shot("confidence_graph.png"),
             lambda: bpy.ops.wm.quit_blender()]
else:  # "panels": the other panels open, the preview of frame 30
    steps = [sidebar_tab, preview_at(30), lambda: shot("panels.png"), lambda: bpy.ops.wm.quit_blender()]


def run_steps():
    if not steps:
        return None
    steps.pop(0)()
    return 2.0


def start():
    if SHOTS[0] not in ("start", "thumbs", "prefs", "cancel", "live"):
        setup()
    bpy.app.timers.register(run_steps, first_interval=3.0)


os.makedirs(OUT, exist_ok=True)
bpy.app.timers.register(start, first_interval=1.0)
