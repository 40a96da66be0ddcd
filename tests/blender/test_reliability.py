"""Reliability of the add-on: each case gets a clear message and a defined result.

  blender -b --factory-startup --python-exit-code 1 -P this.py -- scene VIDEO TMPDIR
      in one Blender run: no target rig / a target not in the scene, targets deleted while the
      (modal) analysis runs, cancelling it, relative paths in an unsaved file, re-runs, undo, the
      CUDA backend where there is no CUDA device, the saved `running` flag. Prints RELIABILITY OK.
  blender -b --factory-startup FILE.blend --python-exit-code 1 -P this.py -- playback FILE.csv
      a .blend written by headless.py, opened without the add-on and with auto-run off: no Python
      drivers or registered text blocks, and the wrist targets (and the IK wrists) play the keyed
      cells of the CSV. Prints PLAYBACK OK.

The modal operator cannot run here (background Blender has no event loop: bpy.ops INVOKE_DEFAULT
runs execute()), so its parts are driven directly: Inputs, AnalysisJob (its worker thread) and
finish_job (what modal() does once the thread ends), with the same context.
"""
import os
import shutil
import sys
import threading

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import TOL, check  # noqa: E402

DATA_COLLECTIONS = ("objects", "actions", "meshes", "armatures", "cameras", "lights", "materials", "images",
                    "movieclips", "texts", "collections", "scenes", "node_groups", "worlds")


def data_counts():
    return {name: len(getattr(bpy.data, name)) for name in DATA_COLLECTIONS}


def full_state(addon, scene):
    """common.scene_state plus what else a run could leave behind: new data-blocks, animation data
    created on the targets, the running flag and the progress."""
    s = scene.sasl
    state = common.scene_state(addon, scene)
    state["data"] = data_counts()
    state["animation_data"] = tuple(o.animation_data is not None for o in (s.target_right, s.target_left) if o)
    state["running"] = (s.running, s.progress)
    return state


def expect_same(label, before, after):
    changed = common.diff_states(before, after)
    check(not changed, f"{label}: changed {changed}: " + "; ".join(f"{k}: {before[k]} -> {after[k]}" for k in changed))


class FakeOperator:
    """Collects what an operator would report (background Blender prints reports but bpy.ops only
    returns ERRORs, as RuntimeError)."""

    def __init__(self):
        self.reports = []

    def report(self, level, message):
        self.reports.append((sorted(level)[0], message))


def refused(label, want, **kwargs):
    """bpy.ops.sasl.animate must be cancelled with an ERROR report containing want; nothing changes."""
    before = full_state(ADDON, bpy.context.scene)
    try:
        ret, message = bpy.ops.sasl.animate(**kwargs), None
    except RuntimeError as e:
        ret, message = {'CANCELLED'}, str(e)
    check(ret == {'CANCELLED'} and message is not None, f"{label}: returned {ret} without an error report")
    check(message.startswith("Error: ") and "Traceback" not in message, f"{label}: not a clean report: {message!r}")
    check(want in message, f"{label}: report {message!r} does not say {want!r}")
    expect_same(label, before, full_state(ADDON, bpy.context.scene))
    print(f"case {label}: refused: {message.strip()}")
    return message


def paused_job(inputs, at=5):
    """An AnalysisJob whose worker waits at frame `at` until resumed: the main thread acts 'mid-run'."""
    reached, resume = threading.Event(), threading.Event()

    def hold(done, total):
        if done >= at and not reached.is_set():
            reached.set()
            check(resume.wait(120), "the test never resumed the job")
        return True

    job = JOB.AnalysisJob(inputs, on_progress=hold).start()
    check(reached.wait(120), "the job never reached the pause frame")
    check(job.running(), "the job is not running at the pause")
    return job, resume


def run_modal_job(label, during, want_ret, want_level, want_text):
    """What the modal operator does (invoke's checks, the worker thread, finish_job), with `during`
    run on the main thread while the worker is paused half way."""
    scene = bpy.context.scene
    inputs = OPS.Inputs(None, bpy.context)
    OPS._set_running(inputs.scene, True)  # as invoke() does
    check(OPS.progress_text(JOB.AnalysisJob(inputs)) == "Loading the model",
          "a job before its first frame does not say it is loading the model")
    job, resume = paused_job(inputs)
    total = job.total
    text = OPS.progress_text(job)
    check(text == f"{job.done}/{total} frames", f"{label}: progress text {text!r}")
    during(job)
    if job.cancelled:
        check(OPS.progress_text(job) == "Cancelling", f"{label}: no 'Cancelling' after Esc")
    resume.set()
    check(job.wait(300), f"{label}: the job did not end")
    OPS._set_running(inputs.scene, False)  # as _cleanup() does
    ret, level, message = OPS.finish_job(bpy.context, job)
    check(ret == want_ret and level == want_level, f"{label}: {ret} {level} {message!r}")
    check(want_text in message, f"{label}: message {message!r} does not say {want_text!r}")
    check(not scene.sasl.running, f"{label}: still marked running")
    print(f"case {label}: paused at frame 5 of {total}, then {ret} {level}: {message}")
    return message


def curves_at(obj):
    return {i: [tuple(k.co) for k in fc.keyframe_points] for i, fc in common.location_curves(ADDON, obj).items()}


def rotation_keys(obj):
    curves = KEYFRAMES.fcurve_collection(obj, create=False)
    return sorted((fc.array_index, tuple(tuple(k.co) for k in fc.keyframe_points))
                  for fc in (curves or []) if fc.data_path == "rotation_euler")


def scene_mode(video, tmp):
    global ADDON, OPS, JOB, KEYFRAMES
    ADDON = addon = common.load_source_addon()
    OPS = common.sub(addon, "operators")
    JOB = common.sub(addon, "core.job")
    KEYFRAMES = common.sub(addon, "core.keyframes")
    bridge = common.sub(addon, "bridge")
    scene = bpy.context.scene
    s = scene.sasl
    right, left = common.setup_targets(addon, scene)
    s.video = video
    processed_frames = None

    # --- No target rig, and a target that is not in the scene -------------------------------------
    s.target_right = None
    refused("no target rig (right wrist target not set)", "no target rig")
    s.target_right = right
    home = list(left.users_collection)
    bpy.ops.object.select_all(action='DESELECT')
    left.select_set(True)
    bpy.context.view_layer.objects.active = left
    check(bpy.ops.object.delete() == {'FINISHED'}, "could not delete the left target")
    check(s.target_left is not None and s.target_left.name == "IK_wrist.L" and not s.target_left.users_scene,
          "expected the deleted target to live on outside the scene (the pointer holds it)")
    refused("target deleted in the viewport before the run", "not in the scene")
    for c in home:
        c.objects.link(left)

    # --- Cancelling half way, through the modal operator's path (Esc) ------------------------------
    before = full_state(addon, scene)
    run_modal_job("cancel half way (Esc, modal path), no keys yet", lambda job: job.cancel(),
                  {'CANCELLED'}, 'WARNING', "cancelled: the scene is unchanged")
    expect_same("cancel half way (modal)", before, full_state(addon, scene))
    check(right.animation_data is None and left.animation_data is None, "cancel created animation data")
    before = full_state(addon, scene)
    # Esc after the job's last progress check (it was loading the model, or classifying the last
    # frames): the finished result is dropped, nothing is keyed.
    late = JOB.AnalysisJob(OPS.Inputs(None, bpy.context)).start()
    check(late.wait(300) and late.result is not None and late.error is None, "the late-cancel job did not finish")
    late.cancel()
    ret, level, message = OPS.finish_job(bpy.context, late)
    check(ret == {'CANCELLED'} and level == 'WARNING' and message == OPS.CANCELLED_MESSAGE,
          f"Esc after the last frame: {ret} {level} {message!r}")
    expect_same("cancel after the last frame (modal)", before, full_state(addon, scene))
    check(bpy.ops.sasl.animate(cancel_after=5) == {'CANCELLED'}, "exec cancel did not cancel")
    expect_same("cancel half way (exec), every data-block counted", before, full_state(addon, scene))
    print("case cancel half way: scene unchanged, data-blocks "
          + ", ".join(f"{k} {v}" for k, v in before["data"].items() if v))

    # --- Re-run: the keys are replaced, nothing is duplicated --------------------------------------
    for obj in (right, left):  # hand-made keys: location far beyond the clip, and a rotation
        obj.location = (0.3, -0.3, 1.0)
        obj.keyframe_insert("location", frame=500)
        obj.rotation_euler = (0.1, 0.2, 0.3)
        obj.keyframe_insert("rotation_euler", frame=3)
    rot_before = {o.name: rotation_keys(o) for o in (right, left)}
    check(bpy.ops.sasl.animate() == {'FINISHED'}, "first run failed")
    processed_frames = s.result.processed
    first = {o.name: curves_at(o) for o in (right, left)}
    first_state = full_state(addon, scene)
    for name, curves in first.items():
        check(sorted(curves) == [0, 1, 2], f"{name}: location curves {sorted(curves)}")
        check(all(len(keys) == processed_frames for keys in curves.values()),
              f"{name}: {[len(k) for k in curves.values()]} keys, {processed_frames} processed frames")
        check(all(k[0] <= s.result.frames for keys in curves.values() for k in keys), f"{name}: the frame-500 key is left")
    check({o.name: rotation_keys(o) for o in (right, left)} == rot_before, "the run touched the rotation keys")
    check(bpy.ops.sasl.animate() == {'FINISHED'}, "second run failed")
    again = full_state(addon, scene)
    first_state["result"], again["result"] = first_state["result"][:4], again["result"][:4]  # not the speed
    check({o.name: curves_at(o) for o in (right, left)} == first, "the re-run's keys differ from the first run's")
    expect_same("re-run (keys, actions, clips, camera backgrounds, data-blocks)", first_state, again)
    print(f"case re-run: {processed_frames} keys per location curve both times, rotation keys kept, data-blocks "
          f"unchanged ({again['data']['actions']} actions, {again['data']['movieclips']} clip, "
          f"{again['camera_backgrounds']} camera background)")

    # --- Undo: one step restores the animation before the run -------------------------------------
    def restate():
        sc = bpy.context.scene
        return full_state(addon, sc), {n: curves_at(bpy.data.objects[n]) for n in ("IK_wrist.R", "IK_wrist.L")}

    bpy.ops.sasl.clear_animation()
    for obj in (right, left):
        obj.animation_data_clear()
    scene.frame_start, scene.frame_end, scene.render.fps = 3, 99, 24
    bpy.ops.ed.undo_push(message="before the run")  # the user's last action, as the UI pushes one
    before = restate()
    check(bpy.ops.sasl.animate('EXEC_DEFAULT', True) == {'FINISHED'}, "animate with undo failed")  # undo=True: as the UI
    after = restate()
    check(after[1]["IK_wrist.R"] and after != before, "the run changed nothing")
    check(bpy.ops.ed.undo() == {'FINISHED'}, "undo failed")
    expect_same("undo after a run (one step)", before[0], restate()[0])
    check(restate()[1] == before[1], "undo left keys")
    check(bpy.ops.ed.redo() == {'FINISHED'}, "redo failed")
    expect_same("redo", after[0], restate()[0])
    check(restate()[1] == after[1], "redo did not bring the keys back")
    # A re-run undone: back to the first run's keys. A refused run pushes no step.
    sc = bpy.context.scene
    sc.sasl.interpolation = 'LINEAR'
    bpy.ops.ed.undo_push(message="interpolation")
    mid = restate()
    check(bpy.ops.sasl.animate('EXEC_DEFAULT', True) == {'FINISHED'}, "second run with undo failed")
    check(bpy.ops.ed.undo() == {'FINISHED'}, "second undo failed")
    expect_same("undo of a re-run", mid[0], restate()[0])
    # A refused and a cancelled run push no step: one undo then goes past the last pushed step.
    sc = bpy.context.scene
    depth = sc.sasl.depth
    sc.sasl.model = os.path.join(tmp, "missing.saslmodel")
    sc.sasl.depth = depth + 0.05
    bpy.ops.ed.undo_push(message="model and depth")
    try:
        bpy.ops.sasl.animate('EXEC_DEFAULT', True)
        check(False, "a run with a missing model did not fail")
    except RuntimeError:
        pass
    sc.sasl.model = ""
    check(bpy.ops.sasl.animate('EXEC_DEFAULT', True, cancel_after=5) == {'CANCELLED'}, "cancel with undo")
    check(bpy.ops.ed.undo() == {'FINISHED'}, "third undo failed")
    sc = bpy.context.scene
    check(abs(sc.sasl.depth - depth) < 1e-9 and sc.sasl.model == "", "a refused or cancelled run pushed an undo step")
    print(f"case undo: ed.undo after a run restores the scene in one step ({len(after[1]['IK_wrist.R'][0])} keys "
          f"-> none), redo brings it back, undo of a re-run gives the first run's keys, a refused run pushes no step")

    # The undo reloaded the scene: fetch everything again.
    scene = bpy.context.scene
    s = scene.sasl
    right, left = s.target_right, s.target_left
    check(right is not None and left is not None, "targets lost by undo")

    # --- Targets deleted while the modal analysis runs --------------------------------------------
    def delete_in_viewport(job):
        bpy.ops.object.select_all(action='DESELECT')
        left.select_set(True)
        bpy.context.view_layer.objects.active = left
        check(bpy.ops.object.delete() == {'FINISHED'}, "delete failed")

    before = full_state(addon, scene)
    home = list(left.users_collection)
    run_modal_job("target deleted in the viewport mid-run", delete_in_viewport, {'CANCELLED'}, 'ERROR',
                  "nothing was keyed: the left wrist target 'IK_wrist.L' is not in the scene")
    expect_same("target deleted mid-run", before, full_state(addon, scene))
    for c in home:
        c.objects.link(left)

    other = bpy.data.scenes.new("Other")

    def switch_scene(job):
        bpy.context.window.scene = other

    run_modal_job("scene switched mid-run", switch_scene, {'CANCELLED'}, 'ERROR', "the current scene is 'Other'")
    bpy.context.window.scene = scene
    bpy.data.scenes.remove(other)
    expect_same("scene switched mid-run", before, full_state(addon, scene))

    def remove_data(job):
        bpy.data.objects.remove(bpy.data.objects["IK_wrist.L"], do_unlink=True)

    keys_right = curves_at(right)
    run_modal_job("target removed from the file mid-run", remove_data, {'CANCELLED'}, 'ERROR',
                  "nothing was keyed: no target rig")
    check(s.target_left is None and curves_at(right) == keys_right, "the right target changed")
    left = bpy.data.objects.new("IK_wrist.L", None)
    scene.collection.objects.link(left)
    s.target_left = left
    # And a run after all that works.
    run_modal_job("a full modal run afterwards", lambda job: None, {'FINISHED'}, 'INFO', f"{s.result.frames} frames")
    check(len(curves_at(left)[0]) == processed_frames, "the modal run did not key the new left target")

    # --- Unsaved file: '//' paths have no folder ----------------------------------------------------
    check(not bpy.data.filepath, "the open Blender file is saved already")
    listing = sorted(os.listdir(tmp))
    s.video = "//" + os.path.basename(video)
    refused("unsaved file, video relative to the .blend", "has not been saved yet")
    s.video, s.model = video, "//default.saslmodel"
    refused("unsaved file, model relative to the .blend", "has not been saved yet")
    s.model = ""
    check(bpy.ops.sasl.animate() == {'FINISHED'}, "run with absolute paths in the unsaved file failed")
    check(sorted(os.listdir(tmp)) == listing, "the add-on wrote files in the unsaved case")
    saved = os.path.join(tmp, "saved", "scene.blend")
    os.makedirs(os.path.dirname(saved))
    shutil.copy(video, os.path.join(tmp, "saved", "clip.mp4"))
    bpy.ops.wm.save_as_mainfile(filepath=saved)
    s = bpy.context.scene.sasl
    s.video = "//clip.mp4"
    check(bpy.ops.sasl.animate() == {'FINISHED'}, "run with a '//' video next to the saved .blend failed")
    check(s.result.video == "clip.mp4", f"result video {s.result.video}")
    check(sorted(os.listdir(os.path.dirname(saved))) == ["clip.mp4", "scene.blend"],
          f"files beside the .blend: {os.listdir(os.path.dirname(saved))}")
    print("case unsaved file: '//' paths refused with a message; absolute paths work and the add-on writes no "
          "file; once saved, '//clip.mp4' resolves beside the .blend")

    # --- CUDA chosen where there is no CUDA device ------------------------------------------------
    backends = bridge.available_backends()
    print(f"backends here: {backends}; CUDA devices: {bridge.cuda_device_names() or 'none'}")
    if "cuda" in backends:
        print("case CUDA without a device: SKIPPED (this machine has a CUDA device)")
    else:
        check(bridge.cuda_device_names() == [] and not bridge.native().has_cuda(), "CUDA reported without a device")
        print(f"CUDA here: {bridge.cuda_missing_reason()} (module built with CUDA: {bridge.native().cuda_built()})")
        offered = [b[0] for b in common.sub(addon, "properties")._backend_items(s, bpy.context)]
        check(offered == ["cpu"], f"backend choices offered: {offered}")
        # A file saved where CUDA worked: its value (1) has no item here and reads as ''.
        real = bridge._backends
        bridge._backends = ["cpu", "cuda"]
        s.backend = "cuda"
        bridge._backends = real
        check(s.backend == "", f"a stale CUDA choice reads {s.backend!r}")
        op = FakeOperator()
        check(common.sub(addon, "settings").resolve_backend(op, s) == "cpu", "the stale CUDA choice did not fall back to the CPU")
        check(len(op.reports) == 1 and op.reports[0][0] == 'WARNING' and "using CPU" in op.reports[0][1]
              and bridge.cuda_missing_reason() in op.reports[0][1], f"reports {op.reports}")
        print(f"case CUDA without a device: {op.reports[0][0]}: {op.reports[0][1]}")
        check(bpy.ops.sasl.animate() == {'FINISHED'}, "animate with the stale CUDA choice failed")
        check(s.result.processed == processed_frames, "the CPU fallback run keyed other frames")
        print("SASL-CUDA-FALLBACK-RUN-DONE")  # the Warning report printed just before is checked by pytest
        try:
            bridge.analyse(video, bridge.default_model_path(), {}, "", "cuda")
            check(False, "bridge.analyse ran on CUDA without a device")
        except bridge.NativeError as e:
            check("no CUDA device" in str(e) or "no CUDA support" in str(e), f"bridge.analyse(cuda): {e}")
            print(f"case bridge.analyse(backend='cuda') without a device: NativeError: {e}")

    # --- The running flag is not left set by a save or an undo ------------------------------------
    scene = bpy.context.scene
    OPS._set_running(scene.name, True)
    check(scene.sasl.running, "running not set")
    copy = os.path.join(tmp, "saved_while_running.blend")
    bpy.ops.wm.save_as_mainfile(filepath=copy, copy=True)
    bpy.ops.ed.undo_push(message="while running")
    OPS._set_running(scene.name, False)
    bpy.ops.ed.undo_push(message="done")
    check(bpy.ops.ed.undo() == {'FINISHED'}, "undo failed")
    check(not bpy.context.scene.sasl.running, "undo to a step pushed mid-run left the scene marked running")
    bpy.ops.wm.open_mainfile(filepath=copy)
    check(not bpy.context.scene.sasl.running, "a file saved mid-run opens marked running (no Animate button)")
    print("case running flag: not restored by undo nor by opening a file saved mid-run")
    print("RELIABILITY OK")


def playback_mode(csv_path):
    """The headless .blend, opened with --factory-startup (auto-run off), without the add-on."""
    import csv
    import importlib.util
    prefs = bpy.context.preferences.filepaths
    check(not prefs.use_scripts_auto_execute, "auto-run is on: the check would prove nothing")
    check(not bpy.app.autoexec_fail, f"Blender blocked auto-run Python in {bpy.data.filepath} "
          f"({bpy.app.autoexec_fail_message})")
    modules = [t.name for t in bpy.data.texts if t.use_module]
    check(not modules, f"registered text blocks (run on load): {modules}")
    drivers, scripted = 0, []
    for coll in (bpy.data.objects, bpy.data.armatures, bpy.data.meshes, bpy.data.shape_keys, bpy.data.materials,
                 bpy.data.scenes, bpy.data.worlds, bpy.data.cameras, bpy.data.lights, bpy.data.node_groups,
                 bpy.data.actions):
        for idb in coll:
            ad = getattr(idb, "animation_data", None)
            for fc in (ad.drivers if ad else []):
                drivers += 1
                d = fc.driver
                if d.type == 'SCRIPTED' and not d.is_simple_expression:
                    scripted.append(f"{idb.name}.{fc.data_path}: {d.expression}")
    check(not scripted, f"drivers with Python expressions: {scripted}")
    print(f"no auto-run Python: {len(bpy.data.texts)} text blocks, none registered; {drivers} drivers, "
          f"none with a Python expression")

    rows = list(csv.DictReader(open(csv_path)))
    keyed = [r for r in rows if r["processed"] in ("1", "true", "True")]
    check(len(keyed) >= 3, "too few processed frames in the csv")
    spec = importlib.util.spec_from_file_location("sasl_mapping", os.path.join(common.ROOT, "addon", "core", "mapping.py"))
    mapping = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mapping)
    arm = bpy.data.objects["SASL_Avatar"]
    frame = mapping.AvatarFrame(tuple(arm["sasl_face_centre"]),
                                float(arm["sasl_face_width"]) * mapping.AVATAR_GRID_FACE_PER_HEAD, 0.12,
                                float(arm["sasl_arm_reach"]),
                                {side: tuple(arm[f"sasl_shoulder_{side}"]) for side in ("R", "L")})
    scene = bpy.context.scene
    targets = {"R": bpy.data.objects["IK_wrist.R"], "L": bpy.data.objects["IK_wrist.L"]}
    pairs, picks = set(), []
    for row in keyed:  # the first frame of each new pair of cells (up to 5), and the last frame
        pair = (row["right_cell"], row["left_cell"])
        if pair not in pairs and len(picks) < 5:
            pairs.add(pair)
            picks.append(row)
    picks += [keyed[-1]] if keyed[-1] not in picks else []
    seen = set()
    for row in picks:
        f = int(row["frame"]) + 1
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        ev_arm = arm.evaluated_get(depsgraph)
        for side, obj in targets.items():
            want = mapping.cell_to_world(int(row["right_cell" if side == "R" else "left_cell"]), frame, side)
            got = tuple(obj.evaluated_get(depsgraph).matrix_world.translation)
            check(max(abs(a - b) for a, b in zip(got, want)) < TOL, f"{obj.name} at frame {f}: {got}, keyed {want}")
            wrist = ev_arm.matrix_world @ ev_arm.pose.bones[f"hand.{side}"].head
            err = (wrist - obj.matrix_world.translation).length
            check(err < 0.03, f"hand.{side} at frame {f} is {err * 100:.1f} cm from its target")
            seen.add((side, tuple(round(v, 4) for v in got)))
        print(f"  frame {f}: cells R {row['right_cell']} L {row['left_cell']}: targets on the keyed points, "
              f"IK wrists within 3 cm")
    check(len(seen) > 2, f"the targets do not move between the checked frames: {seen}")
    print(f"PLAYBACK OK: {len(picks)} frames checked without the add-on and with auto-run off")


if __name__ == "__main__":
    argv = common.args()
    if argv[0] == "scene":
        scene_mode(*argv[1:3])
    elif argv[0] == "playback":
        playback_mode(argv[1])
    else:
        raise AssertionError(f"unknown mode {argv[0]}")
