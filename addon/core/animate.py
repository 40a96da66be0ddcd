"""From analysis results to animation: wrist targets keyed at the mapped cells, scene timing from
the video, the video shown behind the avatar. No UI here; operators and headless.py call this."""
import os

import bpy

from .. import bridge
from . import confidence, keyframes
from .mapping import AVATAR_GRID_FACE_PER_HEAD, AvatarFrame, cell_to_world

RIGHT, LEFT = "IK_wrist.R", "IK_wrist.L"


class AnimateError(Exception):
    """Something the user must fix (shown in Blender's UI)."""


def avatar_frame(settings):
    """Where the grid stands: from our avatar's recorded measurements, or the panel's values."""
    arm = settings.armature
    depth = settings.depth
    if arm is not None and "sasl_face_width" in arm:
        sh = {s: tuple(arm[f"sasl_shoulder_{s}"]) for s in ("R", "L") if f"sasl_shoulder_{s}" in arm}
        grid_face_width = float(arm["sasl_face_width"]) * AVATAR_GRID_FACE_PER_HEAD
        return AvatarFrame(tuple(arm["sasl_face_centre"]), grid_face_width, depth,
                           float(arm.get("sasl_arm_reach", 0.0)) if settings.clamp_reach else 0.0, sh)
    return AvatarFrame(tuple(settings.face_centre), settings.face_width, depth)


def targets(settings):
    r, l = settings.target_right, settings.target_left
    if r is None or l is None:
        raise AnimateError("no target rig: choose the two wrist targets (or add the SASL avatar)")
    if r == l:
        raise AnimateError("the right and left wrist targets must be different objects")
    scene = settings.id_data
    for side, obj in (("right", r), ("left", l)):
        # Deleting an object in the viewport unlinks it, but the target pointer keeps it alive
        # outside every scene: keying it would animate nothing the user can see.
        if scene not in obj.users_scene:
            raise AnimateError(f"the {side} wrist target '{obj.name}' is not in the scene '{scene.name}' "
                               f"(deleted?): choose the two wrist targets (or add the SASL avatar)")
    return r, l


def set_scene_timing(scene, fps, frame_count):
    rate = max(1, round(fps))
    scene.render.fps = rate
    scene.render.fps_base = rate / fps if fps > 0 else 1.0
    scene.frame_start = 1
    scene.frame_end = max(1, frame_count)


def show_video(scene, video, camera):
    """The input video as the camera's background (viewport), frame 1 = video frame 0."""
    if camera is None or camera.type != 'CAMERA':
        return
    clip = next((c for c in bpy.data.movieclips if bpy.path.abspath(c.filepath) == os.path.abspath(video)), None)
    if clip is None:
        try:
            clip = bpy.data.movieclips.load(video)
        except RuntimeError:
            return  # Blender cannot play this file; the animation still works
    cam = camera.data
    bg = next((b for b in cam.background_images if b.source == 'MOVIE_CLIP'), None) or cam.background_images.new()
    bg.source = 'MOVIE_CLIP'
    bg.clip = clip
    bg.alpha = 0.5
    bg.frame_method = 'FIT'
    cam.show_background_images = True


BACKDROP = "SASL_Backdrop"  # the bundled avatar's grey wall, for renders


def show_backdrop(scene, shown):
    """The avatar's opaque backdrop stands between the camera and the video shown as the camera's
    background: hidden in the viewport while the video is shown there (renders keep it)."""
    wall = scene.objects.get(BACKDROP)
    if wall is not None and scene.view_layers:
        for layer in scene.view_layers:
            if wall.name in layer.objects:
                wall.hide_set(not shown, view_layer=layer)


def apply_result(context, settings, result, video):
    """Writes the keys of one analysis result. Replaces earlier keys on both targets."""
    scene = context.scene
    right, left = targets(settings)
    frame = avatar_frame(settings)
    processed = [i for i in range(result["frame_count"]) if result["processed"][i]]
    frames = [i + 1 for i in processed]  # Blender frame 1 shows video frame 0
    right_points = [cell_to_world(int(result["right_cell"][i]), frame, "R") for i in processed]
    left_points = [cell_to_world(int(result["left_cell"][i]), frame, "L") for i in processed]
    keyframes.write_vector_keys(right, "location", frames, right_points, settings.interpolation)
    keyframes.write_vector_keys(left, "location", frames, left_points, settings.interpolation)
    confidence.write(right, frames, confidence.keyed_confidence(result, "right", processed))
    confidence.write(left, frames, confidence.keyed_confidence(result, "left", processed))
    doubtful = confidence.mark(scene, right, left, settings.doubt_threshold)
    set_scene_timing(scene, result["fps"], result["frame_count"])
    if settings.show_video:
        show_video(scene, video, scene.camera)
    show_backdrop(scene, not settings.show_video)
    summary = settings.result
    summary.frames = result["frame_count"]
    summary.processed = len(processed)
    summary.faces = int(result["face_found"].sum())
    summary.held = int(result.get("frames_with_held_face", 0))
    summary.warnings = "\n".join(result.get("warnings", []))
    summary.decoder = str(result.get("decoder", "none"))
    summary.decoded_changes = sum(int(result[f"{w}_cell"][i] != result[f"svm_{w}_cell"][i])
                                  for i in processed for w in ("right", "left")) if "svm_right_cell" in result else 0
    summary.fps = result["frame_count"] / max(result["seconds"], 1e-9)
    summary.video = os.path.basename(video)
    summary.doubtful = doubtful
    if frames:
        scene.frame_set(scene.frame_current)
    return summary


def clear_animation(settings):
    for obj in (settings.target_right, settings.target_left):
        if obj is not None:
            keyframes.remove_fcurves(obj, "location")
            confidence.remove(obj)
    confidence.clear_markers(settings.id_data)
    settings.result.frames = 0  # the result box goes with the keys
    settings.result.doubtful = 0
