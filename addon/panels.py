"""The sidebar panel (3D viewport > N panel > SASL)."""
import textwrap

import bpy

from . import bridge, settings
from .core import live, preview
from .core.live import live_take
from .settings import chosen_backend, prefs

GROUPS = [("face", "Face detection"), ("skin", "Skin"), ("motion", "Motion"), ("gate", "Motion gate"),
          ("morphology", "Morphology"), ("features", "Alignment and features"), ("speed", "Speed")]


def split_column(layout):
    """A column with labels beside their fields, as Blender's own panels lay them out."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout.column()


def figure_rows(box, figures, factor):
    """A box of short rows, a name and its value each: fits the default sidebar width."""
    for name, value in figures:
        row = box.split(factor=factor)
        row.label(text=name)
        row.label(text=str(value))


class SidebarPanel:
    """Where every SASL panel lives: 3D viewport > sidebar (N) > SASL."""
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "SASL"


class SASL_PT_main(SidebarPanel, bpy.types.Panel):
    bl_label = "Sign to avatar"

    def draw(self, context):
        layout = self.layout
        s = context.scene.sasl
        ok, text = bridge.status()
        if not ok:
            box = layout.box()
            box.alert = True
            box.label(text="Native module missing", icon='ERROR')
            box.label(text="Run build_addon.py or install the zip")
        col = split_column(layout)
        col.prop(s, "video")
        col.prop(s, "model")
        col.prop(s, "preset")
        col.prop(s, "backend")
        backend = chosen_backend(s, prefs(context))
        if backend != s.backend:  # the scene has not chosen one: the preferences' default applies
            col.label(text=f"Default: {backend.upper()}", icon='PREFERENCES')
        col.separator()
        if s.running:
            row = col.row()
            row.use_property_split = False  # the words go inside the bar, where they fit
            row.prop(s, "progress", text=s.progress_text or "Analysing", slider=True)
            col.label(text="Esc cancels", icon='CANCEL')
        else:
            col.operator("sasl.animate", icon='PLAY')
        col.operator("sasl.clear_animation", icon='X')
        r = s.result
        if r.frames:
            box = layout.box()
            box.label(text=r.video, icon='FILE_MOVIE')
            figure_rows(box, (("Frames", r.frames), ("Processed", r.processed), ("Faces", r.faces),
                              ("Held faces", r.held), ("Frames/s", f"{r.fps:.0f}")), 0.55)
            if r.decoder and r.decoder != "none":
                box.label(text=f"{r.decoder.capitalize()}: {r.decoded_changes} cells")
            for line in r.warnings.splitlines():
                box.label(text=line, icon='ERROR')


class SASL_PT_live(SidebarPanel, bpy.types.Panel):
    bl_parent_id = "SASL_PT_main"
    bl_label = "Live"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.sasl
        col = split_column(self.layout)
        take = live_take(context.scene)
        col.prop(s, "live_source", text="Source")
        found = live.cameras()
        col.label(text=f"Cameras: {', '.join(map(str, found))}" if found else "No camera found",
                  icon='OUTLINER_OB_CAMERA')
        col.prop(s, "live_record")
        if take is None:
            col.operator("sasl.go_live", icon='REC' if s.live_record else 'PLAY')
            return
        col.operator("sasl.stop_live", icon='SNAP_FACE')
        t = take._take.stats()
        box = self.layout.box()
        figure_rows(box, (("In", f"{t['capture_fps']:.1f} frames/s"), ("Analysed", f"{t['analysed_fps']:.1f} frames/s"),
                          ("Dropped", t["dropped"]), ("Latency", f"{t['latency_median_ms']:.0f} ms")), 0.45)


class SASL_PT_rig(SidebarPanel, bpy.types.Panel):
    bl_parent_id = "SASL_PT_main"
    bl_label = "Target rig"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.sasl
        col = split_column(self.layout)
        col.operator("sasl.add_avatar", icon='ARMATURE_DATA')
        col.prop(s, "armature", text="Rig")
        col.prop(s, "target_right", text="Right")
        col.prop(s, "target_left", text="Left")
        measured = s.armature is not None and "sasl_face_width" in s.armature
        sub = col.column()
        sub.enabled = not measured
        sub.prop(s, "face_centre", text="Face")
        sub.prop(s, "face_width", text="Width")
        col.prop(s, "depth")
        col.prop(s, "clamp_reach", text="In reach")
        col.prop(s, "interpolation", text="Keys")
        col.prop(s, "show_video", text="Video")


class SASL_PT_confidence(SidebarPanel, bpy.types.Panel):
    """Where the analysis is unsure: markers on the timeline, a curve per wrist in the Graph Editor."""
    bl_parent_id = "SASL_PT_main"
    bl_label = "Confidence"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.sasl
        col = split_column(self.layout)
        col.prop(s, "doubt_threshold", text="Below", slider=True)
        if s.result.frames:
            col.label(text=f"{s.result.doubtful} doubtful of {s.result.processed}", icon='MARKER_HLT')
        row = col.row(align=True)
        row.operator("sasl.next_doubtful", text="Previous", icon='TRIA_LEFT').previous = True
        row.operator("sasl.next_doubtful", text="Next", icon='TRIA_RIGHT').previous = False


class SASL_UL_corrections(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=str(item.frame), icon='KEYFRAME')
        row.label(text=f"R {item.right_cell}")
        row.label(text=f"L {item.left_cell}")


class SASL_PT_calibrate(SidebarPanel, bpy.types.Panel):
    """Corrected frames of this signer, and the signer model built from them."""
    bl_parent_id = "SASL_PT_main"
    bl_label = "Calibrate"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.sasl
        col = self.layout.column()
        col.operator("sasl.next_correction", icon='VIEWZOOM')
        col.label(text="Targets onto the hands")
        col.operator("sasl.accept_frame", icon='CHECKMARK')
        row = col.row()
        row.template_list("SASL_UL_corrections", "", s, "corrections", s, "corrections_index", rows=3)
        row.operator("sasl.remove_correction", text="", icon='X')
        sub = col.column()
        sub.enabled = len(s.corrections) > 0 and not s.running
        sub.operator("sasl.train_signer", text=f"Train signer model ({len(s.corrections)})", icon='MOD_SMOOTH')


class SASL_PT_preview(SidebarPanel, bpy.types.Panel):
    bl_parent_id = "SASL_PT_main"
    bl_label = "Preview"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.sasl
        col = self.layout.column()
        row = col.row(align=True)
        row.operator("sasl.preview", icon='IMAGE_DATA')
        row.prop(s, "live_preview", toggle=True, icon='FILE_REFRESH', text="")
        images = [i for i in bpy.data.images if i.name.startswith(preview.PREFIX)]
        if not images:
            col.label(text="No stage images yet")
            return
        if s.preview_note:
            box = col.box()
            for line in textwrap.wrap(s.preview_note, 30):
                box.label(text=line)
        col.prop(s, "preview_stage", text="Stage")
        img = images[min(s.preview_stage, len(images) - 1)]
        col.label(text=img.name[len(preview.PREFIX):])
        img.preview_ensure()
        col.template_icon(icon_value=img.preview.icon_id, scale=10.0)


class SASL_PT_decoder(SidebarPanel, bpy.types.Panel):
    """How each frame's cells are chosen: the SVMs' own, or a decoder over the whole video."""
    bl_parent_id = "SASL_PT_main"
    bl_label = "Temporal decoder"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        d = getattr(context.scene.sasl, "decoder", None)
        col = split_column(self.layout)
        if d is None or not settings.DECODER_TABLE:
            col.label(text="Needs the native module", icon='ERROR')
            return
        col.prop(d, "decoder")
        # Only the chosen decoder's own parameters: the motion prior's, or the majority window.
        prefix = {"viterbi": "prior_", "posterior": "prior_", "smooth": "smooth_"}.get(d.decoder)
        for p in settings.DECODER_TABLE:
            if prefix and p["name"].startswith(prefix):
                col.prop(d, p["name"], text=p["name"][len(prefix):].capitalize())


def short_label(name, group):
    """A parameter's label inside its group's panel: the group's own word dropped (the panel's title
    says it), so that it fits the default sidebar width; the tooltip has the full name and help."""
    words = name.split("_")
    if len(words) > 1 and words[0] in (group, group.rstrip("s"), "face", "skin", "motion", "diff", "mog2", "feature"):
        words = words[1:]
    return " ".join(words).capitalize()


def _group_panel(group, label):
    def draw(self, context):
        params = context.scene.sasl.params
        col = split_column(self.layout)
        for p in settings.PARAM_TABLE:
            if p["group"] == group:
                col.prop(params, p["name"], text=short_label(p["name"], group))

    return type(f"SASL_PT_params_{group}", (SidebarPanel, bpy.types.Panel), {
        "bl_parent_id": "SASL_PT_params",
        "bl_label": label, "bl_options": {'DEFAULT_CLOSED'}, "draw": draw})


class SASL_PT_params(SidebarPanel, bpy.types.Panel):
    bl_parent_id = "SASL_PT_main"
    bl_label = "Parameters"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        col = self.layout.column()
        col.label(text=f"From {context.scene.sasl.params_from}", icon='INFO')
        row = col.row(align=True)
        row.operator("sasl.reset_params", text="Preset", icon='LOOP_BACK')
        row.operator("sasl.load_model_params", text="Model", icon='IMPORT')


classes = [SASL_PT_main, SASL_PT_rig, SASL_PT_confidence, SASL_UL_corrections, SASL_PT_calibrate, SASL_PT_live, SASL_PT_preview, SASL_PT_decoder, SASL_PT_params] + [_group_panel(g, l) for g, l in GROUPS]


def register():
    for c in classes:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
