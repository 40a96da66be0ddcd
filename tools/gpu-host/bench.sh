#!/bin/bash
# The CUDA benchmark on a GPU host without Debian's OpenCV, with binaries built on a Debian machine
# (tools/gpu-host/README.md; figures in docs/benchmarks.md, "CUDA on a GPU host"): CPU and CUDA in
# the same run, every preset, preload (throughput batches), stream, and latency mode (--batch 1),
# on the SGB-FSS real clip and a procedural clip as .y4m.
#   LD_LIBRARY_PATH=$PWD/tools/gpu-host/lib tools/gpu-host/bench.sh [BUILD_DIR] [MODEL]
# Writes the tables to stdout and JSON to $LOGS (default tools/gpu-host/logs/bench).
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
build=${1:-build}
model=${2:-models/default.saslmodel}
out=${LOGS:-$here/logs/bench}
mkdir -p "$out"
data=${SASL_CUDA_CLIPS:-$here/data}
C=(--set "cascade=$data/haarcascade_frontalface_alt2.xml")
tmp=$(mktemp -d "$here/tmp.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
"$build/bin/sasl" info
git log -1 --format='commit %h %s' 2>/dev/null || true
for gz in "$data"/real_sgbfss_signer_640x480.y4m.gz "$data"/procedural_seed1_640x480.y4m.gz; do
  clip=$(basename "$gz" .y4m.gz)
  gunzip -c "$gz" > "$tmp/$clip.y4m"
  for backend in cpu cuda; do
    for mode in preload stream latency; do
      case $mode in
        preload) m=(--preload) ;;
        stream) m=(--stream) ;;
        latency) m=(--preload --batch 1) ;;
      esac
      echo "=== $clip $backend $mode"
      "$build/bin/sasl" bench "$tmp/$clip.y4m" --model "$model" --preset default,mod,orig "${C[@]}" \
          --backend $backend "${m[@]}" --repeat 3 --json "$out/bench_${clip}_${backend}_$mode.json" \
          $( [ $mode = preload ] || echo --no-baselines )
    done
  done
  rm -f "$tmp/$clip.y4m"
done
