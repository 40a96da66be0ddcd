#!/usr/bin/env bash
# Go live inside Blender, in a real window under a virtual display (Xvfb), the viewport drawing the
# avatar in its camera view: a video file played as a live source at its own rate, and the figures
# of the take printed (frames/s in and analysed, dropped, latency from a frame's capture to the
# wrist targets' move toward its answer). Needs xvfb, a built module (build/python) and Blender.
#
#   tools/measure_live.sh VIDEO [WIDTHxHEIGHT]     (default 1920x1080, the window's size)
set -euo pipefail
cd "$(dirname "$0")/.."
video=$(realpath "$1")
screen=${2:-1920x1080}
display=:$((700 + RANDOM % 99))
Xvfb "$display" -screen 0 "${screen}x24" -nolisten tcp > /dev/null 2>&1 &
xvfb=$!
tmp=$(mktemp -d)
trap 'kill $xvfb 2> /dev/null || true; rm -rf "$tmp"' EXIT
sleep 2
DISPLAY=$display SASL_NATIVE_PATH=$PWD/build/python timeout 600 blender --factory-startup \
  -P tests/blender/window_live.py -- "$video" "$tmp/live.json" > "$tmp/blender.log" 2>&1 || true
[ -f "$tmp/live.json" ] || { tail -20 "$tmp/blender.log" >&2; exit 1; }
/usr/bin/python3 - "$tmp/live.json" "$video" "$screen" <<'PY'
import json, sys
report = json.load(open(sys.argv[1]))
if report["errors"]:
    sys.exit("measure_live: " + report["errors"][0])
take = report["takes"][1]  # the take at the file's own rate
s, lat = take["stats"], sorted(take["latencies_ms"])
pick = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] if lat else float("nan")
print(f"measure_live: {sys.argv[2]} in Blender's window ({sys.argv[3]}), at the file's own rate:")
print(f"  {s['captured']} frames captured, {s['analysed']} analysed, {s['dropped']} dropped in {s['seconds']:.1f} s: "
      f"in {s['capture_fps']:.1f} frames/s, analysed {s['analysed_fps']:.1f} frames/s")
print(f"  capture to the targets' move: median {pick(0.5):.1f} ms, 99th percentile {pick(0.99):.1f} ms "
      f"over {len(lat)} target updates")
c = report["takes"][0]["compare"]
print(f"  every frame analysed, recorded: {c['equal']}/{c['keyed_checked']} keys equal the offline analysis's")
PY
