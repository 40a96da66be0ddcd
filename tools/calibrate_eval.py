#!/usr/bin/python3
"""A simulated user calibrating the model to each signer of a folder of labelled real clips.

For every clip DIR/<clip>.mp4 with DIR/labels/<clip>.csv: the base model analyses the video; the
add-on's own next-frame rule (addon/core/calibrate.py) picks K frames, one after the other, from the
first --share of the video (the labels play the user: they give the wrists' positions on the picked
frames, as a person moving the wrist targets would); the signer model is built from those frames
(sasl.Model.calibrated, what the add-on's Train signer model runs); the rest of the video is scored
with it, beside the base model on the same frames. Scoring as `evaluate.py --real`: every video frame
counts, an unprocessed frame holds the last processed frame's cell, within one cell (Chebyshev
distance <= 1) and exact cell.

    /usr/bin/python3 tools/calibrate_eval.py --real "$SASL_SHARED_DIR/real" [--model M] [--k 5,10,20,40]
        [--share 0.6] [--clips a,b] [--report DIR]

Writes a Markdown table (stdout, and DIR/report.md with DIR/report.json where --report is given).
"""
import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import evaluate as ev  # noqa: E402
import real_eval  # noqa: E402

WRISTS = ("right", "left")
PROG = "calibrate_eval"


def load_rule():
    """The add-on's next-frame rule, from its source (no Blender needed)."""
    spec = importlib.util.spec_from_file_location("sasl_calibrate", os.path.join(ROOT, "addon", "core", "calibrate.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.next_frame


def chebyshev(grid, a, b):
    a, b = np.asarray(a) - 1, np.asarray(b) - 1
    return np.maximum(abs(a // grid.cols - b // grid.cols), abs(a % grid.cols - b % grid.cols))


def score(grid, truth, cells, processed, start):
    """(within one, exact, entries) over both wrists, frames >= start with a label."""
    n = len(processed)
    w1 = ex = total = 0
    for w in WRISTS:
        pred = real_eval.hold_last(n, np.flatnonzero(processed), np.asarray(cells[w])[processed])
        t = truth[w]
        m = (np.arange(n) >= start) & (t > 0)
        got = pred[m]
        ok = got > 0
        w1 += int((chebyshev(grid, got[ok], t[m][ok]) <= 1).sum())
        ex += int((got[ok] == t[m][ok]).sum())
        total += int(m.sum())
    return w1, ex, total


def picks(next_frame, confidence, labelled, split, k):
    """K frames of the first part, one after the other, by the add-on's rule, among labelled frames."""
    conf = {f: c for f, c in confidence.items() if f < split and f in labelled}
    chosen = []
    while len(chosen) < k:
        f = next_frame(conf, chosen)
        if f is None:
            break
        chosen.append(f)
    return chosen


def run_clip(sasl, clip, base_path, base, grid, ks, share, next_frame):
    video = clip["video"]
    r = sasl.analyse(video, base, with_features=True)
    n = int(r["frame_count"])
    processed = np.asarray(r["processed"], dtype=bool)
    boxes, _ = real_eval.truth_boxes(r["faces_used"])
    truth = real_eval.true_cells(sasl, grid, n, clip["label_rows"], boxes)
    split = int(share * n)
    base_cells = {w: np.asarray(r[f"{w}_cell"]) for w in WRISTS}
    conf = np.minimum(np.asarray(r["right_conf"]), np.asarray(r["left_conf"]))
    confidence = {int(f): float(conf[f]) for f in np.flatnonzero(processed)}
    labelled = {f for f in range(n) if truth["right"][f] > 0 or truth["left"][f] > 0}
    out = {"name": clip["name"], "frames": n, "split": split, "base": score(grid, truth, base_cells, processed, split),
           "k": {}}
    for k in ks:
        chosen = picks(next_frame, confidence, labelled, split, k)
        if not chosen:
            out["k"][k] = None
            continue
        feats = np.stack([np.asarray(r["features"][f], np.float32).ravel() / 255.0 for f in chosen])
        t0 = time.perf_counter()
        model = sasl.Model.calibrated(base_path, feats, truth["right"][chosen].clip(0), truth["left"][chosen].clip(0))
        with tempfile.TemporaryDirectory() as tmp:
            model.save(os.path.join(tmp, "signer.saslmodel"), True)
        seconds = time.perf_counter() - t0
        s = sasl.analyse(video, model)
        cells = {w: np.asarray(s[f"{w}_cell"]) for w in WRISTS}
        out["k"][k] = {"frames": chosen, "seconds": seconds, "score": score(grid, truth, cells, processed, split)}
    return out


def pct(a, b):
    return 100.0 * a / b if b else float("nan")


def table(results, ks):
    head = ["clip", "frames", "scored from", "base within one %", "base exact %"]
    for k in ks:
        head += [f"K={k} within one %", f"K={k} exact %"]
    rows = []
    sums = {"base": ([], [])} | {k: ([], []) for k in ks}
    for c in results:
        b = c["base"]
        row = [c["name"], str(c["frames"]), str(c["split"]), f"{pct(b[0], b[2]):.1f}", f"{pct(b[1], b[2]):.1f}"]
        sums["base"][0].append(pct(b[0], b[2]))
        sums["base"][1].append(pct(b[1], b[2]))
        for k in ks:
            e = c["k"].get(k)
            if e is None:
                row += ["-", "-"]
                continue
            s = e["score"]
            row += [f"{pct(s[0], s[2]):.1f}", f"{pct(s[1], s[2]):.1f}"]
            sums[k][0].append(pct(s[0], s[2]))
            sums[k][1].append(pct(s[1], s[2]))
        rows.append(row)
    mean = ["**Mean over clips**", "", "", f"{np.nanmean(sums['base'][0]):.1f}", f"{np.nanmean(sums['base'][1]):.1f}"]
    for k in ks:
        mean += [f"**{np.nanmean(sums[k][0]):.1f}**", f"{np.nanmean(sums[k][1]):.1f}"]
    rows.append(mean)
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    secs = []
    for k in ks:
        t = [c["k"][k]["seconds"] for c in results if c["k"].get(k)]
        if t:
            secs.append(f"K={k}: median {np.median(t):.2f} s, most {max(t):.2f} s")
    return "\n".join(lines) + "\n\nBuilding and saving the signer model: " + "; ".join(secs) + "\n", sums


def sasl_error():
    try:
        return ev.import_sasl().Error
    except ev.EvalError:
        return RuntimeError


def main(argv):
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--real", required=True, metavar="DIR", help="folder of <clip>.mp4 with labels/<clip>.csv")
    p.add_argument("--model", default=os.path.join(ROOT, "models", "default.saslmodel"), help="base model")
    p.add_argument("--k", default="5,10,20,40", help="numbers of corrected frames (comma-separated)")
    p.add_argument("--share", type=float, default=0.6, help="the part of each video the frames are picked from")
    p.add_argument("--clips", default="", help="only these clips (comma-separated names)")
    p.add_argument("--report", metavar="DIR", help="also write DIR/report.md and DIR/report.json")
    args = p.parse_args(argv)
    try:
        ks = [int(v) for v in args.k.split(",") if v.strip()]
        if not ks or min(ks) < 1:
            raise ValueError
    except ValueError:
        p.error(f"--k '{args.k}': give whole numbers of 1 or more, comma-separated")
    if not 0 < args.share < 1:
        p.error("--share is a fraction between 0 and 1")
    try:
        sasl = ev.import_sasl()
        base = sasl.Model.load(args.model)
        grid = ev.Grid.of_model(base)
        clips, _ = real_eval.scan_real(args.real, [c for c in args.clips.split(",") if c])
        next_frame = load_rule()
        results = []
        for i, clip in enumerate(clips, 1):
            clip["label_rows"] = real_eval.read_real_labels(clip["labels"])
            t0 = time.time()
            results.append(run_clip(sasl, clip, args.model, base, grid, ks, args.share, next_frame))
            print(f"{PROG}: [{i}/{len(clips)}] {clip['name']} ({time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
    except (ev.EvalError, sasl_error(), OSError) as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 1
    text, _ = table(results, ks)
    command = "tools/calibrate_eval.py " + " ".join(argv)
    report = (f"# Calibration to one signer, simulated on labelled real clips\n\n`{command}`\n\nBase model "
              f"`{os.path.relpath(args.model, ROOT) if args.model.startswith(ROOT) else args.model}`; frames picked "
              f"from the first {args.share:.0%} of each video by the add-on's next-frame rule, scored on the rest "
              f"(within one cell, exact cell; % of labelled wrists).\n\n" + text)
    print(report)
    if args.report:
        os.makedirs(args.report, exist_ok=True)
        ev.atomic_write_text(os.path.join(args.report, "report.md"), report)
        ev.atomic_write_text(os.path.join(args.report, "report.json"),
                             json.dumps({"command": command, "clips": results}, indent=1, default=int))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
