#!/usr/bin/python3
"""Render the synthetic signer corpus and check it.

    /usr/bin/python3 corpus/make_corpus.py --out DIR [--jobs N] [--subjects s01,s02] [--signs Wide,Bye]
                                          [--reps 3] [--free 4] [--limit N] [--force] [--dry-run]
    /usr/bin/python3 corpus/make_corpus.py --out DIR --check [--subjects ...] [--signs ...] [--jobs N]

Render: every subject x sign x repetition (seeds 1..reps) plus --free videos of free random arm
motion per subject (sign "Free", seeds 1..free), each by one `blender -b ... corpus/render_sign.py`
run, N at a time (default: the number of CPUs). Most videos are 640x480 at 15 frames/s as in the
thesis; about a quarter, picked from the video's name, get 25 or 30 frames/s and/or 640x360 or
320x240 (variant()). Videos whose .mp4, .csv and .json already exist are skipped (--force renders
them again). Afterwards DIR/index.csv lists every video of the corpus found in DIR.

Check: decodes every listed video and runs OpenCV's Viola-Jones cascade (haarcascade_frontalface_alt2,
detectMultiScale(grey, 1.1, 3, minSize 20x20), as the thesis's 'orig' face stage) on every frame:
the detection rate per subject must be at least 98 %; it also reports how well the largest
detection overlaps the labelled face box. Label sanity: the CSV has one row per frame, 0-based; the
share of wrist labels inside the frame (at least 95 % overall); and the spread of the wrists over the
168 cells of the wrist grid (docs/design.md, "The wrist grid"; cells computed from the labelled face box): distinct cells per hand
and the largest share of frames in one cell. Exit code 1 when a check fails.

Subjects and the held-out split: corpus/subjects.py. Full-corpus command and timing: corpus/README.md.
"""
import argparse
import csv
import json
import os
import random
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "tools"))  # sasltools

import signs  # noqa: E402
from sasltools import grid  # noqa: E402
from sasltools.atomic import atomic_open  # noqa: E402
import subjects  # noqa: E402

PROG = "make_corpus"
RENDER = os.path.join(HERE, "render_sign.py")
CASCADE_PATHS = ("/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml",
                 "/usr/share/opencv/haarcascades/haarcascade_frontalface_alt2.xml")
INDEX_COLUMNS = ("video", "labels", "meta", "subject", "split", "sign", "seed", "fps", "width", "height", "frames",
                 "seconds")
DETECTION_MIN = 0.98
INSIDE_MIN = 0.95


class Failure(Exception):
    pass


def variant(subject, sign, seed):
    """(fps, width, height) of a video: 640x480 at 15 frames/s (the thesis) for about 73 %, else a
    rate of 15, 25 or 30 frames/s with 640x480, 640x360 or 320x240 (never the default pair)."""
    rng = random.Random(f"variant|{subject}|{sign}|{seed}")
    if rng.random() < 0.73:
        return 15, 640, 480
    while True:
        fps = rng.choice((15, 25, 30))
        w, h = rng.choice(((640, 480), (640, 360), (320, 240)))
        if (fps, w, h) != (15, 640, 480):
            return fps, w, h


# Seeds of the real look (--look real) start here, so its videos never share a name with the standard ones.
REAL_LOOK_SEED0 = 100


def real_variant(subject, sign, seed):
    """(fps, width, height) of a real-look video: 25 or 30 frames/s, as real recordings are, at
    640x480, 640x360 or 320x240."""
    rng = random.Random(f"real-variant|{subject}|{sign}|{seed}")
    return rng.choice((25, 30)), *rng.choice(((640, 480), (640, 360), (320, 240)))


def plan(subject_ids, sign_names, reps, free, look="standard"):
    jobs = []
    seed0, var = (REAL_LOOK_SEED0, real_variant) if look == "real" else (0, variant)
    for s in subject_ids:
        for sign in sign_names:
            for seed in range(seed0 + 1, seed0 + reps + 1):
                jobs.append((s, sign, seed) + var(s, sign, seed))
        for seed in range(seed0 + 1, seed0 + free + 1):
            jobs.append((s, signs.FREE, seed) + var(s, signs.FREE, seed))
    return jobs


def only_videos(jobs, spec):
    """The jobs named by --videos (stems, comma-separated or @FILE), in plan order."""
    if spec.startswith("@"):
        try:
            with open(spec[1:]) as fh:
                names = [ln.strip() for ln in fh if ln.strip()]
        except OSError as exc:
            raise Failure(f"cannot read the video list {spec[1:]}: {exc.strerror}") from None
    else:
        names = [v.strip() for v in spec.split(",") if v.strip()]
    wanted = set(names)
    planned = {stem(*j[:3]) for j in jobs}
    unknown = sorted(wanted - planned)
    if unknown:
        raise Failure(f"{len(unknown)} named video(s) not in the plan of these subjects, signs, --reps and --free: "
                      f"{', '.join(unknown[:5])}{' ...' if len(unknown) > 5 else ''}")
    return [j for j in jobs if stem(*j[:3]) in wanted]


def stem(subject, sign, seed):
    return f"{subject}_{sign}_{seed}"


def complete(out, st):
    return all(os.path.exists(os.path.join(out, st + ext)) for ext in (".mp4", ".csv", ".json"))


def render_one(job, out, blender, timeout, frames=None, keep_every=1, look="standard", head_motion=None):
    subject, sign, seed, fps, w, h = job
    cmd = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", RENDER, "--", "--subject", subject,
           "--sign", sign, "--seed", str(seed), "--out", out, "--fps", str(fps), "--width", str(w), "--height", str(h),
           "--quiet", "--keep-every", str(keep_every), "--look", look] + (["--frames", str(frames)] if frames else []) \
        + (["--head-motion", str(head_motion)] if head_motion is not None else [])
    t0 = time.time()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return job, False, f"timed out after {timeout} s", time.time() - t0
    ok = r.returncode == 0 and complete(out, stem(subject, sign, seed))
    msg = ""
    if not ok:
        lines = [ln for ln in (r.stderr + r.stdout).splitlines() if "error" in ln.lower() and "EGL" not in ln]
        msg = lines[-1] if lines else f"exit code {r.returncode}"
    return job, ok, msg, time.time() - t0


def write_index(out):
    """DIR/index.csv from every video's metadata in DIR (temporary file, then rename)."""
    rows = []
    for name in sorted(os.listdir(out)):
        if not name.endswith(".json") or name.startswith("."):
            continue
        st = name[:-5]
        if not complete(out, st):
            continue
        try:
            with open(os.path.join(out, name)) as fh:
                m = json.load(fh)
        except (OSError, ValueError):
            continue
        if m.get("generator") != "corpus/render_sign.py":
            continue
        rows.append({"video": st + ".mp4", "labels": st + ".csv", "meta": name, "subject": m["subject"],
                     "split": m["split"], "sign": m["sign"], "seed": m["seed"], "fps": m["fps"], "width": m["width"],
                     "height": m["height"], "frames": m["frames"], "seconds": m.get("seconds", "")})
    path = os.path.join(out, "index.csv")
    with atomic_open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=INDEX_COLUMNS)
        wr.writeheader()
        wr.writerows(rows)
    return path, rows


def do_render(args, subject_ids, sign_names):
    blender = shutil.which(args.blender) or args.blender
    if not os.path.exists(blender):
        raise Failure(f"blender not found ({args.blender}); apt install blender")
    os.makedirs(args.out, exist_ok=True)
    jobs = plan(subject_ids, sign_names, args.reps, args.free, args.look)
    if args.videos is not None:
        jobs = only_videos(jobs, args.videos)
    todo = [j for j in jobs if args.force or not complete(args.out, stem(*j[:3]))]
    done = len(jobs) - len(todo)
    if args.limit is not None:
        todo = todo[:args.limit]
    print(f"{PROG}: {len(jobs)} videos planned, {done} already there, rendering {len(todo)} with {args.jobs} jobs",
          flush=True)
    if args.dry_run:
        for j in todo:
            print("  " + stem(*j[:3]) + f"  {j[3]} fps {j[4]}x{j[5]}")
        return 0
    failed = 0
    t0 = time.time()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(render_one, j, args.out, blender, args.timeout, args.frames, args.keep_every,
                               args.look, args.head_motion) for j in todo]
        for n, fut in enumerate(as_completed(futures), 1):
            job, ok, msg, secs = fut.result()
            name = stem(*job[:3])
            if ok:
                print(f"{PROG}: [{n}/{len(todo)}] {name} ({job[3]} fps {job[4]}x{job[5]}) {secs:.1f} s", flush=True)
            else:
                failed += 1
                print(f"{PROG}: [{n}/{len(todo)}] {name} FAILED: {msg}", flush=True)
    path, rows = write_index(args.out)
    print(f"{PROG}: {len(todo) - failed} rendered, {failed} failed in {time.time() - t0:.0f} s; "
          f"{path} lists {len(rows)} videos", flush=True)
    return 1 if failed else 0


# ---------------------------------------------------------------------------------------------
# check

def cell(px, py, face):
    """The wrist grid cell (1..168; docs/design.md, "The wrist grid") of a point, and whether it was inside the grid."""
    return grid.locate(px, py, face)


def check_video(out, row):
    import cv2
    cv2.setNumThreads(1)       # one process per video already
    cascade = next((p for p in CASCADE_PATHS if os.path.exists(p)), None)
    if cascade is None:
        raise Failure("the Haar cascade haarcascade_frontalface_alt2.xml is missing (apt install opencv-data)")
    det = cv2.CascadeClassifier(cascade)
    with open(os.path.join(out, row["labels"])) as fh:
        labels = list(csv.DictReader(fh))
    problems = []
    if [int(r["frame"]) for r in labels] != list(range(len(labels))):
        problems.append("label frames are not 0..N-1")
    if len(labels) != int(row["frames"]):
        problems.append(f"{len(labels)} label rows, metadata says {row['frames']} frames")
    cap = cv2.VideoCapture(os.path.join(out, row["video"]))
    w, h = int(row["width"]), int(row["height"])
    n = found = 0
    ious = []
    inside = 0
    cells_r, cells_l, grid_out = [], [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if n >= len(labels):
            n += 1
            continue
        if frame.shape[1] != w or frame.shape[0] != h:
            problems.append(f"frame size {frame.shape[1]}x{frame.shape[0]}, metadata says {w}x{h}")
            break
        lab = labels[n]
        face = tuple(float(lab[k]) for k in ("face_x", "face_y", "face_w", "face_h"))
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        faces = det.detectMultiScale(grey, 1.1, 3, minSize=(20, 20))
        if len(faces):
            found += 1
            x, y, bw, bh = max(faces, key=lambda b: b[2] * b[3])
            ix = max(0.0, min(x + bw, face[0] + face[2]) - max(x, face[0]))
            iy = max(0.0, min(y + bh, face[1] + face[3]) - max(y, face[1]))
            inter = ix * iy
            ious.append(inter / (bw * bh + face[2] * face[3] - inter))
        for side, acc in (("right", cells_r), ("left", cells_l)):
            px, py = float(lab[side + "_x"]), float(lab[side + "_y"])
            inside += 0 <= px < w and 0 <= py < h
            c, in_grid = cell(px, py, face)
            acc.append(c)
            grid_out += not in_grid
        n += 1
    if n != len(labels):
        problems.append(f"{n} decoded frames, {len(labels)} label rows")
    return {"video": row["video"], "subject": row["subject"], "sign": row["sign"], "frames": n, "found": found,
            "ious": ious, "inside": inside, "wrists": 2 * min(n, len(labels)), "cells_r": cells_r, "cells_l": cells_l,
            "grid_out": grid_out, "problems": problems}


def do_check(args, subject_ids, sign_names):
    index = os.path.join(args.out, "index.csv")
    if not os.path.exists(index):
        if not os.path.isdir(args.out):
            raise Failure(f"{args.out} is not a folder")
        write_index(args.out)
    with open(index) as fh:
        rows = [r for r in csv.DictReader(fh) if r["subject"] in subject_ids and r["sign"] in sign_names]
    if not rows:
        raise Failure(f"no videos to check in {args.out}")
    from collections import Counter, defaultdict
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(check_video, [args.out] * len(rows), rows, chunksize=1))
    ok = True
    per_subject = defaultdict(lambda: {"frames": 0, "found": 0, "ious": [], "videos": 0})
    for r in results:
        p = per_subject[r["subject"]]
        p["frames"] += r["frames"]
        p["found"] += r["found"]
        p["ious"] += r["ious"]
        p["videos"] += 1
        for msg in r["problems"]:
            ok = False
            print(f"{PROG}: {r['video']}: {msg}")
    print("face detection (Viola-Jones alt2, scale 1.1, 3 neighbours, min 20 px) per subject:")
    print(f"  {'subject':8} {'split':6} {'tone':13} {'videos':>6} {'frames':>7} {'found':>7} {'rate':>7} {'IoU':>5}")
    for s in subject_ids:
        if s not in per_subject:
            continue
        p = per_subject[s]
        rate = p["found"] / max(1, p["frames"])
        iou = sum(p["ious"]) / max(1, len(p["ious"]))
        flag = "" if rate >= DETECTION_MIN else f"  < {DETECTION_MIN:.0%}: FAIL"
        ok &= rate >= DETECTION_MIN
        d = subjects.get(s)
        print(f"  {s:8} {d['split']:6} {d['tone']:13} {p['videos']:6d} {p['frames']:7d} {p['found']:7d} {rate:7.1%} "
              f"{iou:5.2f}{flag}")
    worst = sorted(results, key=lambda r: r["found"] / max(1, r["frames"]))[:5]
    print("  lowest videos: " + ", ".join(f"{r['video']} {r['found']}/{r['frames']}" for r in worst))
    inside = sum(r["inside"] for r in results)
    wrists = sum(r["wrists"] for r in results)
    share = inside / max(1, wrists)
    ok &= share >= INSIDE_MIN
    print(f"wrist labels inside the frame: {inside}/{wrists} = {share:.1%}"
          + ("" if share >= INSIDE_MIN else f"  < {INSIDE_MIN:.0%}: FAIL"))
    grid_out = sum(r["grid_out"] for r in results)
    print(f"wrist labels outside the 14x12 grid (clamped into it): {grid_out}/{wrists} = {grid_out / max(1, wrists):.1%}")
    for side in ("r", "l"):
        cnt = Counter(c for r in results for c in r["cells_" + side])
        total = sum(cnt.values())
        top, top_n = cnt.most_common(1)[0] if cnt else (0, 0)
        name = "right" if side == "r" else "left"
        print(f"{name} wrist: {len(cnt)} of 168 cells used; most frequent cell {top} holds {top_n / max(1, total):.1%} "
              f"of the frames")
    per_sign = defaultdict(set)
    for r in results:
        per_sign[r["sign"]].update(r["cells_r"])
    print("right-wrist cells per sign: " + ", ".join(f"{s} {len(per_sign[s])}" for s in sorted(per_sign)))
    print(f"{PROG}: check {'passed' if ok else 'FAILED'} ({len(results)} videos, "
          f"{sum(r['frames'] for r in results)} frames)")
    return 0 if ok else 1


def main(argv):
    p = argparse.ArgumentParser(prog="make_corpus.py", description="Render and check the synthetic signer corpus.")
    p.add_argument("--out", required=True, help="corpus folder")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel renders (default: CPUs)")
    p.add_argument("--subjects", help="comma-separated subject ids (default: all), or 'train' / 'test'")
    p.add_argument("--signs", help="comma-separated sign names (default: the 14 signs and Free; without Free in "
                                   "the list no free-motion videos)")
    p.add_argument("--reps", type=int, default=3, help="repetitions (seeds 1..N) per subject and sign (default 3)")
    p.add_argument("--free", type=int, default=4, help="free-motion videos (sign Free, seeds 1..N) per subject "
                                                          "(default 4)")
    p.add_argument("--videos", metavar="STEMS",
                   help="only these videos of the plan: comma-separated stems (s11_Cracker_2) or @FILE with one "
                        "stem per line (with --force: render exactly these again)")
    p.add_argument("--limit", type=int, help="render at most this many videos")
    p.add_argument("--frames", type=int, help="frames per video (default: from each sign's timing; for quick samples)")
    p.add_argument("--keep-every", type=int, default=1, metavar="K",
                   help="keep every K-th frame of each video (render_sign.py --keep-every; default 1: all): "
                        "training data at a K-th of the cost")
    p.add_argument("--look", choices=("standard", "real"), default="standard",
                   help="real: videos that look as real recordings mostly do (render_sign.py --look real; seeds "
                        f"from {REAL_LOOK_SEED0 + 1}, 25 or 30 frames/s)")
    p.add_argument("--head-motion", type=float, metavar="F",
                   help="scale of the head's motion (render_sign.py --head-motion; default: the look's, 1 standard, "
                        "0.3 real)")
    p.add_argument("--force", action="store_true", help="render again videos that exist")
    p.add_argument("--dry-run", action="store_true", help="list what would be rendered")
    p.add_argument("--check", action="store_true", help="check the corpus instead of rendering")
    p.add_argument("--blender", default="blender", help="Blender executable (default: blender)")
    p.add_argument("--timeout", type=int, default=1800, help="seconds per video before giving up (default 1800)")
    args = p.parse_args(argv)
    if args.jobs < 1 or args.reps < 0 or args.free < 0 or (args.limit is not None and args.limit < 0):
        p.error("--jobs must be at least 1; --reps, --free and --limit not negative")
    if not 1 <= args.keep_every <= 10:
        p.error("--keep-every must be from 1 to 10")
    if args.subjects in ("train", "test"):
        subject_ids = subjects.subject_ids(args.subjects)
    elif args.subjects:
        subject_ids = [s.strip() for s in args.subjects.split(",") if s.strip()]
        bad = [s for s in subject_ids if s not in subjects.SUBJECTS]
        if bad:
            p.error(f"unknown subject(s) {', '.join(bad)} (known: {', '.join(subjects.SUBJECTS)})")
    else:
        subject_ids = subjects.subject_ids()
    if args.signs:
        try:
            sign_names = [signs.canonical(s.strip()) for s in args.signs.split(",") if s.strip()]
        except ValueError as exc:
            p.error(str(exc))
    else:
        sign_names = list(signs.SIGNS) + [signs.FREE]
    if signs.FREE not in sign_names:
        args.free = 0                      # --signs without Free: no free-motion videos
    sign_names = [s for s in sign_names if s != signs.FREE]
    args.out = os.path.abspath(args.out)
    try:
        if args.check:
            return do_check(args, subject_ids, sign_names + ([signs.FREE] if args.free else []))
        return do_render(args, subject_ids, sign_names)
    except Failure as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
