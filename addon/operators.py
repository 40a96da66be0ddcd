"""Operators: UI glue only. The work is in core/ and bridge.py; user-facing problems are reported
with self.report, never as a bare traceback."""
import os
import threading

import bpy
from bpy.props import IntProperty

from . import bridge
from .core import animate, preview
from .properties import param_values, set_param_values

ADDON_ID = __package__


def prefs(context):
    addon = context.preferences.addons.get(ADDON_ID)
    return addon.preferences if addon else None


def resolve_model(context, settings):
    if settings.model:
        return bpy.path.abspath(settings.model)
    p = prefs(context)
    if p is not None and p.model_path:
        return bpy.path.abspath(p.model_path)
    return bridge.default_model_path()


def resolve_backend(operator, settings):
    backend = settings.backend or "cpu"
    if backend not in bridge.available_backends():
        if operator:
            operator.report({'WARNING'}, f"backend {backend} is not available here: using CPU")
        backend = "cpu"
    return backend


class Inputs:
    """Everything one analysis needs, checked up front so errors come before any work."""

    def __init__(self, operator, context):
        s = context.scene.sasl
        bridge.native()  # raises NativeError with install advice when missing
        self.video = bpy.path.abspath(s.video) if s.video else ""
        if not self.video:
            raise bridge.NativeError("no video chosen")
        if not os.path.isfile(self.video):
            raise bridge.NativeError(f"video '{self.video}' not found")
        self.model = resolve_model(context, s)
        bridge.load_model(self.model)
        animate.targets(s)
        self.params = param_values(s.params)
        self.preset = s.preset
        self.backend = resolve_backend(operator, s)


class SASL_OT_animate(bpy.types.Operator):
    """Analyse the video and key the wrist targets on every processed frame"""
    bl_idname = "sasl.animate"
    bl_label = "Analyse and animate"
    bl_options = {'REGISTER', 'UNDO'}

    # For tests in background mode, where there is no Esc key: cancel after this many frames.
    cancel_after: IntProperty(default=0, options={'HIDDEN', 'SKIP_SAVE'})

    _thread = None
    _timer = None

    def _finish(self, context, result, inputs):
        s = context.scene.sasl
        try:
            summary = animate.apply_result(context, s, result, inputs.video)
        except animate.AnimateError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{summary.video}: {summary.frames} frames, {summary.processed} processed, "
                              f"{summary.faces} faces, {summary.fps:.0f} frames/s")
        return {'FINISHED'}

    def execute(self, context):
        try:
            inputs = Inputs(self, context)
            limit = self.cancel_after
            result = bridge.analyse(inputs.video, inputs.model, inputs.params, inputs.preset, inputs.backend,
                                    progress=(lambda done, total: done < limit) if limit else None)
        except (bridge.NativeError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        except bridge.Cancelled:
            self.report({'WARNING'}, "cancelled: the scene is unchanged")
            return {'CANCELLED'}
        return self._finish(context, result, inputs)

    def invoke(self, context, event):
        try:
            self._inputs = Inputs(self, context)
        except (bridge.NativeError, animate.AnimateError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self._cancel = False
        self._done, self._total = 0, 0
        self._result, self._error = None, None
        inputs = self._inputs

        def progress(done, total):
            self._done, self._total = done, total
            return not self._cancel

        def work():
            try:
                self._result = bridge.analyse(inputs.video, inputs.model, inputs.params, inputs.preset,
                                              inputs.backend, progress=progress)
            except BaseException as e:  # handed to the main thread, reported there
                self._error = e

        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        context.scene.sasl.running = True
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC':
            self._cancel = True
        if event.type != 'TIMER':
            return {'PASS_THROUGH'} if not self._cancel else {'RUNNING_MODAL'}
        s = context.scene.sasl
        if self._total > 0:
            s.progress = 100.0 * self._done / self._total
            context.window_manager.progress_update(s.progress)
        for area in context.screen.areas if context.screen else []:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
        if self._thread.is_alive():
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        if isinstance(self._error, bridge.Cancelled):
            self.report({'WARNING'}, "cancelled: the scene is unchanged")
            return {'CANCELLED'}
        if self._error is not None:
            self.report({'ERROR'}, str(self._error))
            return {'CANCELLED'}
        return self._finish(context, self._result, self._inputs)

    def _cleanup(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        s = context.scene.sasl
        s.running = False
        s.progress = 0


class SASL_OT_clear_animation(bpy.types.Operator):
    """Remove the wrist targets' location keys"""
    bl_idname = "sasl.clear_animation"
    bl_label = "Clear animation"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        animate.clear_animation(context.scene.sasl)
        return {'FINISHED'}


def run_preview(context, operator=None):
    s = context.scene.sasl
    video = bpy.path.abspath(s.video) if s.video else ""
    model = resolve_model(context, s)
    frame = max(0, context.scene.frame_current - context.scene.frame_start)
    stages = bridge.stage_images(video, frame, param_values(s.params), s.preset, model if os.path.isfile(model) else "",
                                 resolve_backend(operator, s))
    return preview.show_stages(stages), stages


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


_preview_pending = False


def schedule_live_preview():
    """Debounced refresh after a parameter change (each slider step would otherwise re-run it)."""
    global _preview_pending
    ctx = bpy.context
    scene = getattr(ctx, "scene", None)
    if scene is None or not hasattr(scene, "sasl") or not scene.sasl.live_preview or _preview_pending:
        return
    _preview_pending = True

    def refresh():
        global _preview_pending
        _preview_pending = False
        try:
            run_preview(bpy.context)
        except bridge.NativeError as e:
            print("sasl preview:", e)
        return None

    bpy.app.timers.register(refresh, first_interval=0.3)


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
        from .avatar_loader import build_avatar
        try:
            info = build_avatar(context.scene)
        except (ValueError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        use_avatar(context.scene, info)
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
            values = bridge.model_params(resolve_model(context, s))
        except bridge.NativeError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        set_param_values(s.params, values)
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
        return {'FINISHED'}


classes = (SASL_OT_animate, SASL_OT_clear_animation, SASL_OT_preview, SASL_OT_add_avatar,
           SASL_OT_load_model_params, SASL_OT_reset_params)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.app.handlers.frame_change_post.append(_on_frame_change)


def unregister():
    if _on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(_on_frame_change)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
