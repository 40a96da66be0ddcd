"""Batch runs without a window (docs/design.md, "The command line and headless contracts"):

    blender -b --factory-startup -P addon/headless.py -- animate VIDEO... --out DIR
            [--model M] [--render] [--backend cpu|cuda] [--preset default|mod|orig] [--set NAME=VALUE]...
            [--interpolation BEZIER|LINEAR|CONSTANT] [--summary-dir DIR]
            [--decoder none|viterbi|posterior|smooth] [--decoder-set NAME=VALUE]... [--verbose]

Per video: DIR/<stem>.blend (the bundled avatar, keyed), DIR/<stem>.csv (PRED.csv columns) and with
--render DIR/<stem>.mp4 (input left, avatar right, the video's frame rate). One summary line per
video; a failing video is reported and the batch goes on; the exit code is 1 if any failed. While a
video is analysed and rendered, a progress line (percent, frames/s, time left) is updated in place on
a terminal and printed every few seconds otherwise; Blender's own per-frame render output is kept
out unless --verbose.
Outputs are written to hidden part files and renamed into place once all of a video's outputs are
written, so a failed run leaves that video's earlier outputs intact. The .blend files need no
Python to play back (no drivers, no text blocks): they open with auto-run disabled.
--decoder chooses how each frame's cells are picked, as `sasl predict --decoder` (default none: the
SVMs' own cells); with one, the CSV also has the SVMs' own cells (svm_right_cell, svm_left_cell).
With --summary-dir, each video's result is also written as DIR/<stem>.json (status ok or failed,
frames, processed, faces, fps, error, outputs, settings), atomically and after its outputs are in
place (tools/slurm_batch.py reads them to skip finished videos and to gather a report).
"""
import argparse
import contextlib
import importlib
import json
import os
import socket
import shutil
import subprocess
import sys
import tempfile
import time

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
addon = importlib.import_module(os.path.basename(HERE))  # this folder is the add-on package
from importlib import import_module  # noqa: E402

bridge = import_module(addon.__name__ + ".bridge")
animate = import_module(addon.__name__ + ".core.animate")
settings = import_module(addon.__name__ + ".settings")
operators = import_module(addon.__name__ + ".operators")


def parse(argv):
    p = argparse.ArgumentParser(prog="headless.py", description="Animate the SASL avatar from sign videos")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("animate")
    a.add_argument("videos", nargs="+")
    a.add_argument("--out", required=True, help="output folder")
    a.add_argument("--model", default="", help="model (default: the bundled default model)")
    a.add_argument("--render", action="store_true", help="also write a side-by-side MP4")
    a.add_argument("--backend", default="cpu")
    a.add_argument("--devices", default="",
                   help="share the videos out over CUDA devices: all, or indices such as 0,1 (or cpu); "
                        "the videos are analysed in parallel, the scenes written in input order")
    a.add_argument("--jobs", type=int, default=1, help="with --devices: videos in flight per device (default 1)")
    a.add_argument("--preset", default="", help="default, mod or orig (default: the model's)")
    a.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    a.add_argument("--decoder", default="none", choices=["none", "viterbi", "posterior", "smooth"],
                   help="temporal decoder over each video's cells (default none: the SVMs' own, the thesis's)")
    a.add_argument("--decoder-set", action="append", default=[], metavar="NAME=VALUE",
                   help="a decoder parameter: prior_sigma, prior_jump, smooth_window")
    a.add_argument("--interpolation", default="BEZIER", choices=["BEZIER", "LINEAR", "CONSTANT"])
    a.add_argument("--verbose", action="store_true", help="also show Blender's own output while rendering")
    a.add_argument("--summary-dir", default="",
                   help="also write each video's result as DIR/<stem>.json, after its outputs are in place")
    return p.parse_args(argv)


def fresh_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    info = import_module(addon.__name__ + ".avatar_loader").build_avatar(scene)
    operators.use_avatar(scene, info)
    return scene


def part_path(path):
    """Where an output is written before it is renamed into place: beside it (same file system),
    hidden, this process's own, with the output's extension (Blender and ffmpeg go by it)."""
    folder, name = os.path.split(path)
    stem, ext = os.path.splitext(name)
    return os.path.join(folder, f".{stem}.part-{os.getpid()}{ext}")


def save_blend(path):
    """Saves a copy of the current file at path (no .blend1 backup: path is a fresh part file)."""
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True, check_existing=False)


class Progress:
    """One line per video and stage: updated in place on a terminal, a line every few seconds
    otherwise (a log file), and always the last one."""

    def __init__(self, stem, what, write=None):
        self.stem, self.what = stem, what
        self.write = write or (lambda text: (sys.stdout.write(text), sys.stdout.flush()))
        self.tty = sys.stdout.isatty()
        self.start = time.monotonic()
        self.last = -1e9
        self.first = None

    def __call__(self, done, total):
        now = time.monotonic()
        final = total > 0 and done >= total
        if self.first is None:  # the rate counts from the first frame (the model loads before it)
            self.first = (now, done)
            self.last = now
            if not final:
                return True
        if not final and now - self.last < (0.2 if self.tty else 3.0):
            return True
        self.last = now
        t0, d0 = self.first
        rate = (done - d0) / (now - t0) if now > t0 and done > d0 else done / max(now - self.start, 1e-9)
        left = (total - done) / rate if rate > 0 and total > done else 0.0
        pct = 100.0 * done / total if total > 0 else 0.0
        timing = f", {rate:.0f} frames/s, {left:.0f} s left" if now - self.start >= 0.5 else ""
        line = f"  {self.stem}: {self.what} {pct:3.0f}% ({done}/{total} frames{timing})"
        self.write(("\r" + line + ("\n" if final else "")) if self.tty else line + "\n")
        return True


@contextlib.contextmanager
def blender_output_quiet(verbose):
    """Blender prints two lines per rendered frame (and its GPU back end's notices) straight to the
    process's stdout and stderr: sent to a temporary file unless verbose. Yields a writer for our
    own lines (the real stdout), and on an error the captured output's end is shown."""
    if verbose:
        yield lambda text: (sys.stdout.write(text), sys.stdout.flush())
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile() as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        ok = False
        try:
            yield lambda text: os.write(saved[0], text.encode())
            ok = True
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            if not ok:
                log.seek(0)
                tail = log.read().decode(errors="replace").strip().splitlines()[-5:]
                if tail:
                    print("Blender's output before the error:\n  " + "\n  ".join(tail), file=sys.stderr, flush=True)


def render_side_by_side(scene, video, out_mp4, fps, stem="", verbose=False):
    ffmpeg = shutil.which("ffmpeg")
    if not ffmpeg:
        raise RuntimeError("--render needs ffmpeg (apt-get install ffmpeg)")
    with tempfile.TemporaryDirectory(prefix="sasl_render_") as tmp:
        r = scene.render
        r.engine = 'BLENDER_WORKBENCH'
        scene.display.render_aa = 'FXAA'  # the 8-sample default costs 4x the time for little gain here
        r.resolution_x, r.resolution_y, r.resolution_percentage = 640, 480, 100
        r.image_settings.file_format = 'PNG'
        r.filepath = os.path.join(tmp, "f_")
        with blender_output_quiet(verbose) as write:
            progress = Progress(stem, "rendering", write)
            total = scene.frame_end - scene.frame_start + 1

            def rendered(sc, *args):
                progress(sc.frame_current - sc.frame_start + 1, total)

            bpy.app.handlers.render_post.append(rendered)
            try:
                bpy.ops.render.render(animation=True, scene=scene.name)
            finally:
                bpy.app.handlers.render_post.remove(rendered)
        cmd = [ffmpeg, "-v", "error", "-y", "-i", video, "-framerate", f"{fps:.6f}", "-start_number", str(scene.frame_start),
               "-i", os.path.join(tmp, "f_%04d.png"), "-filter_complex",
               "[0:v]scale=640:480:force_original_aspect_ratio=decrease,pad=640:480:(ow-iw)/2:(oh-ih)/2,setsar=1[a];"
               "[1:v]scale=640:480,setsar=1[b];[a][b]hstack=inputs=2[v]",
               "-map", "[v]", "-r", f"{fps:.6f}", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-shortest", out_mp4]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            err = done.stderr.strip().splitlines()
            raise RuntimeError("ffmpeg failed" + (": " + err[-1] if err else f" (exit code {done.returncode})"))


def output_paths(video, args, out_dir):
    stem = os.path.splitext(os.path.basename(video))[0]
    outputs = {"csv": os.path.join(out_dir, stem + ".csv"), "blend": os.path.join(out_dir, stem + ".blend")}
    if args.render:
        outputs["mp4"] = os.path.join(out_dir, stem + ".mp4")
    return stem, outputs, {k: part_path(v) for k, v in outputs.items()}


def animate_one(video, args, out_dir, result=None):
    """Analyses one video (or takes its analysis, whose CSV is already in the part file) and writes
    its outputs. Every output is first written to a part file and all are renamed into place only
    once all were written: a run that fails anywhere (analysis, keys, saving, rendering) leaves the
    earlier outputs of that video as they were."""
    stem, outputs, parts = output_paths(video, args, out_dir)
    started = time.monotonic()
    try:
        summary = write_outputs(video, stem, args, parts, result)
        for k in ("csv", "mp4", "blend"):  # the .blend last: it is what a user opens
            if k in parts:
                os.replace(parts[k], outputs[k])
    finally:
        for part in parts.values():
            if os.path.exists(part):
                os.remove(part)
    write_summary(video, args, out_dir, summary=summary, seconds=time.monotonic() - started)
    for line in summary.warnings.splitlines():
        print(f"{stem}: warning: {line}", flush=True)
    return (f"{stem}: {summary.frames} frames, {summary.processed} processed, {summary.faces} faces found, "
            f"{summary.held} held, {summary.fps:.0f} frames/s analysis; wrote " + ", ".join(os.path.basename(outputs[k]) for k in
                                                                          ("blend", "csv", "mp4") if k in outputs))


def write_summary(video, args, out_dir, summary=None, error=None, seconds=None):
    """With --summary-dir: the video's result as <stem>.json, written to a part file and renamed,
    so a summary that exists is whole; status "ok" is written only after the outputs are in place."""
    if not args.summary_dir:
        return
    stem, outputs, _ = output_paths(video, args, out_dir)
    ok = summary is not None
    record = {"video": os.path.abspath(video), "stem": stem, "status": "ok" if ok and error is None else "failed",
              "error": None if error is None else str(error),
              "frames": summary.frames if ok else None, "processed": summary.processed if ok else None,
              "faces": summary.faces if ok else None, "held": summary.held if ok else None,
              "warnings": summary.warnings.splitlines() if ok else [], "fps": round(summary.fps, 3) if ok else None,
              "seconds": None if seconds is None else round(seconds, 3), "outputs": outputs if ok else {},
              "model": os.path.abspath(args.model) if args.model else "", "preset": args.preset, "set": args.set,
              "decoder": args.decoder, "decoder_set": args.decoder_set,
              "render": args.render, "interpolation": args.interpolation, "backend": args.backend,
              "devices": args.devices, "host": socket.gethostname(), "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    path = os.path.join(args.summary_dir, stem + ".json")
    part = part_path(path)
    try:
        with open(part, "w") as f:
            json.dump(record, f, indent=1)
        os.replace(part, path)
    except OSError as e:
        print(f"{stem}: could not write the summary {path}: {e.strerror or e}", flush=True)
        if os.path.exists(part):
            os.remove(part)


def param_settings(args):
    """The model and the parameter values every video of the run uses."""
    model = os.path.abspath(args.model) if args.model else bridge.default_model_path()
    values = bridge.preset_params(args.preset) if args.preset else bridge.model_params(model)
    for kv in args.set:
        name, sep, value = kv.partition("=")
        if not sep:
            raise bridge.NativeError(f"--set needs NAME=VALUE, got '{kv}'")
        values[name] = value
    unknown = set(values) - {p["name"] for p in settings.PARAM_TABLE} - {"preset"}
    if unknown:
        raise bridge.NativeError("unknown parameter " + ", ".join(sorted(unknown)))
    return model, values


def decoder_settings(args):
    """The decoder's parameter values for the run, checked by the core (names and ranges)."""
    values = {"decoder": args.decoder}
    for kv in args.decoder_set:
        name, sep, value = kv.partition("=")
        if not sep:
            raise bridge.NativeError(f"--decoder-set needs NAME=VALUE, got '{kv}'")
        if name == "decoder":
            raise bridge.NativeError("choose the decoder with --decoder")
        values[name] = value
    return bridge.check_decoder(values)


def write_outputs(video, stem, args, parts, result=None):
    scene = fresh_scene()
    s = scene.sasl
    s.video = os.path.abspath(video)
    model, values = param_settings(args)
    s.model = model
    s.interpolation = args.interpolation
    settings.set_param_values(s.params, values)
    decoder = decoder_settings(args)
    settings.set_param_values(s.decoder, decoder, settings.DECODER_TABLE)  # kept in the .blend
    if result is None:
        backend = args.backend if args.backend in bridge.available_backends() else None
        if backend is None:
            print(f"{stem}: backend {args.backend} is not available here ({bridge.cuda_missing_reason()}): using CPU",
                  flush=True)
            backend = "cpu"
        progress = Progress(stem, "analysing")
        result = bridge.analyse(s.video, model, settings.param_values(s.params), args.preset or "", backend,
                                progress=progress, csv_out=parts["csv"], decoder=decoder)
    summary = animate.apply_result(bpy.context, s, result, s.video)
    with blender_output_quiet(args.verbose):  # Blender names the hidden part file it saves
        save_blend(parts["blend"])
    if "mp4" in parts:
        render_side_by_side(scene, s.video, parts["mp4"], result["fps"], stem, args.verbose)
    return summary


def run_batch(args, out_dir):
    """--devices: the native batch analyses the videos in parallel on the devices' workers; each
    result comes back here in input order and gets its scene, keys and files on this thread, as
    Blender needs. Returns the number of videos that failed."""
    failed = [0]

    def report_failure(video, e):
        failed[0] += 1
        print(f"{os.path.basename(video)}: FAILED: {e}", flush=True)
        write_summary(video, args, out_dir, error=e)

    model, values = param_settings(args)
    # The parameters as the panel would hold them (the property group's values), for every video.
    s = fresh_scene().sasl
    settings.set_param_values(s.params, values)
    params = settings.param_values(s.params)
    decoder = decoder_settings(args)
    csv_parts = [output_paths(v, args, out_dir)[2]["csv"] for v in args.videos]

    def done(index, result, error, worker):
        video = args.videos[index]
        if error is not None:
            report_failure(video, error)
            return True
        try:
            print(animate_one(video, args, out_dir, result) + f" (on {worker})", flush=True)
        except (bridge.NativeError, animate.AnimateError, RuntimeError, OSError, ValueError) as e:
            report_failure(video, e)
        except Exception as e:  # a bug: still one line, and the batch goes on
            report_failure(video, f"unexpected {type(e).__name__}: {e}")
        return True

    try:
        bridge.analyse_batch([os.path.abspath(v) for v in args.videos], model, params, args.preset or "",
                             args.devices, args.jobs, csv_parts, done, decoder=decoder)
    finally:
        for part in csv_parts:  # videos not reached (the batch refused to start, or stopped)
            if os.path.exists(part):
                os.remove(part)
    return failed[0]


def main(argv):
    args = parse(argv)
    try:
        bridge.native()
    except bridge.NativeError as e:
        print("headless: " + str(e), file=sys.stderr)
        return 1
    if args.render and not shutil.which("ffmpeg"):
        print("headless: --render needs ffmpeg (apt-get install ffmpeg)", file=sys.stderr)
        return 1
    out_dir = os.path.abspath(args.out)  # Blender refuses relative paths when saving
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        print(f"headless: cannot use --out {args.out}: {e.strerror or e}", file=sys.stderr)
        return 1
    if args.summary_dir:
        args.summary_dir = os.path.abspath(args.summary_dir)
        try:
            os.makedirs(args.summary_dir, exist_ok=True)
        except OSError as e:
            print(f"headless: cannot use --summary-dir {args.summary_dir}: {e.strerror or e}", file=sys.stderr)
            return 1
    addon.register()
    try:
        decoder_settings(args)  # bad decoder settings: one error before any video
    except bridge.NativeError as e:
        print(f"headless: {e}", file=sys.stderr)
        return 1
    failed = 0
    if args.devices:
        try:
            failed = run_batch(args, out_dir)
        except bridge.NativeError as e:
            print(f"headless: {e}", file=sys.stderr)
            return 1
        print(f"headless: {len(args.videos) - failed} of {len(args.videos)} videos animated", flush=True)
        return 1 if failed else 0
    for video in args.videos:
        try:
            print(animate_one(video, args, out_dir), flush=True)
        except (bridge.NativeError, animate.AnimateError, RuntimeError, OSError, ValueError) as e:
            failed += 1
            print(f"{os.path.basename(video)}: FAILED: {e}", flush=True)
            write_summary(video, args, out_dir, error=e)
        except Exception as e:  # a bug: still one line, and the batch goes on
            failed += 1
            print(f"{os.path.basename(video)}: FAILED: unexpected {type(e).__name__}: {e}", flush=True)
            write_summary(video, args, out_dir, error=f"unexpected {type(e).__name__}: {e}")
    print(f"headless: {len(args.videos) - failed} of {len(args.videos)} videos animated", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    code = main(argv)
    sys.stdout.flush()
    sys.exit(code)
