#!/usr/bin/env bash
# The project's one test command (README, .ci/run): installs what is missing, builds, and runs
# every tier: C++ unit tests (CTest), Python tests of the module and CLI, Blender tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_deps.sh
jobs=$(nproc)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$jobs"
echo "== C++ unit tests (CTest)"
ctest --test-dir build --output-on-failure -j "$jobs"
echo "== Python and Blender tests (pytest)"
# Debian's interpreter: the one the module is built for and Blender runs.
/usr/bin/python3 -m pytest -q tests/python -p no:cacheprovider
