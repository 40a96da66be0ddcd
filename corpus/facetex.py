"""The avatar's face texture: the astronaut photograph (public domain, shipped with scikit-image),
its face cut out as a feathered oval, tone-shifted to a subject's skin tone.

Imported by render_sign.py inside Blender (Debian's Blender runs the system Python 3.11, which has
NumPy and OpenCV) and usable from /usr/bin/python3.

Mapping. The texture covers the photograph's rectangle CROP (pixels). A photograph pixel (px, py)
sits on the avatar's head (rest pose, body scale 1, metres) at x = (px - PX0) * K and
z = Z0 - (py - PY0) * K, seen from the front; the UVs of the face patch are that planar projection.
K and the anchors are chosen so that the box the Viola-Jones cascade finds in the photograph
(PHOTO_FACE_BOX) is centred on the avatar's face centre (z = 1.6216 m) and is 92 % of the avatar's
head width; the chin lands on the avatar's chin and the hairline below its hair.

Tone shift: the photograph's skin (median L*a*b* over the face's core, eyes and lips excluded by a
lightness window) is moved to the subject's skin colour. For a darker skin the albedo is scaled in
linear light, channel by channel, which is what darker skin does to the light it reflects: the
face's shading pattern survives and the camera's exposure brings it back (the eye whites and teeth,
bright and nearly grey, are scaled only part of the way). For a lighter skin, lightness follows a
power curve through (Ls, Lt) that keeps white at white (L' = 100 (L/100)^g, (Ls/100)^g = Lt/100)
and a*, b* are shifted by the difference of the skin medians. Outside the feathered oval the
texture is the subject's skin colour itself, which is also the avatar's skin material, so the photo
merges into the head and the nose-hue skin detector finds the arms.
"""
import os

import numpy as np

try:
    import cv2
except ImportError as exc:  # pragma: no cover - reported by the caller
    raise ImportError("OpenCV for Python is needed for the face texture (apt install python3-opencv)") from exc

ASTRONAUT_PATHS = (
    "/usr/lib/python3/dist-packages/skimage/data/astronaut.png",
    "/usr/share/skimage/data/astronaut.png",
)

PHOTO_FACE_BOX = (177, 66, 97, 97)    # alt2 cascade on the photograph: detectMultiScale(grey, 1.1, 3)
K = 0.00148                           # metres per photograph pixel on the avatar's head
PX0 = 226.0                           # photograph column on the avatar's midline (x = 0)
PY0 = 114.5                           # photograph row at the avatar's face centre height
Z0 = 1.6216                           # the avatar's face centre height (sasl_face_centre z) at scale 1
CROP = (146, 21, 306, 201)            # x0, y0, x1, y1: the photograph area the texture covers
OVAL = ((226.0, 126.0), (42.0, 57.0))  # face oval in the photograph: centre, semi-axes
FEATHER = 0.28                        # the oval fades to skin over this fraction of its radius
EYES_MOUTH = (((207.0, 101.0), (10.0, 6.0)), ((248.0, 101.0), (10.0, 6.0)), ((230.0, 146.0), (17.0, 8.0)))
TEXTURE_SCALE = 2                     # texture pixels per photograph pixel


def astronaut_path():
    for p in ASTRONAUT_PATHS:
        if os.path.exists(p):
            return p
    raise FileNotFoundError("the astronaut photograph is missing (apt install python3-skimage): looked in "
                            + ", ".join(ASTRONAUT_PATHS))


def photo_to_head(px, py):
    """Photograph pixel -> (x, z) in metres on the avatar's head (rest pose, scale 1)."""
    return (px - PX0) * K, Z0 - (py - PY0) * K


def uv_of_head(x, z):
    """(x, z) on the head (rest, scale 1) -> texture UV (0..1, v up)."""
    x0, y0, x1, y1 = CROP
    px = PX0 + x / K
    py = PY0 - (z - Z0) / K
    return (px - x0) / (x1 - x0), 1.0 - (py - y0) / (y1 - y0)


def face_box_points(n=6):
    """Points (x, z) along the outline of the photograph's face box, on the head (rest, scale 1)."""
    bx, by, bw, bh = PHOTO_FACE_BOX
    pts = []
    for k in range(n + 1):
        f = k / n
        for px, py in ((bx + f * bw, by), (bx + f * bw, by + bh), (bx, by + f * bh), (bx + bw, by + f * bh)):
            pts.append(photo_to_head(px, py))
    return pts


def _lab(rgb_u8):
    """sRGB uint8 (..., 3) RGB -> float32 Lab (L 0..100)."""
    a = np.asarray(rgb_u8, dtype=np.float32).reshape(-1, 1, 3) / 255.0
    return cv2.cvtColor(a, cv2.COLOR_RGB2Lab).reshape(np.shape(rgb_u8))


def _rgb(lab):
    a = np.asarray(lab, dtype=np.float32)
    out = cv2.cvtColor(a.reshape(-1, 1, 3), cv2.COLOR_Lab2RGB).reshape(a.shape)
    return np.clip(out, 0.0, 1.0)


def _ellipse_radius(shape, x0, y0, scale, centre, axes):
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    px = x0 + (xs + 0.5) / scale
    py = y0 + (ys + 0.5) / scale
    (cx, cy), (ax, ay) = centre, axes
    return np.sqrt(((px - cx) / ax) ** 2 + ((py - cy) / ay) ** 2)


def _oval_radius(shape, x0, y0, scale):
    return _ellipse_radius(shape, x0, y0, scale, *OVAL)


def skin_reference(photo_rgb):
    """Median Lab of the photograph's skin: the oval's core without dark (eyes, brows) or very bright pixels."""
    x0, y0, x1, y1 = CROP
    crop = photo_rgb[y0:y1, x0:x1]
    lab = _lab(crop)
    r = _oval_radius(crop.shape[:2], x0, y0, 1.0)
    core = r < 0.65
    L = lab[..., 0]
    med = np.median(L[core])
    sel = core & (np.abs(L - med) < 12.0)
    return np.median(lab[sel].reshape(-1, 3), axis=0)


def _srgb_to_linear(v):
    v = np.asarray(v, dtype=np.float32)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(v):
    v = np.clip(np.asarray(v, dtype=np.float32), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1.0 / 2.4) - 0.055)


def tone_shift(rgb, ref, target, where=1.0):
    """Move an sRGB float image (0..1) so that the skin reference ref lands on target (both Lab).
    where: 0..1 map of the eyes and mouth (the only places that may keep some brightness).
    See the module's docstring."""
    ref_rgb = _rgb(np.array(ref, np.float32).reshape(1, 1, 3))[0, 0]
    tgt_rgb = _rgb(np.array(target, np.float32).reshape(1, 1, 3))[0, 0]
    lab = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.float32), cv2.COLOR_RGB2Lab)
    Ls, Lt = float(ref[0]), float(target[0])
    if Lt <= Ls:
        ratio = _srgb_to_linear(tgt_rgb) / np.maximum(1e-4, _srgb_to_linear(ref_rgb))
        chroma = np.hypot(lab[..., 1], lab[..., 2])
        skin_chroma = float(np.hypot(ref[1], ref[2]))
        bright = np.clip((lab[..., 0] - (Ls + 8.0)) / 10.0, 0.0, 1.0)
        grey = np.clip((0.7 * skin_chroma - chroma) / (0.3 * skin_chroma), 0.0, 1.0)
        keep = (0.65 * bright * grey * where)[..., None]   # 0: skin, up to 0.65: eye whites, teeth
        factor = ratio[None, None, :] ** (1.0 - keep)
        return _linear_to_srgb(_srgb_to_linear(rgb) * factor)
    out = lab.copy()
    L = np.clip(lab[..., 0], 0.0, 100.0) / 100.0
    gamma = np.log(Lt / 100.0) / np.log(Ls / 100.0)
    out[..., 0] = 100.0 * L ** gamma
    out[..., 1] = lab[..., 1] + (target[1] - ref[1])
    out[..., 2] = lab[..., 2] + (target[2] - ref[2])
    return _rgb(out)


def make_face_texture(skin_rgb, photo_path=None):
    """The face texture for skin colour skin_rgb (sRGB 0-255): RGB uint8 array (rows top-down)."""
    photo = cv2.imread(photo_path or astronaut_path(), cv2.IMREAD_COLOR)
    if photo is None:
        raise FileNotFoundError(f"cannot read the face photograph {photo_path or astronaut_path()}")
    photo = cv2.cvtColor(photo, cv2.COLOR_BGR2RGB)
    ref = skin_reference(photo)
    target = _lab(np.array(skin_rgb, dtype=np.uint8).reshape(1, 1, 3))[0, 0]
    x0, y0, x1, y1 = CROP
    crop = photo[y0:y1, x0:x1]
    crop = cv2.resize(crop, ((x1 - x0) * TEXTURE_SCALE, (y1 - y0) * TEXTURE_SCALE), interpolation=cv2.INTER_CUBIC)
    where = np.zeros(crop.shape[:2], np.float32)
    for (cx, cy), (ax, ay) in EYES_MOUTH:
        where = np.maximum(where, (_ellipse_radius(crop.shape[:2], x0, y0, TEXTURE_SCALE, (cx, cy), (ax, ay)) < 1.0)
                           .astype(np.float32))
    where = cv2.GaussianBlur(where, (0, 0), 2.0)
    shifted = tone_shift(crop.astype(np.float32) / 255.0, ref, target, where)
    r = _oval_radius(crop.shape[:2], x0, y0, float(TEXTURE_SCALE))
    t = np.clip((1.0 - r) / FEATHER, 0.0, 1.0)
    alpha = (t * t * (3.0 - 2.0 * t))[..., None]
    skin = np.array(skin_rgb, dtype=np.float32) / 255.0
    out = alpha * shifted + (1.0 - alpha) * skin
    return np.clip(out * 255.0 + 0.5, 0, 255).astype(np.uint8)


if __name__ == "__main__":  # preview: python3 corpus/facetex.py OUT.png R G B
    import sys
    rgb = tuple(int(v) for v in sys.argv[2:5]) if len(sys.argv) >= 5 else (186, 134, 98)
    cv2.imwrite(sys.argv[1], cv2.cvtColor(make_face_texture(rgb), cv2.COLOR_RGB2BGR))
