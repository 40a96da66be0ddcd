"""Real-footage evaluation: `tools/evaluate.py --real DIR` (docs/accuracy.md, "Real clips (`--real`)").

    /usr/bin/python3 tools/evaluate.py --real DIR --model M.saslmodel [--model NAME=M2 ...]
        [--decoder none,viterbi,...] [--set NAME=VALUE ...] [--preset P] [--report OUT] [--jobs N]
        [--clips a,b,c] [--fallback frame|none] [--montage N] [--seed S] [--quiet]

Every DIR/<clip>.mp4 is paired with DIR/labels/<clip>.csv (`frame,right_x,right_y,left_x,left_y[,right_conf,
left_conf]`: wrist pixels, "right"/"left" the signer's own sides, a wrist's position empty where it is not
labelled). A clip without a label file is listed as skipped; a label file without its clip is an error.

Scoring, per clip and configuration (model x decoder), over every labelled (frame, wrist) entry of both wrists:
- the prediction of a video frame is its cell when it was processed; an unprocessed frame holds the last
  processed frame's cell (as the avatar holds its pose); before the first processed frame there is none and
  a labelled wrist there is a miss;
- the true cell is sasl.pixel_to_cell(wrist pixel, face box) with the face box the pipeline used on that frame
  (`faces_used`: detected or held); a frame without one takes the nearest later frame's, else the nearest
  earlier frame's; a clip that never has a face takes the --fallback box ('frame': a box whose grid spans the
  frame's width from its top edge; 'none': no true cell, every entry a miss, no baseline);
- within one: Chebyshev distance <= 1 on the grid; exact: the same cell; mean distance over the entries that
  have both a prediction and a true cell;
- the constant-cell baseline: per wrist the most common true cell over its labelled frames (a tie: the lower
  cell number), scored like a prediction on every entry.
The mean over clips counts every clip with labelled entries once.

The analysis, the decoders, the grid, the tables and the file writing are evaluate.py's.
"""
import csv
import datetime
import json
import math
import os
import random
import re
import shlex
import sys
import time

import numpy as np

import evaluate as ev

WRISTS = ev.WRISTS
FALLBACKS = ("frame", "none")
TILES_PER_CLIP = 4
REACH = 75.0          # "reaches" this within-one percentage
NEAR_BASELINE = 5.0   # "no more than this many points below its baseline"
PNG_LIMIT = 4_800_000  # bytes: the montage is drawn smaller until it fits
LABEL_COLUMNS = ("frame", "right_x", "right_y", "left_x", "left_y")
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


# ----------------------------------------------------------------------------------------- inputs

def read_real_labels(path):
    """The real clips' labels: {"right": {frame: (x, y)}, "left": {...}, "line": {frame: line number}}.
    A wrist whose x and y are both empty is unlabelled on that frame; one of them empty, a value that is not
    a finite number, a frame that is not a whole number >= 0 or is given twice, a row with another number of
    fields than the header: EvalError naming the file and line."""
    if not os.path.isfile(path):
        raise ev.EvalError(f"labels '{path}' not found")
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ev.EvalError(f"labels '{path}' is unreadable: {e}") from None
    if not rows:
        raise ev.EvalError(f"labels '{path}' is empty")
    header = [h.strip() for h in rows[0]]
    col = {h: i for i, h in enumerate(header)}
    if any(k not in col for k in LABEL_COLUMNS):
        raise ev.EvalError(f"labels '{path}' line 1: need columns {','.join(LABEL_COLUMNS)} (wrist pixels)")
    out = {"right": {}, "left": {}, "line": {}}
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ev.EvalError(f"labels '{path}' line {line_no}: {len(row)} fields, the header has {len(header)}")

        def num(name, row=row, line_no=line_no):
            t = row[col[name]].strip()
            if t == "":
                return None
            try:
                v = float(t)
            except ValueError:
                raise ev.EvalError(f"labels '{path}' line {line_no}: {name} '{t}' is not a number") from None
            if not math.isfinite(v):
                raise ev.EvalError(f"labels '{path}' line {line_no}: {name} '{t}' is not a finite number")
            return v

        frame = num("frame")
        if frame is None or frame < 0 or frame != int(frame):
            raise ev.EvalError(f"labels '{path}' line {line_no}: frame must be a whole number >= 0")
        frame = int(frame)
        if frame in out["line"]:
            raise ev.EvalError(f"labels '{path}' line {line_no}: frame {frame} is labelled twice")
        out["line"][frame] = line_no
        for w in WRISTS:
            x, y = num(f"{w}_x"), num(f"{w}_y")
            if (x is None) != (y is None):
                raise ev.EvalError(f"labels '{path}' line {line_no}: {w}_x and {w}_y must both be given or both "
                                   "be empty")
            if x is not None:
                out[w][frame] = (x, y)
        for name in (f"{w}_conf" for w in WRISTS):
            if name in col:
                num(name)  # checked, not used: the labels are empty where it was too low
    return out


def scan_real(folder, only):
    """(clips, skipped): clips [{"name", "video", "labels"}] of DIR/<stem>.mp4 with DIR/labels/<stem>.csv,
    sorted by name, restricted to `only` (stems) when given; skipped: the stems without labels."""
    if not os.path.isdir(folder):
        raise ev.EvalError(f"real-clip folder '{folder}' not found")
    lab_dir = os.path.join(folder, "labels")
    videos = sorted(n[:-4] for n in os.listdir(folder)
                    if n.endswith(".mp4") and not n.startswith(".") and os.path.isfile(os.path.join(folder, n)))
    labels = set()
    if os.path.isdir(lab_dir):
        labels = {n[:-4] for n in os.listdir(lab_dir) if n.endswith(".csv") and not n.startswith(".")}
    orphans = sorted(labels - set(videos))
    if orphans:
        raise ev.EvalError(f"labels '{os.path.join(lab_dir, orphans[0] + '.csv')}' have no clip "
                           f"'{os.path.join(folder, orphans[0] + '.mp4')}'")
    if only:
        missing = [s for s in only if s not in videos]
        if missing:
            raise ev.EvalError(f"--clips: no clip '{missing[0]}' in '{folder}' (no {missing[0]}.mp4)")
        videos = [v for v in videos if v in only]
    if not videos:
        raise ev.EvalError(f"no clips (<name>.mp4) in '{folder}'")
    clips = [{"name": s, "video": os.path.join(folder, s + ".mp4"), "labels": os.path.join(lab_dir, s + ".csv")}
             for s in videos if s in labels]
    skipped = [s for s in videos if s not in labels]
    if not clips:
        raise ev.EvalError(f"no clip in '{folder}' has labels (labels/<name>.csv)")
    return clips, skipped


def parse_real_models(sasl, args):
    """[(label, path, Model, preset to run it under)]. A single --model M: one entry per --preset (default: the
    model's own preset), labelled by the preset. --model NAME=M: labelled NAME, run under preset NAME where
    NAME is a preset, else under --preset P (one) or the model's own preset."""
    presets = list(sasl.presets())
    specs = []
    for spec in args.model or []:
        key, sep, path = spec.partition("=")
        if sep and not os.path.exists(spec):
            if not NAME_RE.match(key):
                raise ev.EvalError(f"--model {spec}: the name '{key}' may only have letters, digits, '_', '.', '-'")
            specs.append((key, path))
        else:
            specs.append((None, spec))
    if not specs:
        raise ev.EvalError("--model is required (a .saslmodel file, or NAME=FILE per model)")
    if any(k is None for k, _ in specs) and len(specs) > 1:
        raise ev.EvalError("with several --model options each needs a name: --model old=A --model new=B")
    chosen = ev.parse_list(args.presets)
    for p in chosen:
        if p not in presets:
            raise ev.EvalError(f"--preset: unknown preset '{p}' ({', '.join(presets)})")
    cache = {}

    def load(path):
        if path not in cache:
            if not os.path.isfile(path):
                raise ev.EvalError(f"model '{path}' not found")
            try:
                cache[path] = sasl.Model.load(path)
            except sasl.Error as e:
                raise ev.EvalError(str(e)) from None
        return cache[path]

    out = []
    if specs[0][0] is None:
        path = specs[0][1]
        model = load(path)
        for p in chosen or [model.preset]:
            out.append((p, path, model, p))
        return out
    if len(chosen) > 1:
        raise ev.EvalError("--preset: one preset for named models (NAME=M); a preset name as NAME picks its own")
    for key, path in specs:
        if any(k == key for k, _, _, _ in out):
            raise ev.EvalError(f"--model {key}= given twice")
        model = load(path)
        out.append((key, path, model, key if key in presets else (chosen[0] if chosen else model.preset)))
    return out


# ---------------------------------------------------------------------------------------- scoring

def hold_last(n, frames, cells):
    """Per video frame 0..n-1: the cell of the last processed frame at or before it (frames: the processed
    frame numbers, increasing; cells: theirs), 0 before the first processed frame."""
    out = np.zeros(n, dtype=np.int32)
    frames = np.asarray(frames, dtype=np.int64)
    cells = np.asarray(cells, dtype=np.int32)
    if len(frames):
        idx = np.searchsorted(frames, np.arange(n), side="right") - 1
        ok = idx >= 0
        out[ok] = cells[idx[ok]]
    return out


def fallback_box(grid, width, height):
    """A face box for a clip that never has one: the grid then spans the frame's width from its top edge."""
    side = width / grid.cols
    w = side / grid.cell_per_face
    cx, cy = grid.origin_left * side, grid.origin_up * side
    return (cx - w / 2, cy - w / 2, w, w)


def truth_boxes(used, fallback=None):
    """Per frame the face box a label is turned into a cell with, and where it came from: the frame's own box
    used ('used'), else the nearest later frame's ('later'), else the nearest earlier frame's ('earlier'),
    else `fallback` ('fallback'; None: no box, 'none'). used: (n, 4), width <= 0 where there is none."""
    used = np.asarray(used, dtype=np.float64).reshape(-1, 4)
    n = len(used)
    have = np.flatnonzero(used[:, 2] > 0)
    boxes, source = np.full((n, 4), np.nan), np.array(["none"] * n, dtype=object)
    if len(have) == 0:
        if fallback is not None:
            boxes[:] = fallback
            source[:] = "fallback"
        return boxes, source
    later = np.searchsorted(have, np.arange(n), side="left")  # first frame with a box at or after i
    for i in range(n):
        if later[i] < len(have):
            j = have[later[i]]
            source[i] = "used" if j == i else "later"
        else:
            j = have[-1]
            source[i] = "earlier"
        boxes[i] = used[j]
    return boxes, source


def cell_of(sasl, grid, x, y, face):
    face = tuple(float(v) for v in face)
    if grid.is_default() and sasl is not None:  # the very function training uses
        return int(sasl.pixel_to_cell(float(x), float(y), face))
    return grid.pixel_to_cell(x, y, face)


def true_cells(sasl, grid, n, labels, boxes):
    """{wrist: (n,) true cells}: 0 where the wrist is unlabelled, -1 where it is labelled but the frame has no
    face box (fallback 'none')."""
    out = {}
    for w in WRISTS:
        t = np.zeros(n, dtype=np.int32)
        for f, (x, y) in labels[w].items():
            t[f] = -1 if np.isnan(boxes[f, 2]) else cell_of(sasl, grid, x, y, boxes[f])
        out[w] = t
    return out


def constant_cell(cells):
    """The most common of the cells (> 0), the lower cell number on a tie; 0 when there are none."""
    cells = np.asarray(cells)
    cells = cells[cells > 0]
    if not len(cells):
        return 0
    values, counts = np.unique(cells, return_counts=True)
    return int(values[int(np.argmax(counts))])


def score(grid, truth, pred):
    """One clip under one configuration. truth: {wrist: (n,) cells, 0 = unlabelled, -1 = labelled without a
    true cell}; pred: {wrist: (n,) cells, 0 = no prediction yet}. Every labelled entry counts; one without a
    prediction or a true cell is a miss (neither exact nor within one, no distance). Returns the counts per
    wrist and, pooled over both wrists, percentages: exact, within1, mean_distance (of the entries scored),
    baseline_exact, baseline_within1 (each wrist's constant_cell scored on its entries; None without true
    cells), misses, entries."""
    out = {"wrists": {}}
    tot = {k: 0 for k in ("entries", "exact", "within1", "misses", "scored", "distance", "truths",
                          "baseline_exact", "baseline_within1")}
    for w in WRISTS:
        t = np.asarray(truth[w], dtype=np.int64)
        p = np.asarray(pred[w], dtype=np.int64)
        lab = t != 0
        tl, pl = t[lab], p[lab]
        ok = (tl > 0) & (pl > 0)
        d = grid.chebyshev(tl[ok], pl[ok]) if ok.any() else np.zeros(0, dtype=np.int64)
        const = constant_cell(tl)
        bd = grid.chebyshev(tl[tl > 0], const) if const else np.zeros(0, dtype=np.int64)
        c = {"entries": int(lab.sum()), "exact": int((d == 0).sum()), "within1": int((d <= 1).sum()),
             "misses": int((~ok).sum()), "scored": int(ok.sum()), "distance": int(d.sum()),
             "truths": int((tl > 0).sum()), "baseline_exact": int((bd == 0).sum()),
             "baseline_within1": int((bd <= 1).sum())}
        c["constant_cell"] = const
        out["wrists"][w] = c
        for k in tot:
            tot[k] += c[k]
    n = tot["entries"]
    out.update(entries=n, misses=tot["misses"], scored=tot["scored"],
               exact=ev.pct(tot["exact"], n), within1=ev.pct(tot["within1"], n),
               mean_distance=tot["distance"] / tot["scored"] if tot["scored"] else None,
               baseline_exact=ev.pct(tot["baseline_exact"], n) if tot["truths"] else None,
               baseline_within1=ev.pct(tot["baseline_within1"], n) if tot["truths"] else None)
    for w in WRISTS:
        c = out["wrists"][w]
        c["exact_pct"], c["within1_pct"] = ev.pct(c["exact"], c["entries"]), ev.pct(c["within1"], c["entries"])
    return out


def summarise(scores):
    """The mean over clips (those with labelled entries, each once) of one configuration's figures, and how
    many clips reach REACH % within one and how many are no more than NEAR_BASELINE points below their
    baseline."""
    use = [s for s in scores if s["entries"]]

    def mean(key):
        vals = [s[key] for s in use if s[key] is not None]
        return float(np.mean(vals)) if vals else None

    near = [s for s in use if s["baseline_within1"] is not None]
    return {"clips": len(use), "within1": mean("within1"), "exact": mean("exact"),
            "baseline_within1": mean("baseline_within1"), "baseline_exact": mean("baseline_exact"),
            "mean_distance": mean("mean_distance"),
            "reach": sum(1 for s in use if s["within1"] >= REACH - 1e-9),
            "near_baseline": sum(1 for s in near if s["within1"] >= s["baseline_within1"] - NEAR_BASELINE - 1e-9),
            "with_baseline": len(near)}


# --------------------------------------------------------------------------------------- analysis

def evaluate_clip(sasl, clip, entry, opts):
    """One clip under one model entry: analyse, decode, hold, true cells, scores per decoder."""
    label, _, model, preset = entry
    grid = ev.Grid.of_model(model)
    item = ev.make_item(clip["video"], None, {})
    a = ev.analyse_video(sasl, item, preset, model, model.preset, opts)
    n, out, pf = a["n"], a["out"], a["pf"]
    labels = clip["label_rows"]
    frames = sorted(labels["line"])
    if frames and frames[-1] >= n:
        f = frames[-1]
        raise ev.EvalError(f"labels '{clip['labels']}' line {labels['line'][f]}: frame {f} but video "
                           f"'{clip['video']}' has {n} frames (0..{n - 1})")
    fb = fallback_box(grid, out["width"], out["height"]) if opts["fallback"] == "frame" else None
    boxes, source = truth_boxes(a["used"], fb)
    truth = true_cells(sasl, grid, n, labels, boxes)
    labelled = np.zeros(n, dtype=bool)
    for w in WRISTS:
        labelled |= truth[w] != 0
    pred = {d: {w: hold_last(n, pf, a["decoded"][d][w]) for w in WRISTS} for d in opts["decoders"]}
    out.update(name=clip["name"], label=label, processed_frames=pf, used=a["used"], truth=truth, boxes=boxes,
               pred=pred, faces_held=int(((a["used"][:, 2] > 0) & ~a["found"]).sum()),
               box_source={s: int(((source == s) & labelled).sum()) for s in ("used", "later", "earlier",
                                                                              "fallback", "none")},
               labelled_frames=np.flatnonzero(labelled),
               scores={d: score(grid, truth, pred[d]) for d in opts["decoders"]})
    return out


# ----------------------------------------------------------------------------------------- tables

def cell_fmt(v, base=None, delta=False):
    return ev.fmt_delta(v, base) if delta else ev.fmt(v)


def main_table(clips, results, entries, decoders):
    configs = [(e[0], d) for e in entries for d in decoders]
    header = ["clip", "frames", "processed", "faces detected", "labelled"]
    for cfg in configs:
        header += [f"{ev.cfg_name(cfg)} within one %", f"{ev.cfg_name(cfg)} exact %"]
    header.append("constant baseline ±1 %")
    first = entries[0][0]
    body = []
    for ci, clip in enumerate(clips):
        r0 = results[(ci, first)]
        row = [clip["name"], r0["frames"], f"{r0['processed']} ({ev.pct(r0['processed'], r0['frames']):.1f}%)",
               f"{r0['faces_detected']} ({ev.pct(r0['faces_detected'], r0['frames']):.1f}%)",
               r0["scores"][decoders[0]]["entries"]]
        for label, dec in configs:
            s = results[(ci, label)]["scores"][dec]
            b = results[(ci, label)]["scores"]["none"]
            for k in ("within1", "exact"):
                row.append(cell_fmt(s[k], b[k], dec != "none"))
        row.append(ev.fmt(r0["scores"]["none"]["baseline_within1"]))
        body.append(row)
    summ = {cfg: summarise([results[(ci, cfg[0])]["scores"][cfg[1]] for ci in range(len(clips))])
            for cfg in configs}
    row = ["**Mean over clips**", "", "", "", ""]
    for label, dec in configs:
        s, b = summ[(label, dec)], summ[(label, "none")]
        for k in ("within1", "exact"):
            row.append(cell_fmt(s[k], b[k], dec != "none"))
    row.append(ev.fmt(summ[(first, "none")]["baseline_within1"]))
    body.append(row)
    align = ["l"] + ["r"] * (len(header) - 1)
    return ev.md_table(header, body, align), summ, configs


def detail_table(clips, results, label, dec):
    header = ["clip", "entries R", "entries L", "±1 R %", "±1 L %", "exact R %", "exact L %", "mean distance",
              "misses", "baseline ±1 %", "baseline exact %", "constant cells R/L", "true face from another frame"]
    body = []
    for ci, clip in enumerate(clips):
        r = results[(ci, label)]
        s = r["scores"][dec]
        wr, wl = s["wrists"]["right"], s["wrists"]["left"]
        body.append([clip["name"], wr["entries"], wl["entries"], ev.fmt(wr["within1_pct"]), ev.fmt(wl["within1_pct"]),
                     ev.fmt(wr["exact_pct"]), ev.fmt(wl["exact_pct"]), ev.fmt(s["mean_distance"], 2), s["misses"],
                     ev.fmt(s["baseline_within1"]), ev.fmt(s["baseline_exact"]),
                     f"{wr['constant_cell'] or '-'}/{wl['constant_cell'] or '-'}",
                     r["box_source"]["later"] + r["box_source"]["earlier"]])
    return ev.md_table(header, body)


# --------------------------------------------------------------------------------------- pictures

def sample_frames(clip, count, seed):
    """count labelled frames of a clip (any wrist labelled), evenly spread: one drawn at random (seeded by the
    seed and the clip's name) from each of count equal stretches of its labelled frames, in order."""
    frames = sorted(set(clip["label_rows"]["right"]) | set(clip["label_rows"]["left"]))
    if not frames or count <= 0:
        return []
    rng = random.Random(f"{seed}/{clip['name']}")
    k = min(count, len(frames))
    out = []
    for j in range(k):
        lo, hi = len(frames) * j // k, max(len(frames) * (j + 1) // k - 1, len(frames) * j // k)
        out.append(frames[rng.randint(lo, hi)])
    return out


def draw_tile(src, res, grid, dec, fno, clip_name, th, min_w):
    """One sampled frame scaled to height th (padded to min_w wide): the face box the true cells come from
    (yellow), the grid outline (grey), labelled wrist pixels (dots) and their true cells (green), the
    predicted cells (red; magenta for a decoder's), the clip, frame and cells in the corner."""
    import cv2
    h, w = src.shape[:2]
    s = th / h
    sw = max(1, int(round(w * s)))
    tw = max(sw, min_w)
    tile = np.full((th, tw, 3), 40, np.uint8)
    ox = (tw - sw) // 2
    tile[:, ox:ox + sw] = cv2.resize(src, (sw, th), interpolation=cv2.INTER_AREA)

    def P(x, y):
        return int(round(ox + x * s)), int(round(y * s))

    box = res["boxes"][fno]
    lines = [f"{clip_name} f{fno}", ""]
    pred_col = (0, 0, 255) if dec == "none" else (255, 0, 255)
    parts = []
    if not np.isnan(box[2]):
        face = tuple(float(v) for v in box)
        x0, y0, x1, y1 = grid.outline(face)
        cv2.rectangle(tile, P(x0, y0), P(x1, y1), (170, 170, 170), 1)
        cv2.rectangle(tile, P(face[0], face[1]), P(face[0] + face[2], face[1] + face[3]), (0, 220, 255), 1)

        def cell_box(cell, col, thick, inset):
            a, b, c, d = grid.cell_rect(int(cell), face)
            p0, p1 = P(a, b), P(c, d)
            cv2.rectangle(tile, (p0[0] + inset, p0[1] + inset), (p1[0] - inset, p1[1] - inset), col, thick)
    else:
        def cell_box(cell, col, thick, inset):
            pass
    for w in WRISTS:
        tag = "R" if w == "right" else "L"
        t = int(res["truth"][w][fno])
        p = int(res["pred"][dec][w][fno])
        if t > 0:
            cell_box(t, (0, 200, 0), 2, 0)
        if p > 0:
            cell_box(p, pred_col, 1, 2)
        parts.append(f"{tag}:{t if t > 0 else '-'}/{p if p > 0 else '-'}")
    for w in WRISTS:
        xy = res["pixels"][w].get(fno)
        if xy is not None:
            c = P(*xy)
            cv2.circle(tile, c, 4, (0, 0, 0), -1, cv2.LINE_AA)
            cv2.circle(tile, c, 3, (0, 255, 0), -1, cv2.LINE_AA)
            cv2.putText(tile, "R" if w == "right" else "L", (c[0] + 5, c[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        (0, 255, 0), 1, cv2.LINE_AA)
    lines[1] = " ".join(parts)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for j, text in enumerate(lines):
        y = 12 + 12 * j
        cv2.putText(tile, text, (3, y), font, 0.34, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(tile, text, (3, y), font, 0.34, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def draw_real_montage(clips, results, label, dec, grid, samples, frames, title, th):
    """A row of sampled labelled frames per clip (every clip), then a legend."""
    import cv2
    gap, title_h, legend_h, min_w = 4, 30, 28, 190
    rows = []
    for ci, clip in enumerate(clips):
        res = dict(results[(ci, label)], pixels=clip["label_rows"])
        tiles = [draw_tile(frames[ci][f], res, grid, dec, f, clip["name"], th, min_w)
                 for f in samples[ci] if f in frames[ci]]
        if not tiles:
            tiles = [np.full((th, min_w, 3), 40, np.uint8)]
            cv2.putText(tiles[0], f"{clip['name']}: no frame", (3, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.34,
                        (255, 255, 255), 1, cv2.LINE_AA)
        row = tiles[0]
        for t in tiles[1:]:
            row = np.hstack([row, np.full((th, gap, 3), 255, np.uint8), t])
        rows.append(row)
    W = max(max(r.shape[1] for r in rows), 760)
    H = title_h + len(rows) * (th + gap) + legend_h
    img = np.full((H, W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (6, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    y = title_h
    for r in rows:
        img[y:y + th, :r.shape[1]] = r
        y += th + gap
    x, ly = 8, H - 9
    legend = [((0, 220, 255), "face box used"), ((170, 170, 170), "grid outline"), ((0, 200, 0), "true cell (dot: label)"),
              ((0, 0, 255) if dec == "none" else (255, 0, 255), "predicted cell" if dec == "none" else f"{dec} cell")]
    for col, text in legend:
        cv2.rectangle(img, (x, ly - 10), (x + 14, ly + 2), col, 2)
        cv2.putText(img, text, (x + 20, ly), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        x += 30 + int(cv2.getTextSize(text, font, 0.42, 1)[0][0])
    return img


def write_montage(path, draw):
    """Draws at decreasing tile heights until the PNG is under PNG_LIMIT bytes, then writes it."""
    import cv2
    params = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    for th in (160, 130, 110, 90, 72):
        img = draw(th)
        ok, buf = cv2.imencode(".png", img, params)
        if ok and len(buf) <= PNG_LIMIT:
            break
    ev.atomic_imwrite(path, img, params)


# ----------------------------------------------------------------------------------------- driver

def run_real(parser, args, argv):
    """`evaluate.py --real DIR ...`: returns (exit code, report dict); EvalError for bad input."""
    if args.inputs or args.video:
        parser.error("--real DIR takes no other inputs (no VIDEO LABELS pairs, no --video)")
    if args.subjects or args.signs or args.limit:
        parser.error("--subjects, --signs and --limit are for corpus folders; with --real use --clips")
    sasl = ev.import_sasl()
    decoders = ev.parse_list(args.decoder) or ["none"]
    for d in decoders:
        if d not in ev.DECODERS:
            raise ev.EvalError(f"--decoder: unknown decoder '{d}' (choose from {', '.join(ev.DECODERS)})")
    decoders = ["none"] + [d for d in dict.fromkeys(decoders) if d != "none"]
    if args.sigma <= 0:
        raise ev.EvalError("--sigma must be more than 0")
    if not 0 <= args.jump < 1:
        raise ev.EvalError("--jump must be in [0, 1)")
    if args.smooth_window < 3:
        raise ev.EvalError("--smooth-window must be 3 or more")
    if args.backend not in sasl.available_backends():
        raise ev.EvalError(f"backend '{args.backend}' is not available here (available: "
                           f"{', '.join(sasl.available_backends())})")
    per_clip = TILES_PER_CLIP if args.montage is None else args.montage
    if per_clip < 0:
        raise ev.EvalError("--montage must be 0 or more")
    fallback = args.fallback or "frame"
    clips, skipped = scan_real(args.real, ev.parse_list(args.clips))
    for c in clips:
        c["label_rows"] = read_real_labels(c["labels"])  # bad labels fail before the long part
    entries = parse_real_models(sasl, args)
    for label, path, m, p in entries:
        if p != m.preset:
            ev.log(args, f"note: model '{path}' was trained with preset '{m.preset}'; evaluating it under '{p}' "
                         f"with that preset's extraction parameters")
    params = ev.parse_sets(args.set)
    opts = {"params": params, "backend": args.backend, "decoders": decoders, "sigma": args.sigma,
            "window": args.smooth_window, "jump": args.jump, "fallback": fallback}
    if args.report:
        os.makedirs(args.report, exist_ok=True)
    jobs = args.jobs if args.jobs > 0 else (os.cpu_count() or 1)
    tasks = [(ci, e) for ci in range(len(clips)) for e in entries]
    ev.log(args, f"{ev.PROG}: {len(clips)} real clip(s) x {len(entries)} model(s) = {len(tasks)} run(s), {jobs} at "
                 f"a time, decoders {','.join(decoders)}" + (f"; skipped (no labels): {', '.join(skipped)}"
                                                             if skipped else ""))
    t0 = time.time()

    def progress(done, key, res):
        ci, label = key
        s = res["scores"]["none"]
        ev.log(args, f"[{done}/{len(tasks)}] {clips[ci]['name']} {label}: {res['frames']} frames, "
                     f"{res['processed']} processed, {res['faces_detected']} faces, {s['entries']} labelled, "
                     f"±1 {ev.fmt(s['within1'])}%, exact {ev.fmt(s['exact'])}%, baseline ±1 "
                     f"{ev.fmt(s['baseline_within1'])}% ({time.time() - t0:.0f} s)")

    results = ev.run_parallel(jobs, {(ci, e[0]): (evaluate_clip, (sasl, clips[ci], e, opts)) for ci, e in tasks},
                              progress)
    table, summ, configs = main_table(clips, results, entries, decoders)
    command = shlex.join(["tools/evaluate.py"] + list(argv if argv is not None else sys.argv[1:]))
    created = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    md = ["# Real-footage accuracy report\n", f"`{command}`\n",
          f"Created {created}, sasl {getattr(sasl, '__version__', '')}, backend {args.backend}. Models: " +
          "; ".join(f"{label}: `{path}` under preset {p} (trained with {m.preset})" for label, path, m, p in entries) +
          ".\n",
          "Percentages of the labelled (frame, wrist) entries of both wrists, over every video frame: an "
          "unprocessed frame holds the last processed frame's cell, a wrist labelled before the first processed "
          "frame is a miss. **within one**: Chebyshev distance <= 1 to the true cell (the labelled pixel in the "
          "face box the frame used); **exact**: the same cell; **constant baseline**: each wrist's most common "
          "true cell on every frame. " + ("A decoder's cells show, in brackets, the difference to the same model "
                                          "without it. " if len(decoders) > 1 else "") +
          "Mean over clips: every clip with labels counts once.\n",
          table + "\n"]
    for cfg in configs:
        s = summ[cfg]
        md.append(f"- {ev.cfg_name(cfg)}: {s['reach']}/{s['clips']} clips reach >= {REACH:.0f} % within one; "
                  f"{s['near_baseline']}/{s['with_baseline']} are no more than {NEAR_BASELINE:.0f} points below "
                  f"their constant baseline; mean exact {ev.fmt(s['exact'])} % (baseline "
                  f"{ev.fmt(s['baseline_exact'])} %), mean distance {ev.fmt(s['mean_distance'], 2)} cells.")
    if skipped:
        md.append(f"\nSkipped (no labels): {', '.join(skipped)}.")
    md.append("")
    for cfg in configs:
        md.append(f"### Details: {ev.cfg_name(cfg)}\n")
        md.append(detail_table(clips, results, *cfg) + "\n")
    text = "\n".join(md)
    print(text)
    report = {"command": command, "created": created, "sasl_version": getattr(sasl, "__version__", ""),
              "backend": args.backend, "folder": args.real, "fallback": fallback,
              "models": {label: {"path": path, "preset": p, "trained_preset": m.preset, "info": m.info,
                                 "grid": ev.Grid.of_model(m).as_dict()} for label, path, m, p in entries},
              "decoders": {"list": decoders, "sigma_cells_per_15th_s": args.sigma, "jump": args.jump,
                           "smooth_window": args.smooth_window},
              "params": params, "configs": [ev.cfg_name(c) for c in configs], "skipped": skipped,
              "summary": {ev.cfg_name(c): summ[c] for c in configs}, "clips": []}
    for ci, clip in enumerate(clips):
        r0 = results[(ci, entries[0][0])]
        v = {"name": clip["name"], "video": os.path.basename(clip["video"]),
             "labels": os.path.join("labels", os.path.basename(clip["labels"])),
             "frames": r0["frames"], "fps": r0["fps"], "width": r0["width"], "height": r0["height"],
             "labelled_entries": {w: len(clip["label_rows"][w]) for w in WRISTS}, "models": {}, "configs": {}}
        for label, _, _, _ in entries:
            r = results[(ci, label)]
            v["models"][label] = {
                "processed": r["processed"], "faces_detected": r["faces_detected"], "faces_held": r["faces_held"],
                "seconds": r["seconds"], "true_face_from": r["box_source"],
                "processed_frames": r["processed_frames"], "faces_used": r["used"],
                "true_face": [None if np.isnan(b[2]) else [round(float(x), 3) for x in b] for b in r["boxes"]],
                "true": r["truth"]}
        for cfg in configs:
            r = results[(ci, cfg[0])]
            v["configs"][ev.cfg_name(cfg)] = dict(r["scores"][cfg[1]], pred=r["pred"][cfg[1]])
        report["clips"].append(v)
    if args.report:
        files = []
        pics = ["## Pictures\n"]
        if per_clip > 0:
            samples = [sample_frames(c, per_clip, args.seed) for c in clips]
            frames = [ev.read_frames(c["video"], set(samples[ci])) for ci, c in enumerate(clips)]
            for label, dec in configs:
                grid = ev.Grid.of_model(next(m for lb, _, m, _ in entries if lb == label))
                name = f"montage_real_{ev.cfg_name((label, dec)).replace('+', '_')}.png"
                title = (f"{ev.cfg_name((label, dec))}: {per_clip} labelled frames per clip (green: true cell, "
                         f"{'red: predicted' if dec == 'none' else 'magenta: ' + dec} cell; corner: true/predicted)")
                write_montage(os.path.join(args.report, name),
                              lambda th, label=label, dec=dec, grid=grid, title=title:
                              draw_real_montage(clips, results, label, dec, grid, samples, frames, title, th))
                files.append(name)
                pics.append(f"![{name}]({name})\n")
        report["files"] = files
        ev.atomic_write_text(os.path.join(args.report, "report.md"), text + "\n\n" + "\n".join(pics))
        ev.atomic_write_text(os.path.join(args.report, "report.json"),
                             json.dumps(ev.jsonable(report)) + "\n")
        ev.log(args, f"{ev.PROG}: wrote {os.path.join(args.report, 'report.md')}, report.json and {len(files)} PNG(s)")
    return 0, report
