"""Build the SASL stand-in avatar with bpy only (no external assets).

What it builds (docs/design.md, "From cells to the avatar"): a smooth, rigged humanoid upper body
(hips up) standing at the origin, Z up, facing -Y (the camera is on -Y, so the avatar's right side
is -X); metres.

* ``SASL_Avatar`` (armature): root, hips, spine, chest, neck, head, shoulder.R/L (clavicles),
  upper_arm.R/L, forearm.R/L, hand.R/L. Each forearm has an IK constraint (chain of 2) aimed at the
  empty ``IK_wrist.R`` / ``IK_wrist.L`` with an elbow pole target ``pole_elbow.R`` / ``.L``; the
  elbow is a hinge that cannot bend backwards and the shoulder has a swing cone, so poses stay human.
  The hands follow the forearms. Custom properties on the armature object give the add-on the
  avatar's scale: ``sasl_face_width``, ``sasl_face_centre``, ``sasl_shoulder_R``, ``sasl_shoulder_L``,
  ``sasl_arm_reach`` and the wrist targets' rest positions ``sasl_wrist_rest_R`` / ``_L``.
* ``SASL_Avatar_Body`` (mesh): lofted body, head with eyes, brows, nose, mouth, ears and hair, hands
  with fingers; explicit vertex-group weights, an Armature modifier and Subdivision Surface.
* ``SASL_Camera``: a 640x480 "webcam" facing the avatar, the face centre in the top quarter of the
  frame and room above the head for raised hands; three area lights and a backdrop.

Everything lands in one collection, ``SASL Avatar``. Importing this file has no side effects; call
``build_avatar()``. As a script::

    blender -b --factory-startup -P avatar/build_avatar.py -- OUT.blend [--render PNG] [--pose rest|raised|sign]
"""
import math
import os
import sys

import bpy
from mathutils import Matrix, Vector

COLLECTION_NAME = "SASL Avatar"
ARMATURE_NAME = "SASL_Avatar"
BODY_NAME = "SASL_Avatar_Body"
CAMERA_NAME = "SASL_Camera"
BACKDROP_NAME = "SASL_Backdrop"
IK_NAMES = {"R": "IK_wrist.R", "L": "IK_wrist.L"}
POLE_NAMES = {"R": "pole_elbow.R", "L": "pole_elbow.L"}
LIGHT_NAMES = ("SASL_Key", "SASL_Fill", "SASL_Rim")
RESOLUTION = (640, 480)

# ---------------------------------------------------------------------------------------------
# Body measurements (metres). Side sign: R = -1 (-X), L = +1 (+X).
SIDES = {"R": -1.0, "L": 1.0}

SHOULDER = Vector((0.175, 0.005, 1.42))      # left shoulder joint; the right one mirrors x
CLAVICLE_ROOT = Vector((0.025, 0.0, 1.445))
UPPER_ARM_LEN = 0.29
FOREARM_LEN = 0.26
HAND_BONE_LEN = 0.10                          # wrist to knuckles
ARM_DROP = math.radians(50.0)                 # rest (A-pose) upper arm: 50 degrees below horizontal
ELBOW_REST_BEND = math.radians(12.0)          # slight forward bend in the rest pose (IK hint)

# The wrist targets' rest position (arms relaxed, hands in front of the belly) and the elbow poles.
IK_REST = Vector((0.13, -0.21, 1.01))         # left; the right one mirrors x
# The poles sit well below the elbows, out to the side and a little in front of the shoulders: the
# elbows then hang down (and back when the hands are low), and stay in front of the chest when a
# hand crosses the body; a pole behind the body pulls the elbow into the chest for such targets.
POLE_POS = Vector((0.40, -0.20, 0.45))
# Rotation of the arm chain about the shoulder-wrist axis that makes the elbow point at its pole.
# With the bone rolls set below (local X = elbow hinge axis) this is -90 degrees on both sides.
POLE_ANGLE = math.radians(-90.0)

# Head: rings from the chin (h = 0) to the crown (h = 1); (h, half width, half depth, y offset).
HEAD_BOTTOM = 1.525
HEAD_HEIGHT = 0.23
HEAD_Y = -0.005
HEAD_PROFILE = (
    (0.00, 0.018, 0.018, -0.055),
    (0.05, 0.035, 0.040, -0.045),
    (0.12, 0.052, 0.062, -0.030),
    (0.22, 0.062, 0.082, -0.012),
    (0.33, 0.069, 0.093, -0.002),
    (0.45, 0.075, 0.098, 0.002),
    (0.58, 0.078, 0.100, 0.004),
    (0.70, 0.077, 0.099, 0.006),
    (0.82, 0.069, 0.090, 0.008),
    (0.91, 0.052, 0.070, 0.010),
    (0.97, 0.028, 0.040, 0.010),
    (1.00, 0.000, 0.000, 0.010),
)
FACE_CENTRE_H = 0.42      # Viola-Jones box centre: about the middle of the nose
EYE_H, BROW_H, NOSE_H, MOUTH_H, EAR_H = 0.50, 0.575, 0.40, 0.235, 0.44

# Torso and neck: (z, half width, half depth, y offset), superellipse cross-sections.
TORSO_PROFILE = (
    (0.84, 0.160, 0.105, 0.010),
    (0.92, 0.164, 0.112, 0.012),
    (0.98, 0.160, 0.106, 0.008),
    (1.05, 0.142, 0.096, 0.000),
    (1.12, 0.142, 0.099, -0.004),
    (1.20, 0.153, 0.108, -0.010),
    (1.28, 0.166, 0.113, -0.012),
    (1.35, 0.173, 0.108, -0.008),
    (1.40, 0.174, 0.099, -0.002),
    (1.43, 0.167, 0.090, 0.002),
    (1.455, 0.145, 0.078, 0.005),
    (1.475, 0.105, 0.066, 0.007),
    (1.495, 0.068, 0.057, 0.009),
    (1.515, 0.055, 0.052, 0.011),
    (1.56, 0.052, 0.050, 0.012),
    (1.60, 0.050, 0.050, 0.012),
)
COLLAR_Z = 1.48           # shirt below, skin above
BELT_Z = 0.965            # trousers below

# Arm radius along the path from the shoulder joint (metres of path length), and the sleeve end.
ARM_PROFILE = (
    (-0.030, 0.030), (0.000, 0.046), (0.050, 0.047), (0.118, 0.047), (0.128, 0.049),
    (0.136, 0.043), (0.200, 0.040), (0.255, 0.036), (0.290, 0.035), (0.320, 0.037),
    (0.360, 0.039), (0.440, 0.033), (0.510, 0.026), (0.550, 0.023), (0.560, 0.021),
)
SLEEVE_END = 0.132

MATERIALS = (  # name, RGB, roughness
    ("SASL_Skin", (0.78, 0.52, 0.38), 0.55),
    ("SASL_Shirt", (0.16, 0.33, 0.58), 0.8),
    ("SASL_Trousers", (0.12, 0.12, 0.14), 0.8),
    ("SASL_Hair", (0.09, 0.055, 0.035), 0.6),
    ("SASL_EyeWhite", (0.92, 0.92, 0.90), 0.3),
    ("SASL_Iris", (0.05, 0.035, 0.03), 0.2),
    ("SASL_Lips", (0.62, 0.30, 0.28), 0.5),
    ("SASL_Backdrop", (0.30, 0.31, 0.33), 0.9),
)
SKIN, SHIRT, TROUSERS, HAIR, EYEWHITE, IRIS, LIPS = range(7)


# ---------------------------------------------------------------------------------------------
# Small geometry helpers

def _hermite(table, x, col):
    """Smooth (cubic Hermite, finite-difference tangents) interpolation of column col over x."""
    xs = [r[0] for r in table]
    if x <= xs[0]:
        return table[0][col]
    if x >= xs[-1]:
        return table[-1][col]
    k = max(i for i in range(len(xs) - 1) if xs[i] <= x)
    x0, x1 = xs[k], xs[k + 1]
    y0, y1 = table[k][col], table[k + 1][col]

    def slope(i):
        if i <= 0:
            return (table[1][col] - table[0][col]) / (xs[1] - xs[0])
        if i >= len(xs) - 1:
            return (table[-1][col] - table[-2][col]) / (xs[-1] - xs[-2])
        return (table[i + 1][col] - table[i - 1][col]) / (xs[i + 1] - xs[i - 1])

    dx = x1 - x0
    t = (x - x0) / dx
    h00, h10 = 2 * t ** 3 - 3 * t ** 2 + 1, t ** 3 - 2 * t ** 2 + t
    h01, h11 = -2 * t ** 3 + 3 * t ** 2, t ** 3 - t ** 2
    return h00 * y0 + h10 * dx * slope(k) + h01 * y1 + h11 * dx * slope(k + 1)


def _ring(centre, u, v, a, b, n, power=2.0, phase=0.0):
    """n points of a superellipse around centre in the (u, v) plane; counter-clockwise about u x v."""
    pts = []
    e = 2.0 / power
    for j in range(n):
        th = phase + 2.0 * math.pi * j / n
        c, s = math.cos(th), math.sin(th)
        x = math.copysign(abs(c) ** e, c)
        y = math.copysign(abs(s) ** e, s)
        pts.append(centre + u * (a * x) + v * (b * y))
    return pts


def _rotate_towards(d, target, angle):
    """d rotated by angle towards target (both unit vectors)."""
    axis = d.cross(target)
    if axis.length < 1e-9:
        return d.copy()
    return (Matrix.Rotation(angle, 3, axis.normalized()) @ d).normalized()


class _MeshBuilder:
    """Accumulates vertices, faces, per-face materials and per-vertex bone weights."""

    def __init__(self):
        self.verts = []
        self.faces = []
        self.face_mats = []
        self.weights = []

    def vert(self, co, weights):
        self.verts.append((co[0], co[1], co[2]))
        self.weights.append(weights)
        return len(self.verts) - 1

    def loft(self, rings, mat, weights, start_pole=None, end_pole=None, closed=True):
        """Quads between consecutive rings (each counter-clockwise about the loft direction), optional
        pole vertices capping either end. mat: int or f(band index); weights: dict or f(co, ring)."""
        wfun = weights if callable(weights) else (lambda co, i: weights)
        mfun = mat if callable(mat) else (lambda band: mat)
        n = len(rings[0])
        idx = [[self.vert(p, wfun(p, i)) for p in ring] for i, ring in enumerate(rings)]
        span = n if closed else n - 1
        for i in range(len(rings) - 1):
            for j in range(span):
                k = (j + 1) % n
                self.faces.append((idx[i][j], idx[i][k], idx[i + 1][k], idx[i + 1][j]))
                self.face_mats.append(mfun(i))
        if start_pole is not None:
            p = self.vert(start_pole, wfun(start_pole, 0))
            for j in range(span):
                self.faces.append((idx[0][(j + 1) % n], idx[0][j], p))
                self.face_mats.append(mfun(0))
        if end_pole is not None:
            p = self.vert(end_pole, wfun(end_pole, len(rings) - 1))
            for j in range(span):
                self.faces.append((idx[-1][j], idx[-1][(j + 1) % n], p))
                self.face_mats.append(mfun(len(rings) - 2))

    def ellipsoid(self, centre, radii, mat, weights, rot=None, n=12, rows=8):
        """An ellipsoid (UV sphere scaled by radii, then rotated) as rings along its local Z."""
        rot = rot if rot is not None else Matrix.Identity(3)
        rx, ry, rz = radii
        ex, ey, ez = rot @ Vector((1, 0, 0)), rot @ Vector((0, 1, 0)), rot @ Vector((0, 0, 1))
        rings = []
        for i in range(1, rows):
            phi = math.pi * i / rows            # from the -Z pole to the +Z pole
            z, r = -math.cos(phi), math.sin(phi)
            rings.append(_ring(centre + ez * (rz * z), ex, ey, rx * r, ry * r, n))
        self.loft(rings, mat, weights, start_pole=centre - ez * rz, end_pole=centre + ez * rz)

    def tube(self, points, radii, mat, weights, ref, n=10, dome=0.6):
        """A tube through points (a polyline) with circular sections, domed ends. ref: a vector
        perpendicular to the path to orient the rings."""
        dirs = [(points[i + 1] - points[i]).normalized() for i in range(len(points) - 1)]
        rings = []
        for i, p in enumerate(points):
            t = dirs[0] if i == 0 else dirs[-1] if i == len(points) - 1 else (dirs[i - 1] + dirs[i]).normalized()
            u = (ref - t * ref.dot(t)).normalized()
            rings.append(_ring(p, u, t.cross(u), radii[i], radii[i], n))
        start = points[0] - dirs[0] * (radii[0] * dome)
        end = points[-1] + dirs[-1] * (radii[-1] * dome)
        self.loft(rings, mat, weights, start_pole=start, end_pole=end)


# ---------------------------------------------------------------------------------------------
# Layout: joint positions and the head's surface

def _head_params(h):
    return (_hermite(HEAD_PROFILE, h, 1), _hermite(HEAD_PROFILE, h, 2), _hermite(HEAD_PROFILE, h, 3))


def _head_z(h):
    return HEAD_BOTTOM + HEAD_HEIGHT * h


def _head_front_y(h, x=0.0):
    a, b, c = _head_params(h)
    f = max(0.0, 1.0 - (x / a) ** 2) ** 0.5 if a > 0 else 0.0
    return HEAD_Y + c - b * f


def _head_point(h, th):
    """A point on the head's surface (before subdivision) at height h and angle th about Z
    (0 = +X, pi/2 = the back, -pi/2 = the face)."""
    a, b, c = _head_params(h)
    return Vector((math.cos(th) * a, HEAD_Y + c + math.sin(th) * b, _head_z(h)))


def _head_normal(h, th, eps=0.004):
    """Outward normal of the head surface in the plane of its meridian through th."""
    t = _head_point(min(h + eps, 1.0), th) - _head_point(max(h - eps, 0.0), th)
    radial = Vector((math.cos(th), math.sin(th), 0.0))
    n = radial * t.z - Vector((0.0, 0.0, 1.0)) * radial.dot(t)
    return n.normalized() if n.length > 1e-12 else Vector((0.0, 0.0, 1.0))


def _face_width():
    return 2.0 * max(_head_params(i / 100.0)[0] for i in range(101))


def _arm_layout(side):
    """World positions (rest pose) of one arm: shoulder, elbow, wrist, knuckles, and the hinge axis."""
    sx = SIDES[side]
    s = Vector((SHOULDER.x * sx, SHOULDER.y, SHOULDER.z))
    d1 = Vector((sx * math.cos(ARM_DROP), 0.0, -math.sin(ARM_DROP)))
    forward = Vector((0.0, -1.0, 0.0))
    d2 = _rotate_towards(d1, forward, ELBOW_REST_BEND)
    e = s + d1 * UPPER_ARM_LEN
    w = e + d2 * FOREARM_LEN
    k = w + d2 * HAND_BONE_LEN
    hinge = d1.cross(forward).normalized()     # local X of the arm bones; +X rotation bends forward
    return {"shoulder": s, "elbow": e, "wrist": w, "knuckles": k, "d1": d1, "d2": d2, "hinge": hinge}


# ---------------------------------------------------------------------------------------------
# The body mesh

def _clamp01(x):
    return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


def _blend(a, b, t):
    """Weights a -> b as t goes 0 -> 1 (smoothstep)."""
    t = _clamp01(t)
    t = t * t * (3 - 2 * t)
    if t <= 0.0:
        return {a: 1.0}
    if t >= 1.0:
        return {b: 1.0}
    return {a: 1.0 - t, b: t}


def _torso_weights(co, ring):
    z = co[2]
    if z < 1.06:
        w = _blend("hips", "spine", (z - 1.00) / 0.10)
    elif z < 1.30:
        w = _blend("spine", "chest", (z - 1.16) / 0.12)
    elif z < 1.53:
        w = _blend("chest", "neck", (z - 1.47) / 0.05)
    else:
        w = _blend("neck", "head", (z - 1.55) / 0.04)
    if "chest" in w and abs(co[0]) > 0.09 and z > 1.30:
        side = "L" if co[0] > 0 else "R"
        k = _clamp01((abs(co[0]) - 0.09) / 0.07) * _clamp01((z - 1.30) / 0.08) * 0.8
        if k > 0:
            c = w.pop("chest")
            w["chest"] = c * (1 - k)
            w["shoulder." + side] = c * k
    return w


def _build_torso(mb):
    rings = []
    n = 32
    for z, a, b, c in TORSO_PROFILE:
        rings.append(_ring(Vector((0.0, c, z)), Vector((1, 0, 0)), Vector((0, 1, 0)), a, b, n, power=2.5))
    zs = [r[0] for r in TORSO_PROFILE]

    def mat(band):
        zm = 0.5 * (zs[band] + zs[band + 1])
        return TROUSERS if zm < BELT_Z else SKIN if zm > COLLAR_Z else SHIRT

    bottom = Vector((0.0, TORSO_PROFILE[0][3], TORSO_PROFILE[0][0] - 0.03))
    top = Vector((0.0, TORSO_PROFILE[-1][3], TORSO_PROFILE[-1][0] + 0.01))
    mb.loft(rings, mat, _torso_weights, start_pole=bottom, end_pole=top)


def _build_head(mb):
    head = {"head": 1.0}
    n = 32
    hs = [0.02, 0.05, 0.09, 0.13, 0.18, 0.23, 0.28, 0.33, 0.39, 0.45, 0.51, 0.58, 0.65, 0.72, 0.79,
          0.85, 0.90, 0.94, 0.97]
    rings = []
    for h in hs:
        a, b, c = _head_params(h)
        rings.append(_ring(Vector((0.0, HEAD_Y + c, _head_z(h))), Vector((1, 0, 0)), Vector((0, 1, 0)), a, b, n))
    c0 = _head_params(0.0)[2]
    c1 = _head_params(1.0)[2]
    mb.loft(rings, SKIN, head, start_pole=Vector((0.0, HEAD_Y + c0 - 0.01, _head_z(0.0))),
            end_pole=Vector((0.0, HEAD_Y + c1, _head_z(1.0))))

    # Hair: a shell over the skull whose hairline is high at the front, above the ears at the sides
    # and low at the back; its lower edge is tucked into the head.
    rows = 10
    hair_rings = []
    for i in range(rows + 1):
        s = i / rows
        ring = []
        for j in range(n):
            th = 2.0 * math.pi * j / n
            sn = math.sin(th)                  # -1 at the face (-Y), +1 at the back
            hl = 0.62 + 0.17 * (-sn) if sn < 0 else 0.62 - 0.30 * sn
            h = hl + (0.995 - hl) * math.sin(0.5 * math.pi * s)
            off = -0.003 if i == 0 else 0.008 * (1.0 - 0.25 * s) + 0.004 * max(0.0, sn) * (1.0 - s)
            ring.append(_head_point(h, th) + _head_normal(h, th) * off)
        hair_rings.append(ring)
    mb.loft(hair_rings, HAIR, head, end_pole=_head_point(1.0, 0.0) + Vector((0.0, 0.0, 0.006)))

    # Face: eyes (white and iris), brows, nose, mouth, ears.
    for sx in (-1.0, 1.0):
        ex = 0.032 * sx
        ey = _head_front_y(EYE_H, ex)
        centre = Vector((ex, ey + 0.006, _head_z(EYE_H)))
        mb.ellipsoid(centre, (0.0125, 0.0125, 0.0115), EYEWHITE, head, n=12, rows=8)
        mb.ellipsoid(centre + Vector((0.0, -0.0105, 0.0)), (0.0065, 0.004, 0.0065), IRIS, head, n=10, rows=6)
        by = _head_front_y(BROW_H, ex)
        tilt = Matrix.Rotation(-0.12 * sx, 3, "Y")
        mb.ellipsoid(Vector((ex, by + 0.001, _head_z(BROW_H))), (0.017, 0.005, 0.0035), HAIR, head,
                     rot=tilt, n=10, rows=6)
        a, b, c = _head_params(EAR_H)
        ear_rot = Matrix.Rotation(0.15 * sx, 3, "Z") @ Matrix.Rotation(-0.15, 3, "X")
        mb.ellipsoid(Vector((sx * (a - 0.001), HEAD_Y + c + 0.012, _head_z(EAR_H))), (0.010, 0.016, 0.029),
                     SKIN, head, rot=ear_rot, n=10, rows=8)
    ny = _head_front_y(NOSE_H)
    nose_rot = Matrix.Rotation(-0.35, 3, "X")
    mb.ellipsoid(Vector((0.0, ny + 0.001, _head_z(NOSE_H))), (0.0095, 0.011, 0.025), SKIN, head,
                 rot=nose_rot, n=12, rows=8)
    for sx in (-1.0, 1.0):  # nostril wings
        mb.ellipsoid(Vector((0.009 * sx, ny + 0.006, _head_z(NOSE_H) - 0.015)), (0.0065, 0.007, 0.006), SKIN,
                     head, n=8, rows=6)
    my = _head_front_y(MOUTH_H)
    mb.ellipsoid(Vector((0.0, my + 0.001, _head_z(MOUTH_H))), (0.022, 0.006, 0.0055), LIPS, head, n=12, rows=6)


def _build_arm(mb, side):
    lay = _arm_layout(side)
    s, e, d1, d2, hinge = lay["shoulder"], lay["elbow"], lay["d1"], lay["d2"], lay["hinge"]
    up, fore = "upper_arm." + side, "forearm." + side
    n = 16
    rings, params = [], []
    for dist, r in ARM_PROFILE:
        if dist <= UPPER_ARM_LEN:
            p = s + d1 * dist
            t = d1 if dist < UPPER_ARM_LEN - 1e-6 else (d1 + d2).normalized()
        else:
            p = e + d2 * (dist - UPPER_ARM_LEN)
            t = d2
        v = t.cross(hinge).normalized()
        # slightly oval: wider across the arm plane below the elbow (forearm, wrist)
        wide = 1.0 + 0.18 * _clamp01((dist - 0.33) / 0.2)
        rings.append(_ring(p, hinge, v, r, r * wide, n))
        params.append(dist)

    def weights(co, i):
        return _blend(up, fore, (params[i] - (UPPER_ARM_LEN - 0.045)) / 0.09)

    def mat(band):
        return SHIRT if 0.5 * (params[band] + params[band + 1]) < SLEEVE_END else SKIN

    mb.loft(rings, mat, weights, start_pole=s + d1 * (ARM_PROFILE[0][0] - 0.012),
            end_pole=e + d2 * (ARM_PROFILE[-1][0] - UPPER_ARM_LEN + 0.008))
    # shoulder ball (deltoid), centred on the joint so it looks right at any arm angle
    mb.ellipsoid(s + Vector((0.0, 0.0, -0.008)), (0.047, 0.049, 0.047), SHIRT, {up: 1.0}, n=16, rows=10)
    _build_hand(mb, side, lay)


def _build_hand(mb, side, lay):
    w0, t, hinge = lay["wrist"], lay["d2"], lay["hinge"]
    hand = {"hand." + side: 1.0}
    back = t.cross(hinge).normalized()          # in the rest pose: towards +Y (the avatar's back)
    palm = hinge if SIDES[side] > 0 else -hinge  # palm normal: towards the body
    fwd = -back                                  # thumb side
    # palm: lofted along the hand, wide across (front-back), thin through (palm normal)
    prof = ((-0.030, 0.025, 0.019), (0.000, 0.027, 0.018), (0.020, 0.032, 0.017), (0.045, 0.038, 0.0155),
            (0.075, 0.041, 0.0135), (0.092, 0.040, 0.012))
    # the ring plane (u, v) must turn counter-clockwise about t (u x v = t) for outward normals
    if fwd.cross(palm).dot(t) > 0:
        rings = [_ring(w0 + t * d, fwd, palm, wa, wb, 12, power=2.3) for d, wa, wb in prof]
    else:
        rings = [_ring(w0 + t * d, palm, fwd, wb, wa, 12, power=2.3) for d, wa, wb in prof]
    mb.loft(rings, SKIN, hand, start_pole=w0 + t * (prof[0][0] - 0.006), end_pole=w0 + t * (prof[-1][0] + 0.006))
    # four fingers, slightly curled towards the palm
    fingers = ((-0.028, 0.072, 0.0095), (-0.009, 0.080, 0.0098), (0.010, 0.075, 0.0093), (0.027, 0.060, 0.0082))
    for offset, length, radius in fingers:
        base = w0 + t * 0.088 + back * offset + palm * 0.001
        d = (t + back * (offset * 1.2)).normalized()
        pts = [base]
        seg = length / 3.0
        for curl in (0.18, 0.30, 0.30):
            d = _rotate_towards(d, palm, curl)
            pts.append(pts[-1] + d * seg)
        radii = [radius * f for f in (1.05, 1.0, 0.92, 0.82)]
        mb.tube(pts, radii, SKIN, hand, ref=palm, n=8)
    # thumb: from the front edge of the palm, forwards and towards the palm
    base = w0 + t * 0.020 + fwd * 0.020 + palm * 0.006
    d = (t * 0.55 + fwd * 0.55 + palm * 0.45).normalized()
    pts = [base]
    for curl, seg in ((0.0, 0.028), (0.25, 0.024), (0.25, 0.02)):
        d = _rotate_towards(d, t, curl * 0.5)
        d = _rotate_towards(d, palm, curl)
        pts.append(pts[-1] + d * seg)
    mb.tube(pts, [0.0135, 0.0118, 0.0105, 0.0092], SKIN, hand, ref=palm, n=8)


def _build_body_mesh():
    mb = _MeshBuilder()
    _build_torso(mb)
    _build_head(mb)
    for side in ("R", "L"):
        _build_arm(mb, side)
    mesh = bpy.data.meshes.new(BODY_NAME)
    mesh.from_pydata(mb.verts, [], mb.faces)
    mesh.polygons.foreach_set("material_index", mb.face_mats)
    try:
        mesh.polygons.foreach_set("use_smooth", [True] * len(mb.faces))
    except (AttributeError, TypeError):  # pragma: no cover - very new Blender
        if hasattr(mesh, "shade_smooth"):
            mesh.shade_smooth()
    mesh.update()
    return mesh, mb.weights


# ---------------------------------------------------------------------------------------------
# Materials, armature, camera, lights

def _make_material(name, rgb, roughness):
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = (rgb[0], rgb[1], rgb[2], 1.0)
    mat.roughness = roughness
    if hasattr(mat, "use_nodes") and not mat.use_nodes:
        mat.use_nodes = True
    tree = mat.node_tree
    if tree is not None:
        bsdf = next((nd for nd in tree.nodes if nd.type == "BSDF_PRINCIPLED"), None)
        if bsdf is not None:
            if "Base Color" in bsdf.inputs:
                bsdf.inputs["Base Color"].default_value = (rgb[0], rgb[1], rgb[2], 1.0)
            if "Roughness" in bsdf.inputs:
                bsdf.inputs["Roughness"].default_value = roughness
    return mat


def _bone_layout():
    """name -> (head, tail, parent, connected, roll-alignment vector or None)."""
    bones = {
        "root": (Vector((0, 0, 0)), Vector((0, 0.25, 0)), None, False, None),
        "hips": (Vector((0, 0.01, 0.95)), Vector((0, 0.01, 1.06)), "root", False, None),
        "spine": (Vector((0, 0.01, 1.06)), Vector((0, 0.0, 1.22)), "hips", True, None),
        "chest": (Vector((0, 0.0, 1.22)), Vector((0, 0.008, 1.48)), "spine", True, None),
        "neck": (Vector((0, 0.008, 1.48)), Vector((0, 0.01, 1.56)), "chest", True, None),
        "head": (Vector((0, 0.01, 1.56)), Vector((0, 0.01, _head_z(1.0))), "neck", True, None),
    }
    for side, sx in SIDES.items():
        lay = _arm_layout(side)
        root = Vector((CLAVICLE_ROOT.x * sx, CLAVICLE_ROOT.y, CLAVICLE_ROOT.z))
        # the bones' Z axes: hinge x direction, so that local X is the elbow hinge
        zup = lay["hinge"].cross(lay["d1"])
        zfo = lay["hinge"].cross(lay["d2"])
        bones["shoulder." + side] = (root, lay["shoulder"], "chest", False, Vector((0, -1, 0)))
        bones["upper_arm." + side] = (lay["shoulder"], lay["elbow"], "shoulder." + side, True, zup)
        bones["forearm." + side] = (lay["elbow"], lay["wrist"], "upper_arm." + side, True, zfo)
        bones["hand." + side] = (lay["wrist"], lay["knuckles"], "forearm." + side, True, zfo)
    return bones


def _edit_bones(arm_obj, scene):
    """Create the bones in edit mode (the one place bpy.ops is needed), then restore the context."""
    view_layer = scene.view_layers[0]
    for vl in scene.view_layers:
        if vl.objects.get(arm_obj.name) is not None:
            view_layer = vl
            break
    ctx = bpy.context
    # edit mode needs every object out of another mode; the user's mode is restored at the end
    user_obj = ctx.view_layer.objects.active if ctx.view_layer is not None else None
    user_mode = user_obj.mode if user_obj is not None else "OBJECT"
    if user_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    prev_active = view_layer.objects.active
    prev_selected = [o for o in view_layer.objects if o.select_get(view_layer=view_layer)]
    for o in prev_selected:
        o.select_set(False, view_layer=view_layer)
    arm_obj.select_set(True, view_layer=view_layer)
    view_layer.objects.active = arm_obj
    layout = _bone_layout()
    try:
        with ctx.temp_override(scene=scene, view_layer=view_layer, active_object=arm_obj, object=arm_obj,
                               selected_objects=[arm_obj], selected_editable_objects=[arm_obj]):
            bpy.ops.object.mode_set(mode="EDIT")
            ebones = arm_obj.data.edit_bones
            for name, (head, tail, parent, connected, zaxis) in layout.items():
                eb = ebones.new(name)
                eb.head, eb.tail = head, tail
                if zaxis is not None:
                    eb.align_roll(zaxis)
                eb.use_deform = name != "root"
            for name, (head, tail, parent, connected, zaxis) in layout.items():
                if parent:
                    ebones[name].parent = ebones[parent]
                    ebones[name].use_connect = connected
            bpy.ops.object.mode_set(mode="OBJECT")
    finally:
        arm_obj.select_set(False, view_layer=view_layer)
        for o in prev_selected:
            o.select_set(True, view_layer=view_layer)
        view_layer.objects.active = prev_active
    if user_mode != "OBJECT":
        try:
            with ctx.temp_override(active_object=user_obj, object=user_obj):
                bpy.ops.object.mode_set(mode=user_mode)
        except RuntimeError:  # pragma: no cover - the mode cannot be re-entered; stay in object mode
            pass


def _setup_ik(arm_obj, side, target, pole):
    pbones = arm_obj.pose.bones
    fore = pbones["forearm." + side]
    upper = pbones["upper_arm." + side]
    ik = fore.constraints.new("IK")
    ik.name = "IK wrist"
    ik.target = target
    ik.pole_target = pole
    ik.pole_angle = POLE_ANGLE
    ik.chain_count = 2
    ik.use_tail = True
    ik.use_stretch = False
    # Elbow: a hinge about local X (the bones are rolled so that +X bends the forearm forwards/up);
    # it cannot hyperextend (rest bend + a few degrees) and stops at 150 degrees of flexion.
    fore.lock_ik_y = True
    fore.lock_ik_z = True
    fore.use_ik_limit_x = True
    fore.ik_min_x = -ELBOW_REST_BEND + math.radians(2.0)
    fore.ik_max_x = math.radians(150.0) - ELBOW_REST_BEND
    fore.ik_stretch = 0.0
    # Shoulder: limits relative to the rest direction (50 degrees below horizontal, out to the side).
    # X: forwards (+) / backwards (-). Z: on the right side +Z swings the arm in towards the body and
    # -Z out and up; the left side mirrors that.
    # The legacy IK solver splits the rotation into a twist about Y and a swing whose X and Z parts
    # are limited. Over every target of the wrist grid in front of the body (8 depths from 0.15 m to
    # 0.5 m in front of the shoulders) the solutions use swing X -35..138, swing Z -5..68 (towards the
    # body) and twist -76..85 degrees; the limits add a margin (tighter ones trap the iterative solver
    # short of some targets) and stop the arm swinging far behind the back or twisting round.
    upper.use_ik_limit_x = True
    upper.ik_min_x = math.radians(-60.0)
    upper.ik_max_x = math.radians(160.0)
    upper.use_ik_limit_z = True
    inwards, outwards = math.radians(100.0), math.radians(30.0)
    if SIDES[side] < 0:
        upper.ik_min_z, upper.ik_max_z = -outwards, inwards
    else:
        upper.ik_min_z, upper.ik_max_z = -inwards, outwards
    upper.use_ik_limit_y = True
    upper.ik_min_y = math.radians(-105.0)
    upper.ik_max_y = math.radians(105.0)
    upper.ik_stretch = 0.0
    pbones["hand." + side].ik_stretch = 0.0


def _look_at(obj, target):
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def _new_object(name, data, collection):
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    if obj.name != name:  # pragma: no cover - guarded by the name check in build_avatar
        raise RuntimeError(f"object name {name!r} is taken")
    return obj


def _check_names_free(collection_name):
    if bpy.data.collections.get(collection_name) is not None:
        raise ValueError(f"a collection named {collection_name!r} already exists; delete it (and its objects) "
                         f"or pass another collection_name to build a second avatar")
    names = [ARMATURE_NAME, BODY_NAME, CAMERA_NAME, BACKDROP_NAME, *IK_NAMES.values(), *POLE_NAMES.values(),
             *LIGHT_NAMES]
    taken = [n for n in names if bpy.data.objects.get(n) is not None]
    if taken:
        raise ValueError(f"cannot build the SASL avatar: objects named {', '.join(taken)} already exist "
                         f"(delete the old avatar first)")


# ---------------------------------------------------------------------------------------------

def build_avatar(scene=None, collection_name=COLLECTION_NAME):
    """Build the avatar into scene (default: the context scene) inside a new collection.

    Raises ValueError when the collection or any of the avatar's object names already exist (nothing
    is deleted or reused). Sets the scene's camera, a 640x480 resolution and Workbench material colours.
    Returns {"armature", "ik_right", "ik_left", "camera", "face_width", "face_centre", "shoulders", "reach"}.
    """
    scene = scene if scene is not None else bpy.context.scene
    _check_names_free(collection_name)

    coll = bpy.data.collections.new(collection_name)
    scene.collection.children.link(coll)
    try:
        return _build_into(scene, coll)
    except Exception:
        # leave nothing half-built behind (orphaned mesh/material data is dropped on save)
        for obj in list(coll.objects):
            bpy.data.objects.remove(obj, do_unlink=True)
        bpy.data.collections.remove(coll)
        raise


def _build_into(scene, coll):
    mats = [_make_material(*m) for m in MATERIALS]

    # armature
    arm_data = bpy.data.armatures.new(ARMATURE_NAME)
    arm_data.display_type = "OCTAHEDRAL"
    arm_obj = _new_object(ARMATURE_NAME, arm_data, coll)
    arm_obj.show_in_front = True
    _edit_bones(arm_obj, scene)

    # body mesh with explicit weights
    mesh, weights = _build_body_mesh()
    for m in mats[:7]:
        mesh.materials.append(m)
    body = _new_object(BODY_NAME, mesh, coll)
    body.parent = arm_obj
    groups = {}
    for vi, w in enumerate(weights):
        for bone, value in w.items():
            if value <= 1e-4:
                continue
            if bone not in groups:
                groups[bone] = body.vertex_groups.new(name=bone)
            groups[bone].add([vi], value, "REPLACE")
    mod = body.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_deform_preserve_volume = True
    sub = body.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = 1
    sub.render_levels = 2

    # wrist targets and elbow poles: world space, no parent
    targets, poles = {}, {}
    for side, sx in SIDES.items():
        t = _new_object(IK_NAMES[side], None, coll)
        t.empty_display_type = "SPHERE"
        t.empty_display_size = 0.035
        t.location = (IK_REST.x * sx, IK_REST.y, IK_REST.z)
        targets[side] = t
        p = _new_object(POLE_NAMES[side], None, coll)
        p.empty_display_type = "PLAIN_AXES"
        p.empty_display_size = 0.05
        p.location = (POLE_POS.x * sx, POLE_POS.y, POLE_POS.z)
        poles[side] = p
        _setup_ik(arm_obj, side, t, p)

    # measurements for the add-on
    face_w = _face_width()
    face_centre = (0.0, _head_front_y(FACE_CENTRE_H), _head_z(FACE_CENTRE_H))
    shoulders = {side: tuple(_arm_layout(side)["shoulder"]) for side in SIDES}
    reach = UPPER_ARM_LEN + FOREARM_LEN
    arm_obj["sasl_face_width"] = face_w
    arm_obj["sasl_face_centre"] = list(face_centre)
    arm_obj["sasl_shoulder_R"] = list(shoulders["R"])
    arm_obj["sasl_shoulder_L"] = list(shoulders["L"])
    arm_obj["sasl_arm_reach"] = reach
    arm_obj["sasl_wrist_rest_R"] = list(targets["R"].location)
    arm_obj["sasl_wrist_rest_L"] = list(targets["L"].location)

    # camera: a webcam on -Y looking straight at the avatar (+Y). The visible height is 6.2 face
    # widths (so the 12 grid rows, 6 face widths, fit), the face centre 1.6 face widths below the top.
    cam_data = bpy.data.cameras.new(CAMERA_NAME)
    cam = _new_object(CAMERA_NAME, cam_data, coll)
    aspect = RESOLUTION[0] / RESOLUTION[1]
    vis_h = 6.2 * face_w
    vis_w = vis_h * aspect
    cam_y = -1.45
    dist = face_centre[1] - cam_y
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = 36.0
    cam_data.lens = cam_data.sensor_width * dist / vis_w
    cam_data.clip_start = 0.05
    cam_data.clip_end = 30.0
    cam.location = (0.0, cam_y, face_centre[2] - (0.5 * vis_h - 1.6 * face_w))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)

    # lights (Eevee/Cycles; Workbench uses studio lighting)
    chest = Vector((0.0, 0.0, 1.38))
    for name, kind, loc, energy, size, aim in (
            (LIGHT_NAMES[0], "AREA", (-1.1, -1.6, 2.3), 40.0, 1.2, chest),
            (LIGHT_NAMES[1], "AREA", (1.4, -1.3, 1.5), 15.0, 1.8, chest),
            (LIGHT_NAMES[2], "SPOT", (0.5, 0.55, 2.1), 25.0, 0.2, Vector((0.0, 0.0, 1.5)))):
        ld = bpy.data.lights.new(name, kind)
        ld.energy = energy
        if kind == "AREA":
            ld.size = size
        else:
            ld.shadow_soft_size = size
            ld.spot_size = math.radians(35.0)
            ld.spot_blend = 0.5
        lo = _new_object(name, ld, coll)
        lo.location = loc
        _look_at(lo, aim)

    # backdrop (a wall behind the avatar)
    bd = bpy.data.meshes.new(BACKDROP_NAME)
    y = 0.9
    bd.from_pydata([(-2.5, y, 0.0), (2.5, y, 0.0), (2.5, y, 3.0), (-2.5, y, 3.0)], [], [(0, 1, 2, 3)])
    bd.materials.append(mats[7])
    bd.update()
    bdo = _new_object(BACKDROP_NAME, bd, coll)
    bdo.hide_select = True

    # scene settings
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = RESOLUTION
    scene.render.resolution_percentage = 100
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "MATERIAL"
    if scene.world is None:
        world = bpy.data.worlds.new("SASL World")
        world.color = (0.05, 0.05, 0.05)
        scene.world = world

    for vl in scene.view_layers:
        vl.update()
    return {
        "armature": arm_obj,
        "ik_right": targets["R"],
        "ik_left": targets["L"],
        "camera": cam,
        "face_width": face_w,
        "face_centre": face_centre,
        "shoulders": shoulders,
        "reach": reach,
    }


# ---------------------------------------------------------------------------------------------
# Demonstration poses for --pose (wrist targets relative to the face centre, in face widths)

def demo_pose(result, name):
    """Move the wrist targets: 'rest' (as built), 'raised' (both hands up beside the head) or 'sign'
    (right hand at the chin, left hand in front of the chest)."""
    fw = result["face_width"]
    fc = Vector(result["face_centre"])
    if name == "rest":
        return
    if name == "raised":
        right = fc + Vector((-2.0 * fw, -0.12, 0.3 * fw))
        left = fc + Vector((2.0 * fw, -0.12, 0.3 * fw))
    elif name == "sign":
        right = fc + Vector((-0.4 * fw, -0.20, -1.1 * fw))
        left = fc + Vector((0.8 * fw, -0.20, -3.0 * fw))
    else:
        raise ValueError(f"unknown pose {name!r} (rest, raised, sign)")
    result["ik_right"].location = right
    result["ik_left"].location = left


def _clear_scene(scene):
    for obj in list(scene.objects):
        bpy.data.objects.remove(obj, do_unlink=True)


def _main(argv):
    import argparse
    import time
    parser = argparse.ArgumentParser(prog="build_avatar.py", description="Build the SASL avatar into a .blend")
    parser.add_argument("out", help="output .blend")
    parser.add_argument("--render", metavar="PNG", help="also render one Workbench still to PNG")
    parser.add_argument("--pose", default="rest", choices=("rest", "raised", "sign"),
                        help="where to put the wrist targets before saving/rendering")
    args = parser.parse_args(argv)
    scene = bpy.context.scene
    _clear_scene(scene)
    t0 = time.time()
    result = build_avatar(scene)
    demo_pose(result, args.pose)
    bpy.context.view_layer.update()
    print(f"SASL avatar built in {time.time() - t0:.2f} s: face width {result['face_width']:.4f} m, "
          f"face centre {tuple(round(v, 4) for v in result['face_centre'])}, reach {result['reach']:.3f} m")
    out = os.path.abspath(args.out)
    tmp = os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.{os.getpid()}.tmp.blend")
    bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True)
    os.replace(tmp, out)
    print(f"saved {out}")
    if args.render:
        png = os.path.abspath(args.render)
        tmp_png = os.path.join(os.path.dirname(png), f".{os.path.basename(png)}.{os.getpid()}.tmp.png")
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.image_settings.file_format = "PNG"
        scene.render.filepath = tmp_png
        t1 = time.time()
        bpy.ops.render.render(write_still=True)
        os.replace(tmp_png, png)
        print(f"rendered {png} in {time.time() - t1:.2f} s")


if __name__ == "__main__":
    _main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
