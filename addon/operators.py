"""Operators: UI glue only. The work is in core/ and bridge.py; user-facing problems are reported
with self.report, never as a bare traceback."""
import os
import time

import bpy
from bpy.props import BoolProperty, IntProperty

from . import bridge
from .core import animate, confidence, live, signer
from .core.job import AnalysisJob, SignerJob, abandon, wait_abandoned
from .core.live import live_take
from .core.preview import run_preview, schedule_live_preview
from .settings import (decoder_values, live_source, param_values, resolve_backend, resolve_model, resolve_path,
                       set_param_values)

class Inputs:
    """Everything one analysis needs, checked up front so errors come before any work."""

    def __init__(self, operator, context):
        s = context.scene.sasl
        bridge.native()  # raises NativeError with install advice when missing
        self.video = resolve_path(s.video, "video")
        if not self.video:
            raise bridge.NativeError("no video chosen")
        if not os.path.isfile(self.video):
            raise bridge.NativeError(f"video '{self.video}' not found")
        self.model = resolve_model(context, s)
        bridge.load_model(self.model)
        animate.targets(s)
        self.scene = context.scene.name
        self.params = param_values(s.params)
        self.decoder = decoder_values(s.decoder)
        self.preset = s.preset
        self.backend = resolve_backend(operator, s)


def apply_analysis(context, inputs, result):
    """Keys the targets from a finished analysis: (return set, report level, message). A problem
    found now (a wrist target deleted while the analysis ran) changes nothing."""
    s = context.scene.sasl
    try:
        summary = animate.apply_result(context, s, result, inputs.video)
    except animate.AnimateError as e:
        return {'CANCELLED'}, 'ERROR', f"the analysis finished but nothing was keyed: {e}"
    message = (f"{summary.video}: {summary.frames} frames, {summary.processed} processed, {summary.faces} faces, "
               f"{summary.held} held, {summary.fps:.0f} frames/s")
    if summary.warnings:
        return {'FINISHED'}, 'WARNING', message + "; " + "; ".join(summary.warnings.splitlines())
    return {'FINISHED'}, 'INFO', message


CANCELLED_MESSAGE = "cancelled: the scene is unchanged"


def progress_text(job):
    """The progress bar's words: what the job is doing from its first moment on (short enough to fit
    beside the percentage at the default sidebar width)."""
    if job.cancelled:
        return "Cancelling"
    if job.total <= 0:
        return "Loading the model"  # the model loads (seconds) before the first frame
    return f"{job.done}/{job.total} frames"


def finish_job(context, job):
    """What the modal operator does once its job's thread has ended: (return set, level, message).
    Esc counts even where the work had already passed its last progress check (loading the model,
    classifying the last frames): a cancelled job keys nothing."""
    if job.cancelled or isinstance(job.error, bridge.Cancelled):
        return {'CANCELLED'}, 'WARNING', CANCELLED_MESSAGE
    if job.error is not None:
        return {'CANCELLED'}, 'ERROR', str(job.error)
    if context.scene.name != job.inputs.scene:
        return {'CANCELLED'}, 'ERROR', (f"the analysis finished but nothing was keyed: it was started in scene "
                                        f"'{job.inputs.scene}', the current scene is '{context.scene.name}'")
    return apply_analysis(context, job.inputs, job.result)


# Scenes whose analysis is running: the truth. Scene.sasl.running (which the panel reads) is saved
# with the file and restored by undo, so it is set again from this after loading and undoing.
_running = set()


def _set_running(scene_name, running):
    (_running.add if running else _running.discard)(scene_name)
    sync_running()


def sync_running(*_args):
    for sc in bpy.data.scenes:
        s = getattr(sc, "sasl", None)
        if s is None:
            continue
        want = sc.name in _running
        if s.running != want:
            s.running = want
        if not want and s.progress:
            s.progress = 0


@bpy.app.handlers.persistent
def _on_load_post(*_args):
    _running.clear()  # a file load ends modal operators (their cancel() runs)
    sync_running()


@bpy.app.handlers.persistent
def _on_undo_redo(*_args):
    sync_running()


def redraw_sidebars(context):
    """Only the sidebars, where the progress is drawn: the viewport does not change while a job runs,
    and redrawing it (software GL, a busy CPU) can hold up Blender's event loop for seconds, Esc and
    the timer included."""
    for area in context.screen.areas if context.screen else []:
        if area.type == 'VIEW_3D':
            for region in area.regions:
                if region.type == 'UI':
                    region.tag_redraw()


class JobModal:
    """The modal half shared by the operators whose work runs on a worker thread: a timer polls the
    job, Esc cancels it and ends the operator at once, the panel's progress follows it, and once it
    ends `finish(context, job)` (the operator's own) reports and returns. `window_progress` also
    drives the window manager's progress cursor."""
    window_progress = False
    _job = None
    _timer = None

    def start_job(self, context, job):
        self._job = job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        if self.window_progress:
            wm.progress_begin(0, 100)
        _set_running(job.inputs.scene, True)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC':
            # Ends at once: the worker stops at its next progress check (a model still loading
            # finishes loading first) and its result is dropped; nothing of it reaches the scene.
            self._job.cancel()
            abandon(self._job)
            self._cleanup(context)
            return self.finish(context, self._job)
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        scene = bpy.data.scenes.get(self._job.inputs.scene)
        if scene is not None:
            scene.sasl.progress_text = progress_text(self._job)
            if self._job.total > 0:
                scene.sasl.progress = 100.0 * self._job.fraction()
                if self.window_progress:
                    context.window_manager.progress_update(scene.sasl.progress)
        redraw_sidebars(context)
        if self._job.running():
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        return self.finish(context, self._job)

    def cancel(self, context):
        """Blender ends the operator (a file is loaded, the window closes): stop the work, keep nothing."""
        self._job.cancel()
        abandon(self._job)
        self._cleanup(context)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        if self.window_progress:
            wm.progress_end()
        _set_running(self._job.inputs.scene, False)
        scene = bpy.data.scenes.get(self._job.inputs.scene)
        if scene is not None:
            scene.sasl.progress, scene.sasl.progress_text = 0.0, ""
        redraw_sidebars(context)


class SASL_OT_animate(JobModal, bpy.types.Operator):
    """Analyse the video and key the wrist targets on every processed frame"""
    bl_idname = "sasl.animate"
    bl_label = "Analyse and animate"
    bl_options = {'REGISTER', 'UNDO'}

    # For tests in background mode, where there is no Esc key: cancel after this many frames.
    cancel_after: IntProperty(default=0, options={'HIDDEN', 'SKIP_SAVE'})
    window_progress = True

    def _report(self, outcome):
        ret, level, message = outcome
        self.report({level}, message)
        return ret

    def execute(self, context):
        try:
            inputs = Inputs(self, context)
            limit = self.cancel_after
            result = bridge.analyse(inputs.video, inputs.model, inputs.params, inputs.preset, inputs.backend,
                                    progress=(lambda done, total: done < limit) if limit else None,
                                    decoder=inputs.decoder)
        except (bridge.NativeError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        except bridge.Cancelled:
            self.report({'WARNING'}, CANCELLED_MESSAGE)
            return {'CANCELLED'}
        return self._report(apply_analysis(context, inputs, result))

    def invoke(self, context, event):
        if context.window is None:  # no window to drive a modal operator
            return self.execute(context)
        try:
            inputs = Inputs(self, context)
        except (bridge.NativeError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return self.start_job(context, AnalysisJob(inputs))

    def finish(self, context, job):
        return self._report(finish_job(context, job))


class SASL_OT_clear_animation(bpy.types.Operator):
    """Remove the wrist targets' location and confidence keys and the doubtful-frame markers"""
    bl_idname = "sasl.clear_animation"
    bl_label = "Clear animation"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        animate.clear_animation(context.scene.sasl)
        return {'FINISHED'}


class SASL_OT_next_doubtful(bpy.types.Operator):
    """Go to the next doubtful frame after the current one (the first again after the last)"""
    bl_idname = "sasl.next_doubtful"
    bl_label = "Next doubtful frame"

    previous: bpy.props.BoolProperty(name="Previous", default=False, description="Go back instead")

    def execute(self, context):
        s = context.scene.sasl
        if s.target_right is None or s.target_left is None:
            self.report({'ERROR'}, "no target rig: choose the two wrist targets (or add the SASL avatar)")
            return {'CANCELLED'}
        frames = [f for f, _, _ in confidence.doubtful(s.target_right, s.target_left, s.doubt_threshold)]
        if not frames:
            self.report({'INFO'}, "no doubtful frames: analyse a video first, or raise the threshold")
            return {'CANCELLED'}
        now = context.scene.frame_current
        if self.previous:
            before = [f for f in frames if f < now]
            target = before[-1] if before else frames[-1]
        else:
            after = [f for f in frames if f > now]
            target = after[0] if after else frames[0]
        context.scene.frame_set(target)
        return {'FINISHED'}


class SASL_OT_next_correction(bpy.types.Operator):
    """Go to the frame where a correction helps most: low confidence, away from the frames already corrected"""
    bl_idname = "sasl.next_correction"
    bl_label = "Next frame to correct"

    def execute(self, context):
        try:
            frame = signer.next_frame(context.scene.sasl)
        except (signer.CalibrationError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        if frame is None:
            self.report({'INFO'}, "every analysed frame is corrected")
            return {'CANCELLED'}
        context.scene.frame_set(frame)
        return {'FINISHED'}


class SASL_OT_accept_frame(bpy.types.Operator):
    """Store this frame's wrist positions as a correction: first move IK_wrist.R and IK_wrist.L onto the signer's hands over the video"""
    bl_idname = "sasl.accept_frame"
    bl_label = "Accept frame"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        s = context.scene.sasl
        try:
            c, replaced = signer.accept(s, context.scene.frame_current)
        except (signer.CalibrationError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"frame {c.frame}: right cell {c.right_cell}, left cell {c.left_cell}"
                              f"{' (replaced)' if replaced else ''}; {len(s.corrections)} corrected frames")
        return {'FINISHED'}


class SASL_OT_remove_correction(bpy.types.Operator):
    """Remove the selected corrected frame"""
    bl_idname = "sasl.remove_correction"
    bl_label = "Remove correction"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        try:
            signer.remove(context.scene.sasl, context.scene.sasl.corrections_index)
        except signer.CalibrationError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class SignerInputs:
    """What building a signer model needs, checked up front."""

    def __init__(self, operator, context):
        s = context.scene.sasl
        bridge.native()
        self.scene = context.scene.name
        self.video = resolve_path(s.video, "video")
        if not self.video or not os.path.isfile(self.video):
            raise bridge.NativeError(f"video '{self.video}' not found" if self.video else "no video chosen")
        self.base = resolve_model(context, s)
        bridge.load_model(self.base)
        self.corrections = signer.corrections_of(s)
        self.out = signer.model_path(self.video)
        if os.path.abspath(self.out) == os.path.abspath(self.base):
            raise signer.CalibrationError("the signer model would replace its own base model: rename the .blend "
                                          "or choose the base model again")
        self.backend = resolve_backend(operator, s)

    def build(self, progress=None):
        return signer.build(self.base, self.video, self.corrections, self.out, self.backend, progress)


def finish_signer(context, inputs, outcome):
    """The signer model is written: make it the scene's model. (return set, level, message)"""
    path, used, skipped = outcome
    s = bpy.data.scenes[inputs.scene].sasl
    s.model = bpy.path.relpath(path) if bpy.data.filepath else path
    message = f"signer model {os.path.basename(path)} from {used} corrected frames"
    if skipped:
        return {'FINISHED'}, 'WARNING', message + f"; frames {', '.join(map(str, skipped))} left out (not processed)"
    return {'FINISHED'}, 'INFO', message


class SASL_OT_train_signer(JobModal, bpy.types.Operator):
    """Build a model for this signer from the corrected frames (saved beside the .blend) and animate again with it"""
    bl_idname = "sasl.train_signer"
    bl_label = "Train signer model"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        try:
            inputs = SignerInputs(self, context)
            outcome = inputs.build()
        except (bridge.NativeError, signer.CalibrationError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        ret, level, message = finish_signer(context, inputs, outcome)
        self.report({level}, message)
        bpy.ops.sasl.animate()
        return ret

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            inputs = SignerInputs(self, context)
        except (bridge.NativeError, signer.CalibrationError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return self.start_job(context, SignerJob(inputs, inputs.build))

    def finish(self, context, job):
        if job.cancelled or isinstance(job.error, bridge.Cancelled):
            self.report({'WARNING'}, CANCELLED_MESSAGE)
            return {'CANCELLED'}
        if job.error is not None:
            self.report({'ERROR'}, str(job.error))
            return {'CANCELLED'}
        ret, level, message = finish_signer(context, job.inputs, job.result)
        self.report({level}, message)
        bpy.ops.sasl.animate('INVOKE_DEFAULT')
        return ret


class SASL_OT_go_live(bpy.types.Operator):
    """Drive the wrist targets from a camera, a stream or a video file played live; Esc or Stop ends it"""
    bl_idname = "sasl.go_live"
    bl_label = "Go live"
    bl_options = {'REGISTER', 'UNDO'}

    # Testing: a file's frames all analysed, as fast as they come (False), instead of at its own rate.
    realtime: BoolProperty(default=True, options={'HIDDEN', 'SKIP_SAVE'})
    _take = None
    _timer = None
    _stop = False
    _figures_drawn = 0.0

    def invoke(self, context, event):
        s = context.scene.sasl
        if context.window is None:
            self.report({'ERROR'}, "Go live needs Blender's window (its timer moves the targets)")
            return {'CANCELLED'}
        if live_take(context.scene) is not None:
            self.report({'ERROR'}, "this scene is already live: Stop it first")
            return {'CANCELLED'}
        try:
            bridge.native()
            animate.targets(s)
            analysis = bridge.open_live(live_source(s), resolve_model(context, s), param_values(s.params), s.preset,
                                          resolve_backend(self, s), realtime=self.realtime)
            self._take = live.LiveTake(analysis, s, s.live_record, s.show_video)
        except (bridge.NativeError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        live.start_take(context.scene.name, self)
        self._stop = False
        wm = context.window_manager
        self._timer = wm.event_timer_add(1.0 / 60.0, window=context.window)  # the viewport's rate
        wm.modal_handler_add(self)
        self.report({'INFO'}, f"live: {s.live_source} at {self._take.fps:.2f} frames/s; Esc or Stop ends it")
        return {'RUNNING_MODAL'}

    def stop(self):
        self._stop = True

    def modal(self, context, event):
        if event.type == 'ESC' or self._stop:
            return self._end(context)
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        now = time.monotonic()
        if not self._take.tick(now):
            return self._end(context)  # the source ended or failed
        if now - self._figures_drawn >= 0.5:  # the panel's figures, twice a second
            self._figures_drawn = now
            redraw_sidebars(context)
        return {'PASS_THROUGH'}

    def cancel(self, context):
        """Blender ends the operator (a file is loaded, the window closes): the take ends, kept."""
        self._end(context, reporting=False)

    def _end(self, context, reporting=True):
        if self._timer is not None and context.window_manager is not None:
            context.window_manager.event_timer_remove(self._timer)
        self._timer = None
        live.end_take(self._take.scene_name)
        stats, keyed = self._take.finish()
        redraw_sidebars(context)
        message = (f"live take: {stats['analysed']} frames analysed, {stats['dropped']} dropped, latency median "
                   f"{stats['latency_median_ms']:.0f} ms (99th {stats['latency_p99_ms']:.0f} ms)"
                   + (f"; {keyed} frames keyed" if self._take.record else ""))
        if reporting:
            if stats["error"]:
                self.report({'ERROR'}, f"the live source stopped: {stats['error']} ({message})")
            else:
                self.report({'INFO'}, message)
        print(f"sasl: {message}")
        return {'FINISHED'} if keyed or not stats["error"] else {'CANCELLED'}


class SASL_OT_stop_live(bpy.types.Operator):
    """End the live take (and key it, when Record is on)"""
    bl_idname = "sasl.stop_live"
    bl_label = "Stop"

    @classmethod
    def poll(cls, context):
        return live_take(context.scene) is not None

    def execute(self, context):
        live_take(context.scene).stop()
        return {'FINISHED'}


class SASL_OT_preview(bpy.types.Operator):
    """Run the extraction on the current frame and show every stage as an image"""
    bl_idname = "sasl.preview"
    bl_label = "Preview stages"

    def execute(self, context):
        try:
            images, stages = run_preview(context, self)
        except bridge.NativeError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        cells = f"cells R {stages['right_cell']} L {stages['left_cell']}" if stages["processed"] else "not processed"
        self.report({'INFO'}, f"{len(images)} stage images; {stages['moving_pixels']} moving pixels; {cells}")
        return {'FINISHED'}


@bpy.app.handlers.persistent
def _on_frame_change(scene, *args):
    if getattr(scene, "sasl", None) is not None and scene.sasl.live_preview and not scene.sasl.running:
        schedule_live_preview()


class SASL_OT_add_avatar(bpy.types.Operator):
    """Build the SASL stand-in avatar and make it the target rig"""
    bl_idname = "sasl.add_avatar"
    bl_label = "Add SASL avatar"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        from .avatar_loader import build_avatar, place_clear_of_scene
        try:
            info = build_avatar(context.scene)
        except (ValueError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        shift = place_clear_of_scene(context.scene, info)
        use_avatar(context.scene, info)
        # Seen through its webcam, as the video saw the signer (the video shows there, behind it).
        for area in context.screen.areas if context.screen else []:
            if area.type == 'VIEW_3D':
                area.spaces[0].region_3d.view_perspective = 'CAMERA'
        where = f", {shift:.1f} m along X, clear of the scene's objects" if shift else ""
        self.report({'INFO'}, f"SASL avatar added{where}; the view looks through its camera")
        return {'FINISHED'}


def use_avatar(scene, info):
    s = scene.sasl
    s.armature = info["armature"]
    s.target_right = info["ik_right"]
    s.target_left = info["ik_left"]
    if info.get("camera") is not None:
        scene.camera = info["camera"]


class SASL_OT_load_model_params(bpy.types.Operator):
    """Set the parameters to those the model was trained with"""
    bl_idname = "sasl.load_model_params"
    bl_label = "Use the model's parameters"

    def execute(self, context):
        s = context.scene.sasl
        try:
            model = resolve_model(context, s)
            values = bridge.model_params(model)
        except bridge.NativeError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        set_param_values(s.params, values)
        s.params_from = os.path.basename(model)
        return {'FINISHED'}


class SASL_OT_reset_params(bpy.types.Operator):
    """Set the parameters back to the chosen preset's values"""
    bl_idname = "sasl.reset_params"
    bl_label = "Reset to preset"

    def execute(self, context):
        s = context.scene.sasl
        try:
            set_param_values(s.params, bridge.preset_params(s.preset))
        except bridge.NativeError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        s.params_from = f"preset {s.preset}"
        return {'FINISHED'}


_HANDLERS = (("frame_change_post", _on_frame_change), ("load_post", _on_load_post), ("undo_post", _on_undo_redo),
             ("redo_post", _on_undo_redo))

classes = (SASL_OT_animate, SASL_OT_clear_animation, SASL_OT_next_doubtful, SASL_OT_next_correction,
           SASL_OT_accept_frame, SASL_OT_remove_correction, SASL_OT_train_signer, SASL_OT_preview, SASL_OT_add_avatar,
           SASL_OT_load_model_params, SASL_OT_reset_params, SASL_OT_go_live, SASL_OT_stop_live)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    for name, fn in _HANDLERS:
        getattr(bpy.app.handlers, name).append(fn)


def unregister():
    wait_abandoned(timeout=10.0)  # the module's functions must outlive a worker still ending
    for name, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while fn in handlers:
            handlers.remove(fn)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
