"""A live take: the wrist targets follow the live analysis's newest answer, the newest analysed frame
is shown behind the avatar, and when recording every analysed frame is kept and keyed at the frame
it was captured once the take ends. No UI here: the *Go live* operator drives a take from its timer."""
import os

import bpy

from . import confidence, keyframes
from .animate import avatar_frame, set_scene_timing, show_backdrop, targets
from .mapping import cell_to_world

LIVE_IMAGE = "SASL Live"  # the image the newest analysed frame is copied into, behind the avatar
IMAGE_WIDTH = 480         # px: enough for the viewport's background, cheap to copy 30 times a second


def cameras():
    """The camera numbers this machine has (/dev/videoN), for the panel; empty where there are none."""
    try:
        names = os.listdir("/dev")
    except OSError:
        return []
    return sorted(int(n[5:]) for n in names if n.startswith("video") and n[5:].isdigit())


# Scene name -> what drives its running take (the Go live operator: stop() ends it, _take is its
# LiveTake): the panel shows the take's figures, Stop ends it.
_takes = {}


def live_take(scene):
    return _takes.get(scene.name)


def start_take(scene_name, driver):
    _takes[scene_name] = driver


def end_take(scene_name):
    _takes.pop(scene_name, None)


def median(values):
    v = sorted(values)
    return v[len(v) // 2] if v else 0.0


def percentile(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else 0.0


class LiveTake:
    """One take: tick(now) from a timer, finish() once, when it ends."""

    def __init__(self, analysis, settings, record, show_video=True):
        self.analysis = analysis
        self.scene_name = settings.id_data.name
        self.right, self.left = targets(settings)
        self.frame = avatar_frame(settings)
        self.record = record
        self.show_video = show_video
        self.fps = analysis.fps
        self.rows = []          # every analysed frame's answer, when recording
        self.latencies = []     # s from a frame's capture to the targets' first move toward its answer
        self.sequence = 0       # the newest answer applied
        self.image_sequence = 0
        self.moves = {}         # target -> (from, to, start time): one frame interval's glide
        self.last_tick = None
        # The targets' keys would pull them back on any frame change: set aside for the take.
        self.actions = {}
        for obj in (self.right, self.left):
            ad = obj.animation_data
            self.actions[obj.name] = ad.action if ad is not None else None
            if ad is not None:
                ad.action = None
        if show_video:
            self._show_image_behind_avatar()

    @property
    def scene(self):
        return bpy.data.scenes.get(self.scene_name)

    def _show_image_behind_avatar(self):
        scene = self.scene
        cam = scene.camera if scene is not None else None
        if cam is None or cam.type != 'CAMERA':
            return
        w = min(IMAGE_WIDTH, self.analysis.width or IMAGE_WIDTH)
        h = max(1, round(w * (self.analysis.height or 3) / (self.analysis.width or 4)))
        img = bpy.data.images.get(LIVE_IMAGE)
        if img is None or tuple(img.size) != (w, h):
            if img is not None:
                bpy.data.images.remove(img)
            img = bpy.data.images.new(LIVE_IMAGE, w, h)
        bgs = cam.data.background_images
        bg = next((b for b in bgs if b.source == 'IMAGE' and b.image == img), None)
        for b in bgs:  # an analysed video shown before: not during the take
            b.show_background_image = b == bg
        if bg is None:
            bg = bgs.new()
            bg.source = 'IMAGE'
            bg.image = img
        bg.show_background_image = True
        bg.alpha = 0.5
        bg.frame_method = 'FIT'
        cam.data.show_background_images = True
        show_backdrop(scene, False)
        self.image = img

    def tick(self, now):
        """Moves the targets toward the newest answer; returns False once the analysis has ended."""
        dt = min(1.0 / self.fps, now - self.last_tick) if self.last_tick is not None else 1.0 / self.fps
        self.last_tick = now
        r = self.analysis.latest()
        if r is not None and r["sequence"] != self.sequence:
            self.sequence = r["sequence"]
            if r["right_cell"] > 0 and r["left_cell"] > 0:
                for obj, cell, side in ((self.right, r["right_cell"], "R"), (self.left, r["left_cell"], "L")):
                    # As the keyed animation would: from where it is to the new pose over one frame
                    # interval, the first step now.
                    self.moves[obj.name] = (tuple(obj.location), cell_to_world(cell, self.frame, side), now - dt)
                self.latencies.append(now - r["capture_time"])
        for name, (a, b, start) in list(self.moves.items()):
            obj = bpy.data.objects.get(name)
            if obj is None:
                continue
            t = min(1.0, (now - start) * self.fps)
            obj.location = tuple(x + t * (y - x) for x, y in zip(a, b))
            if t >= 1.0:
                del self.moves[name]
        rows = self.analysis.take_results()
        if self.record:
            self.rows.extend(rows)
        if self.show_video and getattr(self, "image", None) is not None:
            got = self.analysis.latest_image(self.image.size[0])
            if got is not None and got[0] != self.image_sequence:
                self.image_sequence, pixels = got
                if pixels.shape[0] * pixels.shape[1] == self.image.size[0] * self.image.size[1]:
                    self.image.pixels.foreach_set(pixels.ravel())
                    self.image.update()
        return self.analysis.running

    def stats(self):
        s = self.analysis.stats()
        s["latency_median_ms"] = 1e3 * median(self.latencies)
        s["latency_p99_ms"] = 1e3 * percentile(self.latencies, 0.99)
        s["updates"] = len(self.latencies)
        return s

    def finish(self):
        """Stops the analysis, puts the targets' keys back and, when recording, keys the take on them
        (replacing their location keys, as an analysis does). Returns (stats, frames keyed)."""
        self.analysis.stop()
        if self.record:
            self.rows.extend(self.analysis.take_results())
        stats = self.stats()
        for obj in (self.right, self.left):
            action = self.actions.get(obj.name)
            if action is not None:
                obj.animation_data.action = action
        keyed = 0
        if self.record and self.rows:
            keyed = self._key_take()
        return stats, keyed

    def _key_take(self):
        rows = [r for r in self.rows if r["processed"] and r["right_cell"] > 0 and r["left_cell"] > 0]
        frames = [r["frame"] + 1 for r in rows]  # Blender frame 1 shows the first captured frame
        right = [cell_to_world(r["right_cell"], self.frame, "R") for r in rows]
        left = [cell_to_world(r["left_cell"], self.frame, "L") for r in rows]
        interpolation = self.scene.sasl.interpolation if self.scene is not None else "BEZIER"
        keyframes.write_vector_keys(self.right, "location", frames, right, interpolation)
        keyframes.write_vector_keys(self.left, "location", frames, left, interpolation)
        confidence.write(self.right, frames, [float(r["right_conf"]) for r in rows])
        confidence.write(self.left, frames, [float(r["left_conf"]) for r in rows])
        if self.scene is not None and self.rows:
            set_scene_timing(self.scene, self.fps, self.rows[-1]["frame"] + 1)
        return len(frames)
