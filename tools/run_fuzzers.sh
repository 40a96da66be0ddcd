#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz (clang, -fsanitize=fuzzer,address,undefined, in
# build-fuzz) and runs each for a bounded time on a copy of its committed seed corpus
# (tests/fuzz/corpus/<target>/ is never modified). Prints, per target, the executions, the coverage
# and the findings; exits 1 when any target found a crash, a sanitizer report, a leak, a timeout or
# an out-of-memory, whose inputs and log are kept in out/fuzz/<target>/.
#
#   bash tools/run_fuzzers.sh [SECONDS] [TARGET...]     SECONDS per target (default 60);
#                                                       TARGET: model labels features frames (default all)
#   SASL_FUZZ_PARALLEL=N   targets run N at a time (default: the number of cores)
#
# Reproduce a finding: build-fuzz/fuzz/fuzz_<target> out/fuzz/<target>/crash-...
# Without clang++ or its libFuzzer runtime (Debian: clang, libclang-rt-dev) it says so and exits 0.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=60
if [ $# -gt 0 ]; then
  seconds=$1
  shift
fi
case "$seconds" in '' | *[!0-9]*) echo "usage: tools/run_fuzzers.sh [SECONDS] [TARGET...]" >&2; exit 2 ;; esac
all_targets=(model labels features frames)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all_targets[@]}")
for t in "${targets[@]}"; do
  [ -d "tests/fuzz/corpus/$t" ] || { echo "run_fuzzers: unknown target '$t' (${all_targets[*]})" >&2; exit 2; }
done

CXX=${SASL_FUZZ_CXX:-clang++}
if ! command -v "$CXX" > /dev/null 2>&1; then
  echo "run_fuzzers: SKIPPED: $CXX not found (bash tools/install_deps.sh installs clang and libclang-rt-dev)"
  exit 0
fi
probe=$(mktemp -d)
trap 'rm -rf "$probe"' EXIT
echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }' > "$probe/probe.cpp"
if ! "$CXX" -fsanitize=fuzzer,address,undefined "$probe/probe.cpp" -o "$probe/probe" > "$probe/log" 2>&1; then
  echo "run_fuzzers: SKIPPED: $CXX cannot link a libFuzzer target (no libclang_rt.fuzzer: install libclang-rt-dev):"
  sed 's/^/  /' "$probe/log" | head -5
  exit 0
fi

jobs=$(nproc)
parallel=${SASL_FUZZ_PARALLEL:-$jobs}
echo "run_fuzzers: building ${targets[*]/#/fuzz_} in build-fuzz"
cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER="$CXX" -DSASL_FUZZ=ON -DSASL_WITH_TESTS=OFF -DCMAKE_BUILD_TYPE=Release > "$probe/cmake.log" 2>&1 ||
  { cat "$probe/cmake.log"; exit 1; }
cmake --build build-fuzz -j "$jobs" --target "${targets[@]/#/fuzz_}"

work="$probe/run"
mkdir -p "$work"
run_one() {
  local t=$1 dict=()
  mkdir -p "$work/$t/corpus" "$work/$t/artifacts"
  cp -r "tests/fuzz/corpus/$t/." "$work/$t/corpus/"
  [ -f "tests/fuzz/$t.dict" ] && dict=("-dict=tests/fuzz/$t.dict")
  # -timeout: one input taking 30 s is a hang; -malloc_limit_mb: one allocation of 512 MB from an
  # input of at most a few tens of kilobytes is a size read from the input and not checked.
  local start=$SECONDS rc=0
  "build-fuzz/fuzz/fuzz_$t" -max_total_time="$seconds" -print_final_stats=1 -timeout=30 -rss_limit_mb=3072 \
    -malloc_limit_mb=512 -artifact_prefix="$work/$t/artifacts/" "${dict[@]}" "$work/$t/corpus" \
    > "$work/$t/log" 2>&1 || rc=$?
  echo "$rc $((SECONDS - start))" > "$work/$t/status"
}

echo "run_fuzzers: ${seconds} s per target, $parallel at a time, on copies of tests/fuzz/corpus/<target>"
running=0
for t in "${targets[@]}"; do
  run_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$parallel" ]; then
    wait -n || true
    running=$((running - 1))
  fi
done
wait

failed=0
for t in "${targets[@]}"; do
  read -r rc took < "$work/$t/status"
  log="$work/$t/log"
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  seeds=$(find "tests/fuzz/corpus/$t" -type f | wc -l)
  grown=$(find "$work/$t/corpus" -type f | wc -l)
  # crash-, leak-, timeout-, oom- inputs; slow-unit- ones (a unit above 10 s, which a paused or
  # overloaded machine also gives; a real hang is a timeout) are reported but do not fail.
  findings=$(find "$work/$t/artifacts" -type f ! -name 'slow-unit-*' | wc -l)
  slow=$(find "$work/$t/artifacts" -type f -name 'slow-unit-*' | wc -l)
  printf 'fuzz_%s: %s s, %s executions (%s/s), coverage %s, corpus %s -> %s inputs, ' \
    "$t" "$took" "${execs:-?}" "${rate:-?}" "${cov:-?}" "$seeds" "$grown"
  keep="out/fuzz/$t"
  if [ "$rc" = 0 ] && [ "$findings" = 0 ]; then
    if [ "$slow" = 0 ]; then
      echo "findings: none"
    else
      mkdir -p "$keep"
      cp "$log" "$keep/log.txt"
      cp "$work/$t/artifacts/"slow-unit-* "$keep/"
      echo "findings: none ($slow input(s) slower than 10 s kept in $keep/: rerun them to tell a slow input from a busy machine)"
    fi
    continue
  fi
  failed=1
  mkdir -p "$keep"
  cp "$log" "$keep/log.txt"
  [ -z "$(ls -A "$work/$t/artifacts")" ] || cp "$work/$t/artifacts/"* "$keep/"
  echo "FINDINGS: $findings (exit $rc); inputs and log in $keep/"
  grep -E '^==[0-9]+==ERROR|SUMMARY|runtime error|^==[0-9]+== ERROR: libFuzzer|deadly signal|Test unit written' "$log" |
    head -12 | sed 's/^/  /'
done
if [ "$failed" != 0 ]; then
  echo "run_fuzzers: FAILED (reproduce with build-fuzz/fuzz/fuzz_<target> out/fuzz/<target>/<input>)"
  exit 1
fi
echo "run_fuzzers: no findings"
