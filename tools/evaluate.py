#!/usr/bin/python3
"""Accuracy report: a model's wrist cells against labelled videos, as thesis Tables 6.3 and 6.5.

    /usr/bin/python3 tools/evaluate.py CORPUS_DIR --model M.saslmodel [--report DIR]
    /usr/bin/python3 tools/evaluate.py CORPUS_DIR --model default=M1 --model mod=M2 --model orig=M3
    /usr/bin/python3 tools/evaluate.py VIDEO LABELS [VIDEO LABELS ...] --model M [--presets default,mod]
    /usr/bin/python3 tools/evaluate.py --video V [--video V2 ...] --model M --report DIR   (no labels)
    /usr/bin/python3 tools/evaluate.py --real DIR --model M [--model NAME=M2] [--clips a,b] --report OUT
                                       (real footage: DIR/<clip>.mp4 with DIR/labels/<clip>.csv; tools/real_eval.py)

Options: --split test|train|all (corpus folders only; default test, the held-out subjects),
--subjects s02,s09, --signs Wide,Bye,Free, --limit N (videos), --backend cpu|cuda, --jobs N,
--set NAME=VALUE (extraction parameter), --decoder none,viterbi,posterior,smooth, --sigma S, --smooth-window W,
--montage N (frames), --seed N (montage sampling), --report DIR, --quiet; with --real also --clips a,b,c and
--fallback frame|none.

Per video and preset the video goes through sasl.analyse (the same pipeline as `sasl predict`).
The true cell of a processed frame is sasl.pixel_to_cell(labelled wrist pixel, the face box the
frame was processed with), the face box training uses (make_samples, native/src/io.cpp), so
evaluation and training agree. Metrics over processed frames, per wrist: exact (predicted cell =
true cell) and within one cell (Chebyshev distance <= 1 on the grid: the cell or one of its 8
neighbours). Tables per sign and per subject, one pair of columns per preset (and decoder);
report.md, report.json, a heatmap PNG per preset and decoder, a montage PNG per preset.
See docs/accuracy.md.

Errors (missing files, labels that do not fit the video, a bad model) give one line on stderr
(`evaluate: error: ...`) and exit code 1; bad usage exits 2.
"""
import argparse
import concurrent.futures
import csv
import datetime
import json
import math
import os
import random
import sys
import time

import numpy as np

from sasltools.atomic import atomic_path, atomic_write_text
from sasltools.grid import Grid

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PROG = "evaluate"

SIGN_ORDER = ("Away", "Bye", "Cracker", "Curtains", "Dress", "Eat", "Left", "Light", "Love", "Right", "Run", "We",
              "Why", "Wide", "Free")
WRISTS = ("right", "left")
DECODERS = ("none", "viterbi", "posterior", "smooth")
UNLABELLED_SPLIT = "-"


class EvalError(Exception):
    """Bad input or a failed step: one line on stderr, exit code 1."""


def import_sasl():
    """The native module: $SASL_BUILD_DIR/python, else the source tree's build/python."""
    build = os.environ.get("SASL_BUILD_DIR", os.path.join(ROOT, "build"))
    path = os.path.join(build, "python")
    if path not in sys.path:
        sys.path.insert(0, path)
    try:
        import sasl  # noqa: the compiled module
    except ImportError as e:
        raise EvalError(f"the native module is missing from {path} ({e}); build it (README) or set SASL_BUILD_DIR")
    return sasl


# -------------------------------------------------------------------------------------- decoders
# The reference implementations of the core's decoders (native/src/decoder.cpp), which evaluation
# uses when the module has them; tests/python/test_decoder.py checks that both give the same cells.

class MotionPrior:
    """Transition probabilities between cells for a gap of `step` frames, cached per step: a Gaussian
    in the distance between cell centres, s = sigma * step * 15 / fps, normalised per row, mixed with
    a jump to any cell."""

    def __init__(self, grid, sigma, fps, jump):
        self.d2 = grid.squared_distances().astype(np.float64)
        self.sigma, self.fps, self.jump, self.C = sigma, float(fps or 15.0), jump, grid.cells
        self.cache, self.log_cache = {}, {}

    def transitions(self, step):
        if step not in self.cache:
            s = self.sigma * max(step, 1) * 15.0 / self.fps
            g = np.exp(-self.d2 / (2 * s * s))
            self.cache[step] = (1 - self.jump) * g / g.sum(axis=1, keepdims=True) + self.jump / self.C
        return self.cache[step]

    def log_transitions(self, step):
        if step not in self.log_cache:
            self.log_cache[step] = np.log(np.maximum(self.transitions(step), 1e-300))
        return self.log_cache[step]


def hmm_inputs(who, prob, frames, grid, sigma, fps, jump):
    """The probabilistic decoders' checked inputs: (prob as float64, frame numbers, MotionPrior), the
    prior None for an empty sequence."""
    prob = np.asarray(prob, dtype=np.float64)
    if prob.ndim != 2 or prob.shape[0] == 0:
        return prob, frames, None
    grid = grid or Grid()
    if grid.cells != prob.shape[1]:
        raise EvalError(f"{who}: {prob.shape[1]} probability columns but the grid has {grid.cells} cells")
    if not sigma > 0:
        raise EvalError("--sigma must be more than 0")
    if not 0 <= jump < 1:
        raise EvalError("--jump must be in [0, 1)")
    frames = np.arange(prob.shape[0]) if frames is None else np.asarray(frames)
    return prob, frames, MotionPrior(grid, sigma, fps, jump)


def viterbi(prob, frames=None, grid=None, sigma=1.0, fps=15.0, jump=0.01, floor=1e-6):
    """Most likely cell sequence given per-frame cell probabilities and a motion prior.

    prob: (T, C) per processed frame (C = grid cells, column c = cell c+1). frames: (T,) video frame
    numbers of those rows (gaps between processed frames widen the prior), default 0..T-1.
    Transition cell i -> j: a Gaussian in the grid distance d(i, j) between the cell centres, with
    s = sigma * elapsed frames * 15 / fps (sigma in cells per 1/15 s, the thesis's frame interval),
    normalised over j, mixed with a jump to any cell: A(i, j) = (1 - jump) g(i, j) / sum_j g(i, j)
    + jump / C, so a fast real move costs a bounded amount. Emissions: log max(p, floor) (the
    SVM's probabilities taken as scaled likelihoods); uniform start. Returns (T,) cells 1..C."""
    prob, frames, prior = hmm_inputs("viterbi", prob, frames, grid, sigma, fps, jump)
    if prior is None:
        return np.zeros(0, dtype=np.int32)
    T, C = prob.shape
    log_transitions = prior.log_transitions

    logp = np.log(np.maximum(prob, floor))
    delta = logp[0].copy()
    back = np.zeros((T, C), dtype=np.int32)
    cols = np.arange(C)
    for t in range(1, T):
        scores = delta[:, None] + log_transitions(int(frames[t] - frames[t - 1]))  # from x to
        back[t] = np.argmax(scores, axis=0)
        delta = scores[back[t], cols] + logp[t]
    path = np.zeros(T, dtype=np.int32)
    path[-1] = int(np.argmax(delta))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path + 1


def posterior(prob, frames=None, grid=None, sigma=1.0, fps=15.0, jump=0.01, floor=1e-6):
    """Each frame's most likely cell given the whole sequence (forward-backward) under viterbi()'s
    model: the same transitions and emissions, decoded per frame instead of as one path. Forward and
    backward are normalised at every step. Returns (T,) cells 1..C."""
    prob, frames, prior = hmm_inputs("posterior", prob, frames, grid, sigma, fps, jump)
    if prior is None:
        return np.zeros(0, dtype=np.int32)
    T, C = prob.shape
    transitions = prior.transitions

    e = np.maximum(prob, floor)
    alpha = np.zeros((T, C))
    alpha[0] = e[0] / e[0].sum()
    for t in range(1, T):
        a = (alpha[t - 1] @ transitions(int(frames[t] - frames[t - 1]))) * e[t]
        alpha[t] = a / a.sum()
    beta = np.full((T, C), 1.0 / C)
    for t in range(T - 1, 0, -1):
        b = transitions(int(frames[t] - frames[t - 1])) @ (e[t] * beta[t])
        beta[t - 1] = b / b.sum()
    return np.argmax(alpha * beta, axis=1).astype(np.int32) + 1


def smooth_holds(cells, frames=None, window=5):
    """A majority filter that keeps holds: each processed frame takes the cell that a strict
    majority of the window (window processed frames centred on it, within window video frames)
    agrees on; without a majority (the hand is moving) the frame keeps its own cell. An isolated
    flip inside a hold is removed, a hold and a steady motion are left as they are."""
    cells = np.asarray(cells, dtype=np.int32)
    T = len(cells)
    frames = np.arange(T) if frames is None else np.asarray(frames)
    k = max(int(window) // 2, 1)
    out = cells.copy()
    for t in range(T):
        lo, hi = max(0, t - k), min(T, t + k + 1)
        near = [cells[i] for i in range(lo, hi) if abs(int(frames[i]) - int(frames[t])) <= 2 * k]
        values, counts = np.unique(near, return_counts=True)
        best = int(np.argmax(counts))
        if counts[best] > k:  # a strict majority of a full window
            out[t] = values[best]
    return out


def decode(decoder, cells, prob, frames, grid, fps, sigma, window, jump=0.01):
    if decoder == "none":
        return np.asarray(cells, dtype=np.int32)
    if decoder == "viterbi":
        return viterbi(prob, frames, grid, sigma=sigma, fps=fps, jump=jump)
    if decoder == "posterior":
        return posterior(prob, frames, grid, sigma=sigma, fps=fps, jump=jump)
    if decoder == "smooth":
        return smooth_holds(cells, frames, window)
    raise EvalError(f"unknown decoder '{decoder}' (choose from {', '.join(DECODERS)})")


# ---------------------------------------------------------------------------------------- inputs

def read_labels(path):
    """Labels CSV (docs/formats.md): frame,right_x,right_y,left_x,left_y[,face_x,face_y,face_w,face_h]
    in pixels, or frame,right_cell,left_cell. Returns {frame: dict}; frames with empty values are
    left out. Raises EvalError naming the file and line."""
    if not os.path.isfile(path):
        raise EvalError(f"labels '{path}' not found")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise EvalError(f"labels '{path}' is empty")
    header = [h.strip() for h in rows[0]]
    col = {h: i for i, h in enumerate(header)}
    pixels = all(k in col for k in ("right_x", "right_y", "left_x", "left_y"))
    cells = all(k in col for k in ("right_cell", "left_cell"))
    if "frame" not in col or not (pixels or cells):
        raise EvalError(f"labels '{path}' line 1: need columns frame,right_x,right_y,left_x,left_y or "
                        "frame,right_cell,left_cell")
    has_face = all(k in col for k in ("face_x", "face_y", "face_w", "face_h"))
    out = {}
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue

        def num(name, row=row, line_no=line_no):
            i = col[name]
            t = row[i].strip() if i < len(row) else ""
            if t == "":
                return None
            try:
                v = float(t)
            except ValueError:
                raise EvalError(f"labels '{path}' line {line_no}: {name} '{t}' is not a number") from None
            if not math.isfinite(v):
                raise EvalError(f"labels '{path}' line {line_no}: {name} '{t}' is not a finite number")
            return v

        frame = num("frame")
        if frame is None or frame < 0 or frame != int(frame):
            raise EvalError(f"labels '{path}' line {line_no}: frame must be a whole number >= 0")
        frame = int(frame)
        if frame in out:
            raise EvalError(f"labels '{path}' line {line_no}: frame {frame} is labelled twice")
        lab = {}
        if pixels:
            v = [num(k) for k in ("right_x", "right_y", "left_x", "left_y")]
            if all(x is not None for x in v):
                lab["pixels"] = v
            elif any(x is not None for x in v):
                raise EvalError(f"labels '{path}' line {line_no}: some wrist columns are empty")
        if "pixels" not in lab and cells:
            r, l = num("right_cell"), num("left_cell")
            if r is not None and l is not None:
                if r < 1 or l < 1 or r != int(r) or l != int(l):
                    raise EvalError(f"labels '{path}' line {line_no}: cells must be whole numbers 1 or more")
                lab["cells"] = (int(r), int(l))
        if has_face:
            f = [num(k) for k in ("face_x", "face_y", "face_w", "face_h")]
            if all(x is not None for x in f) and f[2] > 0 and f[3] > 0:
                lab["face"] = f
        if lab:
            out[frame] = lab
    if not any("pixels" in v or "cells" in v for v in out.values()):
        raise EvalError(f"labels '{path}' has no labelled frames")
    return out


def read_meta(video):
    """<stem>.json beside the video (corpus metadata), or {}."""
    path = os.path.splitext(video)[0] + ".json"
    if not os.path.isfile(path):
        return {}
    try:
        with open(path) as fh:
            m = json.load(fh)
    except (OSError, ValueError) as e:
        raise EvalError(f"metadata '{path}' is unreadable: {e}") from None
    return m if isinstance(m, dict) else {}


def make_item(video, labels, meta):
    stem = os.path.splitext(os.path.basename(video))[0]
    return {"name": stem, "video": video, "labels": labels,
            "subject": str(meta.get("subject", stem)), "sign": str(meta.get("sign", "-")),
            "split": str(meta.get("split", UNLABELLED_SPLIT if labels is None else "?")),
            "tone": str(meta.get("skin_tone", "")), "seed": meta.get("seed", ""),
            "fps_meta": meta.get("fps"), "size": meta.get("size", "")}


def scan_corpus(folder):
    """Videos of a corpus folder: its index.csv, or every <stem>.json with its .mp4 and .csv."""
    if not os.path.isdir(folder):
        raise EvalError(f"corpus folder '{folder}' not found")
    index = os.path.join(folder, "index.csv")
    items = []
    if os.path.isfile(index):
        with open(index, newline="") as fh:
            rows = list(csv.DictReader(fh))
        for n, row in enumerate(rows, start=2):
            if not row.get("video") or not row.get("labels"):
                raise EvalError(f"'{index}' line {n}: needs video and labels columns")
            video = os.path.join(folder, row["video"])
            labels = os.path.join(folder, row["labels"])
            meta = read_meta(video)
            for k in ("subject", "split", "sign", "seed", "fps"):
                if row.get(k) and k not in meta:
                    meta[k] = row[k]
            items.append(make_item(video, labels, meta))
    else:
        for name in sorted(os.listdir(folder)):
            if not name.endswith(".json") or name.startswith("."):
                continue
            st = os.path.join(folder, name[:-5])
            if not (os.path.isfile(st + ".mp4") and os.path.isfile(st + ".csv")):
                continue  # not finished rendering (the .mp4 is written last)
            meta = read_meta(st + ".mp4")
            if "subject" not in meta or "sign" not in meta:
                continue
            items.append(make_item(st + ".mp4", st + ".csv", meta))
    if not items:
        raise EvalError(f"no videos in '{folder}' (no index.csv and no finished <stem>.json/.mp4/.csv)")
    return items


def parse_list(text):
    return [t.strip() for t in text.split(",") if t.strip()] if text else []


def select_items(args):
    items = []
    if args.video:
        if args.inputs:
            raise EvalError("--video (unlabelled) cannot be combined with labelled inputs")
        for v in args.video:
            items.append(make_item(v, None, read_meta(v)))
    elif len(args.inputs) == 1 and os.path.isdir(args.inputs[0]):
        items = scan_corpus(args.inputs[0])
        if args.split != "all":
            items = [i for i in items if i["split"] == args.split]
            if not items:
                raise EvalError(f"no '{args.split}' videos in '{args.inputs[0]}' (try --split all)")
    elif args.inputs:
        if len(args.inputs) % 2:
            raise EvalError("give a corpus folder, or VIDEO LABELS pairs (an odd number of files was given)")
        for v, l in zip(args.inputs[::2], args.inputs[1::2]):
            if not l.lower().endswith(".csv"):
                raise EvalError(f"'{l}' should be the labels CSV of '{v}' (VIDEO LABELS pairs)")
            items.append(make_item(v, l, read_meta(v)))
    else:
        raise EvalError("nothing to evaluate: give a corpus folder, VIDEO LABELS pairs or --video V")
    subjects, signs = parse_list(args.subjects), parse_list(args.signs)
    if subjects:
        items = [i for i in items if i["subject"] in subjects]
    if signs:
        items = [i for i in items if i["sign"] in signs]
    if not items:
        raise EvalError("no videos left after the --subjects / --signs filters")
    if args.limit:
        items = items[:args.limit]
    for i in items:
        if not os.path.isfile(i["video"]):
            raise EvalError(f"video '{i['video']}' not found")
        if i["labels"] is not None:
            if not os.path.isfile(i["labels"]):
                raise EvalError(f"labels '{i['labels']}' not found (for video '{i['video']}')")
            i["label_rows"] = read_labels(i["labels"])  # bad labels fail before the long part
    return items


def parse_models(sasl, args):
    """[(preset label, path, Model)]: --model PRESET=M (one per preset) or --model M [--presets ...]."""
    presets = list(sasl.presets())
    specs = []
    for spec in args.model or []:
        key, sep, path = spec.partition("=")
        if sep and key in presets:
            specs.append((key, path))
        elif sep and not os.path.exists(spec):
            raise EvalError(f"--model {spec}: '{key}' is not a preset ({', '.join(presets)})")
        else:
            specs.append((None, spec))
    if not specs:
        raise EvalError("--model is required (a .saslmodel file, or PRESET=FILE per preset)")
    if any(k is None for k, _ in specs) and len(specs) > 1:
        raise EvalError("with several --model options each needs its preset: --model default=A --model mod=B")
    cache = {}

    def load(path):
        if path not in cache:
            if not os.path.isfile(path):
                raise EvalError(f"model '{path}' not found")
            try:
                cache[path] = sasl.Model.load(path)
            except sasl.Error as e:
                raise EvalError(str(e)) from None
        return cache[path]

    out = []
    if specs[0][0] is None:
        path = specs[0][1]
        model = load(path)
        for p in parse_list(args.presets) or [model.preset]:
            if p not in presets:
                raise EvalError(f"--presets: unknown preset '{p}' ({', '.join(presets)})")
            out.append((p, path, model))
    else:
        if args.presets:
            raise EvalError("--presets goes with a single --model M; with PRESET=M give one --model per preset")
        for key, path in specs:
            if any(k == key for k, _, _ in out):
                raise EvalError(f"--model {key}= given twice")
            out.append((key, path, load(path)))
    return out


def parse_sets(items):
    out = {}
    for s in items or []:
        k, sep, v = s.partition("=")
        if not sep or not k:
            raise EvalError(f"--set {s}: expected NAME=VALUE")
        out[k] = v
    return out


# ------------------------------------------------------------------------------------ evaluation

def face_iou(a, b):
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    if aw <= 0 or ah <= 0 or bw <= 0 or bh <= 0:
        return 0.0
    ix = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    iy = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    inter = ix * iy
    return inter / (aw * ah + bw * bh - inter)


def faces_used(result):
    """Per-frame face box each frame was processed with (the module's 'faces_used': what training
    turns label pixels into cells with). It cannot be rebuilt from the detections alone since the
    steadied face size (face_size_window), so a module without it is refused."""
    if "faces_used" not in result:
        raise EvalError("this sasl module does not report faces_used: rebuild it (cmake --build build)")
    return np.asarray(result["faces_used"])


def true_cells(sasl, grid, lab, face):
    if "pixels" in lab:
        rx, ry, lx, ly = lab["pixels"]
        f = tuple(float(v) for v in face)
        if grid.is_default():  # the very function training uses
            return sasl.pixel_to_cell(rx, ry, f), sasl.pixel_to_cell(lx, ly, f)
        return grid.pixel_to_cell(rx, ry, f), grid.pixel_to_cell(lx, ly, f)
    r, l = lab["cells"]
    if r > grid.cells or l > grid.cells:
        raise EvalError(f"label cell outside 1..{grid.cells}")
    return r, l


def analyse_video(sasl, item, preset, model, model_preset, opts):
    """One video under one preset through sasl.analyse, every decoder of opts run over its processed
    frames. Returns a dict: out (frame and face counts, fps, size, seconds), pf (the processed frame
    numbers), decoded ({decoder: {wrist: cells per processed frame}}), and per video frame: faces
    (detections), found, used (the face box each frame was processed with; width 0 where none), n."""
    grid = Grid.of_model(model)
    try:
        r = sasl.analyse(item["video"], model, preset="" if preset == model_preset else preset,
                         params=opts["params"], backend=opts["backend"])
    except sasl.Error as e:
        raise EvalError(f"{item['video']}: {e}") from None
    n = int(r["frame_count"])
    processed = np.asarray(r["processed"], dtype=bool)
    faces = np.asarray(r["faces"])
    found = np.asarray(r["face_found"], dtype=bool)
    used = faces_used(r)
    out = {"frames": n, "processed": int(processed.sum()), "faces_detected": int(found.sum()),
           "fps": float(r["fps"]), "width": int(r["width"]), "height": int(r["height"]),
           "seconds": float(r["seconds"]), "labelled_faces": 0, "faces_found": 0}
    pf = np.flatnonzero(processed)
    raw = {"right": np.asarray(r["right_cell"])[pf], "left": np.asarray(r["left_cell"])[pf]}
    prob = {w: np.asarray(r[w + "_prob"])[pf] if w + "_prob" in r else None for w in WRISTS}
    # Decoders run over every processed frame of the video (the sequence the model saw).
    decoded = {}
    for dec in opts["decoders"]:
        cells = {}
        for w in WRISTS:
            if dec in ("viterbi", "posterior") and prob[w] is None:
                raise EvalError("the module returned no per-cell probabilities; the Viterbi decoder needs them")
            if hasattr(sasl, "decode"):  # the core's decoder, as `sasl predict --decoder` and the add-on run it
                settings = {"decoder": dec, "prior_sigma": repr(float(opts["sigma"])),
                            "prior_jump": repr(float(opts["jump"])), "smooth_window": str(int(opts["window"]))}
                try:
                    cells[w] = np.asarray(sasl.decode(raw[w], prob[w], pf, out["fps"], settings, model), dtype=np.int32)
                except sasl.Error as e:
                    raise EvalError(str(e)) from None
            else:  # an older build: the reference implementation here
                cells[w] = decode(dec, raw[w], prob[w], pf, grid, out["fps"], opts["sigma"], opts["window"],
                                  opts["jump"])
        decoded[dec] = cells
    return {"out": out, "pf": pf, "decoded": decoded, "faces": faces, "found": found, "used": used, "n": n}


def evaluate_video(sasl, item, preset, model, model_preset, opts):
    """One video under one preset: analyse it, pair processed frames with labels, decode.

    Returns a dict with the frame counts, face detection counts, and per processed labelled frame:
    frame numbers, face boxes used, true cells, and the cells of every decoder."""
    grid = Grid.of_model(model)
    a = analyse_video(sasl, item, preset, model, model_preset, opts)
    out, pf, decoded, faces, found, used, n = (a[k] for k in ("out", "pf", "decoded", "faces", "found", "used", "n"))
    if item["labels"] is None:
        out.update(frame=pf, face=used[pf], pred=decoded, labelled=False)
        return out
    labels = item.get("label_rows") or read_labels(item["labels"])
    last = max(labels)
    if last >= n:
        raise EvalError(f"labels '{item['labels']}' have frame {last} but video '{item['video']}' has {n} frames "
                        "(labels of another video?)")
    # Face detection against the labelled face boxes (all frames, processed or not).
    for i in range(n):
        lab = labels.get(i)
        if lab and "face" in lab:
            out["labelled_faces"] += 1
            if found[i] and face_iou(faces[i], lab["face"]) >= 0.5:
                out["faces_found"] += 1
    keep, truth, agree = [], {"right": [], "left": []}, 0
    for k, i in enumerate(pf):
        lab = labels.get(int(i))
        if not lab or not ("pixels" in lab or "cells" in lab):
            continue
        rc, lc = true_cells(sasl, grid, lab, used[i])
        keep.append(k)
        truth["right"].append(rc)
        truth["left"].append(lc)
        if "pixels" in lab and "face" in lab:
            agree += (rc, lc) == true_cells(sasl, grid, lab, lab["face"])
    keep = np.asarray(keep, dtype=np.int64)
    frames = pf[keep]
    out.update(frame=frames, face=used[frames], labelled=True, label_face_agree=agree,
               truth={w: np.asarray(truth[w], dtype=np.int32) for w in WRISTS},
               pred={d: {w: c[w][keep] for w in WRISTS} for d, c in decoded.items()})
    return out


def counts_of(grid, truth, pred):
    """Frames, exact and within-one counts per wrist and for both wrists at once."""
    n = len(truth["right"])
    c = {"n": n}
    hit, near = {}, {}
    for w in WRISTS:
        d = grid.chebyshev(truth[w], pred[w]) if n else np.zeros(0, dtype=int)
        hit[w], near[w] = d == 0, d <= 1
        c[w] = {"exact": int(hit[w].sum()), "within1": int(near[w].sum())}
    c["both"] = {"exact": int((hit["right"] & hit["left"]).sum()), "within1": int((near["right"] & near["left"]).sum())}
    return c


def add_counts(a, b):
    if a is None:
        return json.loads(json.dumps(b))
    a["n"] += b["n"]
    for k in ("right", "left", "both"):
        for m in ("exact", "within1"):
            a[k][m] += b[k][m]
    return a


def pct(num, den):
    return 100.0 * num / den if den else None


def metrics_of(c):
    """Percentages from counts: right/left/mean/both for exact and within one."""
    out = {"n": c["n"]}
    for m in ("exact", "within1"):
        r, l, b = (pct(c[k][m], c["n"]) for k in ("right", "left", "both"))
        out[m] = {"right": r, "left": l, "mean": None if r is None else (r + l) / 2, "both": b}
    return out


def sign_key(s):
    return (SIGN_ORDER.index(s) if s in SIGN_ORDER else len(SIGN_ORDER), s)


def aggregate(items, results, configs, grids):
    """Per sign and per subject tables from per-video results: {config: rows}."""
    per_sign, per_subject, heat = {}, {}, {}
    for cfg in configs:
        preset, dec = cfg
        grid = grids[preset]
        groups = {"sign": {}, "subject": {}}
        cells = grid.cells
        hm = {w: {"n": np.zeros(cells, int), "wrong": np.zeros(cells, int), "dist": np.zeros(cells, float)}
              for w in WRISTS}
        for idx, item in enumerate(items):
            res = results[(idx, preset)]
            c = counts_of(grid, res["truth"], res["pred"][dec])
            for w in WRISTS:
                t = res["truth"][w]
                if len(t):
                    d = grid.chebyshev(t, res["pred"][dec][w])
                    np.add.at(hm[w]["n"], t - 1, 1)
                    np.add.at(hm[w]["wrong"], t - 1, (d > 0).astype(int))
                    np.add.at(hm[w]["dist"], t - 1, d.astype(float))
            for kind, key in (("sign", item["sign"]), ("subject", item["subject"])):
                g = groups[kind].setdefault(key, {"videos": 0, "frames": 0, "processed": 0, "labelled_faces": 0,
                                                  "faces_found": 0, "faces_detected": 0, "counts": None,
                                                  "split": item["split"], "tone": item["tone"]})
                g["videos"] += 1
                for k in ("frames", "processed", "labelled_faces", "faces_found", "faces_detected"):
                    g[k] += res[k]
                g["counts"] = add_counts(g["counts"], c)
        for kind, target, order in (("sign", per_sign, sign_key), ("subject", per_subject, str)):
            rows = []
            for key in sorted(groups[kind], key=order):
                g = groups[kind][key]
                row = {kind: key, "videos": g["videos"], "frames": g["frames"], "processed": g["processed"],
                       "faces_detected": g["faces_detected"], "labelled_faces": g["labelled_faces"],
                       "faces_found": g["faces_found"], "face_rate": pct(g["faces_found"], g["labelled_faces"])}
                if kind == "subject":
                    row["split"], row["tone"] = g["split"], g["tone"]
                row.update(metrics_of(g["counts"]))
                rows.append(row)
            target[cfg] = rows
        heat[cfg] = hm
    return per_sign, per_subject, heat


def summary_rows(rows, kind):
    """Mean (and SD) over the table's rows, Free left out of the sign mean when real signs are
    there, and the pooled figure over every frame."""
    use = rows
    if kind == "sign" and any(r["sign"] != "Free" for r in rows):
        use = [r for r in rows if r["sign"] != "Free"]
    out = {}
    for stat in ("mean", "sd"):
        s = {}
        for m in ("exact", "within1"):
            s[m] = {}
            for w in ("right", "left", "mean", "both"):
                vals = [r[m][w] for r in use if r[m][w] is not None]
                if not vals:
                    s[m][w] = None
                elif stat == "mean":
                    s[m][w] = float(np.mean(vals))
                else:
                    s[m][w] = float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0
        s["rows"] = len(use)
        out[stat] = s
    tot = {k: sum(r[k] for r in rows) for k in ("frames", "processed", "faces_detected", "labelled_faces",
                                                "faces_found", "n")}
    out["all"] = tot
    return out


def pooled(rows):
    """Pooled percentages over all frames of the rows (weighted by frames)."""
    out = {"n": sum(r["n"] for r in rows)}
    for m in ("exact", "within1"):
        out[m] = {}
        for w in ("right", "left", "mean", "both"):
            num = sum(r[m][w] * r["n"] for r in rows if r[m][w] is not None)
            out[m][w] = num / out["n"] if out["n"] else None
    return out


# ---------------------------------------------------------------------------------------- tables

def cfg_name(cfg):
    preset, dec = cfg
    return preset if dec == "none" else f"{preset}+{dec}"


def fmt(v, digits=1):
    return "-" if v is None else f"{v:.{digits}f}"


def fmt_delta(v, base):
    if v is None:
        return "-"
    if base is None:
        return fmt(v)
    d = round(v - base, 1) + 0.0  # no "-0.0"
    return f"{v:.1f} ({d:+.1f})"


def md_table(header, rows, align=None):
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) if rows else len(str(h)) for i, h in enumerate(header)]
    align = align or ["l"] + ["r"] * (len(header) - 1)

    def line(cells):
        out = []
        for c, w, a in zip(cells, widths, align):
            out.append(str(c).ljust(w) if a == "l" else str(c).rjust(w))
        return "| " + " | ".join(out) + " |"

    sep = "|" + "|".join(("-" * (w + 1) + ":" if a == "r" else ":" + "-" * (w + 1))
                         for w, a in zip(widths, align)) + "|"
    return "\n".join([line(header), sep] + [line(r) for r in rows])


def compact_table(kind, tables, configs):
    """Thesis layout (Tables 6.3 / 6.5): one row per sign or subject, per preset (and decoder) the
    exact and within-one percentages, mean of both wrists; a decoder's cell adds its difference to
    the same preset without decoder."""
    first = tables[configs[0]]
    keys = [r[kind] for r in first]
    header = [kind.capitalize()]
    if kind == "subject":
        header += ["split", "skin tone"]
    for cfg in configs:
        header += [f"{cfg_name(cfg)} exact %", f"{cfg_name(cfg)} ±1 %"]
    body = []

    def cells_for(get):
        out = []
        for cfg in configs:
            base = get((cfg[0], "none")) if cfg[1] != "none" and (cfg[0], "none") in tables else None
            cur = get(cfg)
            for m in ("exact", "within1"):
                v = cur[m]["mean"] if cur else None
                b = base[m]["mean"] if base else None
                out.append(fmt_delta(v, b) if cfg[1] != "none" else fmt(v))
        return out

    for i, key in enumerate(keys):
        row = [key]
        if kind == "subject":
            row += [first[i]["split"], first[i]["tone"] or "-"]
        row += cells_for(lambda cfg, i=i: tables[cfg][i])
        body.append(row)
    summ = {cfg: summary_rows(tables[cfg], kind) for cfg in configs}
    pad = ["", ""] if kind == "subject" else []
    label = "Mean over signs" if kind == "sign" else "Mean over subjects"
    if kind == "sign" and any(k == "Free" for k in keys) and len(keys) > 1:
        label += " (Free left out)"
    body.append([f"**{label}**"] + pad + cells_for(lambda cfg: summ[cfg]["mean"]))
    if kind == "subject" and len(keys) > 1:
        body.append(["SD over subjects"] + pad + cells_for(lambda cfg: summ[cfg]["sd"]))
    body.append(["All frames (pooled)"] + pad + cells_for(lambda cfg: pooled(tables[cfg])))
    align = ["l"] + (["l", "l"] if kind == "subject" else []) + ["r"] * (2 * len(configs))
    return md_table(header, body, align)


def detail_table(kind, rows, with_faces):
    """One preset and decoder: frames, processed, (faces), right / left / mean / both."""
    header = [kind.capitalize()]
    if kind == "subject":
        header += ["split", "skin tone"]
    header += ["videos", "frames", "processed", "labelled"]
    if with_faces:
        header += ["faces detected", "faces found"]
    header += ["exact R", "exact L", "exact mean", "exact both", "±1 R", "±1 L", "±1 mean", "±1 both"]
    body = []
    for r in rows:
        row = [r[kind]] + ([r["split"], r["tone"] or "-"] if kind == "subject" else [])
        row += [r["videos"], r["frames"], r["processed"], r["n"]]
        if with_faces:
            row.append(f"{r['faces_detected']} ({pct(r['faces_detected'], r['frames']):.1f}%)" if r["frames"] else "-")
            row.append("-" if r["face_rate"] is None
                       else f"{r['faces_found']}/{r['labelled_faces']} ({r['face_rate']:.1f}%)")
        row += [fmt(r[m][w]) for m in ("exact", "within1") for w in ("right", "left", "mean", "both")]
        body.append(row)
    s = summary_rows(rows, kind)
    p = pooled(rows)
    a = s["all"]
    pad = ["", ""] if kind == "subject" else []
    fr = pct(a["faces_found"], a["labelled_faces"])
    fd = pct(a["faces_detected"], a["frames"])
    tail = ([f"{a['faces_detected']} ({fd:.1f}%)" if fd is not None else "-",
             f"{a['faces_found']}/{a['labelled_faces']} ({fr:.1f}%)" if fr is not None else "-"] if with_faces else [])
    mean_label = "**Mean**" + (" (Free left out)" if kind == "sign" and len(s["mean"]) and s["mean"]["rows"] < len(rows)
                               else "")
    body.append([mean_label] + pad + ["", "", "", ""] + (["", ""] if with_faces else []) +
                [fmt(s["mean"][m][w]) for m in ("exact", "within1") for w in ("right", "left", "mean", "both")])
    body.append(["All frames"] + pad + [sum(r["videos"] for r in rows), a["frames"], a["processed"], a["n"]] + tail +
                [fmt(p[m][w]) for m in ("exact", "within1") for w in ("right", "left", "mean", "both")])
    text_cols = 3 if kind == "subject" else 1
    align = ["l"] * text_cols + ["r"] * (len(header) - text_cols)
    return md_table(header, body, align)


# -------------------------------------------------------------------------------------- pictures

def atomic_imwrite(path, img, params=None):
    import cv2
    with atomic_path(path, suffix=os.path.splitext(path)[1]) as tmp:  # OpenCV picks the format by extension
        if not cv2.imwrite(tmp, img, params or []):
            raise EvalError(f"cannot write '{path}'")


def colour(v, vmax):
    """BGR for v in [0, vmax] on OpenCV's 'inferno'-like ramp reversed: light = good, dark red = bad."""
    import cv2
    t = 0.0 if vmax <= 0 else min(max(v / vmax, 0.0), 1.0)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(1, -1), cv2.COLORMAP_INFERNO)[0]
    return tuple(int(c) for c in lut[int(round((1 - t * 0.85) * 255))])


def draw_heatmap(grid, hm, title):
    """Four panels: the share of frames not exact per true cell (right, left) and the mean
    Chebyshev distance (right, left); grey where the wrist never was; the face drawn in white."""
    import cv2
    cs = 46
    gw, gh = grid.cols * cs, grid.rows * cs
    pad, top = 24, 70
    panels = [("not exact (% of frames)", "wrong", 100.0), ("mean distance (cells)", "dist", 3.0)]
    W = pad + 2 * (gw + pad)
    gap = 95
    H = top + len(panels) * (gh + gap) + 40
    img = np.full((H, W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (pad, 30), font, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
    for pi, (label, key, vmax) in enumerate(panels):
        y0 = top + pi * (gh + gap)
        for wi, w in enumerate(WRISTS):
            x0 = pad + wi * (gw + pad)
            cv2.putText(img, f"{w} wrist: {label}", (x0, y0 - 8), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
            n = hm[w]["n"]
            for c in range(grid.cells):
                col, row = c % grid.cols, c // grid.cols
                p0 = (x0 + col * cs, y0 + row * cs)
                p1 = (p0[0] + cs - 1, p0[1] + cs - 1)
                if n[c] == 0:
                    cv2.rectangle(img, p0, p1, (215, 215, 215), -1)
                    continue
                v = 100.0 * hm[w]["wrong"][c] / n[c] if key == "wrong" else hm[w]["dist"][c] / n[c]
                bg = colour(v, vmax)
                cv2.rectangle(img, p0, p1, bg, -1)
                lum = 0.114 * bg[0] + 0.587 * bg[1] + 0.299 * bg[2]
                fg = (0, 0, 0) if lum > 110 else (255, 255, 255)
                text = f"{v:.0f}" if key == "wrong" else f"{v:.1f}"
                cv2.putText(img, text, (p0[0] + 4, p0[1] + 20), font, 0.45, fg, 1, cv2.LINE_AA)
                cv2.putText(img, f"n{n[c]}", (p0[0] + 4, p0[1] + 38), font, 0.32, fg, 1, cv2.LINE_AA)
            for i in range(grid.cols + 1):
                cv2.line(img, (x0 + i * cs, y0), (x0 + i * cs, y0 + gh), (150, 150, 150), 1)
            for j in range(grid.rows + 1):
                cv2.line(img, (x0, y0 + j * cs), (x0 + gw, y0 + j * cs), (150, 150, 150), 1)
            # the face: centred origin_left cells from the left, origin_up from the top, 1/cell_per_face cells wide
            fw = cs / grid.cell_per_face
            fc = (x0 + grid.origin_left * cs, y0 + grid.origin_up * cs)
            cv2.ellipse(img, (int(fc[0]), int(fc[1])), (int(fw / 2), int(fw * 0.6)), 0, 0, 360, (255, 255, 255), 2,
                        cv2.LINE_AA)
            cv2.ellipse(img, (int(fc[0]), int(fc[1])), (int(fw / 2), int(fw * 0.6)), 0, 0, 360, (0, 0, 0), 1,
                        cv2.LINE_AA)
        # legend
        lx, ly = pad, y0 + gh + 14
        for i in range(200):
            cv2.line(img, (lx + i, ly), (lx + i, ly + 12), colour(i / 199 * vmax, vmax), 1)
        cv2.rectangle(img, (lx, ly), (lx + 200, ly + 12), (0, 0, 0), 1)
        unit = "%" if key == "wrong" else " cells"
        cv2.putText(img, f"0{unit}", (lx, ly + 28), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{vmax:g}{unit}{'+' if key == 'dist' else ''}", (lx + 170, ly + 28), font, 0.4, (0, 0, 0),
                    1, cv2.LINE_AA)
    cv2.putText(img, "per true cell; grey: no frames; number: value, n: frames; white oval: the face; "
                "right = signer's right (image left)", (pad, H - 30), font, 0.42, (60, 60, 60), 1, cv2.LINE_AA)
    return img


def read_frames(video, wanted):
    """{frame: BGR image} for the wanted frame numbers (decoded in order)."""
    import cv2
    out = {}
    if not wanted:
        return out
    cap = cv2.VideoCapture(video)
    last = max(wanted)
    i = 0
    while i <= last:
        ok, img = cap.read()
        if not ok:
            break
        if i in wanted:
            out[i] = img
        i += 1
    cap.release()
    return out


def pick_samples(items, results, preset, count, seed):
    """Up to count (video index, row) pairs spread over videos, signs first, then frames."""
    rng = random.Random(seed)
    by_sign = {}
    for idx, item in enumerate(items):
        if len(results[(idx, preset)]["frame"]):
            by_sign.setdefault(item["sign"], []).append(idx)
    for v in by_sign.values():
        rng.shuffle(v)
    order = []
    signs = sorted(by_sign, key=sign_key)
    while any(by_sign.values()):
        for s in signs:
            if by_sign[s]:
                order.append(by_sign[s].pop())
    if not order:
        return []
    picks = []
    per_video = max(1, math.ceil(count / len(order)))
    for idx in order:
        rows = len(results[(idx, preset)]["frame"])
        k = min(per_video, rows)
        for j in range(k):
            lo, hi = rows * j // k, max(rows * (j + 1) // k - 1, rows * j // k)
            picks.append((idx, rng.randint(lo, hi)))
    picks = picks[:count] if len(order) >= count else picks
    return sorted(picks[:count], key=lambda p: (sign_key(items[p[0]]["sign"]), items[p[0]]["name"], p[1]))


def draw_montage(items, results, preset, decoders, grid, count, seed, title):
    """Tiles of sampled frames: face box (yellow), grid outline (grey), true cells (green),
    predicted cells (red; a decoder's in magenta), labels in the corner."""
    import cv2
    picks = pick_samples(items, results, preset, count, seed)
    if not picks:
        return None
    tw, th = 320, 240
    ncol = 4
    nrow = math.ceil(len(picks) / ncol)
    legend_h, title_h = 30, 34
    img = np.full((title_h + nrow * th + legend_h, ncol * tw, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (8, 23), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    wanted = {}
    for idx, row in picks:
        wanted.setdefault(idx, set()).add(int(results[(idx, preset)]["frame"][row]))
    frames = {idx: read_frames(items[idx]["video"], w) for idx, w in wanted.items()}
    extra = [d for d in decoders if d != "none"]
    for k, (idx, row) in enumerate(picks):
        res = results[(idx, preset)]
        fno = int(res["frame"][row])
        src = frames[idx].get(fno)
        if src is None:
            continue
        h, w = src.shape[:2]
        s = min(tw / w, th / h)
        tile = np.full((th, tw, 3), 40, np.uint8)
        small = cv2.resize(src, (max(1, int(round(w * s))), max(1, int(round(h * s)))), interpolation=cv2.INTER_AREA)
        ox, oy = (tw - small.shape[1]) // 2, (th - small.shape[0]) // 2
        tile[oy:oy + small.shape[0], ox:ox + small.shape[1]] = small

        def P(x, y):
            return int(round(ox + x * s)), int(round(oy + y * s))

        face = tuple(float(v) for v in res["face"][row])
        x0, y0, x1, y1 = grid.outline(face)
        cv2.rectangle(tile, P(x0, y0), P(x1, y1), (170, 170, 170), 1)
        cv2.rectangle(tile, P(face[0], face[1]), P(face[0] + face[2], face[1] + face[3]), (0, 220, 255), 1)

        def cell_box(cell, col, thick, inset=0):
            if cell < 1:
                return
            a, b, c, d = grid.cell_rect(int(cell), face)
            p0, p1 = P(a, b), P(c, d)
            cv2.rectangle(tile, (p0[0] + inset, p0[1] + inset), (p1[0] - inset, p1[1] - inset), col, thick)

        lines = [f"{items[idx]['name']} f{fno}"]
        for wname in WRISTS:
            tag = "R" if wname == "right" else "L"
            pred = int(res["pred"]["none"][wname][row])
            if res.get("labelled"):
                t = int(res["truth"][wname][row])
                cell_box(t, (0, 200, 0), 2)
                line = f"{tag} true {t} pred {pred}"
            else:
                line = f"{tag} pred {pred}"
            cell_box(pred, (0, 0, 255), 1, 1)
            for d in extra:
                dc = int(res["pred"][d][wname][row])
                cell_box(dc, (255, 0, 255), 1, 3)
                line += f" {d[:3]} {dc}"
            lines.append(line)
        for j, t in enumerate(lines):
            y = 14 + 13 * j
            cv2.putText(tile, t, (4, y), font, 0.38, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(tile, t, (4, y), font, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
        r, c = divmod(k, ncol)
        img[title_h + r * th:title_h + (r + 1) * th, c * tw:(c + 1) * tw] = tile
    ly = title_h + nrow * th + 20
    x = 8
    legend = [((0, 220, 255), "face box used"), ((170, 170, 170), "grid outline (14x12)")]
    if any(results[(i, preset)].get("labelled") for i, _ in picks):
        legend.append(((0, 200, 0), "true cell"))
    legend.append(((0, 0, 255), "predicted cell"))
    if extra:
        legend.append(((255, 0, 255), f"{'/'.join(extra)} cell"))
    for col, text in legend:
        cv2.rectangle(img, (x, ly - 10), (x + 14, ly + 2), col, 2)
        cv2.putText(img, text, (x + 20, ly), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        x += 30 + int(cv2.getTextSize(text, font, 0.42, 1)[0][0])
    return img


# ---------------------------------------------------------------------------------------- driver

def build_parser():
    p = argparse.ArgumentParser(prog=PROG, description="Accuracy report of a wrist model on labelled videos "
                                "(thesis Tables 6.3 and 6.5). See docs/accuracy.md.")
    p.add_argument("inputs", nargs="*", help="a corpus folder, or VIDEO LABELS pairs")
    p.add_argument("--video", action="append", help="an unlabelled video (repeatable): frames, processed, faces, "
                   "montage of predicted cells")
    p.add_argument("--model", action="append",
                   help="M.saslmodel (its own preset) or PRESET=M.saslmodel, one per preset")
    p.add_argument("--presets", "--preset", dest="presets",
                   help="with one --model M: evaluate it under these presets (comma-separated)")
    p.add_argument("--split", choices=("test", "train", "all"), default="test",
                   help="corpus folder: which subjects (default test = the held-out ones)")
    p.add_argument("--subjects", help="only these subjects (comma-separated)")
    p.add_argument("--signs", help="only these signs (comma-separated; Free for free motion)")
    p.add_argument("--limit", type=int, default=0, help="at most N videos")
    p.add_argument("--backend", default="cpu", help="cpu or cuda")
    p.add_argument("--jobs", type=int, default=0, help="videos analysed at once (threads; default: CPUs)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="an extraction parameter (repeatable)")
    p.add_argument("--decoder", default="none", help="none, viterbi, posterior, smooth, comma-separated (default none)")
    p.add_argument("--sigma", type=float, default=1.0, help="Viterbi motion prior: cells per 1/15 s (default 1)")
    p.add_argument("--jump", type=float, default=0.01, help="Viterbi: probability of a jump to any cell (default 0.01)")
    p.add_argument("--smooth-window", type=int, default=5,
                   help="smooth decoder: window in processed frames (default 5)")
    p.add_argument("--montage", type=int, default=None,
                   help="frames in the montage (default 16; 0: none); with --real: frames per clip (default 4)")
    p.add_argument("--seed", type=int, default=1, help="montage sampling seed")
    p.add_argument("--report", help="write report.md, report.json and the PNGs into this folder")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    g = p.add_argument_group("real footage (tools/real_eval.py, docs/accuracy.md)")
    g.add_argument("--real", metavar="DIR", help="score every DIR/<clip>.mp4 against DIR/labels/<clip>.csv (wrist "
                   "pixels; empty = unlabelled), unprocessed frames holding the last prediction")
    g.add_argument("--clips", help="with --real: only these clips (comma-separated stems)")
    g.add_argument("--fallback", choices=("frame", "none"), default=None,
                   help="with --real, for a clip where no face is ever found: 'frame' (default) scores its labels "
                        "in a grid spanning the frame's width from its top edge; 'none' leaves it without true "
                        "cells (every entry a miss, no baseline)")
    return p


def log(args, msg):
    if not args.quiet:
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()


def jsonable(v):
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def run(argv=None):
    """The command; returns (exit code, report dict). Raises EvalError for bad input."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.real is not None:
        if HERE not in sys.path:
            sys.path.insert(0, HERE)
        import real_eval
        return real_eval.run_real(parser, args, argv)
    if args.clips is not None or args.fallback is not None:
        parser.error("--clips and --fallback go with --real DIR")
    if args.montage is None:
        args.montage = 16
    sasl = import_sasl()
    decoders = parse_list(args.decoder) or ["none"]
    for d in decoders:
        if d not in DECODERS:
            raise EvalError(f"--decoder: unknown decoder '{d}' (choose from {', '.join(DECODERS)})")
    if "none" not in decoders:
        decoders.insert(0, "none")
    if args.sigma <= 0:
        raise EvalError("--sigma must be more than 0")
    if not 0 <= args.jump < 1:
        raise EvalError("--jump must be in [0, 1)")
    if args.smooth_window < 3:
        raise EvalError("--smooth-window must be 3 or more")
    if args.backend not in sasl.available_backends():
        raise EvalError(f"backend '{args.backend}' is not available here (available: "
                        f"{', '.join(sasl.available_backends())})")
    models = parse_models(sasl, args)
    items = select_items(args)
    labelled = items[0]["labels"] is not None
    params = parse_sets(args.set)
    grids = {p: Grid.of_model(m) for p, _, m in models}
    for p, path, m in models:
        if p != m.preset:
            log(args, f"note: model '{path}' was trained with preset '{m.preset}'; evaluating it under '{p}' "
                      f"with that preset's extraction parameters")
    opts = {"params": params, "backend": args.backend, "decoders": decoders, "sigma": args.sigma,
            "window": args.smooth_window, "jump": args.jump}
    if args.report:
        os.makedirs(args.report, exist_ok=True)
    jobs = args.jobs if args.jobs > 0 else (os.cpu_count() or 1)
    tasks = [(idx, p, m) for idx in range(len(items)) for p, _, m in models]
    log(args, f"{PROG}: {len(items)} video(s) x {len(models)} preset(s) = {len(tasks)} run(s), {jobs} at a time, "
              f"decoders {','.join(decoders)}")
    t0 = time.time()

    def progress(done, key, res):
        idx, p = key
        msg = f"[{done}/{len(tasks)}] {items[idx]['name']} {p}: {res['frames']} frames, {res['processed']} processed"
        if res.get("labelled"):
            c = counts_of(grids[p], res["truth"], res["pred"]["none"])
            m = metrics_of(c)
            msg += f", {c['n']} labelled, exact {fmt(m['exact']['mean'])}%, ±1 {fmt(m['within1']['mean'])}%"
        log(args, msg + f" ({time.time() - t0:.0f} s)")

    results = run_parallel(jobs, {(idx, p): (evaluate_video, (sasl, items[idx], p, m, m.preset, opts))
                                  for idx, p, m in tasks}, progress)
    configs = [(p, d) for p, _, _ in models for d in decoders]
    report = {"command": " ".join(["tools/evaluate.py"] + list(argv if argv is not None else sys.argv[1:])),
              "created": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
              "sasl_version": getattr(sasl, "__version__", ""), "backend": args.backend,
              "models": {p: {"path": path, "trained_preset": m.preset, "info": m.info, "grid": grids[p].as_dict()}
                         for p, path, m in models},
              "decoders": {"list": decoders, "sigma_cells_per_15th_s": args.sigma, "jump": args.jump,
                           "smooth_window": args.smooth_window},
              "params": params, "split": args.split if len(args.inputs) == 1 else "n/a",
              "configs": [cfg_name(c) for c in configs], "labelled": labelled}
    md = [f"# Accuracy report\n", f"`{report['command']}`\n",
          f"Created {report['created']}, sasl {report['sasl_version']}, backend {args.backend}. "
          f"Models: " + "; ".join(f"{p}: `{path}` (trained with preset {m.preset})" for p, path, m in models) + ".\n"]
    files = {}
    if labelled:
        per_sign, per_subject, heat = aggregate(items, results, configs, grids)
        md.append("Percentages of processed, labelled frames: **exact** = predicted cell is the true cell, "
                  "**±1** = within one cell (the cell or one of its 8 neighbours); mean of the right and left "
                  "wrists. The true cell comes from the labelled wrist pixel and the face box the frame was "
                  "processed with, as in training. " +
                  ("A decoder's cells show, in brackets, the difference to the same preset without it. "
                   if len(decoders) > 1 else "") + "\n")
        md.append("## Per sign (thesis Table 6.3)\n")
        md.append(compact_table("sign", per_sign, configs) + "\n")
        md.append("## Per subject (thesis Table 6.5)\n")
        md.append(compact_table("subject", per_subject, configs) + "\n")
        md.append("## Details per preset\n")
        md.append("R, L: the signer's right and left wrist; mean: of the two; both: frames with both wrists "
                  "right. *labelled*: processed frames with a label (the frames measured). *faces detected*: frames "
                  "where the face detector found a face. *faces found*: frames "
                  "whose detected face overlaps the labelled face box with IoU >= 0.5, of the frames with a "
                  "labelled face box (every frame, processed or not).\n")
        for cfg in configs:
            md.append(f"### {cfg_name(cfg)}: per sign\n")
            md.append(detail_table("sign", per_sign[cfg], with_faces=False) + "\n")
            md.append(f"### {cfg_name(cfg)}: per subject\n")
            md.append(detail_table("subject", per_subject[cfg], with_faces=cfg[1] == "none") + "\n")
        report["per_sign"] = {cfg_name(c): per_sign[c] for c in configs}
        report["per_subject"] = {cfg_name(c): per_subject[c] for c in configs}
        report["summary"] = {cfg_name(c): {"sign": summary_rows(per_sign[c], "sign"),
                                           "subject": summary_rows(per_subject[c], "subject"),
                                           "pooled": pooled(per_sign[c])} for c in configs}
        report["heatmap"] = {cfg_name(c): {w: {"n": heat[c][w]["n"], "not_exact": heat[c][w]["wrong"],
                                                "distance_sum": heat[c][w]["dist"]} for w in WRISTS} for c in configs}
    else:
        header = ["Video", "frames", "processed", "faces detected", "analysis fps"]
        for p, _, _ in models:
            rows = []
            for idx, item in enumerate(items):
                r = results[(idx, p)]
                rows.append([item["name"], r["frames"], f"{r['processed']} ({pct(r['processed'], r['frames']):.1f}%)",
                             f"{r['faces_detected']} ({pct(r['faces_detected'], r['frames']):.1f}%)",
                             f"{r['frames'] / r['seconds']:.1f}" if r["seconds"] > 0 else "-"])
            md.append(f"## {p} (no labels)\n")
            md.append(md_table(header, rows) + "\n")
    report["videos"] = []
    for idx, item in enumerate(items):
        v = {k: item[k] for k in ("name", "video", "labels", "subject", "sign", "split", "tone", "seed")}
        v["presets"] = {}
        for p, _, _ in models:
            r = results[(idx, p)]
            e = {k: r[k] for k in ("frames", "processed", "faces_detected", "labelled_faces", "faces_found", "fps",
                                   "seconds")}
            if r.get("labelled"):
                e["label_face_agree"] = r["label_face_agree"]
                e["decoders"] = {d: metrics_of(counts_of(grids[p], r["truth"], r["pred"][d])) for d in decoders}
            v["presets"][p] = e
        report["videos"].append(v)
    text = "\n".join(md)
    print(text)
    if args.report:
        if labelled:
            md_pics = ["## Pictures\n"]
            for cfg in configs:
                name = f"heatmap_{cfg_name(cfg).replace('+', '_')}.png"
                atomic_imwrite(os.path.join(args.report, name),
                               draw_heatmap(grids[cfg[0]], heat[cfg], f"Error per true cell: {cfg_name(cfg)}"))
                files.setdefault("heatmaps", []).append(name)
                md_pics.append(f"![{name}]({name})\n")
        else:
            md_pics = ["## Pictures\n"]
        if args.montage > 0:
            for p, _, _ in models:
                img = draw_montage(items, results, p, decoders, grids[p], args.montage, args.seed,
                                   f"{p}: sampled processed frames" + (" (green true, red predicted)" if labelled
                                                                      else " (red: predicted cells)"))
                if img is None:
                    continue
                name = f"montage_{p}.png"
                atomic_imwrite(os.path.join(args.report, name), img)
                files.setdefault("montages", []).append(name)
                md_pics.append(f"![{name}]({name})\n")
        report["files"] = files
        atomic_write_text(os.path.join(args.report, "report.md"), text + "\n\n" + "\n".join(md_pics))
        atomic_write_text(os.path.join(args.report, "report.json"), json.dumps(jsonable(report), indent=1) + "\n")
        log(args, f"{PROG}: wrote {os.path.join(args.report, 'report.md')}, report.json and "
                  f"{sum(len(v) for v in files.values())} PNG(s)")
    return 0, report


def run_parallel(jobs, calls, progress):
    """calls: {key: (function, args)} run on `jobs` threads (the module releases the GIL); progress(done,
    key, result) as each finishes. Returns {key: result}; the first error cancels the rest and is raised."""
    results = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = {pool.submit(fn, *a): key for key, (fn, a) in calls.items()}
        try:
            for fut in concurrent.futures.as_completed(futs):
                key = futs[fut]
                results[key] = fut.result()
                progress(len(results), key, results[key])
        except BaseException:
            for f in futs:
                f.cancel()
            raise
    return results


def main(argv=None):
    try:
        code, _ = run(argv)
        return code
    except EvalError as e:
        sys.stderr.write(f"{PROG}: error: {e}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.modules.setdefault("evaluate", sys.modules[__name__])  # real_eval's `import evaluate`: this very module
    sys.exit(main())
