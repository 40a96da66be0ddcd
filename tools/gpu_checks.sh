#!/bin/bash
# The CUDA checks and figures on a GPU host in one call, with binaries built elsewhere (each step
# has its own time limit so a slow step cannot starve the ones after it; the CUDA tests take about
# 6 minutes, most of it libsvm checking the bundled model).
#   LD_LIBRARY_PATH=$PWD/.carry/lib tools/gpu_checks.sh [BUILD_DIR]
# Steps: the card; the CUDA test suite with the GPU cascade (tools/run_cuda_tests.sh, including the
# out-of-memory tests); the benchmark table (tools/gpu_bench.sh, real clip); the several-videos
# scaling (tools/gpu_batch_bench.sh); an Nsight Systems profile of one CUDA run where nsys exists;
# compute-sanitizer last. Step logs under $OUT (or /tmp/sasl_gpu_checks); their folders end up in logs.tgz.
set -uo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
out=${OUT:-/tmp/sasl_gpu_checks}
mkdir -p "$out"
export SASL_SOURCE_DIR=$PWD
data=tests/data/generated
step() {  # seconds name command...
  local limit=$1 name=$2
  shift 2
  echo "=== $name (limit ${limit}s)"
  local t0=$SECONDS
  timeout "$limit" "$@" > "$out/$name.txt" 2>&1
  local rc=$?
  echo "--- $name: exit $rc in $((SECONDS - t0)) s"
}
date -u
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
echo "host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), load $(cut -d' ' -f1 /proc/loadavg)"

step 420 cuda_tests env OUT="$out/cuda" bash tools/run_cuda_tests.sh "$build" --gpu-faces
grep -E '^\[(cuda-oom|cuda-classifier)\]|^\[  (PASSED|FAILED|SKIPPED) |Failure|identical|DIFFER|^== done' "$out/cuda_tests.txt" | head -40
grep -E '^\[cuda-vs-cpu\]' "$out/cuda_tests.txt" | head -40

step 100 bench env OUT="$out/bench" bash tools/gpu_bench.sh "$build"
sed -n '/=== real_sgbfss/,$p' "$out/bench.txt" | grep -vE '^\s*$' | head -150

step 60 batch_bench bash tools/gpu_batch_bench.sh "$build" 4
tail -12 "$out/batch_bench.txt"

if command -v nsys > /dev/null; then
  clip=/tmp/sasl_profile_clip.y4m
  gunzip -c "$data/real_sgbfss_signer_640x480.y4m.gz" > "$clip"
  step 45 nsys nsys profile --stats=true -o "$out/profile" --force-overwrite true \
      "$build/bin/sasl" bench "$clip" --model models/default.saslmodel --preset default --backend cuda --preload \
      --repeat 1 --no-baselines --set "cascade=$data/haarcascade_frontalface_alt2.xml"
  grep -A14 -E 'cuda_gpu_kern_sum|cuda_api_sum' "$out/nsys.txt" | head -40
else
  echo "=== nsys not on this machine: no profile"
fi

step 110 sanitizer env OUT="$out/sanitize" bash tools/run_cuda_tests.sh "$build" --sanitize-only
grep -E '^== compute|ERROR SUMMARY|^== done' "$out/sanitizer.txt"

# The step folders as one archive, which is easier to copy back than many files.
(cd "$out" && tar -czf logs.tgz --exclude=logs.tgz */ 2>/dev/null && rm -rf -- */) || true
echo "=== logs: $out/*.txt and $out/logs.tgz"
