"""The preview operator makes the six stage images of the current frame, and they follow the
parameters. Run: blender -b --factory-startup --python-exit-code 1 -P this.py -- VIDEO [VIDEO_FRAME]"""
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import check  # noqa: E402

argv = common.args()
video = argv[0]
video_frame = int(argv[1]) if len(argv) > 1 else 60

addon = common.load_source_addon()
preview = common.sub(addon, "core.preview")
bridge = common.sub(addon, "bridge")
settings = common.sub(addon, "settings")
scene = bpy.context.scene
s = scene.sasl
s.video = video
scene.frame_start = 1
scene.frame_end = 250
scene.frame_current = scene.frame_start + video_frame  # the operator previews frame_current - frame_start

NAMES = [preview.PREFIX + label for _, label in preview.STAGES]


def images():
    return {i.name: i for i in bpy.data.images if i.name.startswith(preview.PREFIX)}


def pixels(name):
    img = bpy.data.images[name]
    a = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(img.size[1], img.size[0], 4)


def run():
    ret = bpy.ops.sasl.preview()
    check(ret == {'FINISHED'}, f"preview returned {ret}")
    return {n: pixels(n) for n in NAMES}


check(not images(), "stage images before any preview")
first = run()
got = images()
check(sorted(got) == sorted(NAMES), f"stage images {sorted(got)}, want {sorted(NAMES)}")
# The same frame straight from the native module, with the panel's parameters: the skin and
# cleaned images must be those (rows bottom-up, grey in R, G and B).
stages = bridge.stage_images(video, video_frame, settings.param_values(s.params))
check(stages["face_found"], f"no face in video frame {video_frame}: pick another frame")
h, w = stages["skin"].shape
for n in NAMES[:5]:
    check(tuple(got[n].size) == (w, h), f"{n}: size {tuple(got[n].size)}, video {w}x{h}")
check(tuple(got[NAMES[5]].size) == (s.params.feature_width, s.params.feature_height),
      f"features image {tuple(got[NAMES[5]].size)}, want {s.params.feature_width}x{s.params.feature_height}")
for key, label in (("skin", "2 skin"), ("cleaned", "5 cleaned"), ("features", "6 features 40x30")):
    img = first[preview.PREFIX + label]
    want = stages[key][::-1].astype(np.float32) / 255.0
    check(np.allclose(img[:, :, 0], want, atol=1e-6) and np.allclose(img[:, :, 2], want, atol=1e-6),
          f"'{preview.PREFIX}{label}' is not the native {key} image of video frame {video_frame}")
sums = {n: float(first[n][:, :, :3].sum()) for n in NAMES}
check(sums[NAMES[1]] > 0 and sums[NAMES[4]] > 0, f"skin or cleaned image is black: {sums}")
print("stage image sums:", {n[len(preview.PREFIX):]: round(v) for n, v in sums.items()})
want_note = "Processed: right cell" if stages["processed"] else "Not processed"
check(s.preview_note.startswith(want_note), f"the panel's note says {s.preview_note!r}")

# Frame 1 has no earlier frame to compare with: the panel says so, and what the analysis does.
scene.frame_current = scene.frame_start
run()
check("has no frame" in s.preview_note and "lead-in" in s.preview_note, f"frame 1's note: {s.preview_note!r}")

# Another frame gives other images.
scene.frame_current = scene.frame_start + video_frame - 20
other = run()
check(not np.array_equal(other[NAMES[0]], first[NAMES[0]]), "the face image did not change with the frame")
scene.frame_current = scene.frame_start + video_frame

# Parameters change the images: a higher brightness floor of the skin gate means less skin (the
# back-projection is nearly binary here, so skin_threshold hardly matters on this frame), a bigger
# erosion a smaller cleaned image; both back to their values restore the first images exactly.
vmin0, erode0 = s.params.skin_v_min, s.params.erode_size
s.params.skin_v_min = vmin0 + 100
stricter = run()
s.params.skin_v_min = vmin0
s.params.erode_size = erode0 + 8
eroded = run()
s.params.erode_size = erode0
back = run()
sk = lambda imgs: float(imgs[NAMES[1]][:, :, 0].sum())  # noqa: E731
cl = lambda imgs: float(imgs[NAMES[4]][:, :, 0].sum())  # noqa: E731
print(f"skin sum {sk(first):.0f} -> {sk(stricter):.0f} (skin_v_min {vmin0} -> {vmin0 + 100}); "
      f"cleaned sum {cl(first):.0f} -> {cl(eroded):.0f} (erode_size {erode0} -> {erode0 + 8})")
check(sk(stricter) < sk(first), "skin image did not shrink with a higher skin_v_min")
check(cl(eroded) < cl(first), "cleaned image did not shrink with a bigger erode_size")
check(np.array_equal(sk(eroded), sk(first)), "erode_size changed the skin image (it comes before morphology)")
check(all(np.array_equal(back[n], first[n]) for n in NAMES), "restoring the parameters did not restore the images")
check(sorted(images()) == sorted(NAMES), f"re-running made extra images: {sorted(images())}")

# Without a video: an error report, not a traceback.
s.video = ""
try:
    ret = bpy.ops.sasl.preview()
    check(ret == {'CANCELLED'}, f"preview without a video returned {ret}")
except RuntimeError as e:
    check(str(e).startswith("Error: ") and "Traceback" not in str(e) and "no video" in str(e), f"bad report: {e}")
print("PREVIEW OK")
