#!/usr/bin/env bash
# The quick tier, to run while working: builds what changed, then the C++ tests that neither load
# the bundled model, nor read the real clips, nor compare the cascade port exhaustively
# (ctest -LE "model|real|slow"), and the Python tests that are neither slow nor Blender's
# (pytest -m "not slow and not blender"). tests/run_all.sh runs every tier. Extra arguments go to
# pytest (e.g. -k decoder, -x).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
[ -f build/CMakeCache.txt ] || cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$jobs"
echo "== C++ tests without the bundled model, the real clips and the slow ones (ctest -LE \"model|real|slow\")"
ctest --test-dir build -LE "model|real|slow" --output-on-failure -j "$jobs"
echo "== Python tests, neither slow nor Blender's (pytest -m \"not slow and not blender\")"
# Debian's interpreter: the one the module is built for.
/usr/bin/python3 -m pytest -q -p no:cacheprovider -m "not slow and not blender" "$@"
