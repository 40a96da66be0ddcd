#!/usr/bin/python3
"""Convert a video OpenCV can read into YUV4MPEG2 (.y4m), for machines without OpenCV's videoio
(a GPU host without Debian's OpenCV): native/src/video.cpp reads .y4m itself.

Writes C444 (no chroma subsampling: full-range YCbCr as OpenCV's COLOR_BGR2YCrCb, planes Y, Cb, Cr,
the layout sasl::Y4mWriter writes and the reader expects), or C420jpeg with --420 (OpenCV's I420).
An output name ending in .gz is gzip-compressed (the CUDA equivalence test inflates it). The file
is written under a temporary name and renamed when complete.

  /usr/bin/python3 tools/make_y4m.py ../shared/real/sgbfss_signer_640x480.mp4 --out clip.y4m.gz
  /usr/bin/python3 tools/make_y4m.py in.mp4 --out in.y4m --frames 60 --420

Exit codes: 0 done, 1 a failure while reading or writing (one line on stderr), 2 bad arguments.
"""

import argparse
import fractions
import gzip
import os
import sys

try:
    import cv2
except ImportError:  # pragma: no cover - reported as a clear error
    sys.stderr.write("make_y4m: error: OpenCV for Python is missing (apt install python3-opencv)\n")
    sys.exit(1)

from sasltools.atomic import atomic_path
from sasltools.y4m import Y4mWriter

PROG = "make_y4m"


def fail(message):
    sys.stderr.write("%s: error: %s\n" % (PROG, message))
    sys.exit(1)


def frame_rate(fps):
    """F<num>:<den> as sasl::Y4mWriter writes it (fps to a thousandth)."""
    if not (fps > 0 and fps < 1000):
        fps = 25.0
    f = fractions.Fraction(int(round(fps * 1000)), 1000)
    return "%d:%d" % (f.numerator, f.denominator)


def main(argv):
    parser = argparse.ArgumentParser(prog=PROG, description="Convert a video to YUV4MPEG2 (.y4m or .y4m.gz).")
    parser.add_argument("video", help="input video (anything cv2.VideoCapture opens)")
    parser.add_argument("--out", required=True, help="output .y4m, or .y4m.gz to compress")
    parser.add_argument("--frames", type=int, default=0, help="at most this many frames (0: all)")
    parser.add_argument("--420", dest="subsample", action="store_true", help="write C420jpeg instead of C444")
    args = parser.parse_args(argv)
    if args.frames < 0:
        parser.error("--frames must be 0 or more")
    if not (args.out.endswith(".y4m") or args.out.endswith(".y4m.gz")):
        parser.error("--out must end with .y4m or .y4m.gz")
    if not os.path.isfile(args.video):
        fail("cannot read video '%s': file not found" % args.video)

    cap = cv2.VideoCapture(args.video)
    if not cap.isOpened():
        fail("cannot read video '%s': not a video file OpenCV can open" % args.video)
    ok, frame = cap.read()
    if not ok or frame is None:
        fail("cannot read video '%s': no frames could be decoded" % args.video)
    height, width = frame.shape[:2]
    if args.subsample and (width % 2 or height % 2):
        fail("--420 needs an even width and height (%dx%d)" % (width, height))
    rate = frame_rate(cap.get(cv2.CAP_PROP_FPS))

    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    count = 0
    try:
        opener = (lambda p: gzip.open(p, "wb", compresslevel=6)) if args.out.endswith(".gz") else (lambda p: open(p, "wb"))
        with atomic_path(args.out) as tmp, opener(tmp) as out:
            y4m = Y4mWriter(out, width, height, rate, args.subsample)
            while ok and frame is not None and (args.frames == 0 or count < args.frames):
                if frame.shape[:2] != (height, width):
                    raise RuntimeError("frame %d has another size" % count)
                y4m.write(frame)
                count += 1
                ok, frame = cap.read()
    except Exception as e:  # noqa: BLE001 - one clear line, no partial file
        fail("cannot write '%s': %s" % (args.out, e))
    print("%s: %d frames %dx%d -> %s" % (args.video, count, width, height, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
