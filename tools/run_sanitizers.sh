#!/usr/bin/env bash
# The C++ unit tests once more under AddressSanitizer and UndefinedBehaviorSanitizer:
# configures build-asan with -DSASL_SANITIZE=ON (-fsanitize=address,undefined, -O1, no LTO, CPU
# only, no Python module), builds sasl_unit_tests and runs the CTest suite; a sanitizer report fails
# the test it happened in. GPU tests skip as they do without a GPU.
#
#   bash tools/run_sanitizers.sh [CTEST ARGS...]      e.g. -R Model to run some tests only
#   SASL_SANITIZE_CXX=g++   the compiler (default clang++ where installed: builds in about half
#                           GCC's time; else the system's c++)
#
# Suppressions (third-party reports only) live in tests/sanitizers/lsan.supp.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -n "${SASL_SANITIZE_CXX:-}" ]; then
  CXX=$SASL_SANITIZE_CXX
elif command -v clang++ > /dev/null 2>&1; then
  CXX=clang++
else
  CXX=c++
fi
if ! command -v "$CXX" > /dev/null 2>&1; then
  echo "run_sanitizers: SKIPPED: no C++ compiler '$CXX'"
  exit 0
fi
CXX=$(command -v "$CXX")
probe=$(mktemp -d)
trap 'rm -rf "$probe"' EXIT
echo 'int main() { return 0; }' > "$probe/probe.cpp"
if ! "$CXX" -fsanitize=address,undefined "$probe/probe.cpp" -o "$probe/probe" > "$probe/log" 2>&1; then
  echo "run_sanitizers: SKIPPED: $CXX cannot link -fsanitize=address,undefined (GCC: libasan8 and libubsan1;"
  echo "  clang: libclang-rt-dev; bash tools/install_deps.sh installs them):"
  sed 's/^/  /' "$probe/log" | head -5
  exit 0
fi

# build-asan is ours alone: start afresh when it was configured with another compiler.
if [ -f build-asan/.sasl-cxx ] && [ "$(cat build-asan/.sasl-cxx)" != "$CXX" ]; then
  rm -rf build-asan
fi
jobs=$(nproc)
echo "run_sanitizers: building sasl_unit_tests in build-asan with $CXX -fsanitize=address,undefined -O1"
cmake -S . -B build-asan -DSASL_SANITIZE=ON -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER="$CXX" > "$probe/cmake.log" 2>&1 ||
  { cat "$probe/cmake.log"; exit 1; }
echo "$CXX" > build-asan/.sasl-cxx
cmake --build build-asan -j "$jobs" --target sasl_unit_tests
ctest --test-dir build-asan --output-on-failure -j "$jobs" "$@"
