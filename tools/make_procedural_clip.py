#!/usr/bin/python3
"""Render a procedurally generated "signer" clip with exact wrist labels.

The signer is a real face photograph (the astronaut from scikit-image, cut out once with GrabCut)
on a drawn neck and dark-shirted torso, with two skin-coloured arms (shoulder -> elbow -> wrist,
hand blob at the wrist) whose wrists follow a seeded random smooth motion inside the 14x12 wrist
grid (docs/design.md, "The wrist grid"). The arms take the hue of the face's nose patch, so the
nose-hue skin detection (docs/design.md, "Pipeline stages per frame") finds them, and they move fast
enough that frame differencing passes the 7000-pixel motion gate on most frames.

Outputs: an .mp4 (ffmpeg + libx264 yuv420p when available, else OpenCV 'mp4v'), an optional raw
.y4m (C444 full-range YCbCr as OpenCV's YCrCb, or C420jpeg as OpenCV's I420 -- the conversions the
project's own y4m reader uses), and a labels CSV
  frame,right_x,right_y,left_x,left_y,face_x,face_y,face_w,face_h
(wrist pixels per frame; right = signer's right = image left; the face box where the face was drawn).

--check prints the Viola-Jones detection rate and the motion-gate share over the rendered frames (and
over the decoded .mp4 when one was written).

Runs with Debian 12's /usr/bin/python3 and python3-opencv / python3-numpy (python3-skimage only as a
fallback to find the photograph). See tools/README.md.
"""

import argparse
import fractions
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np

try:
    import cv2
except ImportError:  # pragma: no cover - reported as a clear error
    sys.stderr.write("make_procedural_clip: error: OpenCV for Python is missing (apt install python3-opencv)\n")
    sys.exit(1)

from sasltools import grid
from sasltools.atomic import commit, temporary_name
from sasltools.y4m import Y4mWriter as Y4mStream

PROG = "make_procedural_clip"

ASTRONAUT_PATHS = [
    "/usr/lib/python3/dist-packages/skimage/data/astronaut.png",
    "/usr/share/skimage/data/astronaut.png",
]
CASCADE_PATHS = [
    "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml",
    "/usr/share/opencv/haarcascades/haarcascade_frontalface_alt2.xml",
]

# Where things are in the 512x512 astronaut photograph (measured once with the alt2 cascade:
# detectMultiScale(grey, 1.1, 3) -> (177, 66, 97, 97)).
SRC_FACE = (177, 66, 97, 97)
SRC_CROP = (135, 0, 320, 192)          # x0, y0, x1, y1 of the head cut-out (hair to chin)
SRC_NECK_CUT = 184                     # rows from here down (the suit collar) are never head
SRC_JAW_FROM = 150                     # from this row down the head outline is SRC_JAW, not GrabCut's
SRC_JAW = [(184, 146), (186, 168), (192, 177), (204, 183), (240, 183), (251, 176), (255, 165), (258, 146)]
SRC_NECK = (191, 252)                  # x0, x1 of the photograph's neck below the chin
SRC_HEAD_ELLIPSE = ((225, 102), (78, 88))   # GrabCut "probably head" (centre, axes), crop-relative below
SRC_CORE_ELLIPSE = ((225, 112), (40, 55))   # GrabCut "surely head"

REF_W, REF_H = 640, 480
FACE_W_REF = 116.0                     # drawn face-box width at 640x480 (design wants ~100-130 px)
GATE_PIXELS_REF = 7000                 # the motion gate at 640x480 (docs/design.md)
DIFF_THRESHOLD = 20

NAMED_COLOURS = {  # RGB
    "black": (18, 18, 20), "charcoal": (45, 47, 52), "darkgrey": (60, 60, 64), "darkgray": (60, 60, 64),
    "grey": (110, 110, 115), "gray": (110, 110, 115), "navy": (28, 34, 66), "darkblue": (20, 30, 90),
    "blue": (35, 60, 140), "maroon": (80, 20, 28), "darkred": (100, 18, 22), "darkgreen": (22, 60, 36),
    "green": (40, 110, 60), "purple": (60, 30, 80), "teal": (20, 80, 85), "white": (235, 235, 235),
    "wall": (118, 134, 150), "beige": (200, 190, 165), "lightgrey": (200, 200, 200),
    "lightgray": (200, 200, 200), "slate": (90, 105, 120),
}


class ClipError(Exception):
    """A runtime failure reported as one line on stderr with exit code 1."""


# --------------------------------------------------------------------------------------------------
# argument handling


def parse_colour(text):
    """'navy', '#1c2242', '1c2242' or '28,34,66' (RGB) -> BGR tuple of ints."""
    t = text.strip().lower()
    if t in NAMED_COLOURS:
        r, g, b = NAMED_COLOURS[t]
        return (b, g, r)
    h = t[1:] if t.startswith("#") else t
    if len(h) == 6 and all(c in "0123456789abcdef" for c in h):
        r, g, b = int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)
        return (b, g, r)
    parts = t.split(",")
    if len(parts) == 3:
        try:
            r, g, b = (int(p) for p in parts)
        except ValueError:
            r = -1
        if all(0 <= v <= 255 for v in (r, g, b)) and r != -1:
            return (b, g, r)
    raise argparse.ArgumentTypeError(
        "bad colour %r: use a name (%s), #RRGGBB or R,G,B with 0..255" % (text, ", ".join(sorted(NAMED_COLOURS))))


def build_parser():
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Render a procedural signer clip (real face photo, drawn torso and arms) with exact wrist labels.")
    p.add_argument("--out", metavar="PATH.mp4", help="video to write (ffmpeg+libx264 yuv420p if available, else mp4v)")
    p.add_argument("--y4m", metavar="PATH.y4m", help="also write raw YUV4MPEG2 (C444 unless --y4m-420)")
    p.add_argument("--y4m-420", action="store_true", help="write the .y4m as C420jpeg instead of C444")
    p.add_argument("--labels", metavar="PATH.csv", help="per-frame wrist and face-box labels")
    p.add_argument("--frames", type=int, default=120, help="number of frames (default 120)")
    p.add_argument("--fps", type=float, default=15.0, help="frames per second (default 15)")
    p.add_argument("--width", type=int, default=640, help="frame width, even, >= 160 (default 640)")
    p.add_argument("--height", type=int, default=480, help="frame height, even, >= 120 (default 480)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the motion and background (default 0)")
    p.add_argument("--sleeves", choices=["bare", "short"], default="short",
                   help="upper arms bare skin or in short shirt sleeves (default short); forearms are always bare")
    p.add_argument("--background", choices=["plain", "textured"], default="plain", help="background (default plain)")
    p.add_argument("--bg-color", type=parse_colour, default=parse_colour("wall"),
                   help="background colour (default 'wall', a blue-grey far from skin in hue and brightness)")
    p.add_argument("--shirt", type=parse_colour, default=parse_colour("navy"),
                   help="shirt colour: name, #RRGGBB or R,G,B (default navy)")
    p.add_argument("--noise", type=float, default=2.0, help="sensor noise sigma in grey levels, 0 = off (default 2)")
    p.add_argument("--head-bob", type=float, default=1.5,
                   help="head bob amplitude in pixels at 640x480 (scaled with the frame), 0 = still (default 1.5)")
    p.add_argument("--speed", type=float, default=1.0, help="wrist speed multiplier (default 1)")
    p.add_argument("--encoder", choices=["auto", "x264", "mp4v"], default="auto",
                   help="auto: ffmpeg+libx264 when available, else OpenCV mp4v (default auto)")
    p.add_argument("--crf", type=int, default=16, help="libx264 quality, lower is better (default 16)")
    p.add_argument("--check", action="store_true",
                   help="print the Viola-Jones detection rate and the motion-gate share of the clip")
    p.add_argument("--dump-png", metavar="DIR", help="also write frame_NNNN.png for the frames in --dump-frames")
    p.add_argument("--dump-frames", default="0,30,60,90", help="comma-separated frame numbers for --dump-png")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors (and --check results)")
    return p


def validate(p, a):
    if a.frames < 1:
        p.error("--frames must be at least 1 (got %d)" % a.frames)
    if a.frames > 1000000:
        p.error("--frames must be at most 1000000 (got %d)" % a.frames)
    if not (a.fps > 0 and math.isfinite(a.fps)) or a.fps > 1000:
        p.error("--fps must be a number in (0, 1000] (got %s)" % a.fps)
    if a.width < 160 or a.height < 120:
        p.error("--width/--height must be at least 160x120 (got %dx%d)" % (a.width, a.height))
    if a.width > 7680 or a.height > 4320:
        p.error("--width/--height must be at most 7680x4320 (got %dx%d)" % (a.width, a.height))
    if a.width % 2 or a.height % 2:
        p.error("--width and --height must be even (4:2:0 video needs it; got %dx%d)" % (a.width, a.height))
    if a.width > 4 * a.height or a.height > 4 * a.width:
        p.error("--width/--height aspect ratio must be within 4:1 (got %dx%d)" % (a.width, a.height))
    if a.y4m_420 and not a.y4m:
        p.error("--y4m-420 needs --y4m PATH")
    if not (0 <= a.noise <= 50):
        p.error("--noise must be in [0, 50] (got %s)" % a.noise)
    if not (0 <= a.head_bob <= 20):
        p.error("--head-bob must be in [0, 20] (got %s)" % a.head_bob)
    if not (0.05 <= a.speed <= 10):
        p.error("--speed must be in [0.05, 10] (got %s)" % a.speed)
    if not (0 <= a.crf <= 51):
        p.error("--crf must be in [0, 51] (got %d)" % a.crf)
    paths = [x for x in (a.out, a.y4m, a.labels) if x]
    if len(set(os.path.abspath(x) for x in paths)) != len(paths):
        p.error("--out, --y4m and --labels must be different files")
    for opt, path in (("--out", a.out), ("--y4m", a.y4m), ("--labels", a.labels)):
        if not path:
            continue
        if os.path.isdir(path):
            p.error("%s %s is a directory" % (opt, path))
        d = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(d):
            p.error("%s %s: directory %s does not exist" % (opt, path, d))
        if not os.access(d, os.W_OK):
            p.error("%s %s: directory %s is not writable" % (opt, path, d))
    if a.out and os.path.splitext(a.out)[1].lower() not in (".mp4", ".mkv", ".avi", ".mov"):
        p.error("--out %s: use a .mp4 (or .mkv/.avi/.mov) name" % a.out)
    if a.dump_png:
        if not os.path.isdir(a.dump_png):
            p.error("--dump-png %s: directory does not exist" % a.dump_png)
        try:
            a.dump_set = {int(x) for x in a.dump_frames.split(",") if x.strip()}
        except ValueError:
            p.error("--dump-frames must be comma-separated whole numbers (got %r)" % a.dump_frames)
    else:
        a.dump_set = set()
    if not (a.out or a.y4m or a.labels or a.check or a.dump_png):
        p.error("nothing to do: give at least one of --out, --y4m, --labels, --check, --dump-png")


# --------------------------------------------------------------------------------------------------
# the face photograph


def _imread_quiet(path):
    """cv2.imread without libpng's 'iCCP: known incorrect sRGB profile' chatter on stderr."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        try:
            return cv2.imread(path, cv2.IMREAD_COLOR)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            os.close(devnull)
    except OSError:
        return cv2.imread(path, cv2.IMREAD_COLOR)


def load_astronaut():
    for path in ASTRONAUT_PATHS:
        if os.path.exists(path):
            img = _imread_quiet(path)
            if img is not None and img.shape[:2] == (512, 512):
                return img
    try:
        from skimage import data  # noqa: WPS433 - optional fallback
        return cv2.cvtColor(np.ascontiguousarray(data.astronaut()), cv2.COLOR_RGB2BGR)
    except Exception as e:  # noqa: BLE001
        raise ClipError("cannot find skimage's astronaut.png (apt install python3-skimage): %s" % e)


def find_cascade():
    for path in CASCADE_PATHS:
        if os.path.exists(path):
            return path
    base = getattr(getattr(cv2, "data", None), "haarcascades", None)
    if base and os.path.exists(os.path.join(base, "haarcascade_frontalface_alt2.xml")):
        return os.path.join(base, "haarcascade_frontalface_alt2.xml")
    return None


def head_cutout(photo):
    """The head (hair to chin) of the photograph and a soft alpha mask, via GrabCut."""
    x0, y0, x1, y1 = SRC_CROP
    crop = photo[y0:y1, x0:x1].copy()
    h, w = crop.shape[:2]
    (hcx, hcy), hax = SRC_HEAD_ELLIPSE
    (ccx, ccy), cax = SRC_CORE_ELLIPSE
    mask = np.full((h, w), cv2.GC_BGD, np.uint8)
    cv2.ellipse(mask, (hcx - x0, hcy - y0), hax, 0, 0, 360, cv2.GC_PR_FGD, -1)
    cv2.ellipse(mask, (ccx - x0, ccy - y0), cax, 0, 0, 360, cv2.GC_FGD, -1)
    mask[SRC_NECK_CUT - y0:, :] = cv2.GC_BGD
    fallback = (mask != cv2.GC_BGD).astype(np.uint8)
    try:
        cv2.setRNGSeed(12345)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(crop, mask, None, bgd, fgd, 5, cv2.GC_INIT_WITH_MASK)
        m = ((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)).astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9)))
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m)
        if n > 1:
            m = (lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
        if m.sum() < 0.5 * fallback.sum():  # GrabCut went wrong: fall back to the ellipse
            m = fallback
    except cv2.error:
        m = fallback
    # the eyes-to-mouth core of the face is always head (keeps the cascade's features intact)
    fx, fy, fw, fh = SRC_FACE
    cv2.rectangle(m, (fx - x0 + 14, fy - y0 + 6), (fx - x0 + fw - 14, fy - y0 + fh - 22), 1, -1)
    # below the mouth GrabCut also takes some of the suit's collar ring: use a hand-traced jaw and neck
    m[SRC_JAW_FROM - y0:, :] = 0
    jaw = np.array([(x - x0, y - y0) for x, y in SRC_JAW], np.int32)
    cv2.fillPoly(m, [jaw], 1)
    m[SRC_NECK_CUT - y0:, :] = 0
    return crop, m.astype(np.float32)


def nose_colour(photo):
    """Mean BGR of the 10x10 nose patch (face-box centre, slightly below mid-height)."""
    fx, fy, fw, fh = SRC_FACE
    cx, cy = fx + fw // 2, fy + int(round(fh * 0.55))
    patch = photo[cy - 5:cy + 5, cx - 5:cx + 5].reshape(-1, 3).astype(np.float64)
    return patch.mean(axis=0)


# --------------------------------------------------------------------------------------------------
# geometry


class Layout:
    """Body geometry in pixels of the output frame; everything scales with the face width w."""

    def __init__(self, W, H):
        self.W, self.H = W, H
        self.sc = min(W / REF_W, H / REF_H)
        self.w = FACE_W_REF * self.sc
        w = self.w
        self.k = self.w / SRC_FACE[2]                  # photograph -> frame scale
        self.cx, self.cy = W / 2.0, 0.29 * H           # nominal face centre
        s = w * grid.CELL_PER_FACE                     # grid cell side (docs/design.md, "The wrist grid")
        self.s = s
        self.grid = (self.cx - grid.ORIGIN_LEFT * s, self.cy - grid.ORIGIN_UP * s,
                     self.cx + (grid.COLS - grid.ORIGIN_LEFT) * s, self.cy + (grid.ROWS - grid.ORIGIN_UP) * s)
        self.shoulder_y = self.cy + 1.5 * w
        self.shoulder = {"R": np.array([self.cx - 1.28 * w, self.shoulder_y]),
                         "L": np.array([self.cx + 1.28 * w, self.shoulder_y])}
        self.L1, self.L2 = 1.9 * w, 1.6 * w            # upper arm, forearm (to the wrist)
        self.reach = 0.97 * (self.L1 + self.L2)
        gx0, gy0, gx1, gy1 = self.grid
        m = 0.02 * s
        self.box = (max(gx0 + m, 0.12 * w), max(gy0 + m, 0.10 * w),
                    min(gx1 - m, W - 0.12 * w), min(gy1 - m, H - 0.15 * w))
        # keep-out zone for the wrists: the face box grown so that hand and forearm stay off the face.
        # For the signer's right wrist (image left) it is {x > fx_lo, y < fy_hi}: crossing the body's
        # midline is only allowed below the chin; mirrored for the left wrist.
        self.keep_x = 0.97 * w
        self.keep_y = self.cy + 1.30 * w

    def forbidden(self, side, p):
        x, y = p
        if y >= self.keep_y:
            return False
        return x > self.cx - self.keep_x if side == "R" else x < self.cx + self.keep_x

    def inside_box(self, p):
        x0, y0, x1, y1 = self.box
        return x0 <= p[0] <= x1 and y0 <= p[1] <= y1

    def allowed(self, side, p):
        return (self.inside_box(p) and not self.forbidden(side, p)
                and np.hypot(*(p - self.shoulder[side])) <= 0.95 * self.reach)

    def project(self, side, p):
        """Move p to the nearest allowed place (continuous near the boundary)."""
        x0, y0, x1, y1 = self.box
        p = np.array([min(max(p[0], x0), x1), min(max(p[1], y0), y1)], float)
        if self.forbidden(side, p):
            edge = self.cx - self.keep_x if side == "R" else self.cx + self.keep_x
            dx = abs(p[0] - edge)
            dy = self.keep_y - p[1]
            if dx < dy:
                p[0] = edge
            else:
                p[1] = self.keep_y
        v = p - self.shoulder[side]
        d = np.hypot(*v)
        if d > self.reach:
            p = self.shoulder[side] + v * (self.reach / d)
        return p


def smooth_noise(rng, n, fps, lo, hi, freqs=(0.08, 0.45), terms=3):
    """Sum of a few sinusoids with random frequencies and phases, mapped into [lo, hi]."""
    t = np.arange(n) / fps
    f = rng.uniform(freqs[0], freqs[1], terms)
    ph = rng.uniform(0, 2 * np.pi, terms)
    amp = rng.uniform(0.5, 1.0, terms)
    v = (amp[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None])).sum(0) / amp.sum()
    return lo + (hi - lo) * (0.5 + 0.5 * v)


def wrist_track(lay, side, rng, n, fps, speed):
    """Random waypoints inside the allowed region joined by a Catmull-Rom spline in time."""
    w = lay.w
    x0, y0, x1, y1 = lay.box
    chest = np.array([lay.cx + (-0.7 if side == "R" else 0.7) * w, lay.cy + 2.5 * w])

    def sample(prev):
        for _ in range(200):
            if rng.random() < 0.35:
                p = chest + rng.normal(0, 0.9 * w, 2)
            else:
                p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if not lay.allowed(side, p):
                continue
            if prev is not None:
                d = np.hypot(*(p - prev))
                if d < 0.9 * w or d > 3.8 * w:
                    continue
                ts = np.linspace(0, 1, 24)[:, None]
                seg = prev[None, :] * (1 - ts) + p[None, :] * ts
                if any(lay.forbidden(side, q) for q in seg):
                    continue
            return p
        return lay.project(side, chest + rng.normal(0, 0.3 * w, 2))

    pts, times = [], []
    t = 0.0
    p = sample(None)
    pts.append(p)
    times.append(t)
    duration = (n + 2) / fps
    while t < duration + 1.0:
        if rng.random() < 0.10:                        # short pause
            t += rng.uniform(0.07, 0.25)
            pts.append(p.copy())
            times.append(t)
        q = sample(p)
        v = rng.uniform(2.6, 5.2) * w * speed           # pixels per second
        t += max(np.hypot(*(q - p)) / v, 1.5 / fps)
        pts.append(q)
        times.append(t)
        p = q
    P = np.array(pts)
    T = np.array(times)
    m = np.zeros_like(P)
    for i in range(1, len(P) - 1):
        if np.allclose(P[i], P[i - 1]) or np.allclose(P[i], P[i + 1]):
            continue
        tangent = (P[i + 1] - P[i - 1]) / (T[i + 1] - T[i - 1])
        cap = 1.2 * min(np.hypot(*(P[i + 1] - P[i])) / (T[i + 1] - T[i]),
                        np.hypot(*(P[i] - P[i - 1])) / (T[i] - T[i - 1]))
        norm = np.hypot(*tangent)
        m[i] = tangent * (min(1.0, cap / norm) if norm > 0 else 0.0)
    tf = np.arange(n) / fps
    idx = np.clip(np.searchsorted(T, tf, side="right") - 1, 0, len(T) - 2)
    out = np.empty((n, 2))
    for f in range(n):
        i = idx[f]
        dt = T[i + 1] - T[i]
        u = (tf[f] - T[i]) / dt
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        q = h00 * P[i] + h10 * dt * m[i] + h01 * P[i + 1] + h11 * dt * m[i + 1]
        out[f] = lay.project(side, q)
    return out


def arm_pose(lay, side, wrist, elbow_angle_deg, prev_dir):
    """Shoulder, elbow (2D) and depths from a 2D wrist and an elbow angle, pseudo-3D two-bone IK."""
    L1, L2 = lay.L1, lay.L2
    S = np.array([lay.shoulder[side][0], lay.shoulder[side][1], 0.0])
    th = math.radians(elbow_angle_deg)
    d3 = math.sqrt(L1 * L1 + L2 * L2 - 2 * L1 * L2 * math.cos(th))
    v2 = wrist - S[:2]
    d2 = float(np.hypot(*v2))
    d3 = min(max(d3, d2), 0.995 * (L1 + L2))
    z = math.sqrt(max(d3 * d3 - d2 * d2, 0.0))          # wrist towards the camera
    W = np.array([wrist[0], wrist[1], z])
    axis = (W - S) / d3
    a = (d3 * d3 + L1 * L1 - L2 * L2) / (2 * d3)
    h = math.sqrt(max(L1 * L1 - a * a, 0.0))
    out = -1.0 if side == "R" else 1.0
    g = np.array([0.45 * out, 1.0, -0.25])             # elbows hang down, a little out and back
    perp = g - axis * float(g @ axis)
    nrm = float(np.linalg.norm(perp))
    if nrm < 1e-6:
        perp = prev_dir if prev_dir is not None else np.array([out, 0.0, 0.0])
    else:
        perp = perp / nrm
    E = S + axis * a + perp * h
    return S, E, W, perp


# --------------------------------------------------------------------------------------------------
# drawing

SHIFT = 4
ONE = 1 << SHIFT


def _pt(p):
    return (int(round(p[0] * ONE)), int(round(p[1] * ONE)))


def shade(colour, f):
    """Scale a BGR colour (keeps its hue and saturation as long as nothing clips)."""
    c = np.asarray(colour, float) * f
    top = c.max()
    if top > 255:
        c = c * (255.0 / top)
    return tuple(float(v) for v in c)


def circle(img, c, r, col):
    cv2.circle(img, _pt(c), int(round(r * ONE)), col, -1, cv2.LINE_AA, SHIFT)


def taper(img, a, b, ra, rb, col):
    """Filled capsule from a (radius ra) to b (radius rb)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    L = float(np.hypot(*d))
    if L > 1e-6:
        n = np.array([-d[1], d[0]]) / L
        poly = np.array([_pt(a + n * ra), _pt(b + n * rb), _pt(b - n * rb), _pt(a - n * ra)], np.int32)
        cv2.fillConvexPoly(img, poly, col, cv2.LINE_AA, SHIFT)
    circle(img, a, ra, col)
    circle(img, b, rb, col)


def ellipse(img, c, axes, angle_deg, col):
    cv2.ellipse(img, _pt(c), (int(round(axes[0] * ONE)), int(round(axes[1] * ONE))), angle_deg, 0, 360,
                col, -1, cv2.LINE_AA, SHIFT)


class Renderer:
    def __init__(self, args):
        self.a = args
        W, H = args.width, args.height
        self.W, self.H = W, H
        self.lay = Layout(W, H)
        lay = self.lay
        self.photo = load_astronaut()
        self.skin = nose_colour(self.photo)
        self.shirt = np.array(args.shirt, float)
        seeds = np.random.SeedSequence(args.seed).spawn(6)
        self.rng_bg = np.random.default_rng(seeds[0])
        rng_r, rng_l = np.random.default_rng(seeds[1]), np.random.default_rng(seeds[2])
        rng_misc = np.random.default_rng(seeds[3])
        self.rng_noise = np.random.default_rng(seeds[4])
        n, fps = args.frames, args.fps

        # wrists, elbow angles, hand flex and width, head bob
        self.track = {"R": wrist_track(lay, "R", rng_r, n, fps, args.speed),
                      "L": wrist_track(lay, "L", rng_l, n, fps, args.speed)}
        self.elbow = {s: smooth_noise(rng_misc, n, fps, 65.0, 160.0) for s in ("R", "L")}
        self.flex = {s: smooth_noise(rng_misc, n, fps, -30.0, 30.0, (0.1, 0.6)) for s in ("R", "L")}
        self.palm = {s: smooth_noise(rng_misc, n, fps, 0.72, 1.0, (0.1, 0.5)) for s in ("R", "L")}
        amp = args.head_bob * lay.sc
        if amp > 0:
            bx = smooth_noise(rng_misc, n, fps, -amp, amp, (0.2, 0.7), 2)
            by = smooth_noise(rng_misc, n, fps, -0.7 * amp, 0.7 * amp, (0.2, 0.7), 2)
        else:
            bx = by = np.zeros(n)
        self.bob = np.stack([np.round(bx), np.round(by)], 1).astype(int)

        self._build_head()
        self.base = self._build_base()
        self._build_noise()
        self.prev_perp = {"R": None, "L": None}

    # ---- static parts
    def _build_head(self):
        crop, mask = head_cutout(self.photo)
        k = self.lay.k
        sw, sh = int(round(crop.shape[1] * k)), int(round(crop.shape[0] * k))
        interp = cv2.INTER_AREA if k < 1 else cv2.INTER_CUBIC
        sprite = cv2.resize(crop, (sw, sh), interpolation=interp).astype(np.float32)
        alpha = cv2.resize(mask, (sw, sh), interpolation=cv2.INTER_LINEAR)
        feather = max(1, int(round(2.0 * k))) * 2 + 1
        alpha = cv2.GaussianBlur(alpha, (feather, feather), 0)
        alpha = np.clip(alpha, 0, 1)[:, :, None]
        self.head_pm = sprite * alpha
        self.head_inv = 1.0 - alpha
        fx, fy, fw, fh = SRC_FACE
        x0, y0 = SRC_CROP[0], SRC_CROP[1]
        # sprite origin so that the face centre lands on the layout's face centre
        fcx_s, fcy_s = (fx - x0 + fw / 2) * k, (fy - y0 + fh / 2) * k
        self.head_x = int(round(self.lay.cx - fcx_s))
        self.head_y = int(round(self.lay.cy - fcy_s))
        self.face_in_sprite = ((fx - x0) * k, (fy - y0) * k, fw * k, fh * k)

    def _build_base(self):
        a, lay, W, H = self.a, self.lay, self.W, self.H
        w = lay.w
        bg = np.empty((H, W, 3), np.float32)
        bg[:] = np.asarray(a.bg_color, np.float32)
        rng = self.rng_bg
        if a.background == "textured":
            lo = rng.normal(0, 1, (7, 9, 1)).astype(np.float32)
            lo = cv2.resize(lo, (W, H), interpolation=cv2.INTER_CUBIC)[:, :, None]
            bg += 9.0 * lo
            # a door frame or wall edge, a framed picture, a shelf line, grain
            xd = int(rng.uniform(0.72, 0.9) * W)
            bg[:, xd:] *= 0.9
            cv2.rectangle(bg, (xd - int(0.02 * W), 0), (xd, H), shade(a.bg_color, 0.75), -1)
            px, py = int(rng.uniform(0.04, 0.16) * W), int(rng.uniform(0.05, 0.2) * H)
            pw, ph = int(0.16 * W), int(0.14 * H)
            cv2.rectangle(bg, (px, py), (px + pw, py + ph), (60.0, 70.0, 85.0), -1)
            cv2.rectangle(bg, (px + 5, py + 5), (px + pw - 5, py + ph - 5), (150.0, 160.0, 120.0), -1)
            cv2.line(bg, (px + 8, py + ph - 14), (px + pw // 2, py + 16), (110.0, 130.0, 90.0), 4)
            ys = int(rng.uniform(0.55, 0.7) * H)
            cv2.rectangle(bg, (0, ys), (int(0.2 * W), ys + max(3, H // 80)), shade(a.bg_color, 0.7), -1)
            bg += rng.normal(0, 2.5, (H, W, 1)).astype(np.float32)
        else:
            # plain wall with a faint light falloff
            yy = (np.arange(H, dtype=np.float32) / H)[:, None, None]
            bg *= (1.04 - 0.08 * yy)
        img = np.clip(bg, 0, 255)

        skin = self.skin
        cx, cy = lay.cx, lay.cy
        # neck (behind the head's chin)
        neck_top = cy + 0.5 * w
        neck_bot = lay.shoulder_y
        nx0, nx1 = SRC_NECK[0], SRC_NECK[1]
        ncx = cx + ((nx0 + nx1) / 2.0 - (SRC_FACE[0] + SRC_FACE[2] / 2.0)) * lay.k
        nr = (nx1 - nx0) / 2.0 * lay.k * 0.95
        neck = np.zeros((H, W), np.uint8)
        taper(neck, (ncx, neck_top), (ncx, neck_bot), nr, nr * 1.06, 255)
        # lit from the image's left as in the photograph
        xx = np.arange(W, dtype=np.float32)
        f = np.clip(0.98 - 0.42 * (xx - (ncx - nr)) / (2 * nr), 0.56, 0.98)[None, :, None]
        col = np.asarray(skin, np.float32)[None, None, :] * f
        a = (neck.astype(np.float32) / 255.0)[:, :, None]
        img = img * (1 - a) + col * a
        # torso: trapezius slope, round shoulders, sides down to the frame bottom
        sy = lay.shoulder_y
        sh = self.shirt
        dark = shade(sh, 0.85)
        xs = lay.shoulder["R"][0]
        xe = lay.shoulder["L"][0]
        poly = np.array([
            _pt((cx - 0.4 * w, cy + 0.95 * w)), _pt((cx + 0.4 * w, cy + 0.95 * w)),
            _pt((xe, sy - 0.38 * w)), _pt((xe + 0.32 * w, sy - 0.1 * w)),
            _pt((xe + 0.36 * w, H + 2)), _pt((xs - 0.36 * w, H + 2)),
            _pt((xs - 0.32 * w, sy - 0.1 * w)), _pt((xs, sy - 0.38 * w)),
        ], np.int32)
        cv2.fillPoly(img, [poly], tuple(float(v) for v in sh), cv2.LINE_AA, SHIFT)
        circle(img, (xs, sy), 0.38 * w, tuple(float(v) for v in sh))
        circle(img, (xe, sy), 0.38 * w, tuple(float(v) for v in sh))
        # neckline (skin V), collar rim, a couple of folds
        v = np.array([_pt((cx - 0.3 * w, cy + 0.93 * w)), _pt((cx + 0.3 * w, cy + 0.93 * w)),
                      _pt((cx, cy + 1.36 * w))], np.int32)
        cv2.fillConvexPoly(img, v, shade(skin, 0.8), cv2.LINE_AA, SHIFT)
        rim = shade(sh, 1.35) if sh.max() < 150 else shade(sh, 0.8)
        t = max(1, int(round(0.05 * w)))
        cv2.polylines(img, [v[[0, 2, 1]]], False, rim, t, cv2.LINE_AA, SHIFT)
        for dx in (-0.6, 0.55):
            cv2.line(img, _pt((cx + dx * w, sy + 0.7 * w)), _pt((cx + dx * 1.1 * w, H)), dark,
                     max(1, int(0.03 * w)), cv2.LINE_AA, SHIFT)
        yy = (np.arange(H, dtype=np.float32) / H)[:, None, None]
        body = np.zeros((H, W), np.uint8)
        cv2.fillPoly(body, [poly], 1, cv2.LINE_8, SHIFT)
        shadefield = np.where(body[:, :, None] > 0, 1.0 - 0.12 * yy, 1.0).astype(np.float32)
        img = img * shadefield
        return np.clip(img, 0, 255).astype(np.uint8)

    def _build_noise(self):
        sigma = self.a.noise
        self.noise_bank = []
        if sigma <= 0:
            return
        for _ in range(6):
            nz = self.rng_noise.normal(0, sigma, (self.H, self.W, 3)).astype(np.float32)
            nz = np.clip(np.round(nz), -127, 127)
            self.noise_bank.append((np.maximum(nz, 0).astype(np.uint8), np.maximum(-nz, 0).astype(np.uint8)))

    # ---- per frame
    def face_box(self, f):
        fx, fy, fw, fh = self.face_in_sprite
        bx, by = self.bob[f]
        return (self.head_x + bx + fx, self.head_y + by + fy, fw, fh)

    def _paste_head(self, img, f):
        bx, by = self.bob[f]
        x, y = self.head_x + bx, self.head_y + by
        h, w = self.head_pm.shape[:2]
        X0, Y0 = max(x, 0), max(y, 0)
        X1, Y1 = min(x + w, self.W), min(y + h, self.H)
        if X1 <= X0 or Y1 <= Y0:
            return
        sx0, sy0 = X0 - x, Y0 - y
        roi = img[Y0:Y1, X0:X1].astype(np.float32)
        pm = self.head_pm[sy0:sy0 + (Y1 - Y0), sx0:sx0 + (X1 - X0)]
        inv = self.head_inv[sy0:sy0 + (Y1 - Y0), sx0:sx0 + (X1 - X0)]
        img[Y0:Y1, X0:X1] = np.clip(roi * inv + pm + 0.5, 0, 255).astype(np.uint8)

    def _hand_dir(self, side, E, W2, flex_deg):
        lay = self.lay
        d = W2 - E
        L = float(np.hypot(*d))
        base = d / L if L > 1e-6 else np.array([0.0, -1.0])
        # a short (foreshortened) forearm points at the camera: let the hand point up-ish instead
        wgt = min(1.0, L / (0.5 * lay.L2))
        base = base * wgt + np.array([0.0, -1.0]) * (1 - wgt)
        base /= max(1e-6, float(np.hypot(*base)))
        fx, fy, fw, fh = self.face_box_cur
        margin = 0.08 * lay.w
        box = (fx - margin, fy - margin, fx + fw + margin, fy + fh + margin)
        hand_len = 1.0 * lay.w

        def hits(ang):
            c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))
            dd = np.array([c * base[0] - s * base[1], s * base[0] + c * base[1]])
            for t in (0.3, 0.6, 0.85, 1.05):
                q = W2 + dd * hand_len * t
                r = 0.3 * lay.w
                if box[0] - r < q[0] < box[2] + r and box[1] - r < q[1] < box[3] + r:
                    return True, dd
            return False, dd

        best = None
        for step in range(0, 181, 6):
            for ang in ((flex_deg,) if step == 0 else (flex_deg + step, flex_deg - step)):
                hit, dd = hits(ang)
                if not hit:
                    best = dd
                    break
            if best is not None:
                break
        if best is None:
            best = hits(flex_deg)[1]
        return best

    def _draw_arm(self, img, side, S, E, W, f):
        lay, a = self.lay, self.a
        w = lay.w
        skin = self.skin
        S2, E2, W2 = S[:2], E[:2], W[:2]
        edge = shade(skin, 0.72)
        # upper arm
        ru_s, ru_e = 0.27 * w, 0.21 * w
        taper(img, S2, E2, ru_s + 1, ru_e + 1, edge)
        taper(img, S2, E2, ru_s, ru_e, shade(skin, 0.9))
        if a.sleeves == "short":
            sh = self.shirt
            hem = S2 + (E2 - S2) * 0.62
            taper(img, S2, hem, ru_s + 0.05 * w, ru_e + 0.06 * w, tuple(float(v) for v in sh))
            circle(img, hem, ru_e + 0.06 * w, shade(sh, 1.25) if sh.max() < 150 else shade(sh, 0.85))
            taper(img, S2 + (hem - S2) * 0.05, hem - (hem - S2) * 0.04, ru_s + 0.03 * w, ru_e + 0.04 * w,
                  tuple(float(v) for v in sh))
        # forearm
        rf_e, rf_w = 0.2 * w, 0.14 * w
        taper(img, E2, W2, rf_e + 1, rf_w + 1, edge)
        taper(img, E2, W2, rf_e, rf_w, shade(skin, 0.95))
        # hand: palm, fingers, thumb
        d = self._hand_dir(side, E2, W2, self.flex[side][f])
        n = np.array([-d[1], d[0]])
        palm = self.palm[side][f]
        fore = float(np.hypot(*(W2 - E2))) / lay.L2
        length = 0.75 + 0.25 * min(1.0, fore)
        ang = math.degrees(math.atan2(d[1], d[0]))
        thumb_side = 1.0 if side == "R" else -1.0
        hand = shade(skin, 1.0)
        c_palm = W2 + d * 0.32 * w * length
        ellipse(img, c_palm, (0.34 * w * length + 1, 0.25 * w * palm + 1), ang, edge)
        taper(img, W2 + d * 0.15 * w + n * thumb_side * 0.12 * w * palm,
              W2 + d * 0.42 * w * length + n * thumb_side * 0.33 * w * palm, 0.08 * w + 1, 0.065 * w + 1, edge)
        ellipse(img, c_palm, (0.34 * w * length, 0.25 * w * palm), ang, hand)
        ellipse(img, W2 + d * 0.72 * w * length, (0.28 * w * length, 0.2 * w * palm), ang, shade(skin, 0.97))
        taper(img, W2 + d * 0.15 * w + n * thumb_side * 0.12 * w * palm,
              W2 + d * 0.42 * w * length + n * thumb_side * 0.33 * w * palm, 0.08 * w, 0.065 * w, hand)

    def render(self, f):
        img = self.base.copy()
        self._paste_head(img, f)
        self.face_box_cur = self.face_box(f)
        poses = {}
        for side in ("R", "L"):
            S, E, W, perp = arm_pose(self.lay, side, self.track[side][f], self.elbow[side][f], self.prev_perp[side])
            self.prev_perp[side] = perp
            poses[side] = (S, E, W)
        # the arm nearer the camera (larger wrist depth) is drawn last
        order = sorted(("R", "L"), key=lambda s: poses[s][2][2] + 0.5 * poses[s][1][2])
        for side in order:
            self._draw_arm(img, side, *poses[side], f)
        if self.noise_bank:
            pos, neg = self.noise_bank[int(self.rng_noise.integers(len(self.noise_bank)))]
            sh = int(self.rng_noise.integers(0, 64))
            if sh:
                pos, neg = np.roll(pos, sh, axis=1), np.roll(neg, sh, axis=1)
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        return img

    def labels_row(self, f):
        r, l = self.track["R"][f], self.track["L"][f]
        fx, fy, fw, fh = self.face_box(f)
        return "%d,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f\n" % (f, r[0], r[1], l[0], l[1], fx, fy, fw, fh)


# --------------------------------------------------------------------------------------------------
# writers (all to temporary names, renamed at the end)


def temp_name(path):
    return temporary_name(path, os.path.splitext(path)[1])  # ffmpeg and OpenCV pick the format by extension


def fps_fraction(fps):
    fr = fractions.Fraction(fps).limit_denominator(1001)
    return fr.numerator, fr.denominator


def ffmpeg_has_x264():
    exe = shutil.which("ffmpeg") or ("/usr/bin/ffmpeg" if os.path.exists("/usr/bin/ffmpeg") else None)
    if not exe:
        return None
    try:
        r = subprocess.run([exe, "-hide_banner", "-encoders"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return exe if " libx264 " in r.stdout else None


class FfmpegWriter:
    def __init__(self, exe, path, W, H, fps, crf):
        self.tmp = temp_name(path)
        num, den = fps_fraction(fps)
        cmd = [exe, "-hide_banner", "-loglevel", "error", "-y",
               "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", "%dx%d" % (W, H), "-r", "%d/%d" % (num, den), "-i", "-",
               "-an", "-c:v", "libx264", "-preset", "veryfast", "-crf", str(crf), "-pix_fmt", "yuv420p",
               "-movflags", "+faststart", self.tmp]
        self.errlog = open(self.tmp + ".log", "w+b")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=self.errlog)
        self.name = "ffmpeg libx264 yuv420p crf %d" % crf

    def write(self, img):
        try:
            self.proc.stdin.write(img.tobytes())
        except BrokenPipeError:
            raise ClipError("ffmpeg stopped early: %s" % self._err())

    def _err(self):
        self.errlog.seek(0)
        return self.errlog.read().decode("utf-8", "replace").strip().splitlines()[-1:] or ["(no message)"]

    def close(self):
        try:
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        rc = self.proc.wait()
        msg = self._err()
        self.errlog.close()
        os.remove(self.tmp + ".log")
        if rc != 0:
            raise ClipError("ffmpeg failed (exit %d): %s" % (rc, msg[0]))

    def abort(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if not self.errlog.closed:
            self.errlog.close()
        for p in (self.tmp, self.tmp + ".log"):
            if os.path.exists(p):
                os.remove(p)


class CvWriter:
    def __init__(self, path, W, H, fps):
        self.tmp = temp_name(path)
        self.vw = cv2.VideoWriter(self.tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H))
        if not self.vw.isOpened():
            raise ClipError("cannot open an OpenCV 'mp4v' writer for %s" % path)
        self.name = "OpenCV VideoWriter mp4v"

    def write(self, img):
        self.vw.write(img)

    def close(self):
        self.vw.release()
        if not os.path.exists(self.tmp) or os.path.getsize(self.tmp) == 0:
            raise ClipError("OpenCV's mp4v writer produced no file")

    def abort(self):
        self.vw.release()
        if os.path.exists(self.tmp):
            os.remove(self.tmp)


class TempFileWriter:
    """A file written under a temporary name; the caller renames it into place after close()."""

    def __init__(self, path, mode):
        self.tmp = temp_name(path)
        self.f = open(self.tmp, mode, **({} if "b" in mode else {"newline": "\n"}))

    def close(self):
        self.f.close()

    def abort(self):
        if not self.f.closed:
            self.f.close()
        if os.path.exists(self.tmp):
            os.remove(self.tmp)


class Y4mWriter(TempFileWriter):
    def __init__(self, path, W, H, fps, c420):
        super().__init__(path, "wb")
        self.y4m = Y4mStream(self.f, W, H, "%d:%d" % fps_fraction(fps), c420)

    def write(self, img):
        self.y4m.write(img)


class CsvWriter(TempFileWriter):
    HEADER = "frame,right_x,right_y,left_x,left_y,face_x,face_y,face_w,face_h\n"

    def __init__(self, path):
        super().__init__(path, "w")
        self.f.write(self.HEADER)

    def write_row(self, row):
        self.f.write(row)



# --------------------------------------------------------------------------------------------------
# check


class Checker:
    """Viola-Jones detection (alt2 cascade, `mod`-style largest window) and the motion gate."""

    def __init__(self, W, H, cascade_path):
        self.W, self.H = W, H
        self.cascade = cv2.CascadeClassifier(cascade_path) if cascade_path else None
        if self.cascade is not None and self.cascade.empty():
            self.cascade = None
        self.gate = GATE_PIXELS_REF * (W * H) / float(REF_W * REF_H)
        side = math.sqrt(1.0 / 8.0)
        self.max_size = (int(W * side), int(H * side))
        m = max(20, int(round(0.05 * min(W, H))))
        self.min_size = (m, m)
        self.prev = None
        self.n = 0
        self.detected = 0
        self.matched = 0
        self.widths = []
        self.moving = []

    def add(self, img, label_box=None):
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if self.prev is not None:
            self.moving.append(int(np.count_nonzero(cv2.absdiff(g, self.prev) > DIFF_THRESHOLD)))
        self.prev = g
        self.n += 1
        if self.cascade is None:
            return
        faces = self.cascade.detectMultiScale(g, scaleFactor=1.1, minNeighbors=3, minSize=self.min_size,
                                              maxSize=self.max_size)
        if len(faces) == 0:
            return
        self.detected += 1
        x, y, w, h = max(faces, key=lambda r: r[2] * r[3])
        self.widths.append(int(w))
        if label_box is not None:
            lx, ly, lw, lh = label_box
            ix = max(0.0, min(x + w, lx + lw) - max(x, lx))
            iy = max(0.0, min(y + h, ly + lh) - max(y, ly))
            inter = ix * iy
            iou = inter / (w * h + lw * lh - inter)
            if iou >= 0.5:
                self.matched += 1

    def report(self, what):
        lines = []
        if self.cascade is None:
            lines.append("%s: face detection: cascade not available" % what)
        else:
            wd = ("detected width mean %.1f px (min %d, max %d)"
                  % (np.mean(self.widths), min(self.widths), max(self.widths))) if self.widths else "no detections"
            lines.append("%s: Viola-Jones (alt2) detection rate %d/%d = %.1f%% (IoU>=0.5 with the drawn face box: %d); %s"
                         % (what, self.detected, self.n, 100.0 * self.detected / max(1, self.n), self.matched, wd))
        mv = np.array(self.moving)
        if len(mv):
            ok = int((mv >= self.gate).sum())
            lines.append("%s: motion gate (grey diff > %d on >= %.0f px): %d/%d frame pairs = %.1f%%; "
                         "changed pixels median %d, min %d, max %d"
                         % (what, DIFF_THRESHOLD, self.gate, ok, len(mv), 100.0 * ok / len(mv),
                            int(np.median(mv)), int(mv.min()), int(mv.max())))
        else:
            lines.append("%s: motion gate: only one frame" % what)
        return lines


def check_video(path, W, H, cascade_path, boxes):
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        return ["decoded %s: OpenCV cannot open it" % os.path.basename(path)]
    ch = Checker(W, H, cascade_path)
    while True:
        ok, img = cap.read()
        if not ok:
            break
        ch.add(img, boxes[ch.n] if ch.n < len(boxes) else None)
    cap.release()
    return ch.report("decoded %s (%d frames)" % (os.path.basename(path), ch.n))


# --------------------------------------------------------------------------------------------------


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    validate(parser, args)
    t0 = time.time()
    t_check = 0.0
    writers = []
    try:
        r = Renderer(args)
        video = None
        if args.out:
            exe = None
            if args.encoder in ("auto", "x264"):
                exe = ffmpeg_has_x264()
                if exe is None and args.encoder == "x264":
                    raise ClipError("--encoder x264: /usr/bin/ffmpeg with libx264 is not available")
            video = FfmpegWriter(exe, args.out, r.W, r.H, args.fps, args.crf) if exe else CvWriter(
                args.out, r.W, r.H, args.fps)
            writers.append((video, args.out))
        y4m = Y4mWriter(args.y4m, r.W, r.H, args.fps, args.y4m_420) if args.y4m else None
        if y4m:
            writers.append((y4m, args.y4m))
        csv = CsvWriter(args.labels) if args.labels else None
        if csv:
            writers.append((csv, args.labels))
        checker = Checker(r.W, r.H, find_cascade()) if args.check else None
        for f in range(args.frames):
            img = r.render(f)
            if video:
                video.write(img)
            if y4m:
                y4m.write(img)
            if csv:
                csv.write_row(r.labels_row(f))
            if checker:
                tc = time.time()
                checker.add(img, r.face_box(f))
                t_check += time.time() - tc
            if f in args.dump_set:
                cv2.imwrite(os.path.join(args.dump_png, "frame_%04d.png" % f), img)
        for wr, _ in writers:
            wr.close()
        for wr, path in writers:
            commit(wr.tmp, path)
        writers = []
    except ClipError as e:
        for wr, _ in writers:
            wr.abort()
        sys.stderr.write("%s: error: %s\n" % (PROG, e))
        return 1
    except OSError as e:
        for wr, _ in writers:
            wr.abort()
        sys.stderr.write("%s: error: %s\n" % (PROG, e))
        return 1
    except KeyboardInterrupt:
        for wr, _ in writers:
            wr.abort()
        sys.stderr.write("%s: interrupted\n" % PROG)
        return 130
    dt = time.time() - t0 - t_check
    if not args.quiet:
        made = ", ".join(p for p in (args.out, args.y4m, args.labels) if p) or "nothing written"
        enc = (" (%s)" % video.name) if args.out else ""
        print("%s: %d frames %dx%d @ %g fps, seed %d -> %s%s in %.1f s (not counting --check)"
              % (PROG, args.frames, r.W, r.H, args.fps, args.seed, made, enc, dt))
    if args.check:
        lines = checker.report("rendered")
        if args.out:
            lines += check_video(args.out, r.W, r.H, find_cascade(), [r.face_box(f) for f in range(args.frames)])
        for line in lines:
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
