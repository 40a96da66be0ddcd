#!/usr/bin/env python3
"""Compare the optimised CPU path's answers with the plain per-frame path's, video by video.

    /usr/bin/python3 tools/compare_paths.py VIDEO... [--model M] [--preset P] [--set NAME=VALUE] [--min 99.9] [--jobs N]
    /usr/bin/python3 tools/compare_paths.py --corpus out/corpus [--seeds 1] [--model M] ...

Each video goes through `sasl.analyse` twice, as it is and with `plain=true` (whole-frame face search
every frame, one OpenCV call per stage, one frame at a time), and the tool counts the frames whose
processed flag and both cells are equal, and those whose face boxes are equal. It prints one line
per video that differs and a total; it exits 1 when the share of frames with equal cells is below
--min per cent (default 99.9), 2 on bad arguments.
"""
import argparse
import csv
import os
import sys
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
# The native module: $SASL_BUILD_DIR/python, else the source tree's build/python.
sys.path.insert(0, os.path.join(os.environ.get("SASL_BUILD_DIR", os.path.join(HERE, "..", "build")), "python"))


def corpus_videos(folder, seeds):
    index = os.path.join(folder, "index.csv")
    if not os.path.isfile(index):
        raise SystemExit(f"compare_paths: no {index} (render the corpus: corpus/README.md)")
    with open(index, newline="") as f:
        rows = [r for r in csv.DictReader(f) if not seeds or r["seed"] in seeds]
    return [os.path.join(folder, r["video"]) for r in rows]


def compare(sasl, model, video, preset, params):
    fast = sasl.analyse(video, model, preset=preset, params=params)
    plain = sasl.analyse(video, model, preset=preset, params={**params, "plain": "true"})
    same = ((fast["processed"] == plain["processed"]) & (fast["right_cell"] == plain["right_cell"])
            & (fast["left_cell"] == plain["left_cell"]))
    faces = (fast["faces"] == plain["faces"]).all(axis=1)
    return len(same), int(same.sum()), int(faces.sum())


def main(argv):
    p = argparse.ArgumentParser(prog="compare_paths.py", description=__doc__.split("\n\n")[0])
    p.add_argument("videos", nargs="*", help="videos to compare")
    p.add_argument("--corpus", help="a corpus folder: its index.csv's videos")
    p.add_argument("--seeds", help="with --corpus: only these repetitions (comma-separated seeds, e.g. 1)")
    p.add_argument("--model", default=os.path.join(HERE, "..", "models", "default.saslmodel"))
    p.add_argument("--preset", default="", help="extraction preset (default: the model's)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="an extraction parameter for both paths (repeatable; `sasl params` lists them)")
    p.add_argument("--min", type=float, default=99.9, help="per cent of frames with equal cells to pass (default 99.9)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="videos at once (default: CPUs)")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error("--jobs must be at least 1")
    if not 0 <= args.min <= 100:
        p.error("--min must be a percentage")
    params = {}
    for item in args.set:
        name, eq, value = item.partition("=")
        if not eq or not name:
            p.error(f"--set wants NAME=VALUE, not {item!r}")
        if name == "plain":
            p.error("--set plain: the tool runs both paths itself")
        params[name] = value
    videos = list(args.videos)
    if args.corpus:
        seeds = {s.strip() for s in args.seeds.split(",")} if args.seeds else set()
        videos += corpus_videos(args.corpus, seeds)
    if not videos:
        p.error("no videos (give some, or --corpus)")
    missing = [v for v in videos if not os.path.isfile(v)]
    if missing:
        p.error(f"not a file: {missing[0]}")
    try:
        import sasl
    except ImportError as e:
        print(f"compare_paths: the native module is missing ({e}); build it (README) or set SASL_BUILD_DIR", file=sys.stderr)
        return 2
    try:
        model = sasl.Model.load(args.model)
    except Exception as e:  # the core's error says what is wrong with the file
        print(f"compare_paths: {e}", file=sys.stderr)
        return 2

    frames = equal = faces = 0
    try:
        with ThreadPoolExecutor(args.jobs) as pool:
            results = pool.map(lambda v: compare(sasl, model, v, args.preset, params), videos)
            for video, (n, same, face) in zip(videos, results):
                frames += n
                equal += same
                faces += face
                if same < n or face < n:
                    print(f"{os.path.basename(video)}: cells equal {same}/{n}, faces equal {face}/{n}", flush=True)
    except Exception as e:  # the core's error names the parameter or the video
        print(f"compare_paths: {e}", file=sys.stderr)
        return 2
    share = 100.0 * equal / frames if frames else 100.0
    print(f"compare_paths: {len(videos)} video{'' if len(videos) == 1 else 's'}, {frames} frames: cells equal on {equal} ({share:.2f} %), "
          f"faces equal on {faces} ({100.0 * faces / max(frames, 1):.2f} %); bar {args.min} %: "
          f"{'met' if share >= args.min else 'NOT met'}")
    return 0 if share >= args.min else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
