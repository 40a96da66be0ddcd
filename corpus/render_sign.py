"""Render one synthetic signer video with exact wrist and face labels (run inside Blender).

    blender -b --factory-startup --python-exit-code 1 -P corpus/render_sign.py -- \
        --subject S --sign NAME --seed N --out DIR [--fps 15] [--width 640 --height 480] [--frames N]

writes DIR/<subject>_<sign>_<seed>.mp4 (H.264), .csv (labels) and .json (metadata), each first under
a temporary name and then renamed (the .mp4 last), so a finished .mp4 means a complete video.

What it does (corpus/README.md has the whole story):

* builds the project's avatar (avatar/build_avatar.py) and dresses it as the subject of
  corpus/subjects.py: skin tone, body size, hair, one of the subject's outfits (shirt colour, sleeve
  length, trousers); the avatar's modelled eyes, brows, nose and lips are removed and a face-shaped
  patch on the front of the head carries the astronaut photograph, cut to the face and tone-shifted
  to the subject's skin (corpus/facetex.py), so that the Viola-Jones cascade finds the face and the
  nose-hue skin detector finds the arms;
* sets a random scene from the seed: background (plain, textured, cluttered with primitives, some of
  them skin-coloured), Workbench lighting (studio light, rotation, shadows) and a colour grade,
  camera distance, framing, tilt and roll;
* keys the wrist targets IK_wrist.R / IK_wrist.L (world space) along the sign's scripted trajectory
  (corpus/signs.py, thesis Table 5.6) with natural variation, and the head and spine bones with small
  head motion and sway;
* renders with Workbench (no anti-aliasing), optionally several sub-frames per frame that are
  averaged (motion blur), adds sensor noise and pipes the frames to ffmpeg (libx264, random CRF);
* labels every frame from the scene itself: the forearm tails (the wrists) and the outline of the
  face box, projected with world_to_camera_view into pixels (x right, y down, origin at the image's
  top-left corner; 0..width across the frame).

Labels CSV: frame,right_x,right_y,left_x,left_y,face_x,face_y,face_w,face_h (frame 0-based; right =
the signer's right = IK_wrist.R, which the camera sees on the image's left).

Bad arguments or a failure: one line on stderr, exit code 1, no output left behind.
"""
import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "avatar"))
sys.path.insert(0, HERE)

PROG = "render_sign"
# how far behind the body's centre plane (metres, towards the wall) every part of a background
# object stays; the avatar reaches 0.14 m behind it (0.14 in front)
BODY_CLEARANCE_M = 0.15


class Failure(Exception):
    """A failure reported as one line on stderr with exit code 1."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise Failure(message)


def _even_size(text):
    v = int(text)
    if v < 64 or v > 3840 or v % 2:
        raise argparse.ArgumentTypeError(f"{text} is not an even size in pixels from 64 to 3840")
    return v


def _fps(text):
    v = int(text)
    if v < 5 or v > 120:
        raise argparse.ArgumentTypeError(f"{text} is not a frame rate from 5 to 120")
    return v


def _keep_every(text):
    v = int(text)
    if v < 1 or v > 10:
        raise argparse.ArgumentTypeError(f"{text} is not a frame step from 1 to 10")
    return v


def _head_motion(text):
    v = float(text)
    if not 0 <= v <= 3:
        raise argparse.ArgumentTypeError(f"{text} is not a head-motion scale from 0 to 3")
    return v


def _frames(text):
    v = int(text)
    if v < 2 or v > 5000:
        raise argparse.ArgumentTypeError(f"{text} is not a frame count from 2 to 5000")
    return v


def _seed(text):
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text} is not a non-negative integer seed")
    return v


# How a video looks (--look). 'real' is what real sign-language recordings mostly show, measured on
# public clips in face-detector box widths: the picture's bottom edge 2.5-3.5 box widths below the
# face centre (the corpus's standard framing: about 4.1), long sleeves, mostly dark, and a head that
# hardly moves, so that the hands are the only moving skin.
LOOKS = ("standard", "real")
REAL_DARK_SHIRTS = ("black", "charcoal", "navy", "maroon", "brown", "cocoa", "purple", "teal", "grey", "green")
HAAR_PER_FACE = 1.2   # the detector's box width over the face unit on the avatar (corpus/README.md)


def parse_args(argv):
    import signs
    import subjects
    p = _Parser(prog="render_sign.py", description="Render one synthetic signer video with labels.")
    p.add_argument("--subject", required=True, help="subject id (corpus/subjects.py): " + ", ".join(subjects.SUBJECTS))
    p.add_argument("--sign", required=True, help="sign name: " + ", ".join(signs.ALL))
    p.add_argument("--seed", required=True, type=_seed, help="variation seed (non-negative integer)")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--fps", type=_fps, default=15, help="frames per second (default 15, as in the thesis)")
    p.add_argument("--width", type=_even_size, default=640, help="frame width (default 640)")
    p.add_argument("--height", type=_even_size, default=480, help="frame height (default 480)")
    p.add_argument("--frames", type=_frames, help="number of frames (default: from the sign's timing, 51 to 161 "
                                                   "at 15 frames/s, the same durations at other rates)")
    p.add_argument("--keep-every", type=_keep_every, default=1, metavar="K",
                   help="keep every K-th frame of the video at --fps (default 1: all); the file then has fps/K "
                        "frames per second; the motion and motion blur are those of --fps (cheap training data: "
                        "the frames a classifier trained on every K-th frame sees, at a K-th of the cost)")
    p.add_argument("--look", choices=LOOKS, default="standard",
                   help="standard: the corpus's varied scenes; real: as real sign recordings mostly look (long, "
                        "mostly dark sleeves, framed from the chest or waist up, a still head; corpus/README.md)")
    p.add_argument("--head-motion", type=_head_motion, default=None, metavar="F",
                   help="scale of the head's turning, nodding and tilting (default: 1 for the standard look, 0.3 "
                        "for the real look); the other random draws of the video stay the same")
    p.add_argument("--blur", choices=("auto", "off", "on"), default="auto",
                   help="motion blur by averaged sub-frames: from the seed (auto), never, or always")
    p.add_argument("--save-blend", action="store_true", help="also save DIR/<stem>.blend (for inspection)")
    p.add_argument("--save-png", metavar="FRAMES", default="",
                   help="also save these final frames (comma-separated, 0-based) as DIR/<stem>_fNNN.png")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    args = p.parse_args(argv)
    if args.subject not in subjects.SUBJECTS:
        raise Failure(f"unknown subject {args.subject!r} (known: {', '.join(subjects.SUBJECTS)})")
    try:
        args.sign = signs.canonical(args.sign)
    except ValueError as exc:
        raise Failure(str(exc)) from None
    try:
        args.save_png = sorted({int(v) for v in args.save_png.split(",") if v.strip()})
    except ValueError:
        raise Failure(f"--save-png wants comma-separated frame numbers, not {args.save_png!r}") from None
    return args


# ---------------------------------------------------------------------------------------------
# colours

def srgb_to_linear(c):
    c = c / 255.0
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def lin(rgb):
    return tuple(srgb_to_linear(v) for v in rgb) + (1.0,)


def jitter_rgb(rng, rgb, s):
    return tuple(max(0, min(255, int(round(v * math.exp(rng.gauss(0, s)))))) for v in rgb)


# ---------------------------------------------------------------------------------------------
# the scene

class Scene:
    """Everything render_sign builds, with the random choices it made (params, for the metadata)."""

    def __init__(self, args):
        import bpy
        import build_avatar as ba
        import subjects
        self.bpy, self.ba, self.args = bpy, ba, args
        self.subject = subjects.get(args.subject)
        self.rng = random.Random(f"scene|{args.subject}|{args.sign}|{args.seed}")
        self.params = {}
        self.sc = bpy.context.scene
        for obj in list(self.sc.objects):
            bpy.data.objects.remove(obj, do_unlink=True)
        self.av = ba.build_avatar(self.sc)
        self.arm = self.av["armature"]
        self.body = bpy.data.objects[ba.BODY_NAME]
        self.scale = self.subject["scale"] * self.rng.uniform(0.98, 1.02)
        self.fw = self.av["face_width"] * self.scale                      # face unit in metres
        fc = self.av["face_centre"]
        self.face_z = fc[2] * self.scale
        self.face_y = fc[1] * self.scale
        self.params["scale"] = round(self.scale, 4)

    # ---- the subject
    def dress(self, workdir):
        import facetex
        import subjects
        rng = self.rng
        subj = self.subject
        skin = jitter_rgb(rng, subj["skin"], 0.025)      # a little day-to-day variation
        outfit = subj["outfits"][rng.randrange(len(subj["outfits"]))]
        shirt_name, sleeve, trousers_name = outfit
        if self.args.look == "real":
            # own draws, so the standard look's choices above stay as they were
            look_rng = random.Random(f"look|{self.args.subject}|{self.args.sign}|{self.args.seed}")
            sleeve = "wrist" if look_rng.random() < 0.85 else sleeve
            if look_rng.random() < 0.8:
                shirt_name = look_rng.choice(REAL_DARK_SHIRTS)
        shirt = jitter_rgb(rng, subjects.COLOURS[shirt_name], 0.05)
        trousers = jitter_rgb(rng, subjects.COLOURS[trousers_name], 0.05)
        hair = jitter_rgb(rng, subjects.HAIR[subj["hair"]], 0.05)
        mats = {m.name: m for m in self.body.data.materials}
        for name, rgb in (("SASL_Skin", skin), ("SASL_Shirt", shirt), ("SASL_Trousers", trousers),
                          ("SASL_Hair", hair)):
            m = mats[name]
            m.diffuse_color = lin(rgb)
            m.roughness = rng.uniform(0.7, 1.0) if name == "SASL_Skin" else rng.uniform(0.45, 0.9)
        self.skin_rgb = skin
        self.params.update({"skin": list(skin), "outfit": {"shirt": shirt_name, "sleeve": sleeve,
                                                          "trousers": trousers_name},
                            "shirt_rgb": list(shirt), "hair_rgb": list(hair)})
        self._set_sleeves(subjects.SLEEVES[sleeve] + rng.uniform(-0.015, 0.015) if sleeve != "none" else 0.0)
        self.params["look"] = self.args.look
        self._remove_face_features()
        tex = facetex.make_face_texture(skin)
        self._add_face_patch(tex, workdir)
        # no subdivision: at webcam sizes the base mesh looks the same and renders 2-3x faster
        for mod in self.body.modifiers:
            if mod.type == "SUBSURF":
                mod.show_viewport = False
                mod.show_render = False

    def _set_sleeves(self, sleeve_end):
        """Shirt on the arm up to sleeve_end metres (at scale 1) from the shoulder joint, skin beyond."""
        ba = self.ba
        me = self.body.data
        groups = {g.index: g.name for g in self.body.vertex_groups}
        names_of = [m.name for m in me.materials]
        skin_i, shirt_i = names_of.index("SASL_Skin"), names_of.index("SASL_Shirt")
        layouts = {side: ba._arm_layout(side) for side in ("R", "L")}
        vgroups = [{groups[g.group] for g in v.groups if g.weight > 1e-4} for v in me.vertices]
        for poly in me.polygons:
            if poly.material_index not in (skin_i, shirt_i):
                continue
            names = set().union(*(vgroups[i] for i in poly.vertices))
            for side, lay in layouts.items():
                if not names or not names <= {"upper_arm." + side, "forearm." + side}:
                    continue
                c = poly.center
                a = (c - lay["shoulder"]).dot(lay["d1"])
                dist = a if a <= ba.UPPER_ARM_LEN else ba.UPPER_ARM_LEN + (c - lay["elbow"]).dot(lay["d2"])
                poly.material_index = shirt_i if dist < sleeve_end else skin_i
        me.update()

    def _remove_face_features(self):
        """Delete the modelled eyes, irises, brows, nose and lips (loose parts on the face): the photo
        replaces them."""
        import bmesh
        me = self.body.data
        bm = bmesh.new()
        bm.from_mesh(me)
        bm.verts.ensure_lookup_table()
        seen = set()
        doomed = []
        for v in bm.verts:
            if v.index in seen:
                continue
            island, stack = [], [v]
            seen.add(v.index)
            while stack:
                u = stack.pop()
                island.append(u)
                for e in u.link_edges:
                    w = e.other_vert(u)
                    if w.index not in seen:
                        seen.add(w.index)
                        stack.append(w)
            if len(island) < 400 and all(abs(u.co.x) < 0.06 and 1.54 < u.co.z < 1.72 and u.co.y < -0.04
                                         for u in island):
                doomed.extend(island)
        bmesh.ops.delete(bm, geom=doomed, context="VERTS")
        bm.to_mesh(me)
        bm.free()
        me.update()
        self.params["face_feature_vertices_removed"] = len(doomed)

    def _add_face_patch(self, tex_rgb, workdir):
        """A patch on the front of the head (1.5 mm above it) textured with the face photograph by a
        planar front projection; parented to the head bone so it follows the head."""
        import cv2
        import facetex
        bpy, ba = self.bpy, self.ba
        png = os.path.join(workdir, "face.png")
        cv2.imwrite(png, cv2.cvtColor(tex_rgb, cv2.COLOR_RGB2BGR))
        img = bpy.data.images.load(png)
        img.colorspace_settings.name = "sRGB"
        img.pack()
        hs = [0.8 * i / 30 for i in range(31)]
        ths = [-math.pi / 2 + 1.25 * (2 * j / 36 - 1) for j in range(37)]
        verts, uvs = [], []
        for h in hs:
            for th in ths:
                p = ba._head_point(h, th) + ba._head_normal(h, th) * 0.0015
                verts.append(tuple(p))
                uvs.append(facetex.uv_of_head(p.x, p.z))
        nj = len(ths)
        faces = []
        for i in range(len(hs) - 1):
            for j in range(nj - 1):
                a, b = i * nj + j, i * nj + j + 1
                faces.append((a, a + nj, b + nj, b))
        me = bpy.data.meshes.new("Corpus_Face")
        me.from_pydata(verts, [], faces)
        me.update()
        # outward normals (the winding above depends on the parameter directions): flip if inwards
        probe = me.polygons[len(faces) // 2]
        centre = probe.center
        if probe.normal.dot(centre - self._head_centre()) < 0:
            me.flip_normals()
        uv = me.uv_layers.new(name="UVMap")
        for poly in me.polygons:
            for li in poly.loop_indices:
                uv.data[li].uv = uvs[me.loops[li].vertex_index]
        me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
        mat = bpy.data.materials.new("Corpus_FaceMat")
        mat.use_nodes = True
        tree = mat.node_tree
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = img
        node.interpolation = "Linear"
        bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
        tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
        tree.nodes.active = node
        mat.diffuse_color = lin(self.skin_rgb)
        mat.roughness = self.body.data.materials["SASL_Skin"].roughness
        me.materials.append(mat)
        obj = bpy.data.objects.new("Corpus_Face", me)
        self.sc.collection.objects.link(obj)
        arm = self.arm
        bone = arm.data.bones["head"]
        obj.parent = arm
        obj.parent_type = "BONE"
        obj.parent_bone = "head"
        from mathutils import Matrix
        rest_tail = bone.matrix_local @ Matrix.Translation((0.0, bone.length, 0.0))
        obj.matrix_parent_inverse = (arm.matrix_world @ rest_tail).inverted()
        self.face = obj
        # face-box outline in the patch's local (rest) coordinates, on the face's front plane
        self.face_box_local = [(x, self.av["face_centre"][1], z) for x, z in facetex.face_box_points()]

    def enlarge_head(self):
        """Real look: the head (and the face on it) 1.15-1.3 times larger about the neck. Real people's
        faces are larger against their shoulders than the avatar's (shoulders 1.46 detector-box widths
        wide on a real signer, 1.89 on the avatar), so with the avatar's head the same hand position is
        further from the face in face widths. Signs stay in body units (animate()); the camera frames
        the face as it now is (cam_fw, cam_face_z)."""
        self.cam_fw, self.cam_face_z = self.fw, self.face_z
        if self.args.look != "real":
            return
        look_rng = random.Random(f"look-head|{self.args.subject}|{self.args.sign}|{self.args.seed}")
        k = look_rng.uniform(1.15, 1.3)
        self.arm.pose.bones["head"].scale = (k, k, k)
        neck_z = (self.arm.matrix_world @ self.arm.data.bones["head"].head_local).z
        self.cam_fw = self.fw * k
        self.cam_face_z = neck_z + k * (self.face_z - neck_z)
        self.params["head_scale"] = round(k, 3)

    def _head_centre(self):
        from mathutils import Vector
        return Vector((0.0, self.ba.HEAD_Y, self.ba._head_z(0.45)))

    def apply_scale(self):
        """Scale the body about the origin (its feet) and move the elbow poles with it (the wrist targets
        are keyed in the scaled body's coordinates by animate())."""
        s = self.scale
        self.arm.scale = (s, s, s)
        for side in ("R", "L"):
            pole = self.bpy.data.objects[self.ba.POLE_NAMES[side]]
            pole.location = pole.location * s
        self.sc.view_layers[0].update()

    # ---- the world
    def environment(self, workdir):
        bpy, rng = self.bpy, self.rng
        for name in (self.ba.BACKDROP_NAME,):
            obj = bpy.data.objects.get(name)
            if obj is not None:
                bpy.data.objects.remove(obj, do_unlink=True)
        kind = rng.choices(("plain", "textured", "cluttered", "room"), weights=(0.25, 0.25, 0.3, 0.2))[0]
        wall_y = rng.uniform(0.45, 2.4)
        wall_rgb = self._random_colour(rng)
        self.params["background"] = {"kind": kind, "wall_distance": round(wall_y, 3), "wall_rgb": list(wall_rgb)}
        tex = None
        if kind in ("textured", "room") or (kind == "cluttered" and rng.random() < 0.5):
            tex = self._pattern_image(workdir, wall_rgb)
        self._plane("Corpus_Wall", (0.0, wall_y, 1.5), (9.0, 6.0), "Y", wall_rgb, tex, tile=rng.uniform(1.0, 4.0))
        if kind == "room":
            side = rng.choice((-1.0, 1.0))
            x = side * rng.uniform(0.9, 2.0)
            self._plane("Corpus_SideWall", (x, wall_y - 2.5, 1.5), (5.0, 6.0), "X", self._random_colour(rng),
                        self._pattern_image(workdir, self._random_colour(rng), "side") if rng.random() < 0.5 else None,
                        tile=rng.uniform(1.0, 3.0))
        n_clutter = rng.randint(5, 16) if kind in ("cluttered", "room") else 0
        skin_like = 0
        self.clutter_refitted = 0
        for k in range(n_clutter):
            colour = self._random_colour(rng)
            if rng.random() < 0.3:
                colour = jitter_rgb(rng, self.skin_rgb, 0.12)
                skin_like += 1
            self._primitive(k, rng, wall_y, colour)
        self.params["background"].update({"objects": n_clutter, "skin_coloured_objects": skin_like,
                                          "objects_refitted": self.clutter_refitted,
                                          "textured": tex is not None})
        self._lighting()

    @staticmethod
    def _random_colour(rng):
        import colorsys
        h = rng.random()
        s = rng.choice((rng.uniform(0.0, 0.15), rng.uniform(0.1, 0.5), rng.uniform(0.3, 0.9)))
        v = rng.uniform(0.12, 0.95)
        return tuple(int(round(c * 255)) for c in colorsys.hsv_to_rgb(h, s, v))

    def _pattern_image(self, workdir, base_rgb, tag="wall"):
        """A procedural wall texture (noise blobs, stripes, tiles, bricks or wood), tileable-ish."""
        import numpy as np
        import cv2
        rng = self.rng
        n = 256
        base = np.array(base_rgb, np.float32) / 255.0
        other = np.array(self._random_colour(rng), np.float32) / 255.0
        kind = rng.choice(("noise", "stripes", "tiles", "bricks", "wood", "dots"))
        y, x = np.mgrid[0:n, 0:n].astype(np.float32) / n
        nrs = np.random.default_rng(rng.randrange(1 << 30))
        if kind == "noise":
            m = cv2.GaussianBlur(nrs.random((n, n), dtype=np.float32), (0, 0), rng.uniform(3, 14), borderType=cv2.BORDER_REFLECT)
            m = (m - m.min()) / max(1e-6, m.max() - m.min())
        elif kind == "stripes":
            k = rng.randint(2, 12)
            m = (np.sin(2 * np.pi * k * (x if rng.random() < 0.5 else y)) > rng.uniform(-0.5, 0.5)).astype(np.float32)
        elif kind == "tiles":
            k = rng.randint(2, 8)
            m = (((x * k).astype(int) + (y * k).astype(int)) % 2).astype(np.float32)
        elif kind == "bricks":
            rows = rng.randint(4, 12)
            r = (y * rows).astype(int)
            xx = x * rows / 2 + 0.5 * (r % 2)
            mortar = (np.abs(y * rows - np.round(y * rows)) < 0.06) | (np.abs(xx - np.round(xx)) < 0.03)
            m = 1.0 - mortar.astype(np.float32) * 0.8
            other = base * rng.uniform(0.4, 0.8)
        elif kind == "wood":
            k = rng.randint(3, 10)
            m = 0.5 + 0.5 * np.sin(2 * np.pi * (k * x + 0.3 * np.sin(2 * np.pi * 2 * y) + 0.05 * nrs.random((n, n))))
        else:
            k = rng.randint(3, 10)
            m = ((((x * k) % 1 - 0.5) ** 2 + ((y * k) % 1 - 0.5) ** 2) < 0.08).astype(np.float32)
        img = base[None, None, :] * (1 - m[..., None]) + other[None, None, :] * m[..., None]
        img = np.clip(img * (1.0 + 0.06 * (nrs.random((n, n, 1), dtype=np.float32) - 0.5)), 0, 1)
        path = os.path.join(workdir, f"{tag}_{len(os.listdir(workdir))}.png")
        cv2.imwrite(path, (img[..., ::-1] * 255 + 0.5).astype(np.uint8))
        im = self.bpy.data.images.load(path)
        im.pack()
        self.params.setdefault("patterns", []).append(kind)
        return im

    def _material(self, name, rgb, image=None):
        bpy = self.bpy
        mat = bpy.data.materials.new(name)
        mat.diffuse_color = lin(rgb)
        mat.roughness = self.rng.uniform(0.3, 0.95)
        if image is not None:
            mat.use_nodes = True
            tree = mat.node_tree
            node = tree.nodes.new("ShaderNodeTexImage")
            node.image = image
            bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
            tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
            tree.nodes.active = node
        return mat

    def _plane(self, name, centre, size, normal_axis, rgb, image, tile=1.0):
        bpy = self.bpy
        cx, cy, cz = centre
        w, h = size
        if normal_axis == "Y":
            verts = [(cx - w / 2, cy, cz - h / 2), (cx + w / 2, cy, cz - h / 2), (cx + w / 2, cy, cz + h / 2),
                     (cx - w / 2, cy, cz + h / 2)]
        else:
            verts = [(cx, cy - w / 2, cz - h / 2), (cx, cy + w / 2, cz - h / 2), (cx, cy + w / 2, cz + h / 2),
                     (cx, cy - w / 2, cz + h / 2)]
        me = bpy.data.meshes.new(name)
        me.from_pydata(verts, [], [(0, 1, 2, 3)])
        uv = me.uv_layers.new(name="UVMap")
        ratio = h / w
        for li, (u, v) in enumerate(((0, 0), (tile, 0), (tile, tile * ratio), (0, tile * ratio))):
            uv.data[li].uv = (u, v)
        me.materials.append(self._material(name + "Mat", rgb, image))
        obj = bpy.data.objects.new(name, me)
        self.sc.collection.objects.link(obj)
        return obj

    def _primitive(self, k, rng, wall_y, rgb):
        import bmesh
        from mathutils import Vector
        bpy = self.bpy
        bm = bmesh.new()
        kind = rng.choice(("box", "box", "panel", "cylinder", "sphere", "cone"))
        if kind in ("box", "panel"):
            bmesh.ops.create_cube(bm, size=1.0)
            if kind == "panel":
                sx, sy, sz = rng.uniform(0.3, 1.2), 0.02, rng.uniform(0.3, 1.2)
            else:
                sx, sy, sz = rng.uniform(0.1, 0.8), rng.uniform(0.1, 0.6), rng.uniform(0.1, 0.9)
        elif kind == "cylinder":
            bmesh.ops.create_cone(bm, cap_ends=True, segments=24, radius1=0.5, radius2=0.5, depth=1.0)
            sx = sy = rng.uniform(0.05, 0.4)
            sz = rng.uniform(0.1, 1.0)
        elif kind == "cone":
            bmesh.ops.create_cone(bm, cap_ends=True, segments=24, radius1=0.5, radius2=0.05, depth=1.0)
            sx = sy = rng.uniform(0.1, 0.4)
            sz = rng.uniform(0.15, 0.6)
        else:
            bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=0.5)
            sx = sy = sz = rng.uniform(0.08, 0.5)
        me = bpy.data.meshes.new(f"Corpus_Clutter{k}")
        bm.to_mesh(me)
        bm.free()
        me.polygons.foreach_set("use_smooth", [kind in ("sphere", "cylinder", "cone")] * len(me.polygons))
        me.materials.append(self._material(f"Corpus_Clutter{k}Mat", rgb))
        obj = bpy.data.objects.new(f"Corpus_Clutter{k}", me)
        self.sc.collection.objects.link(obj)
        # behind the body (which is at most 0.12 m deep) and in front of the wall; never between the
        # camera and the signer
        y = rng.uniform(0.3, max(0.35, wall_y - 0.1))
        half = 0.6 + 0.45 * y
        obj.location = Vector((rng.uniform(-half, half), y, rng.uniform(0.5, 2.3)))
        obj.rotation_euler = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))
        # The whole object, not only its centre, stays behind the body: a metre-wide panel turned
        # towards the camera used to reach in front of the face (s11_Cracker_2). An object that
        # stays behind keeps its draw, so those renders are unchanged; one that reaches forward moves
        # back, and where the wall is too near for that it shrinks until it sits half in the wall
        # (pushed behind the wall it would vanish).
        turn = obj.rotation_euler.to_matrix()
        reach = -min((turn @ Vector((v.co.x * sx, v.co.y * sy, v.co.z * sz))).y for v in me.vertices)
        if y - reach < BODY_CLEARANCE_M:          # y >= 0.3, so reach > 0.15 here
            fit = min(1.0, (wall_y - 0.05 - BODY_CLEARANCE_M) / reach)
            sx, sy, sz = sx * fit, sy * fit, sz * fit
            obj.location.y = BODY_CLEARANCE_M + reach * fit
            self.clutter_refitted += 1
        obj.scale = (sx, sy, sz)

    def _lighting(self):
        rng, sc = self.rng, self.sc
        sc.render.engine = "BLENDER_WORKBENCH"
        sh = sc.display.shading
        sh.color_type = "TEXTURE"
        sc.display.render_aa = "OFF"
        sh.show_cavity = False
        sh.show_object_outline = False
        sh.show_backface_culling = False
        if rng.random() < 0.1:
            sh.light = "FLAT"
            studio = None
        else:
            sh.light = "STUDIO"
            # (rim.sl is left out: it lights from behind and leaves a dark face nearly black)
            studio = rng.choice(("Default", "basic.sl", "outdoor.sl", "paint.sl", "studio.sl"))
            sh.studio_light = studio
            sh.use_world_space_lighting = True
            sh.studiolight_rotate_z = math.radians(rng.uniform(-30, 30))   # beyond, dark faces go half black
            # Workbench's specular highlights wash dark skin out to grey; the photograph has its own
            sh.show_specular_highlight = False
        shadows = rng.random() < 0.35
        sh.show_shadows = shadows
        if shadows:
            sh.shadow_intensity = rng.uniform(0.15, 0.5)
            az, el = rng.uniform(-1.2, 1.2), rng.uniform(0.3, 1.1)
            sc.display.light_direction = (math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el) * 0.5 + 0.5,
                                          math.sin(el))
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        if sc.world is None:
            sc.world = self.bpy.data.worlds.new("Corpus World")
        sc.world.color = (0.05, 0.05, 0.05)
        self.params["lighting"] = {"light": sh.light, "studio": studio,
                                   "rotate_deg": round(math.degrees(sh.studiolight_rotate_z), 1) if studio else 0.0,
                                   "shadows": shadows}

    def camera(self, width, height):
        """A webcam framing: the face 1.25-1.9 face widths below the top edge, 5.4-7.8 face widths of
        visible height (at least 4.2 below the face centre), 1-2.4 m away, a little off-centre, tilted
        and rolled."""
        from mathutils import Vector
        rng, sc = self.rng, self.sc
        cam = self.av["camera"]
        fw = self.cam_fw
        if self.args.look == "real":
            look_rng = random.Random(f"look-camera|{self.args.subject}|{self.args.sign}|{self.args.seed}")
            top = look_rng.uniform(1.2, 2.0)
            vis_h = top + look_rng.uniform(2.5, 3.5) * HAAR_PER_FACE
        elif height >= 400:
            top = rng.uniform(1.25, 1.9)
            vis_h = rng.uniform(max(5.4, top + 4.2), 7.8)
        else:
            # small frames are framed tighter, so that the face stays over ~40 pixels wide (the
            # Viola-Jones cascade's 20-pixel window finds faces of 35 pixels and less only unreliably)
            top = rng.uniform(1.2, 1.45)
            vis_h = rng.uniform(max(5.4, top + 4.15), 5.9)
        dist = rng.uniform(1.0, 2.4)
        off_x = rng.uniform(-0.5, 0.5) * (1.0 if height >= 400 else 0.4)   # face off the centre line (face widths)
        elev = rng.uniform(-0.12, 0.2)                 # camera height relative to the face (m)
        lateral = rng.uniform(-0.15, 0.15)             # camera position off the midline (m)
        roll = math.radians(rng.gauss(0.0, 1.5))
        face = Vector((0.0, self.face_y, self.cam_face_z))
        pos = face + Vector((lateral, -dist, elev))
        aim = face + Vector((-off_x * fw, 0.0, -(0.5 * vis_h - top) * fw))
        d = aim - pos
        rot = d.to_track_quat("-Z", "Y").to_euler()
        cam.location = pos
        cam.rotation_euler = rot
        cam.rotation_mode = "XYZ"
        # roll about the viewing axis
        q = cam.rotation_euler.to_quaternion()
        from mathutils import Quaternion
        cam.rotation_euler = (q @ Quaternion((0.0, 0.0, 1.0), roll)).to_euler()
        cd = cam.data
        cd.sensor_fit = "VERTICAL"
        cd.sensor_height = 24.0
        cd.lens = cd.sensor_height * d.length / (vis_h * fw)
        cd.shift_x = cd.shift_y = 0.0
        cd.clip_start = 0.05
        cd.clip_end = 50.0
        sc.camera = cam
        sc.render.resolution_x, sc.render.resolution_y = width, height
        sc.render.resolution_percentage = 100
        sc.render.pixel_aspect_x = sc.render.pixel_aspect_y = 1.0
        self.params["camera"] = {"distance": round(dist, 3), "visible_height_faces": round(vis_h, 3),
                                 "face_below_top_faces": round(top, 3), "face_offset_faces": round(off_x, 3),
                                 "elevation": round(elev, 3), "lateral": round(lateral, 3),
                                 "roll_deg": round(math.degrees(roll), 2), "lens_mm": round(cd.lens, 2)}


# ---------------------------------------------------------------------------------------------
# animation

LINEAR = "LINEAR"


def build_scene(args, workdir):
    """The avatar dressed and scaled for args' subject, and the world around it (no camera yet)."""
    scene = Scene(args)
    scene.dress(workdir)
    scene.apply_scale()
    scene.enlarge_head()
    scene.environment(workdir)
    return scene


def _fcurves(action, data_path, n, group):
    return [action.fcurves.new(data_path, index=i, action_group=group) for i in range(n)]


def _key(fcs, times, values):
    """Bulk keys: times (frames) and values [(v0, v1, ...)] on fcurves fcs, linear in between."""
    for i, fc in enumerate(fcs):
        fc.keyframe_points.add(len(times))
        co = []
        for t, v in zip(times, values):
            co.extend((t, v[i]))
        fc.keyframe_points.foreach_set("co", co)
        for kp in fc.keyframe_points:
            kp.interpolation = LINEAR
        fc.update()


class _Wobble:
    def __init__(self, rng, amp_deg, fmin=0.1, fmax=0.9):
        self.terms = [(rng.uniform(fmin, fmax), rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 1.0)) for _ in range(3)]
        total = sum(a for _, _, a in self.terms)
        self.k = math.radians(amp_deg) / total

    def at(self, t):
        return self.k * sum(a * math.sin(2 * math.pi * f * t + ph) for f, ph, a in self.terms)


def animate(scene, perf, times, fps):
    """Key the wrist targets (world space) and the head and spine at every render time (frames)."""
    bpy = scene.bpy
    rng = random.Random(f"head|{scene.args.subject}|{scene.args.sign}|{scene.args.seed}")
    fw, fz = scene.fw, scene.face_z

    def world(p):
        return (p[0] * fw, p[1] * fw, fz + p[2] * fw)

    rights, lefts = [], []
    for t in times:
        r, l = perf.at(t / fps)
        rights.append(world(r))
        lefts.append(world(l))
    for obj, vals in ((scene.av["ik_right"], rights), (scene.av["ik_left"], lefts)):
        obj.animation_data_create()
        act = bpy.data.actions.new(obj.name + "Action")
        obj.animation_data.action = act
        _key(_fcurves(act, "location", 3, "location"), times, vals)
    # head motion and body sway on the armature's bones
    head_amp = scene.subject["style"].get("head", 1.0) * rng.uniform(0.3, 1.2)
    head_scale = scene.args.head_motion
    if head_scale is None:
        head_scale = 0.3 if scene.args.look == "real" else 1.0   # real signers keep the head nearly still
    head_amp *= head_scale
    yaw, pitch, tilt = _Wobble(rng, 6.0 * head_amp), _Wobble(rng, 4.0 * head_amp), _Wobble(rng, 3.0 * head_amp)
    sway_x, sway_z = _Wobble(rng, 1.5, 0.05, 0.4), _Wobble(rng, 2.0, 0.05, 0.4)
    arm = scene.arm
    arm.animation_data_create()
    act = bpy.data.actions.new("Corpus_BodyAction")
    arm.animation_data.action = act
    for name in ("head", "spine"):
        arm.pose.bones[name].rotation_mode = "XYZ"
    secs = [t / fps for t in times]
    _key(_fcurves(act, 'pose.bones["head"].rotation_euler', 3, "head"), times,
         [(pitch.at(u), yaw.at(u), tilt.at(u)) for u in secs])
    _key(_fcurves(act, 'pose.bones["spine"].rotation_euler', 3, "spine"), times,
         [(sway_x.at(u), sway_z.at(u) * 0.5, sway_z.at(u)) for u in secs])
    scene.params["head_motion_deg"] = round(6.0 * head_amp, 2)


# ---------------------------------------------------------------------------------------------
# post-processing (the camera's part): colour grade, defocus, noise

def _srgb_to_lin_u8(v):
    return srgb_to_linear(max(0.0, min(255.0, v)))


class Post:
    """The camera's part: auto exposure (metered on a first render, applied as Blender's exposure, so in
    linear light before quantisation), then per frame a tone curve, white balance, defocus, vignette,
    and sensor noise that grows with the exposure gain. The H.264 quality (CRF) is chosen here too."""

    def __init__(self, rng, width, height):
        import numpy as np
        self.np = np
        self.exposure_error = math.exp(rng.uniform(math.log(0.8), math.log(1.25)))
        self.target = rng.uniform(95.0, 135.0)
        self.face_floor = rng.uniform(90.0, 115.0)
        self.face_ceiling = rng.uniform(170.0, 210.0)
        self.ae_gain = 1.0
        self.face_mean = None
        self.frame_mean = None
        self.gamma = rng.uniform(0.85, 1.15)
        self.wb = [math.exp(rng.gauss(0, 0.05)) for _ in range(3)]
        self.noise = math.exp(rng.uniform(math.log(0.6), math.log(4.0)))
        self.chroma = rng.uniform(0.0, 1.5)
        self.defocus = rng.uniform(0.5, 1.1) * min(1.0, height / 480.0) if rng.random() < 0.25 else 0.0
        self.vignette = rng.uniform(0.0, 0.35) if rng.random() < 0.5 else 0.0
        self.crf = rng.randint(17, 30)
        self.noise_seed = rng.randrange(1 << 30)
        y, x = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((x - width / 2) / (width / 2)) ** 2 + ((y - height / 2) / (height / 2)) ** 2
        self.vmap = (1.0 - self.vignette * 0.5 * r2)[..., None]
        self._gain_map = None
        self.lut = np.clip(255.0 * (np.arange(256, dtype=np.float32) / 255.0) ** self.gamma, 0, 255)
        self.noise_gain = 1.0

    def meter(self, bgr, face_box):
        """Auto exposure, as a webcam does it, from a render at exposure 0: the linear gain that puts the
        centre-weighted mean brightness on a target (95-135 of 255), then face-priority: raised where
        the face would still be darker than a floor (90-115; dark skin in a bright scene or dim light,
        and the background may then clip) and lowered where it would be brighter than a ceiling
        (170-210; light skin before a dark background). Returns Blender's exposure (stops)."""
        np = self.np
        h, w = bgr.shape[:2]
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        wt = np.exp(-0.5 * (((x - 0.5 * w) / (0.3 * w)) ** 2 + ((y - 0.45 * h) / (0.3 * h)) ** 2))
        grey = bgr.astype(np.float32).mean(axis=2)
        self.frame_mean = float((grey * wt).sum() / wt.sum())
        gain = _srgb_to_lin_u8(self.target) / max(1e-4, _srgb_to_lin_u8(self.frame_mean))
        fx, fy, fw, fh = face_box
        x0, x1 = int(max(0, fx + 0.2 * fw)), int(min(w, fx + 0.8 * fw))
        y0, y1 = int(max(0, fy + 0.2 * fh)), int(min(h, fy + 0.8 * fh))
        if x1 > x0 and y1 > y0:
            self.face_mean = float(grey[y0:y1, x0:x1].mean())
            face_lin = max(1e-4, _srgb_to_lin_u8(self.face_mean))
            gain = max(gain, _srgb_to_lin_u8(self.face_floor) / face_lin / self.exposure_error)
            gain = min(gain, _srgb_to_lin_u8(self.face_ceiling) / face_lin / self.exposure_error)
        self.ae_gain = min(16.0, max(0.3, gain))
        total = self.ae_gain * self.exposure_error
        self.noise_gain = min(2.0, max(0.8, total ** 0.5))   # more gain, more visible sensor noise
        return math.log2(total)

    def params(self):
        return {"auto_exposure_gain": round(self.ae_gain, 3), "exposure_error": round(self.exposure_error, 3),
                "exposure_stops": round(math.log2(self.ae_gain * self.exposure_error), 3),
                "metered_mean": round(self.frame_mean, 1) if self.frame_mean is not None else None,
                "metered_face_mean": round(self.face_mean, 1) if self.face_mean is not None else None,
                "exposure_target": round(self.target, 1), "face_floor": round(self.face_floor, 1),
                "face_ceiling": round(self.face_ceiling, 1),
                "gamma": round(self.gamma, 3), "white_balance": [round(v, 3) for v in self.wb],
                "noise_sigma": round(self.noise * self.noise_gain, 2), "chroma_noise_sigma": round(self.chroma, 2),
                "defocus_sigma": round(self.defocus, 2), "vignette": round(self.vignette, 3), "crf": self.crf}

    def __call__(self, bgr):
        """bgr: HxWx3 render (uint8, or float32 0..255 when sub-frames were averaged) -> uint8 BGR."""
        np = self.np
        import cv2
        if self._gain_map is None:
            h, w = bgr.shape[:2]
            self._gain_map = np.ascontiguousarray((self.vmap * np.array(self.wb[::-1], np.float32))
                                                  .astype(np.float32))   # wb is RGB, the image BGR
            self._lut8 = np.clip(self.lut + 0.5, 0, 255).astype(np.uint8)
            self._noise = np.empty((h, w, 3), np.float32)
            self._luma = np.empty((h, w), np.float32)
            cv2.setRNGSeed(self.noise_seed)
        img = bgr if bgr.dtype == np.uint8 else np.clip(bgr + 0.5, 0, 255).astype(np.uint8)
        if self.defocus > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.defocus)
        img = cv2.LUT(img, self._lut8).astype(np.float32)
        img *= self._gain_map
        cv2.randn(self._luma, 0.0, self.noise * self.noise_gain)
        img += self._luma[..., None]
        if self.chroma > 0:
            cv2.randn(self._noise, (0.0, 0.0, 0.0), (self.chroma, self.chroma, self.chroma))
            img += self._noise
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------------------

def _project(scene_bpy, cam, co, width, height):
    from bpy_extras.object_utils import world_to_camera_view
    v = world_to_camera_view(scene_bpy, cam, co)
    return v.x * width, (1.0 - v.y) * height


def labels_now(scene, width, height):
    """Wrists (forearm tails) and the face box of the current frame, in pixels."""
    bpy = scene.bpy
    from mathutils import Vector
    dg = bpy.context.evaluated_depsgraph_get()
    arm = scene.arm.evaluated_get(dg)
    cam = scene.sc.camera
    out = []
    for side in ("R", "L"):
        pb = arm.pose.bones["forearm." + side]
        out.extend(_project(scene.sc, cam, arm.matrix_world @ pb.tail, width, height))
    face = scene.face.evaluated_get(dg)
    pts = [_project(scene.sc, cam, face.matrix_world @ Vector(p), width, height) for p in scene.face_box_local]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    out.extend((min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)))
    return out


def _restore_stdout(redirect):
    real_stdout, self_out = redirect
    sys.stdout.flush()
    os.dup2(real_stdout, 1)
    os.close(real_stdout)
    if self_out is not sys.stderr:
        self_out.close()


def main(argv):
    args = parse_args(argv)
    import bpy
    import signs
    import subjects
    t_start = time.time()
    out_dir = os.path.abspath(args.out)
    os.makedirs(out_dir, exist_ok=True)
    stem = f"{args.subject}_{args.sign}_{args.seed}"
    final = {ext: os.path.join(out_dir, stem + ext) for ext in (".mp4", ".csv", ".json")}
    tmp = {ext: os.path.join(out_dir, f".{stem}{ext}.{os.getpid()}.tmp{ext}") for ext in final}
    if shutil.which("ffmpeg") is None:
        raise Failure("ffmpeg is not installed (apt install ffmpeg)")
    workdir = tempfile.mkdtemp(prefix=f"render_sign_{stem}_")
    enc = None
    redirect = None
    try:
        subj = subjects.get(args.subject)
        scene = build_scene(args, workdir)
        scene.camera(args.width, args.height)

        perf_rng = random.Random(f"perf|{args.subject}|{args.sign}|{args.seed}")
        perf = signs.perform(args.sign, perf_rng, subj["style"], args.look)
        frames = args.frames or signs.natural_frames(perf, args.fps, perf_rng)
        perf.fit(frames / args.fps, perf_rng)

        blur_rng = random.Random(f"blur|{args.subject}|{args.sign}|{args.seed}")
        blur_on = args.blur == "on" or (args.blur == "auto" and blur_rng.random() < 0.45)
        if blur_on:
            k = blur_rng.choice((2, 3))
            shutter = blur_rng.uniform(0.25, 0.6)
            offsets = [shutter * (m / (k - 1) - 0.5) for m in range(k)]
        else:
            k, shutter, offsets = 1, 0.0, [0.0]
        kept = list(range(0, frames, args.keep_every))
        render_times = sorted({round(i + o, 6) for i in kept for o in offsets} | set(kept))
        animate(scene, perf, render_times, args.fps)

        sc = scene.sc
        sc.render.fps = args.fps
        sc.render.fps_base = 1.0
        sc.frame_start, sc.frame_end = 0, frames - 1
        img = sc.render.image_settings
        img.file_format = "PNG"
        img.color_mode = "RGB"
        img.color_depth = "8"
        img.compression = 0
        png = os.path.join(workdir, "frame.png")
        sc.render.filepath = png
        sc.render.use_file_extension = False

        post = Post(random.Random(f"post|{args.subject}|{args.sign}|{args.seed}"), args.width, args.height)
        scene.params.update({"motion_blur": {"samples": k, "shutter": round(shutter, 3)}, "post": post.params(),
                             "performance": perf.params, "time_scale": round(perf.time_scale, 3),
                             "lead_s": round(perf.lead, 3)})
        if args.save_blend:
            bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out_dir, stem + ".blend"), copy=True)

        import numpy as np
        import cv2
        enc = subprocess.Popen(
            ["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "bgr24",
             "-s", f"{args.width}x{args.height}", "-r", f"{args.fps}/{args.keep_every}", "-i", "-", "-an", "-c:v", "libx264",
             "-preset", "veryfast", "-crf", str(post.crf), "-pix_fmt", "yuv420p", "-movflags", "+faststart",
             "-f", "mp4", tmp[".mp4"]], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        rows = []
        t_render = 0.0
        renders = 0
        # Blender prints two lines per render on stdout; keep them out of the way (progress goes to the
        # real stdout)
        sys.stdout.flush()
        real_stdout = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
        try:
            self_out = os.fdopen(os.dup(real_stdout), "w")
        except OSError:
            self_out = sys.stderr
        redirect = (real_stdout, self_out)
        # metering render (auto exposure) of the first frame
        sc.frame_set(0, subframe=0.0)
        sc.view_settings.exposure = 0.0
        bpy.ops.render.render(write_still=True)
        metered = cv2.imread(png, cv2.IMREAD_COLOR)
        if metered is None:
            raise Failure("the metering render failed")
        sc.view_settings.exposure = post.meter(metered, labels_now(scene, args.width, args.height)[4:8])
        for n, i in enumerate(kept):
            acc = None
            for o in offsets:
                t = i + o
                f = math.floor(t)
                sc.frame_set(f, subframe=t - f)
                if abs(o) < 1e-9:
                    rows.append(labels_now(scene, args.width, args.height))
                t0 = time.time()
                bpy.ops.render.render(write_still=True)
                t_render += time.time() - t0
                renders += 1
                im = cv2.imread(png, cv2.IMREAD_COLOR)
                if im is None or im.shape[:2] != (args.height, args.width):
                    raise Failure(f"the render of frame {i} is missing or has the wrong size")
                if len(offsets) == 1:
                    acc = im
                else:
                    acc = im.astype(np.float32) if acc is None else acc + im
            if len(rows) <= n:
                sc.frame_set(i, subframe=0.0)
                rows.append(labels_now(scene, args.width, args.height))
            frame = post(acc if len(offsets) == 1 else acc / len(offsets))
            if n in args.save_png:
                cv2.imwrite(os.path.join(out_dir, f"{stem}_f{n:03d}.png"), frame)
            try:
                enc.stdin.write(frame.tobytes())
            except BrokenPipeError:
                raise Failure("ffmpeg stopped: " + enc.stderr.read().decode(errors="replace").strip()[-300:]) from None
            if not args.quiet and (n % 20 == 0 or n == len(kept) - 1):
                print(f"{PROG}: {stem}: frame {n + 1}/{len(kept)} ({t_render / renders:.3f} s per render)",
                      file=self_out, flush=True)
        _restore_stdout(redirect)
        redirect = None
        enc.stdin.close()
        err = enc.stderr.read().decode(errors="replace")
        if enc.wait() != 0:
            raise Failure("ffmpeg failed: " + err.strip()[-300:])
        enc = None

        scene.params["post"] = post.params()
        with open(tmp[".csv"], "w") as fh:
            fh.write("frame,right_x,right_y,left_x,left_y,face_x,face_y,face_w,face_h\n")
            for i, r in enumerate(rows):
                fh.write(f"{i}," + ",".join(f"{v:.2f}" for v in r) + "\n")
        elapsed = time.time() - t_start
        meta = {
            "video": os.path.basename(final[".mp4"]), "labels": os.path.basename(final[".csv"]),
            "subject": args.subject, "split": subj["split"], "skin_tone": subj["tone"], "sign": args.sign,
            "description": signs.DESCRIPTIONS[args.sign], "seed": args.seed, "fps": round(args.fps / args.keep_every, 4),
            "source_fps": args.fps, "keep_every": args.keep_every,
            "width": args.width, "height": args.height, "size": f"{args.width}x{args.height}", "frames": len(kept),
            "label_columns": "frame,right_x,right_y,left_x,left_y,face_x,face_y,face_w,face_h",
            "label_convention": "pixels, origin top-left, y down; right = signer's right (IK_wrist.R), seen on "
                                "the image's left; wrist = forearm tail; face box = projected outline of the "
                                "photograph's Viola-Jones box",
            "params": scene.params, "renders": renders, "render_seconds": round(t_render, 2),
            "seconds_per_render": round(t_render / max(1, renders), 4),
            "seconds_per_frame": round(elapsed / len(kept), 4), "seconds": round(elapsed, 2),
            "blender": bpy.app.version_string, "generator": "corpus/render_sign.py",
        }
        with open(tmp[".json"], "w") as fh:
            json.dump(meta, fh, indent=1)
            fh.write("\n")
        os.replace(tmp[".csv"], final[".csv"])
        os.replace(tmp[".json"], final[".json"])
        os.replace(tmp[".mp4"], final[".mp4"])
        print(f"{PROG}: wrote {final['.mp4']} ({len(kept)} frames, {args.width}x{args.height} at "
              f"{args.fps / args.keep_every:g} fps, "
              f"{renders} renders, {t_render / max(1, renders):.3f} s per render, {elapsed:.1f} s)", flush=True)
    finally:
        if redirect is not None:
            _restore_stdout(redirect)
        if enc is not None:
            try:
                enc.kill()
                enc.wait()
            except OSError:
                pass
        for p in tmp.values():
            if os.path.exists(p):
                os.remove(p)
        shutil.rmtree(workdir, ignore_errors=True)


def _entry():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    try:
        main(argv)
    except Failure as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        sys.stderr.flush()
        sys.exit(1)
    except Exception as exc:  # one line, not a traceback
        sys.stderr.write(f"{PROG}: error: {type(exc).__name__}: {exc}\n")
        sys.stderr.flush()
        sys.exit(1)
    sys.exit(0)


if __name__ == "__main__":
    _entry()
