#!/bin/bash
# Runs the CUDA backend's checks on a GPU host without Debian's OpenCV, with binaries built on a
# Debian machine (it builds nothing; tools/gpu-host/README.md). Needs the checkout with build/bin,
# models/, tools/gpu-host/data (make_data.sh) and a folder of the libraries (build_libs.sh) that
# LD_LIBRARY_PATH points at.
#
#   LD_LIBRARY_PATH=$PWD/tools/gpu-host/lib tools/gpu-host/run_tests.sh [BUILD_DIR] [--sanitize] [--gpu-faces]
#
# 1. `sasl info` (backends, devices);
# 2. the GoogleTest CUDA tests (CudaBackend, CudaKernels, CudaReference, CudaEquivalence,
#    Backends, CudaClassifier, CudaOutOfMemory), whose [cuda-vs-cpu] lines are the per clip / preset / mode summary
#    and [cuda-classifier] lines the GPU SVM's share of the CPU's cells;
# 3. `sasl extract` with --backend cpu and --backend cuda on the real clips (.y4m), every preset,
#    and cmp of the two .saslfeat files (they must be byte-identical; where they are not, the first
#    differing per-frame lines are shown); this runs whatever step 2 gave;
# 4. with --sanitize (or --sanitize-only: this step alone; --sanitize-all: memcheck over the whole
#    CUDA suite but the out-of-memory tests, much longer): compute-sanitizer memcheck, racecheck and initcheck on the kernel tests and
#    a short end-to-end test (a few minutes);
# with --gpu-faces, also CudaEquivalence.GpuFaceDetector: the whole pipeline with the GPU cascade
# (cuda/face_detect.cu, CudaOptions::gpu_faces) against the CPU.
#
# The test binary finds models/ through SASL_SOURCE_DIR (this checkout) and the clips, the cascade
# and the photograph through SASL_CUDA_CLIPS (default tools/gpu-host/data); where the installed
# cascade is missing, the tests and the sasl commands here take that folder's copy. Logs go to
# $LOGS (default tools/gpu-host/logs). Exit status: 0 when everything passed.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
export SASL_SOURCE_DIR=$PWD
build=build
sanitize=0
only_sanitize=0
sanitize_all=0
gpu_faces=0
for a in "$@"; do
  case "$a" in
    --sanitize) sanitize=1 ;;
    --sanitize-only) sanitize=1; only_sanitize=1 ;;
    --sanitize-all) sanitize=1; sanitize_all=1 ;;
    --gpu-faces) gpu_faces=1 ;;
    *) build=$a ;;
  esac
done
bin=$build/bin
data=${SASL_CUDA_CLIPS:-$here/data}
export SASL_CUDA_CLIPS=$data
logs=${LOGS:-$here/logs}
mkdir -p "$logs"
status=0
cascade=()
system_cascade=/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml
[ -f "$system_cascade" ] || cascade=(--set "cascade=$data/haarcascade_frontalface_alt2.xml")

echo "== sasl info"
"$bin/sasl" info || status=1

if [ "$only_sanitize" = 0 ]; then
echo "== GoogleTest (log: $logs/gtest.log)"
filter='CudaBackend.*:CudaKernels.*:CudaReference.*:CudaEquivalence.*:Backends.*:Classifier.*:CudaClassifier.*:CudaOutOfMemory.*:CudaSvmGpu.*:CudaFaceGpu.*:BatchCuda.*'
[ "$gpu_faces" = 1 ] || filter="$filter:-CudaEquivalence.GpuFaceDetector"
"$bin/sasl_unit_tests" --gtest_filter="$filter" > "$logs/gtest.log" 2>&1 || status=1
grep -E '^\[(cuda|cuda-vs-cpu|cuda-classifier|cuda-oom|mog2 port)\]' "$logs/gtest.log"
grep -E '^\[  (PASSED|FAILED|SKIPPED) |Failure' "$logs/gtest.log"

echo "== sasl extract, cpu against cuda"
# Runs whether or not the GoogleTest step passed (its own failures count on their own).
# The per-frame lines of a .saslfeat: frame, face, face used, moving, processed, cleaned, has.
frame_lines() { grep -a -E '^[0-9]+ [01]( -?[0-9]+){8} [0-9]+ [01] [0-9]+ [01]$' "$1"; }
if ! "$bin/sasl" info | grep -q '^backends:.*cuda'; then
  echo "no usable CUDA device: skipped"
  status=1
else
  tmp=$(mktemp -d "$here/tmp.XXXXXX")
  for gz in "$data"/real_*.y4m.gz; do
    [ -e "$gz" ] || { echo "no $data/real_*.y4m.gz (tools/gpu-host/make_data.sh)"; status=1; break; }
    clip=$(basename "$gz" .y4m.gz)
    gunzip -c "$gz" > "$tmp/$clip.y4m"
    for preset in default mod orig; do
      rm -f "$tmp/cpu.saslfeat" "$tmp/cuda.saslfeat"
      "$bin/sasl" extract "$tmp/$clip.y4m" --preset $preset "${cascade[@]}" --out "$tmp/cpu.saslfeat" --quiet || status=1
      "$bin/sasl" extract "$tmp/$clip.y4m" --preset $preset "${cascade[@]}" --backend cuda --out "$tmp/cuda.saslfeat" \
          > "$logs/extract_${clip}_$preset.txt" 2>&1 || { status=1; cat "$logs/extract_${clip}_$preset.txt"; }
      if cmp -s "$tmp/cpu.saslfeat" "$tmp/cuda.saslfeat"; then
        echo "$clip $preset: .saslfeat identical ($(sed -n 3p "$logs/extract_${clip}_$preset.txt" | sed 's/^ *//'))"
      else
        echo "$clip $preset: .saslfeat DIFFER ($(cmp "$tmp/cpu.saslfeat" "$tmp/cuda.saslfeat" 2>&1 | sed 's/^.*differ: //'))"
        status=1
        # The frames whose counts or flags differ (first 10), '<' cpu, '>' cuda; features bytes are not shown.
        diff <(frame_lines "$tmp/cpu.saslfeat") <(frame_lines "$tmp/cuda.saslfeat") | grep -E '^[<>]' | head -n 20
        cp "$tmp/cpu.saslfeat" "$logs/${clip}_${preset}_cpu.saslfeat"
        cp "$tmp/cuda.saslfeat" "$logs/${clip}_${preset}_cuda.saslfeat"
      fi
    done
    rm -f "$tmp/$clip.y4m"
  done
  rm -rf "$tmp"
fi
fi  # only_sanitize

if [ "$sanitize" = 1 ]; then
  sanitizer=${CUDA_HOME:-/usr/local/cuda}/bin/compute-sanitizer
  command -v "$sanitizer" > /dev/null || sanitizer=$(command -v compute-sanitizer || true)
  if [ -z "$sanitizer" ]; then
    echo "== compute-sanitizer not found: skipped"
  else
    subset='CudaKernels.MorphologyMatchesOpenCv:CudaKernels.AreaResizeMatchesOpenCv:CudaKernels.GeneralAreaResizeMatchesOpenCv:CudaEquivalence.ParameterVariants'
    # --sanitize-all: memcheck over every CUDA test but the out-of-memory ones (they fill the device
    # the tool needs too); racecheck and initcheck, much slower, stay on the subset.
    everything='CudaBackend.*:CudaKernels.*:CudaEquivalence.*:CudaClassifier.*:CudaSvmGpu.*:CudaFaceGpu.*:BatchCuda.*'
    for tool in memcheck racecheck initcheck; do
      if [ "$sanitize_all" = 1 ] && [ $tool = memcheck ]; then
        # One run per suite, each with its own time limit, so that one slow suite (the GPU cascade
        # under memcheck) cannot take the others' time; a suite cut off reports what it printed.
        IFS=: read -ra suites <<< "$everything"
        for suite in "${suites[@]}"; do
          log="$logs/sanitizer_memcheck_${suite%.*}.log"
          echo "== compute-sanitizer --tool memcheck $suite (log: $log)"
          timeout "${SASL_SANITIZE_LIMIT:-300}" "$sanitizer" --tool memcheck --error-exitcode 97 "$bin/sasl_unit_tests" \
              --gtest_filter="$suite" > "$log" 2>&1
          rc=$?
          [ $rc = 0 ] || { status=1; echo "   exit $rc (124: cut off by the time limit)"; }
          grep -E 'ERROR SUMMARY|^\[  (PASSED|FAILED) ' "$log"
        done
        continue
      fi
      echo "== compute-sanitizer --tool $tool (log: $logs/sanitizer_$tool.log)"
      "$sanitizer" --tool $tool --error-exitcode 97 "$bin/sasl_unit_tests" --gtest_filter="$subset" \
          > "$logs/sanitizer_$tool.log" 2>&1 || status=1
      tail -n 3 "$logs/sanitizer_$tool.log"
    done
  fi
fi
echo "== done: status $status"
exit $status
