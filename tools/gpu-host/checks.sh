#!/bin/bash
# The CUDA checks and figures on a GPU host without Debian's OpenCV in one call, with binaries built
# on a Debian machine (tools/gpu-host/README.md).
#   LD_LIBRARY_PATH=$PWD/tools/gpu-host/lib tools/gpu-host/checks.sh [BUILD_DIR]
# Steps: the card; the CUDA test suite with the GPU cascade (run_tests.sh, including the
# out-of-memory tests); the benchmark table (bench.sh, real clip); the several-videos scaling
# (batch_bench.sh); an Nsight Systems profile of one CUDA run where nsys exists; compute-sanitizer
# last. Each step's whole output goes to $LOGS/<step>.txt (default tools/gpu-host/logs); the lines
# that matter are printed here.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
build=${1:-build}
out=${LOGS:-$here/logs}
mkdir -p "$out"
data=${SASL_CUDA_CLIPS:-$here/data}
step() {  # name command...
  local name=$1
  shift
  echo "=== $name"
  local t0=$SECONDS
  "$@" > "$out/$name.txt" 2>&1
  local rc=$?
  echo "--- $name: exit $rc in $((SECONDS - t0)) s"
}
date -u
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
echo "host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), load $(cut -d' ' -f1 /proc/loadavg)"

step cuda_tests env LOGS="$out/cuda" bash "$here/run_tests.sh" "$build" --gpu-faces
grep -E '^\[(cuda-oom|cuda-classifier)\]|^\[  (PASSED|FAILED|SKIPPED) |Failure|identical|DIFFER|^== done' "$out/cuda_tests.txt" | head -40
grep -E '^\[cuda-vs-cpu\]' "$out/cuda_tests.txt" | head -40

step bench env LOGS="$out/bench" bash "$here/bench.sh" "$build"
sed -n '/=== real_sgbfss/,$p' "$out/bench.txt" | grep -vE '^\s*$' | head -150

step batch_bench bash "$here/batch_bench.sh" "$build" 4
tail -12 "$out/batch_bench.txt"

if command -v nsys > /dev/null; then
  tmp=$(mktemp -d "$here/tmp.XXXXXX")
  clip=$tmp/real_sgbfss_signer_640x480.y4m
  gunzip -c "$data/real_sgbfss_signer_640x480.y4m.gz" > "$clip"
  step nsys nsys profile --stats=true -o "$out/profile" --force-overwrite true \
      "$build/bin/sasl" bench "$clip" --model models/default.saslmodel --preset default --backend cuda --preload \
      --repeat 1 --no-baselines --set "cascade=$data/haarcascade_frontalface_alt2.xml"
  rm -rf "$tmp"
  grep -A14 -E 'cuda_gpu_kern_sum|cuda_api_sum' "$out/nsys.txt" | head -40
else
  echo "=== nsys not on this machine: no profile"
fi

step sanitizer env LOGS="$out/sanitize" bash "$here/run_tests.sh" "$build" --sanitize-only
grep -E '^== compute|ERROR SUMMARY|^== done' "$out/sanitizer.txt"
echo "=== logs: $out"
