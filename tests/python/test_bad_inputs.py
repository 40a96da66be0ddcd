"""Reliability: every bad or unusual input gives one clear line on stderr and a non-zero exit,
or a defined result (docs/formats.md), never a crash, a hang or a half-written output.

Videos, models, labels, the headless Blender batch, a 10-minute run's memory, and outputs that are
written to a temporary name and renamed. The media are drawn here, at run time, into
tests/data/generated/bad_inputs/ (git-ignored; about 6 MB, most of it the 10-minute clip)."""
import csv
import gzip
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import GENERATOR, PYTHON_DIR, ROOT, SASL, model_text, run_sasl

cv2 = pytest.importorskip("cv2")

MODEL = ROOT / "models" / "default.saslmodel"
GEN = ROOT / "tests" / "data" / "generated" / "bad_inputs"
MEDIA_VERSION = "1"  # bump when a medium below is drawn differently: the old ones are thrown away


# ------------------------------------------------------------------------------------------ media

def frames_of(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f)


def write_mp4(path, frames, fps, h264=True):
    """An .mp4 through OpenCV: H.264 ('avc1') where OpenCV's FFmpeg has an encoder, else MPEG-4 part 2."""
    h, w = frames[0].shape[:2]
    for fourcc in (["avc1"] if h264 else []) + ["mp4v"]:
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
        if vw.isOpened():
            break
    assert vw.isOpened(), f"OpenCV cannot write {path}"
    for f in frames:
        vw.write(f)
    vw.release()


def write_y4m(path, frames, fps=(15, 1), chroma="420"):
    """YUV4MPEG2 as the project's reader takes it: C444 (OpenCV's YCrCb), C420jpeg (OpenCV's I420), Cmono."""
    h, w = frames[0].shape[:2]
    tag = {"444": "C444", "420": "C420jpeg", "mono": "Cmono"}[chroma]
    with open(path, "wb") as out:
        out.write(f"YUV4MPEG2 W{w} H{h} F{fps[0]}:{fps[1]} Ip A1:1 {tag}\n".encode())
        for f in frames:
            out.write(b"FRAME\n")
            if chroma == "444":
                ycc = cv2.cvtColor(f, cv2.COLOR_BGR2YCrCb)
                out.write(ycc[:, :, 0].tobytes() + ycc[:, :, 2].tobytes() + ycc[:, :, 1].tobytes())
            elif chroma == "420":
                out.write(cv2.cvtColor(f, cv2.COLOR_BGR2YUV_I420).tobytes())
            else:
                out.write(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY).tobytes())


def face_boxes(labels):
    return [tuple(float(r[k]) for k in ("face_x", "face_y", "face_w", "face_h")) for r in csv.DictReader(open(labels))]


def blank_face(frame, box, margin=0.35):
    """Paints the background's colour over the face (and hair): a frame the detector finds no face in."""
    x, y, w, h = box
    out = frame.copy()
    cv2.rectangle(out, (max(int(x - margin * w), 0), max(int(y - margin * h), 0)),
                  (int(x + w * (1 + margin)), int(y + h * (1 + margin))), out[5, 5].tolist(), -1)
    return out


def shift(frame, dx, dy):
    h, w = frame.shape[:2]
    return cv2.warpAffine(frame, np.float32([[1, 0, dx], [0, 1, dy]]), (w, h), borderMode=cv2.BORDER_REPLICATE)


def with_second_face(frame, box, scale, corner):
    """The frame with a copy of the signer's head, `scale` times as big, pasted in a top corner."""
    x, y, w, h = (int(v) for v in box)
    m = int(0.4 * w)
    head = frame[max(y - m, 0):y + h + m, max(x - m, 0):x + w + m]
    copy = cv2.resize(head, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    out = frame.copy()
    ch, cw = copy.shape[:2]
    x0 = 4 if corner == "left" else frame.shape[1] - 4 - cw
    out[4:4 + ch, x0:x0 + cw] = copy
    # where the copy's face lies: the signer's face box, moved and scaled with the head cut-out
    return out, (x0 + (x - max(x - m, 0)) * scale, 4 + (y - max(y - m, 0)) * scale, w * scale, h * scale)


class Media:
    """Test media, drawn on first use and kept in GEN for the next run."""

    def __init__(self, root):
        self.root = root
        stamp = root / "VERSION"
        if root.exists() and (not stamp.exists() or stamp.read_text() != MEDIA_VERSION):
            shutil.rmtree(root)
        root.mkdir(parents=True, exist_ok=True)
        stamp.write_text(MEDIA_VERSION)
        self._frames = {}

    def clip(self, name, width, height, frames, seed, extra=()):
        """A procedural signer clip (tools/make_procedural_clip.py: H.264 through ffmpeg where it is
        installed) and its labels."""
        video, labels = self.root / f"{name}.mp4", self.root / f"{name}.csv"
        if not video.exists():
            subprocess.run([sys.executable, str(GENERATOR), "--out", str(video), "--labels", str(labels),
                            "--seed", str(seed), "--frames", str(frames), "--width", str(width), "--height",
                            str(height), "--fps", "15", "--quiet", *extra], check=True, timeout=600)
        return video, labels

    def small(self):  # 90 frames, 320x240: small on disk (no noise, crf 28)
        return self.clip("small", 320, 240, 90, 5, ["--noise", "0", "--crf", "28"])

    def vga(self):  # 60 frames, 640x480: the size the thesis worked at
        return self.clip("vga", 640, 480, 60, 5)

    def frames(self, which):
        if which not in self._frames:
            self._frames[which] = frames_of(getattr(self, which)()[0])
        return self._frames[which]

    def get(self, name):
        path = self.root / name
        if not path.exists():
            tmp = path.with_name(path.stem + ".part" + path.suffix)
            getattr(self, "make_" + path.stem)(tmp)
            tmp.rename(path)
        return path

    # Each make_<stem>(path) writes one medium.
    def make_cut_h264(self, path):  # an H.264 .mp4 cut in the middle (index at the front, as the generator writes it)
        data = self.small()[0].read_bytes()
        if not data.find(b"moov") < data.find(b"mdat"):
            pytest.skip("the generator wrote no H.264 with its index first (ffmpeg missing: tools/install_deps.sh)")
        path.write_bytes(data[: len(data) // 2])

    def make_cut_moov_last(self, path):  # an .mp4 with its index at the end, cut in the middle
        full = self.root / "moov_last_full.mp4"
        write_mp4(full, self.frames("small")[:40], 15)
        data = full.read_bytes()
        assert data.find(b"moov") > data.find(b"mdat")
        path.write_bytes(data[: len(data) // 2])

    def make_cut_y4m(self, path):
        full = self.root / "y4m_full.y4m"
        write_y4m(full, self.frames("small")[:20])
        data = full.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    def make_zero_frames_y4m(self, path):
        path.write_bytes(b"YUV4MPEG2 W320 H240 F15:1 C420jpeg\n")

    def make_zero_frames_mp4(self, path):  # an MP4 container with a video track and no frames
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 15, (320, 240))
        vw.release()

    def make_one_frame(self, path):
        write_mp4(path, self.frames("small")[:1], 15)

    def make_one_frame_y4m(self, path):
        write_y4m(path, self.frames("small")[:1])

    def make_tiny_y4m(self, path):  # 17x13: odd sizes need 4:4:4 (4:2:0 needs even sides)
        write_y4m(path, [cv2.resize(f, (17, 13), interpolation=cv2.INTER_AREA) for f in self.frames("small")[:20]],
                  chroma="444")

    def make_large_4k(self, path):
        write_mp4(path, [cv2.resize(f, (3840, 2160)) for f in self.frames("vga")[:4]], 15)

    def make_grey_y4m(self, path):  # a real grey-scale format: luma only
        write_y4m(path, self.frames("small")[:30], chroma="mono")

    def make_grey_mp4(self, path):  # grey content in a colour format
        write_mp4(path, [cv2.cvtColor(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
                         for f in self.frames("small")[:30]], 15)

    def make_fps_7_5(self, path):
        write_mp4(path, self.frames("small")[:30], 7.5)

    def make_fps_59_94(self, path):
        write_mp4(path, self.frames("small")[:30], 60000 / 1001)

    def make_fps_7_5_y4m(self, path):
        write_y4m(path, self.frames("small")[:20], fps=(15, 2))

    def make_fps_59_94_y4m(self, path):
        write_y4m(path, self.frames("small")[:20], fps=(60000, 1001))

    def make_no_face(self, path):
        boxes = face_boxes(self.vga()[1])
        write_mp4(path, [blank_face(f, boxes[i]) for i, f in enumerate(self.frames("vga"))], 15)

    def make_face_lost(self, path):  # the face painted out of frames 20..39
        boxes = face_boxes(self.vga()[1])
        write_mp4(path, [blank_face(f, boxes[i]) if 20 <= i < 40 else f for i, f in enumerate(self.frames("vga"))], 15)

    def _two_faces(self, path, scale, corner):
        boxes = face_boxes(self.vga()[1])
        frames, copies = [], []
        for i, f in enumerate(self.frames("vga")):
            frame, copy_box = with_second_face(f, boxes[i], scale, corner)
            frames.append(frame)
            copies.append(copy_box)
        write_mp4(path, frames, 15)
        with open(self.root / path.name.replace(".part.mp4", ".copy.csv"), "w") as out:  # path: the temporary name
            out.write("face_x,face_y,face_w,face_h\n" + "".join(",".join(f"{v:.1f}" for v in b) + "\n" for b in copies))

    def make_two_faces_small(self, path):  # a second, smaller face (someone behind the signer)
        self._two_faces(path, 0.6, "right")

    def make_two_faces_big(self, path):  # a second face bigger than the signer's
        self._two_faces(path, 1.3, "left")

    def _shifted(self, path, where):
        x, y, w, h = face_boxes(self.vga()[1])[0]
        dx, dy = {"edge_touch": (-x + 2, 0), "edge_half_left": (-x - w / 2, 0), "edge_top": (0, -y - 0.4 * h),
                  "edge_right": (640 - x - 0.6 * w, 0)}[where]
        write_mp4(path, [shift(f, dx, dy) for f in self.frames("vga")], 15)

    make_edge_touch = lambda self, p: self._shifted(p, "edge_touch")  # noqa: E731
    make_edge_half_left = lambda self, p: self._shifted(p, "edge_half_left")  # noqa: E731
    make_edge_top = lambda self, p: self._shifted(p, "edge_top")  # noqa: E731
    make_edge_right = lambda self, p: self._shifted(p, "edge_right")  # noqa: E731

    def make_edge_drift(self, path):  # the face found, then drifting over the top-left corner out of the frame
        x, y, w, h = face_boxes(self.vga()[1])[0]
        out = []
        for k, f in enumerate(self.frames("vga")):
            t = max(0, k - 20) / 39.0
            out.append(shift(f, -t * (x + 0.75 * w), -t * (y + 0.3 * h)))
        write_mp4(path, out, 15)

    def _looped(self, path, loops):
        """The small clip played `loops` times (ffmpeg stream copy: instant and small; OpenCV else)."""
        small = self.small()[0]
        if shutil.which("ffmpeg"):
            subprocess.run(["ffmpeg", "-v", "error", "-y", "-stream_loop", str(loops - 1), "-i", str(small), "-c", "copy",
                            "-f", "mp4", str(path)], check=True, timeout=600)
        else:
            write_mp4(path, self.frames("small") * loops, 15)

    def make_long_1min(self, path):
        self._looped(path, 10)  # 900 frames at 15 fps

    def make_long_10min(self, path):
        self._looped(path, 100)  # 9000 frames at 15 fps


@pytest.fixture(scope="session")
def media():
    return Media(GEN)


@pytest.fixture(scope="session")
def quick(media, tmp_path_factory):
    """A small model (the small clip's 88 frames; loads in a tenth of the time of the default model's
    24 MB) for the tests about videos."""
    path = tmp_path_factory.mktemp("quick") / "quick.saslmodel"
    video, labels = media.small()
    run_sasl("train", "--data", video, labels, "--out", path, "--quiet")
    return path


# -------------------------------------------------------------------------------------- helpers

EARLIER = "the user's earlier result\n"


def predict(video, out, *args, model=MODEL, check=True):
    return run_sasl("predict", video, "--model", model, "--out", out, *args, check=check)


def rows_of(path):
    return list(csv.DictReader(open(path)))


def one_error_line(r, *words):
    """Exit 1 (bad input: not 0, not a crash or signal, not 2 = usage) and one line on stderr naming the problem."""
    assert r.returncode == 1, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"want one line on stderr, got: {r.stderr!r}"
    assert lines[0].startswith("sasl: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def untouched(out):
    """The earlier file at `out` is as it was and no temporary file is left beside it."""
    assert out.read_text() == EARLIER, f"{out} was overwritten"
    assert not [p.name for p in out.parent.iterdir() if p.name.startswith(out.name + ".tmp")], "temporary file left"


def check_predictions(out, frames):
    rows = rows_of(out)
    assert [int(r["frame"]) for r in rows] == list(range(frames))
    for r in rows:
        if r["processed"] == "1":
            assert 1 <= int(r["right_cell"]) <= 168 and 1 <= int(r["left_cell"]) <= 168
        else:
            assert r["right_cell"] == r["left_cell"] == ""
        assert r["face_held"] in ("0", "1")
    return rows


def summary_number(stdout, label):
    """The number after `label` in sasl predict's summary, e.g. 'held face (face_reuse_last) 20'."""
    tail = stdout.split(label, 1)[1].split()[0]
    return int(tail.split("/")[0].rstrip(","))


# ------------------------------------------------------------------------------ videos: refused

def put(path, data=None, how=None):
    """Makes path (data: its bytes; how: a function that makes it) and returns it."""
    if data is not None:
        path.write_bytes(data)
    if how is not None:
        how(path)
    return path


BAD_VIDEOS = {
    # name: (how to make it, words the error line must have)
    "missing": (lambda m, d: d / "missing.mp4", ["missing.mp4", "file not found"]),
    "zero_byte": (lambda m, d: put(d / "zero.mp4", b""), ["zero.mp4", "empty (0 bytes)"]),
    "text_named_mp4": (lambda m, d: put(d / "notes.mp4", b"not a video at all\n" * 50), ["notes.mp4", "not a video"]),
    "folder": (lambda m, d: put(d / "dir.mp4", how=os.mkdir), ["dir.mp4", "folder"]),
    "fifo": (lambda m, d: put(d / "pipe.mp4", how=os.mkfifo), ["pipe.mp4", "not a regular file"]),
    "truncated_h264_mp4": (lambda m, d: m.get("cut_h264.mp4"), ["cut_h264.mp4", "truncated or damaged", "of the 90 frames"]),
    "truncated_mp4_index_last": (lambda m, d: m.get("cut_moov_last.mp4"), ["cut_moov_last.mp4", "truncated or damaged"]),
    "truncated_y4m": (lambda m, d: m.get("cut_y4m.y4m"), ["cut_y4m.y4m", "truncated", "frame 9 is cut short"]),
    "zero_frames_y4m": (lambda m, d: m.get("zero_frames_y4m.y4m"), ["zero_frames_y4m.y4m", "no frames"]),
    "zero_frames_mp4": (lambda m, d: m.get("zero_frames_mp4.mp4"), ["zero_frames_mp4.mp4", "no frames"]),
    "y4m_huge_size": (lambda m, d: put(d / "huge.y4m", b"YUV4MPEG2 W100000 H100000 C444\nFRAME\n\0\0"),
                      ["huge.y4m", "bad YUV4MPEG2 size"]),
}


@pytest.mark.parametrize("case", list(BAD_VIDEOS))
def test_bad_video_refused_by_predict(quick, sasl_bin, media, tmp_path, case):
    make, words = BAD_VIDEOS[case]
    video = make(media, tmp_path)
    out = tmp_path / "p.csv"
    out.write_text(EARLIER)
    r = predict(video, out, model=quick, check=False)
    print(one_error_line(r, *words))
    untouched(out)


@pytest.mark.parametrize("case", ["missing", "zero_byte", "text_named_mp4", "fifo", "truncated_h264_mp4", "truncated_y4m",
                                  "zero_frames_mp4"])
def test_bad_video_raises_sasl_error_in_module(core, media, tmp_path, case):
    make, words = BAD_VIDEOS[case]
    video = make(media, tmp_path)
    out = tmp_path / "p.csv"
    out.write_text(EARLIER)
    with pytest.raises(core.Error) as e:
        core.analyse(str(video), csv_out=str(out))
    message = str(e.value)
    assert "\n" not in message and all(w in message for w in words), message
    untouched(out)
    with pytest.raises(core.Error, match=words[0]):  # a frame after the damage, where there is one
        core.stage_images(str(video), 80)


def test_unreadable_video_refused(sasl_bin, media, tmp_path):
    """No read permission. Root reads anything, so as root the command runs as 'nobody' instead."""
    folder = GEN / "unreadable"
    folder.mkdir(exist_ok=True)
    video = folder / "locked.mp4"
    shutil.copy(media.small()[0], video)
    os.chmod(video, 0)
    os.chmod(folder, 0o755)
    cmd = [str(SASL), "predict", str(video), "--model", str(MODEL), "--out", str(folder / "p.csv")]
    module = [sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); import sasl; sasl.analyse(sys.argv[2])",
              str(PYTHON_DIR), str(video)]
    preexec = None
    if os.geteuid() == 0:
        try:
            import pwd
            nobody = pwd.getpwnam("nobody")
        except KeyError:
            pytest.skip("running as root and there is no 'nobody' user to lose the permission as")

        def preexec():
            os.setgid(nobody.pw_gid)
            os.setuid(nobody.pw_uid)
        probe = subprocess.run([str(SASL), "info"], capture_output=True, preexec_fn=preexec, timeout=60)
        if probe.returncode != 0:
            pytest.skip(f"'nobody' cannot run {SASL} (build folder not readable by others)")
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=preexec, timeout=120)
        print(one_error_line(r, "locked.mp4", "permission denied"))
        assert not (folder / "p.csv").exists()
        m = subprocess.run(module, capture_output=True, text=True, preexec_fn=preexec, timeout=120)
        assert m.returncode == 1 and "sasl._core.Error" in m.stderr and "permission denied" in m.stderr, m.stderr
    finally:
        os.chmod(video, 0o644)


# ---------------------------------------------------------------------- videos: defined results

@pytest.mark.parametrize("name,frames,size,fps", [
    ("one_frame.mp4", 1, "320x240", 15), ("one_frame_y4m.y4m", 1, "320x240", 15),
    ("tiny_y4m.y4m", 20, "17x13", 15), ("large_4k.mp4", 4, "3840x2160", 15),
    ("grey_y4m.y4m", 30, "320x240", 15), ("grey_mp4.mp4", 30, "320x240", 15),
    ("fps_7_5.mp4", 30, "320x240", 7.5), ("fps_59_94.mp4", 30, "320x240", 59.94),
    ("fps_7_5_y4m.y4m", 20, "320x240", 7.5), ("fps_59_94_y4m.y4m", 20, "320x240", 59.94),
])
@pytest.mark.slow
def test_unusual_video_gives_a_defined_result(quick, sasl_bin, core, media, tmp_path, name, frames, size, fps):
    video = media.get(name)
    out = tmp_path / "p.csv"
    r = predict(video, out, model=quick)
    assert f"{frames} frames {size} @ {fps:.2f} fps" in r.stdout, r.stdout
    rows = check_predictions(out, frames)
    faces = summary_number(r.stdout, "faces found")
    grey = name.startswith("grey")
    assert all(ln.startswith("note: ") or (grey and ln.startswith("warning: ")) for ln in r.stderr.splitlines()), r.stderr
    if name.startswith("tiny"):  # far below the smallest face the detector looks for
        assert faces == 0 and "no face found in any of the 20 frames" in r.stderr
    else:
        assert faces == frames
    if frames == 1:  # nothing moved yet: one row, not processed
        assert rows[0]["processed"] == "0"
    if grey:  # no hue, so no skin: processed frames have empty cleaned images, and a warning says so
        assert "non-empty cleaned image 0/" in r.stdout
        assert f"warning: {video}: the video has no colour (grey-scale)" in r.stderr, r.stderr
    w, h = map(int, size.split("x"))
    res = core.analyse(str(video))
    assert any("grey-scale" in w for w in res["warnings"]) == grey, res["warnings"]
    assert res["frame_count"] == frames and (res["width"], res["height"]) == (w, h)
    assert res["fps"] == pytest.approx(fps, rel=1e-3)


@pytest.mark.parametrize("args", [["--preset", "orig"], ["--preset", "mod"], ["--set", "plain=true"]])
@pytest.mark.parametrize("name,frames", [("tiny_y4m.y4m", 20), ("one_frame.mp4", 1), ("edge_drift.mp4", 60),
                                         ("grey_y4m.y4m", 30)])
def test_unusual_video_other_pipelines(quick, sasl_bin, media, tmp_path, name, frames, args):
    """The presets' and the plain pipeline's own code paths (MOG2, whole-frame face search, ...)."""
    out = tmp_path / "p.csv"
    predict(media.get(name), out, *args, model=quick)
    check_predictions(out, frames)


def test_no_face_in_any_frame(quick, sasl_bin, core, media, tmp_path):
    video = media.get("no_face.mp4")
    out = tmp_path / "p.csv"
    r = predict(video, out, model=quick)
    assert "faces found 0/60" in r.stdout and "held face (face_reuse_last) 0," in r.stdout
    assert r.stderr.strip() == "note: no face found in any of the 60 frames of '%s': no frame could be processed" % video
    rows = check_predictions(out, 60)
    assert all(r["processed"] == "0" and r["face_w"] == "" for r in rows)
    res = core.analyse(str(video))
    assert not res["face_found"].any() and not res["processed"].any() and res["frames_with_held_face"] == 0


def test_face_lost_for_a_stretch_is_held_and_counted(sasl_bin, core, media, tmp_path):
    video = media.get("face_lost.mp4")  # no face in frames 20..39
    model = core.Model.load(str(MODEL))
    out = tmp_path / "p.csv"
    r = predict(video, out)
    assert "faces found 40/60" in r.stdout and "held face (face_reuse_last) 20," in r.stdout, r.stdout
    rows = check_predictions(out, 60)
    held = [int(r["frame"]) for r in rows if r["face_held"] == "1"]
    assert held == list(range(20, 40))
    assert all(rows[i]["face_w"] == "" and rows[i]["processed"] == "1" for i in held)  # processed with the held face
    res = core.analyse(str(video), model)
    assert res["frames_with_held_face"] == 20 and list(np.flatnonzero(res["face_held"])) == held
    assert (res["faces_used"][20:40] == res["faces_used"][19]).all()  # the last face found, held
    # Without face_reuse_last: nothing held, and those frames are not processed.
    r = predict(video, out, "--set", "face_reuse_last=false")
    assert "held face (face_reuse_last) 0," in r.stdout
    rows = check_predictions(out, 60)
    assert not any(r["face_held"] == "1" for r in rows) and all(rows[i]["processed"] == "0" for i in held)
    res = core.analyse(str(video), model, params={"face_reuse_last": "false"})
    assert res["frames_with_held_face"] == 0 and not res["face_held"].any()


def iou(a, b):
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    ix = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    iy = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    return ix * iy / (aw * ah + bw * bh - ix * iy)


@pytest.mark.parametrize("params", [{}, {"plain": "true"}], ids=["default", "plain"])
@pytest.mark.parametrize("which", ["small", "big"])
def test_two_faces_the_biggest_is_used(core, media, which, params):
    video = media.get(f"two_faces_{which}.mp4")
    signer = face_boxes(media.vga()[1])
    copy = face_boxes(video.with_suffix(".copy.csv"))
    res = core.analyse(str(video), params=params)
    assert res["face_found"].all()
    for i, box in enumerate(res["faces"]):
        biggest = signer[i] if which == "small" else copy[i]
        other = copy[i] if which == "small" else signer[i]
        assert iou(box, biggest) > 0.4 and iou(box, other) == 0, (i, box, biggest, other)


@pytest.mark.parametrize("name,min_faces", [("edge_touch.mp4", 60), ("edge_half_left.mp4", 0), ("edge_top.mp4", 0),
                                            ("edge_right.mp4", 0), ("edge_drift.mp4", 20)])
def test_signer_partly_out_of_frame(quick, sasl_bin, core, media, tmp_path, name, min_faces):
    video = media.get(name)
    out = tmp_path / "p.csv"
    stages = tmp_path / "stages"
    r = predict(video, out, "--dump-stages", stages, "--frames", "0,30,59", model=quick)
    assert summary_number(r.stdout, "faces found") >= min_faces
    rows = check_predictions(out, 60)
    for row in rows:  # a detected face lies in the frame
        if row["face_w"]:
            x, y, w, h = (int(row[k]) for k in ("face_x", "face_y", "face_w", "face_h"))
            assert x >= 0 and y >= 0 and x + w <= 640 and y + h <= 480
    if min_faces:
        assert (stages / "frame_000059_1_face.png").exists()
    if name == "edge_drift.mp4":  # the held face's grid reaches out of the frame, and frames are still processed
        res = core.analyse(str(video))
        held = res["face_held"]
        assert held.any() and res["processed"][held].any()


# ------------------------------------------------------------------------------ models and labels

def damaged_model(tmp_path, how):
    data = model_text(MODEL)
    right = data.index(b"right_svm ")
    left = data.index(b"left_svm ", right)
    path = tmp_path / f"{how}.saslmodel"
    if how.startswith("gz_"):  # the compressed form (sasl train --compress): its own damage, then the text's checks
        packed = gzip.compress(data, mtime=0)
        path.write_bytes({"gz_cut": packed[: len(packed) // 2],
                          "gz_flip": packed[:len(packed) // 2] + bytes([packed[len(packed) // 2] ^ 0xFF]) + packed[len(packed) // 2 + 1:],
                          "gz_of_cut_text": gzip.compress(data[: right // 2], mtime=0)}[how])
    elif how.startswith("cut_"):
        at = {"cut_header": right // 2, "cut_right_svm": right + (left - right) // 2,
              "cut_left_svm": left + (len(data) - left) // 2, "cut_last_byte": len(data) - 1}[how]
        path.write_bytes(data[:at])
    elif how.startswith("flip_"):
        d = bytearray(data)
        at = {"flip_header": data.index(b"extraction.motion=") + 12, "flip_right_svm": right + (left - right) // 2,
              "flip_left_svm": left + (len(data) - left) // 2, "flip_section_length": right + len("right_svm ") + 1}[how]
        d[at] ^= 0xFF
        path.write_bytes(bytes(d))
    else:
        first, rest = data.split(b"\n", 1)
        path.write_bytes({"version_0": b"SASLMODEL 0", "version_2": b"SASLMODEL 2", "version_text": b"SASLMODEL one",
                          "no_version": b"SASLMODEL"}[how] + b"\n" + rest)
    return path


MODEL_CASES = {
    "cut_header": ["truncated"], "cut_right_svm": ["right_svm", "truncated"], "cut_left_svm": ["left_svm", "truncated"],
    "cut_last_byte": ["truncated"], "flip_header": ["unknown parameter", "\\x90"], "flip_right_svm": ["right_svm"], "flip_left_svm": ["left_svm"],
    "flip_section_length": [], "version_0": ["version", "0"], "version_2": ["version", "2"],
    "version_text": ["version"], "no_version": ["version"],
    "gz_cut": ["compressed", "cut short"], "gz_flip": ["compressed", "damaged"], "gz_of_cut_text": ["truncated"],
}


@pytest.fixture(scope="module")
def model_cases(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    return {how: damaged_model(d, how) for how in MODEL_CASES}


@pytest.mark.slow
@pytest.mark.parametrize("how", list(MODEL_CASES))
def test_damaged_model_refused(sasl_bin, core, media, tmp_path, model_cases, how):
    model = model_cases[how]
    out = tmp_path / "p.csv"
    out.write_text(EARLIER)
    r = predict(media.get("one_frame.mp4"), out, model=model, check=False)
    line = one_error_line(r, f"'{model}'")
    print(line)
    assert all(w in line.lower() for w in MODEL_CASES[how]), line
    untouched(out)
    with pytest.raises(core.Error, match=model.name) as e:
        core.Model.load(str(model))
    assert "\n" not in str(e.value)


def test_randomly_flipped_bytes_never_crash(core, media, tmp_path):
    """A small model with single bytes flipped (xor 0xFF) all over it: refused with a message naming the file."""
    small = tmp_path / "small.saslmodel"
    labels = tmp_path / "cells.csv"
    labels.write_text("frame,right_cell,left_cell\n" + "".join(f"{i},{1 + i % 7},{20 + i % 5}\n" for i in range(90)))
    video = media.small()[0]
    run_sasl("train", "--data", video, labels, "--out", small, "--no-probability", "--quiet")
    data = small.read_bytes()
    rng = random.Random(7)
    damaged = tmp_path / "flipped.saslmodel"
    for _ in range(150):
        d = bytearray(data)
        d[rng.randrange(len(d))] ^= 0xFF
        damaged.write_bytes(bytes(d))
        with pytest.raises(core.Error) as e:
            core.Model.load(str(damaged))
        assert "flipped.saslmodel" in str(e.value) and "\n" not in str(e.value), str(e.value)


@pytest.fixture(scope="module")
def other_models(media, tmp_path_factory):
    """Models trained with other extraction parameters than the default preset's."""
    d = tmp_path_factory.mktemp("other_models")
    video, labels = media.small()
    no_hold, narrow = d / "no_hold.saslmodel", d / "narrow.saslmodel"
    run_sasl("train", "--data", video, labels, "--out", no_hold, "--set", "face_reuse_last=false", "--quiet")
    run_sasl("train", "--data", video, labels, "--out", narrow, "--set", "feature_width=20", "--quiet")
    return {"no_hold": no_hold, "narrow": narrow}


def test_predict_uses_the_models_parameters(sasl_bin, core, media, tmp_path, other_models):
    video, out, model = media.get("face_lost.mp4"), tmp_path / "p.csv", other_models["no_hold"]
    r = predict(video, out, model=model)
    assert r.stderr == "" and "held face (face_reuse_last) 0," in r.stdout  # the model's face_reuse_last=false
    res = core.analyse(str(video), core.Model.load(str(model)))
    assert res["params"]["face_reuse_last"] == "false" and res["frames_with_held_face"] == 0


@pytest.mark.parametrize("args,differs", [(["--set", "face_reuse_last=true"], "face_reuse_last"),
                                          (["--preset", "default"], "face_reuse_last"),
                                          (["--preset", "orig"], "motion")])
def test_settings_that_contradict_the_model_are_noted(sasl_bin, media, tmp_path, other_models, args, differs):
    out = tmp_path / "p.csv"
    r = predict(media.get("face_lost.mp4"), out, *args, model=other_models["no_hold"])
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("note: predicting with settings other than the model was trained with")
    assert differs in lines[0], lines[0]
    check_predictions(out, 60)
    if args[0] == "--set":
        assert "held face (face_reuse_last) 20," in r.stdout


@pytest.mark.parametrize("args", [[], ["--preset", "default"], ["--set", "feature_width=40"]])
def test_settings_that_cannot_fit_the_model_are_refused(sasl_bin, core, media, tmp_path, other_models, args):
    out = tmp_path / "p.csv"
    out.write_text(EARLIER)
    model = other_models["narrow"]  # 20x30 features
    r = predict(media.get("face_lost.mp4"), out, *args, model=model, check=False)
    if not args:  # the model's own settings fit it
        assert r.returncode == 0 and r.stderr == ""
        return
    one_error_line(r, "trained on 20x30 features, these settings make 40x30")
    untouched(out)
    with pytest.raises(core.Error, match="model expects 600 features but the extraction makes 1200"):
        core.analyse(str(media.get("one_frame.mp4")), core.Model.load(str(model)), preset="default")


@pytest.fixture(scope="module")
def features(media, tmp_path_factory):
    """The small clip's features, and which of its frames are processed."""
    video, labels = media.small()
    path = tmp_path_factory.mktemp("features") / "small.saslfeat"
    run_sasl("extract", video, "--out", path, "--quiet")
    import sasl
    processed = set(np.flatnonzero(sasl.analyse(str(video))["processed"]).tolist())
    return path, labels, processed


def test_labels_with_missing_frames_train_on_the_labelled_ones(sasl_bin, features, tmp_path):
    feat, labels, processed = features
    rows = open(labels).read().splitlines()
    kept = [rows[0]] + rows[1::3]  # every third frame labelled
    sparse = tmp_path / "sparse.csv"
    sparse.write_text("\n".join(kept) + "\n")
    out = tmp_path / "m.saslmodel"
    r = run_sasl("train", "--data", feat, sparse, "--out", out)
    labelled = {int(line.split(",")[0]) for line in kept[1:]}
    assert f"{len(labelled & processed)} labelled processed frames" in r.stdout
    assert r.stderr.count("note:") == 0 and out.exists()
    # Labels for frames the video does not have (labels of another video?): noted, not used.
    beyond = tmp_path / "beyond.csv"
    beyond.write_text("\n".join(kept + ["500,100,100,200,100", "501,100,110,200,110"]) + "\n")
    r = run_sasl("train", "--data", feat, beyond, "--out", out)
    assert "note: labels '%s': 2 of %d labelled frames lie beyond the 90 frames" % (beyond, len(kept) + 1) in r.stderr
    only_beyond = tmp_path / "only_beyond.csv"
    only_beyond.write_text("frame,right_cell,left_cell\n500,10,20\n501,11,21\n")
    r = run_sasl("train", "--data", feat, only_beyond, "--out", tmp_path / "none.saslmodel", check=False)
    assert r.returncode == 1 and r.stderr.splitlines()[-1] == "sasl: error: training needs at least 2 labelled frames, got 0"
    assert not (tmp_path / "none.saslmodel").exists()


@pytest.mark.parametrize("content,words", [
    ("frame,right_cell,left_cell\n3,169,2\n", ["line 2", "right_cell 169 is outside the grid's cells 1..168"]),
    ("frame,right_cell,left_cell\n3,4,0\n", ["line 2", "left_cell 0 is outside"]),
    ("frame,right_cell,left_cell\n3,4,5\n4,-3,5\n", ["line 3", "right_cell -3 is outside"]),
    ("frame,right_cell,left_cell\n3,1.5,2\n", ["line 2", "'1.5' is not a whole number"]),
    ("frame,right_cell,left_cell\n3,nan,2\n", ["line 2", "'nan' is not a number"]),
    ("frame,right_x,right_y,left_x,left_y\n3,inf,20,30,40\n", ["line 2", "'inf' is not a number"]),
    ("frame,right_cell,left_cell\n-1,4,5\n", ["line 2", "frame must be a whole number"]),
    ("Frame,RightX,RightY,LeftX,LeftY\n3,1,2,3,4\n", ["line 1", "need columns"]),
    ("frame;right_cell;left_cell\n3;4;5\n", ["line 1", "need columns"]),
    ("frame,right_cell\n3,4\n", ["line 1", "need columns"]),
    ("right_x,right_y,left_x,left_y\n1,2,3,4\n", ["line 1", "need columns"]),
    ("frame,right_cell,left_cell\n", ["no labelled frames"]),
])
def test_bad_labels_refused(sasl_bin, features, tmp_path, content, words):
    feat = features[0]
    labels = tmp_path / "labels.csv"
    labels.write_text(content)
    out = tmp_path / "m.saslmodel"
    out.write_text(EARLIER)
    r = run_sasl("train", "--data", feat, labels, "--out", out, check=False)
    print(one_error_line(r, "labels.csv", *words))
    untouched(out)


def test_labels_edge_cases_that_are_accepted(sasl_bin, features, tmp_path):
    """A spreadsheet's UTF-8 mark before the header; wrists far outside the grid (clamped into its edge
    cells: docs/design.md, "The wrist grid")."""
    feat, _, processed = features
    frames = sorted(processed)[:6]
    labels = tmp_path / "labels.csv"
    labels.write_bytes(b"\xef\xbb\xbfframe,right_x,right_y,left_x,left_y\n" +
                       b"".join(b"%d,%d,-5000,%d,1e6\n" % (f, -9000 if i % 2 else 9000, 9000 if i % 2 else -9000)
                                for i, f in enumerate(frames)))
    r = run_sasl("train", "--data", feat, labels, "--out", tmp_path / "m.saslmodel")
    assert "6 labelled processed frames" in r.stdout


# ------------------------------------------------------------------------------- outputs: atomic

def test_predict_and_train_replace_outputs_whole(quick, sasl_bin, media, features, tmp_path):
    out, model = tmp_path / "p.csv", tmp_path / "m.saslmodel"
    out.write_text(EARLIER)
    model.write_text(EARLIER)
    predict(media.get("one_frame.mp4"), out, model=quick)
    assert len(rows_of(out)) == 1
    run_sasl("train", "--data", features[0], features[1], "--out", model, "--quiet")
    assert model.read_bytes().startswith(b"SASLMODEL 1\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.saslmodel", "p.csv"], "temporary files left"


@pytest.mark.parametrize("target", ["missing_folder", "is_a_folder"])
def test_unwritable_output_refused(quick, sasl_bin, media, features, tmp_path, target):
    out = tmp_path / "nowhere" / "p.csv" if target == "missing_folder" else tmp_path / "folder.csv"
    if target == "is_a_folder":
        out.mkdir()
    r = predict(media.get("one_frame.mp4"), out, model=quick, check=False)
    print(one_error_line(r, "cannot write", f"{out}'"))
    r = run_sasl("train", "--data", features[0], features[1], "--out", out, "--quiet", check=False)
    print(one_error_line(r, "cannot write", f"{out}'"))
    assert out.is_dir() if target == "is_a_folder" else not out.parent.exists()


def start_and_stop(args, sig, after):
    # A test runner started in the background by a non-interactive shell inherits SIGINT ignored,
    # and so would sasl: give it the default action, as from an interactive terminal.
    p = subprocess.Popen([str(SASL), *map(str, args)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(after)  # the model loaded, the video being analysed
        assert p.poll() is None, "finished before it could be interrupted"
        p.send_signal(sig)
        p.wait(timeout=60)
        return p.returncode
    finally:  # a failed check leaves no sasl running on (it would analyse the 10-minute clip)
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["INT", "TERM", "KILL"])
def test_interrupted_predict_and_train_leave_the_earlier_output(sasl_bin, media, tmp_path, sig):
    long = media.get("long_10min.mp4")
    out, model = tmp_path / "p.csv", tmp_path / "m.saslmodel"
    out.write_text(EARLIER)
    model.write_text(EARLIER)
    assert start_and_stop(["predict", long, "--model", MODEL, "--out", out], sig, 2.5) == -sig
    untouched(out)
    labels = tmp_path / "labels.csv"
    labels.write_text("frame,right_cell,left_cell\n" + "".join(f"{i},{1 + i % 168},{1 + (i * 7) % 168}\n"
                                                                for i in range(9000)))
    assert start_and_stop(["train", "--data", long, labels, "--out", model], sig, 2) == -sig
    untouched(model)


# -------------------------------------------------------------------------------- headless batch

@pytest.mark.blender
def test_headless_batch_names_the_bad_video_and_finishes_the_others(media, tmp_path):
    if not shutil.which("blender"):
        pytest.fail("blender not installed (the README's test command installs it)")
    small = media.small()[0]
    videos = [tmp_path / "good_a.mp4", media.get("cut_h264.mp4"), tmp_path / "good_b.mp4"]
    shutil.copy(small, videos[0])
    shutil.copy(small, videos[2])
    out = tmp_path / "out"
    r = subprocess.run(["blender", "-b", "--factory-startup", "-P", str(ROOT / "addon" / "headless.py"), "--",
                        "animate", *map(str, videos), "--out", str(out)], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "SASL_NATIVE_PATH": str(PYTHON_DIR)})  # this build's module
    log = r.stdout + r.stderr
    print(log[-3000:])
    assert r.returncode == 1, log[-3000:]
    assert "Traceback" not in log
    lines = r.stdout.splitlines()
    bad = [ln for ln in lines if ln.startswith("cut_h264.mp4: FAILED")]
    assert len(bad) == 1 and "truncated or damaged" in bad[0], log[-3000:]
    for stem in ("good_a", "good_b"):
        assert len([ln for ln in lines if ln.startswith(stem + ":") and "90 frames" in ln]) == 1, log[-3000:]
        assert len(rows_of(out / f"{stem}.csv")) == 90
    assert "headless: 2 of 3 videos animated" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == ["good_a.blend", "good_a.csv", "good_b.blend", "good_b.csv"]


# ------------------------------------------------------------------------------- long run memory

# Runs a command and prints its exit code and peak resident memory (KB). Through this small process
# because a child's peak counts the memory it had when it was forked, before it became sasl: from the
# test process (hundreds of MB once it has drawn the 4K clip) it would be the test's size, not sasl's.
RSS_WRAPPER = """import resource, subprocess, sys
rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode
print(rc, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"""


def peak_rss_mb(args, timeout=300):
    """Runs sasl with args: its exit code and peak resident memory (MB), from the kernel's own count."""
    r = subprocess.run([sys.executable, "-c", RSS_WRAPPER, str(SASL), *map(str, args)], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr
    rc, kb = r.stdout.split()
    return int(rc), int(kb) / 1024.0


@pytest.mark.slow
def test_ten_minutes_take_no_more_memory_than_one(sasl_bin, media, tmp_path):
    """9000 frames (10 minutes at 15 frames/s, 320x240) against 900: memory must not grow with the video."""
    short, long = media.get("long_1min.mp4"), media.get("long_10min.mp4")
    rc1, one = peak_rss_mb(["predict", short, "--model", MODEL, "--out", tmp_path / "1.csv", "--quiet"])
    rc10, ten = peak_rss_mb(["predict", long, "--model", MODEL, "--out", tmp_path / "10.csv", "--quiet"])
    assert rc1 == rc10 == 0
    assert len(rows_of(tmp_path / "10.csv")) == 9000 and len(rows_of(tmp_path / "1.csv")) == 900
    report = f"peak RSS: 1 minute (900 frames) {one:.1f} MB, 10 minutes (9000 frames) {ten:.1f} MB"
    print(report)
    (GEN / "peak_rss.txt").write_text(report + "\n")
    assert ten < 1.3 * one + 20, report
    # Stricter: 8100 more frames may add 25 MB at most (3 KB a frame). Keeping each frame's 2 x 168
    # probabilities, as predict did before, added 46 MB here (166 -> 212 MB).
    assert ten - one < 25, report
