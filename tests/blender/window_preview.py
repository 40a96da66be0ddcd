"""The Preview panel's thumbnail follows the previewed frame, in a real Blender window (previews
are drawn only there): preview one frame, let the panel draw its thumbnail, preview another, and
compare the thumbnail's pixels with each stage image's own.

Run under a display: blender --factory-startup -P this.py -- VIDEO OUT.json
Writes OUT.json ({"frames": [...], "errors": [...]}); the pytest side judges it."""
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

video, out_path = common.args()[:2]
FRAMES = (10, 70)
bpy.context.preferences.view.show_splash = False
report = {"frames": [], "errors": []}


def thumbnail(img):
    """The preview's pixels and the image's own, both at the preview's size, as (h, w, 3) arrays."""
    p = img.preview
    w, h = p.image_size
    thumb = np.array(p.image_pixels_float[:], dtype=np.float32).reshape(h, w, 4)[:, :, :3]
    iw, ih = img.size
    full = np.array(img.pixels[:], dtype=np.float32).reshape(ih, iw, 4)[:, :, :3]
    # The preview keeps the image's aspect inside a square: compare the image shrunk the same way
    # (nearest pixels), on the preview's filled part.
    scale = min(w / iw, h / ih)
    sw, sh = max(1, int(iw * scale)), max(1, int(ih * scale))
    ys = (np.arange(sh) / scale).astype(int).clip(0, ih - 1)
    xs = (np.arange(sw) / scale).astype(int).clip(0, iw - 1)
    small = full[ys][:, xs]
    oy, ox = (h - sh) // 2, (w - sw) // 2
    return thumb[oy:oy + sh, ox:ox + sw], small


def sidebar_tab(area):
    """The sidebar opens on its Item tab: click the SASL tab (the fourth, 160 px below the region's
    top at the default scale), as a person would; only the open tab's panels are drawn."""
    ui = next(r for r in area.regions if r.type == 'UI')
    win = bpy.context.window_manager.windows[0]
    os.system(f"xdotool mousemove {ui.x + ui.width - 14} {win.height - (ui.y + ui.height) + 160} click 1")


def steps():
    addon = common.load_source_addon()
    panels = common.sub(addon, "panels")
    bpy.utils.unregister_class(panels.SASL_PT_preview)  # open, as after a click on its header
    panels.SASL_PT_preview.bl_options = set()
    bpy.utils.register_class(panels.SASL_PT_preview)
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == 'VIEW_3D')
    area.spaces[0].show_region_ui = True
    with bpy.context.temp_override(window=win, area=area):
        assert bpy.ops.sasl.add_avatar() == {'FINISHED'}
    yield 1.0
    sidebar_tab(area)
    s = bpy.context.scene.sasl
    s.video = video
    s.preview_stage = 0  # the input with the face box and the grid: it changes from frame to frame
    yield 1.0
    shown = []
    for frame in FRAMES:
        bpy.context.scene.frame_set(frame)
        assert bpy.ops.sasl.preview() == {'FINISHED'}
        for region in area.regions:
            region.tag_redraw()
        yield 3.0  # the panel draws the thumbnail; the preview is made in the background
        prefix = common.sub(addon, "core.preview").PREFIX
        img = sorted((i for i in bpy.data.images if i.name.startswith(prefix)), key=lambda i: i.name)[0]
        thumb, small = thumbnail(img)
        shown.append(thumb)
        report["frames"].append({"frame": frame, "image": img.name, "preview_size": list(img.preview.image_size),
                                 "thumbnail_vs_image": float(np.abs(thumb - small).mean())})
    if len(shown) == 2 and shown[0].shape == shown[1].shape:
        report["thumbnails_differ_by"] = float(np.abs(shown[0] - shown[1]).mean())


common.run_in_window(steps(), report, out_path)
