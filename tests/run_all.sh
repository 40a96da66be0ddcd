#!/usr/bin/env bash
# The project's one test command (README, .ci/run): installs what is missing, builds, and runs
# every tier: C++ tests (CTest, every label: unit, cuda, model, real; tests/ctest_labels.cmake),
# Python tests of the module and CLI (pytest -m "not blender"), Blender tests (pytest -m blender;
# markers: pytest.ini), the main job; then the
# reliability tiers: the C++ unit tests again under AddressSanitizer and
# UndefinedBehaviorSanitizer (build-asan), and the libFuzzer targets for SASL_FUZZ_SECONDS
# (default 60) each on their seed corpora (build-fuzz). Each says SKIPPED where its compiler
# support is missing. SASL_RELIABILITY=0 leaves both out (a quick local run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_deps.sh
jobs=$(nproc)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$jobs"
echo "== C++ tests (CTest: labels unit, cuda, model, real)"
ctest --test-dir build --output-on-failure -j "$jobs"
# Debian's interpreter: the one the module is built for and Blender runs.
echo "== Python tests of the module, the CLI and the tools (pytest -m \"not blender\")"
py_status=0
/usr/bin/python3 -m pytest -q tests/python -p no:cacheprovider -m "not blender" || py_status=$?
echo "== Blender tests (pytest -m blender)"
/usr/bin/python3 -m pytest -q tests/python -p no:cacheprovider -m blender || py_status=$?
[ "$py_status" = 0 ] || exit "$py_status"
echo "== The main job on the bundled clip and model (tools/run_demo.sh)"
bash tools/run_demo.sh
if [ "${SASL_RELIABILITY:-1}" != 0 ]; then
  echo "== C++ unit tests under AddressSanitizer and UndefinedBehaviorSanitizer (tools/run_sanitizers.sh)"
  bash tools/run_sanitizers.sh
  echo "== Fuzzers, ${SASL_FUZZ_SECONDS:-60} s each (tools/run_fuzzers.sh)"
  bash tools/run_fuzzers.sh "${SASL_FUZZ_SECONDS:-60}"
fi
