"""Runs inside `blender -b --factory-startup --python-exit-code 1 -P this.py -- ROOT` (ROOT: the
project root): builds the avatar of avatar/build_avatar.py and checks its names, measurements,
camera framing, skinning and that the wrist IK targets drive the hands naturally. Any failure raises
AssertionError, so Blender exits non-zero."""
import os
import sys
import time

import bpy
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
ROOT = os.path.abspath(argv[0] if argv else os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "avatar"))

objects_before = len(bpy.data.objects)
import build_avatar  # noqa: E402

assert len(bpy.data.objects) == objects_before, "importing build_avatar must not change the file"

TOLERANCE = 0.03   # metres: how close the wrist must come to a reachable target


def fmt(v):
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def evaluated_pose(arm):
    """World-space head/tail of every pose bone after evaluation."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = arm.evaluated_get(depsgraph)
    mw = ev.matrix_world
    return {pb.name: (mw @ pb.head, mw @ pb.tail, (mw.to_3x3() @ pb.matrix.to_3x3())) for pb in ev.pose.bones}


def main():
    scene = bpy.context.scene
    for obj in list(scene.objects):  # the factory cube, light and camera
        bpy.data.objects.remove(obj, do_unlink=True)

    t0 = time.time()
    r = build_avatar.build_avatar()
    build_s = time.time() - t0
    print(f"avatar built in {build_s:.2f} s")
    assert build_s < 10.0, f"building took {build_s:.1f} s (limit 10 s)"

    # --- names, types, collection -----------------------------------------------------------
    coll = bpy.data.collections.get("SASL Avatar")
    assert coll is not None and coll.name in scene.collection.children, "collection 'SASL Avatar' not in the scene"
    expect = {"SASL_Avatar": "ARMATURE", "SASL_Avatar_Body": "MESH", "SASL_Camera": "CAMERA",
              "IK_wrist.R": "EMPTY", "IK_wrist.L": "EMPTY", "pole_elbow.R": "EMPTY", "pole_elbow.L": "EMPTY"}
    for name, kind in expect.items():
        obj = bpy.data.objects.get(name)
        assert obj is not None, f"object {name} missing"
        assert obj.type == kind, f"{name} is {obj.type}, expected {kind}"
        assert obj.name in coll.objects, f"{name} not in the collection"
    lights = [o for o in coll.objects if o.type == "LIGHT"]
    assert 2 <= len(lights) <= 4, f"{len(lights)} lights"
    arm = bpy.data.objects["SASL_Avatar"]
    body = bpy.data.objects["SASL_Avatar_Body"]
    cam = bpy.data.objects["SASL_Camera"]
    ik = {"R": bpy.data.objects["IK_wrist.R"], "L": bpy.data.objects["IK_wrist.L"]}
    assert r["armature"] is arm and r["camera"] is cam, "build_avatar() returned the wrong armature/camera"
    assert r["ik_right"] is ik["R"] and r["ik_left"] is ik["L"], "build_avatar() returned the wrong wrist targets"
    for name in ("IK_wrist.R", "IK_wrist.L", "pole_elbow.R", "pole_elbow.L"):
        assert bpy.data.objects[name].parent is None, f"{name} must be unparented (world space)"

    bones = ["root", "hips", "spine", "chest", "neck", "head"] + [
        f"{b}.{s}" for s in "RL" for b in ("shoulder", "upper_arm", "forearm", "hand")]
    for b in bones:
        assert b in arm.data.bones, f"bone {b} missing"
    for s in "RL":
        assert arm.data.bones[f"hand.{s}"].parent.name == f"forearm.{s}"
        assert arm.data.bones[f"forearm.{s}"].parent.name == f"upper_arm.{s}"
        assert arm.data.bones[f"upper_arm.{s}"].parent.name == f"shoulder.{s}"
        cons = [c for c in arm.pose.bones[f"forearm.{s}"].constraints if c.type == "IK"]
        assert len(cons) == 1, f"forearm.{s} needs one IK constraint"
        c = cons[0]
        assert c.target is ik[s] and c.chain_count == 2, f"forearm.{s} IK: target {c.target}, chain {c.chain_count}"
        assert c.pole_target is bpy.data.objects[f"pole_elbow.{s}"], f"forearm.{s} IK pole"
        fore = arm.pose.bones[f"forearm.{s}"]
        assert fore.use_ik_limit_x and fore.lock_ik_y and fore.lock_ik_z, "the elbow must be a limited hinge"
    assert body.parent is arm
    mods = [m for m in body.modifiers if m.type == "ARMATURE"]
    assert mods and mods[0].object is arm, "body needs an Armature modifier on SASL_Avatar"
    assert any(m.type == "SUBSURF" for m in body.modifiers), "body should be subdivided (smooth)"
    deform = [b.name for b in arm.data.bones if b.use_deform]
    groups = {g.name for g in body.vertex_groups}
    assert set(deform) <= groups, f"vertex groups missing for {set(deform) - groups}"
    unweighted = sum(1 for v in body.data.vertices if sum(g.weight for g in v.groups) < 0.5)
    assert unweighted == 0, f"{unweighted} vertices are not skinned"
    assert len(body.data.polygons) > 1000, "the body mesh is suspiciously coarse"

    # --- measurements -----------------------------------------------------------------------
    for key in ("sasl_face_width", "sasl_face_centre", "sasl_shoulder_R", "sasl_shoulder_L", "sasl_arm_reach"):
        assert key in arm.keys(), f"armature property {key} missing"
    fw = float(arm["sasl_face_width"])
    fc = Vector(arm["sasl_face_centre"])
    sh = {"R": Vector(arm["sasl_shoulder_R"]), "L": Vector(arm["sasl_shoulder_L"])}
    reach = float(arm["sasl_arm_reach"])
    print(f"face width {fw:.4f}, face centre {fmt(fc)}, shoulders R {fmt(sh['R'])} L {fmt(sh['L'])}, reach {reach:.3f}")
    assert abs(fw - r["face_width"]) < 1e-6 and (fc - Vector(r["face_centre"])).length < 1e-6
    assert abs(reach - r["reach"]) < 1e-6
    assert 0.12 < fw < 0.20, f"face width {fw}"
    assert 1.45 < fc.z < 1.80 and abs(fc.x) < 1e-6 and fc.y < 0, f"face centre {fc}"
    assert sh["R"].x < -0.1 and sh["L"].x > 0.1, "the avatar's right shoulder must be at -X"
    assert abs(sh["R"].x + sh["L"].x) < 1e-6 and fc.z - 0.35 < sh["R"].z < fc.z - 0.1
    bone_reach = arm.data.bones["upper_arm.R"].length + arm.data.bones["forearm.R"].length
    assert abs(bone_reach - reach) < 1e-4, f"reach {reach} but bones give {bone_reach}"
    rest = evaluated_pose(arm)
    for s in "RL":
        assert (rest[f"upper_arm.{s}"][0] - sh[s]).length < 1e-4, f"sasl_shoulder_{s} is not the shoulder joint"

    # --- camera: 640x480, facing the avatar, face in the upper part of the frame --------------
    assert (scene.render.resolution_x, scene.render.resolution_y) == (640, 480)
    assert scene.camera is cam
    view_dir = cam.matrix_world.to_3x3() @ Vector((0, 0, -1))
    assert view_dir.y > 0.95, f"the camera must look along +Y at the avatar (looks along {fmt(view_dir)})"
    assert cam.location.y < -0.5
    p = world_to_camera_view(scene, cam, fc)
    face_px = (world_to_camera_view(scene, cam, fc + Vector((fw / 2, 0, 0))).x
               - world_to_camera_view(scene, cam, fc - Vector((fw / 2, 0, 0))).x) * 640
    print(f"face centre in the image at ({p.x * 640:.0f}, {(1 - p.y) * 480:.0f}) px, face {face_px:.0f} px wide")
    assert abs(p.x - 0.5) < 0.02 and 0.62 < p.y < 0.85, "the face must be centred in the upper part of the frame"
    assert 55 < face_px < 130, f"face {face_px:.0f} px wide"
    # the whole 14x12 grid around the face (cell side = half the face width) fits roughly in frame
    top = world_to_camera_view(scene, cam, fc + Vector((0, 0, 1.5 * fw)))
    assert top.y < 1.0, "no room above the head for raised hands"
    for s in "RL":  # hips/belly rest position in front of the avatar
        loc = ik[s].location
        assert loc.y < -0.1 and 0.9 < loc.z < sh[s].z - 0.2, f"IK_wrist.{s} rest {fmt(loc)}"

    # --- IK: the wrist follows its target naturally -------------------------------------------
    sx = {"R": -1.0, "L": 1.0}
    rest_loc = {s: ik[s].location.copy() for s in "RL"}

    def check_side(s, targets, other):
        other_hand_before = evaluated_pose(arm)[f"hand.{other}"][0]
        for label, target in targets:
            d = (target - sh[s]).length
            assert d < 0.97 * reach, f"test target {label} is out of reach ({d:.3f} m)"
            ik[s].location = target
            bpy.context.view_layer.update()
            pose = evaluated_pose(arm)
            wrist = pose[f"hand.{s}"][0]
            elbow = pose[f"forearm.{s}"][0]
            shoulder = pose[f"upper_arm.{s}"][0]
            err = (wrist - target).length
            line = wrist - shoulder
            t = (elbow - shoulder).dot(line) / line.length_squared
            foot = shoulder + line * t
            # bend sense: the forearm turns forwards about the upper arm's hinge axis (local X)
            hinge = pose[f"upper_arm.{s}"][2].col[0]
            bend = (elbow - shoulder).normalized().cross((wrist - elbow).normalized()).dot(hinge)
            print(f"  IK_wrist.{s} {label:22s} target {fmt(target)} wrist {fmt(wrist)} err {err * 100:.2f} cm, "
                  f"elbow {fmt(elbow)} ({(elbow.z - foot.z) * 100:+.1f} cm vs the shoulder-wrist line)")
            assert err < TOLERANCE, f"{s} wrist {err * 100:.1f} cm from target {label}"
            assert (pose[f"hand.{s}"][0] - pose[f"forearm.{s}"][1]).length < 1e-4, "the hand must follow the forearm"
            assert elbow.z <= foot.z + 0.01, f"{s} elbow points up for target {label}"
            assert bend > -1e-3, f"{s} elbow bends backwards for target {label}"
            assert elbow.x * sx[s] > -0.03, f"{s} elbow crosses the body's midline for target {label}"
            if label.startswith("chest"):
                assert elbow.z < foot.z - 0.02, f"{s} elbow should hang below the shoulder-wrist line at chest height"
            assert (pose[f"hand.{other}"][0] - other_hand_before).length < 1e-4, \
                f"moving IK_wrist.{s} moved hand.{other}"
            # the skinned mesh follows: some body vertex lies near the wrist
            ev = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
            me = ev.to_mesh()
            near = min((ev.matrix_world @ v.co - wrist).length for v in me.vertices)
            ev.to_mesh_clear()
            assert near < 0.04, f"the skinned mesh does not follow the {s} wrist (nearest vertex {near:.3f} m)"

    for s, other in (("R", "L"), ("L", "R")):
        x = sx[s]
        depth = fc.y - 0.2
        targets = [
            ("face centre", Vector((fc.x, depth, fc.z))),
            ("face + 1 face width", Vector((fc.x + x * fw, depth, fc.z))),
            ("face - 1 face width", Vector((fc.x - x * fw, depth, fc.z))),
            ("chest level", Vector((sh[s].x * 0.6, -0.35, sh[s].z - 0.12))),
            ("chest, across", Vector((-sh[s].x * 0.5, -0.30, sh[s].z - 0.1))),
            ("above the shoulder", Vector((sh[s].x * 1.2, -0.22, sh[s].z + 0.32))),
            ("out to the side", Vector((sh[s].x + x * 0.3, -0.25, sh[s].z - 0.05))),
            ("belly", Vector((x * 0.10, -0.25, 1.05))),
            ("grid top corner", Vector((fc.x + x * 2.0 * fw, -0.20, fc.z + 1.4 * fw))),
        ]
        check_side(s, targets, other)
        ik[s].location = rest_loc[s]

    # the right target drives the avatar's right hand, at -X
    ik["R"].location = (-0.30, -0.30, 1.40)
    ik["L"].location = (0.30, -0.30, 1.40)
    bpy.context.view_layer.update()
    pose = evaluated_pose(arm)
    assert pose["hand.R"][0].x < -0.2 and pose["hand.L"][0].x > 0.2, "IK_wrist.R must drive the right (-X) hand"

    # --- a second build refuses to clobber the first ------------------------------------------
    for kwargs in ({}, {"collection_name": "Another"}):
        try:
            build_avatar.build_avatar(**kwargs)
        except ValueError as e:
            print(f"second build refused: {e}")
        else:
            raise AssertionError(f"a second build_avatar({kwargs}) should raise ValueError")
    assert bpy.data.collections.get("Another") is None, "a refused build must not leave a collection"
    print("AVATAR OK")


main()
