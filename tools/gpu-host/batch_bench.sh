#!/bin/bash
# Scaling figures: `sasl batch` over many videos against the number of GPUs (1, 2, 4, 8 where the
# host has them) and workers per GPU, on a GPU host without Debian's OpenCV, with binaries built on
# a Debian machine (tools/gpu-host/README.md).
#   LD_LIBRARY_PATH=$PWD/tools/gpu-host/lib tools/gpu-host/batch_bench.sh [BUILD_DIR] [COPIES]
# Inputs: the real clips as .y4m (tools/gpu-host/data/real_*.y4m.gz, inflated once), each linked
# COPIES times (default 8) under its own name, so the batch holds 3 x COPIES videos. Prints one line
# per run and a table: frames/s and the scaling efficiency (fps / (GPUs x the one-GPU fps)).
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
build=${1:-build}
copies=${2:-8}
data=${SASL_CUDA_CLIPS:-$here/data}
tmp=$(mktemp -d "$here/tmp.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
C=(--set "cascade=$data/haarcascade_frontalface_alt2.xml")
videos=()
for gz in "$data"/real_*.y4m.gz; do
  clip=$(basename "$gz" .y4m.gz)
  gunzip -c "$gz" > "$tmp/$clip.y4m"
  for k in $(seq 1 "$copies"); do
    ln -s "$tmp/$clip.y4m" "$tmp/${clip}_$k.y4m"
    videos+=("$tmp/${clip}_$k.y4m")
  done
done
gpus=$(nvidia-smi --query-gpu=index --format=csv,noheader 2>/dev/null | wc -l)
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | head -1
echo "videos: ${#videos[@]}; GPUs: $gpus"
declare -A fps
run() {  # devices jobs label
  local line
  line=$("$build/bin/sasl" batch "${videos[@]}" --model models/default.saslmodel "${C[@]}" --out-dir "$tmp/out" \
         --devices "$1" --jobs "$2" | grep '^batch:')
  echo "$3 devices=$1 jobs=$2: $line"
  fps[$3]=$(echo "$line" | sed -E 's/.* ([0-9.]+) frames\/s over.*/\1/')
}
counts=()
for n in 1 2 4 8; do [ "$n" -le "$gpus" ] && counts+=("$n"); done
run cpu 1 cpu_1
for jobs in 1 2 4; do
  for n in "${counts[@]}"; do
    devices=$(seq -s, 0 $((n - 1)))
    run "$devices" "$jobs" "g${n}_j$jobs"
  done
done
echo
printf '%-6s %-12s %12s %12s\n' GPUs "workers/GPU" "frames/s" efficiency
for jobs in 1 2 4; do
  for n in "${counts[@]}"; do
    one=${fps[g1_j$jobs]}
    f=${fps[g${n}_j$jobs]}
    printf '%-6s %-12s %12s %12s\n' "$n" "$jobs" "$f" "$(awk -v f="$f" -v o="$one" -v n="$n" 'BEGIN{printf "%.2f", f/(n*o)}')"
  done
done
echo "(CPU, one worker, for scale: ${fps[cpu_1]} frames/s)"
