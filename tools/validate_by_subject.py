#!/usr/bin/env python3
"""Choose the SVM's C and gamma (and whether to mirror) by holding training subjects out.

The grid search of `sasl train --grid-search` deals frames into folds at random, so each fold's
test frames have near-identical neighbours (the next frame of the same video) in its training
folds: it rewards fitting the subjects it has seen, and picks a large C. What the default model
has to do is place the wrists of a signer it has never seen. This tool measures that directly and
on the training subjects only (the held-out test subjects are never read): for each setting it
trains both wrist SVMs on the training subjects less the validation ones (`sasl train
--no-probability`, from the features tools/make_default_model.sh extracted), runs the validation
subjects' videos through the module (`sasl.analyse`, as tools/evaluate.py does) and prints the
share of processed frames whose cell is exact and within one cell, mean over the two wrists,
pooled and averaged over signs. The best setting by exact cells, averaged over signs, is marked.

  /usr/bin/python3 tools/validate_by_subject.py out/corpus --validate s03,s08 \\
      --C 8,16,32,128 --log2g -9 [--log2g -10,-9] [--mirror both|on|off] [--features out/features]
      [--every N] [--train-seeds 1,2] [--validate-seeds 1]

--train-seeds and --validate-seeds pick the corpus's repetitions (its `seed` column) to train and to
validate on, so that more repetitions can be compared on the same validation videos; --every N
trains on every Nth labelled frame of each video (`sasl train --every`), to compare more
repetitions at the same number of frames.

Needs build/bin/sasl (or $SASL_BIN), the module (build/python or $SASL_BUILD_DIR) and the
features of the training videos (tools/make_default_model.sh extracts them, or this tool does
with `sasl extract`). Each setting costs one training (about 1 to 3 minutes on 2 cores for 90
videos, mirrored) and the validation videos' analysis (about 10 s).
"""
import argparse
import itertools
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import evaluate as ev  # noqa: E402  (the accuracy report's own reading and scoring)

PROG = "validate_by_subject"


class ValidateError(Exception):
    pass


def parse_numbers(text, what):
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ValidateError(f"{what}: '{text}' is not a comma-separated list of numbers") from None


def features_for(sasl_bin, item, featdir, preset):
    """The video's features, extracted unless a file newer than the video is there."""
    path = os.path.join(featdir, os.path.splitext(os.path.basename(item["video"]))[0] + ".saslfeat")
    if not (os.path.isfile(path) and os.path.getsize(path) > 0
            and os.path.getmtime(path) > os.path.getmtime(item["video"])):
        r = subprocess.run([sasl_bin, "extract", item["video"], "--preset", preset, "--out", path, "--quiet"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise ValidateError(f"extracting '{item['video']}' failed: {r.stderr.strip()}")
    return path


def train(sasl_bin, pairs, C, gamma, mirror, out, every=1):
    cmd = [sasl_bin, "train", "--out", out, "--C", repr(C), "--gamma", repr(gamma), "--no-probability", "--quiet",
           "--every", str(every)]
    for feat, labels in pairs:
        cmd += ["--data", feat, labels]
    if mirror:
        cmd.append("--mirror")
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise ValidateError(f"sasl train failed: {r.stderr.strip()}")


def score(sasl, items, model_path, jobs):
    """Exact and within-one shares (mean of the two wrists), pooled and averaged over signs."""
    model = sasl.Model.load(model_path)
    grid = ev.Grid.of_model(model)
    opts = dict(params={}, backend="cpu", decoders=["none"], sigma=1.0, window=5, jump=0.01)
    from concurrent.futures import ThreadPoolExecutor  # the module releases the GIL
    with ThreadPoolExecutor(jobs) as pool:
        results = list(pool.map(lambda it: ev.evaluate_video(sasl, it, model.preset, model, model.preset, opts), items))
    per_sign, pooled = {}, None
    for item, res in zip(items, results):
        c = ev.counts_of(grid, res["truth"], res["pred"]["none"])
        per_sign[item["sign"]] = ev.add_counts(per_sign.get(item["sign"]), c)
        pooled = ev.add_counts(pooled, c)
    signs = [s for s in per_sign if s != "Free"] or list(per_sign)
    m = {s: ev.metrics_of(per_sign[s]) for s in per_sign}
    p = ev.metrics_of(pooled)
    return {"frames": pooled["n"],
            "exact_signs": float(np.mean([m[s]["exact"]["mean"] for s in signs])),
            "within1_signs": float(np.mean([m[s]["within1"]["mean"] for s in signs])),
            "exact_pooled": p["exact"]["mean"], "within1_pooled": p["within1"]["mean"]}


def run(argv=None):
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("corpus", help="a corpus folder with its index.csv (corpus/make_corpus.py)")
    ap.add_argument("--validate", required=True, help="training subjects to hold out, e.g. s03,s08")
    ap.add_argument("--C", default="16", help="C values, comma-separated (default 16)")
    ap.add_argument("--log2g", default="-9", help="log2 gamma values, comma-separated (default -9)")
    ap.add_argument("--mirror", choices=("on", "off", "both"), default="both")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--features", default=os.path.join(ROOT, "out", "features"),
                    help="folder of <preset>/<video>.saslfeat (default out/features)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--every", type=int, default=1, help="train on every Nth labelled frame of each video (default 1)")
    ap.add_argument("--train-seeds", default="", help="repetitions (the corpus's seed column) to train on (default all)")
    ap.add_argument("--validate-seeds", default="", help="repetitions to validate on (default all)")
    args = ap.parse_args(argv)
    if args.every < 1:
        raise ValidateError("--every must be 1 or more")
    sasl_bin = os.environ.get("SASL_BIN", os.path.join(ROOT, "build", "bin", "sasl"))
    if not os.access(sasl_bin, os.X_OK):
        raise ValidateError(f"'{sasl_bin}' not found: build first (README) or set SASL_BIN")
    sasl = ev.import_sasl()
    items = [i for i in ev.scan_corpus(args.corpus) if i["split"] == "train"]
    held = set(ev.parse_list(args.validate))
    subjects = {i["subject"] for i in items}
    if not held or not held <= subjects:
        raise ValidateError(f"--validate must name training subjects of the corpus ({', '.join(sorted(subjects))})")
    if held == subjects:
        raise ValidateError("--validate holds out every training subject: nothing left to train on")
    def of_seeds(chosen, text, what):
        seeds = set(ev.parse_list(text))
        out = [i for i in chosen if not seeds or str(i["seed"]) in seeds]
        if not out:
            raise ValidateError(f"{what} {text}: no such videos in the corpus")
        return out

    fit = of_seeds([i for i in items if i["subject"] not in held], args.train_seeds, "--train-seeds")
    check = of_seeds([i for i in items if i["subject"] in held], args.validate_seeds, "--validate-seeds")
    for i in items:
        i["label_rows"] = ev.read_labels(i["labels"])
    # Every argument is checked before the first extraction.
    mirrors = {"on": [True], "off": [False], "both": [False, True]}[args.mirror]
    settings = list(itertools.product(mirrors, parse_numbers(args.C, "--C"), parse_numbers(args.log2g, "--log2g")))
    featdir = os.path.join(args.features, args.preset)
    os.makedirs(featdir, exist_ok=True)
    pairs = [(features_for(sasl_bin, i, featdir, args.preset), i["labels"]) for i in fit]
    n = args.every
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    frames = "every frame" if n == 1 else f"every {n}{suffix} frame"
    print(f"{PROG}: training on {len(fit)} videos of {', '.join(sorted(subjects - held))} ({frames}); "
          f"validating on {len(check)} videos of {', '.join(sorted(held))}; {len(settings)} settings", file=sys.stderr)
    rows = []
    with tempfile.TemporaryDirectory(prefix="sasl_validate_") as tmp:
        for n, (mirror, C, log2g) in enumerate(settings, start=1):
            model = os.path.join(tmp, "model.saslmodel")
            train(sasl_bin, pairs, C, 2.0 ** log2g, mirror, model, args.every)
            s = score(sasl, check, model, args.jobs)
            s.update(mirror=mirror, C=C, log2g=log2g, size_mb=os.path.getsize(model) / 1e6)
            rows.append(s)
            print(f"[{n}/{len(settings)}] mirror {'on' if mirror else 'off'}, C={C:g}, log2 gamma={log2g:g}: "
                  f"exact {s['exact_signs']:.1f} %, within one {s['within1_signs']:.1f} % (mean over signs)",
                  file=sys.stderr)
    best = max(range(len(rows)), key=lambda k: rows[k]["exact_signs"])
    print(f"Validation subjects {', '.join(sorted(held))} ({rows[0]['frames']} processed labelled frames), "
          f"models trained on {', '.join(sorted(subjects - held))}:\n")
    print("| mirror | C | log2 gamma | exact % (signs) | ±1 % (signs) | exact % (pooled) | ±1 % (pooled) | model MB |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k, r in enumerate(rows):
        mark = " **best**" if k == best else ""
        print(f"| {'on' if r['mirror'] else 'off'} | {r['C']:g} | {r['log2g']:g} | {r['exact_signs']:.1f}{mark} | "
              f"{r['within1_signs']:.1f} | {r['exact_pooled']:.1f} | {r['within1_pooled']:.1f} | {r['size_mb']:.0f} |")
    return 0


def main(argv=None):
    try:
        return run(argv)
    except (ValidateError, ev.EvalError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
