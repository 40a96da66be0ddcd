#!/bin/sh
# The CMake target graph of a configured build folder as a picture: docs/images/targets.png by default.
#   tools/target_graph.sh [BUILD_DIR [PNG]]      (needs graphviz's dot)
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$root/build}
png=${2:-$root/docs/images/targets.png}
cp "$root/tools/CMakeGraphVizOptions.cmake" "$build/CMakeGraphVizOptions.cmake"
mkdir -p "$build/graphviz"
cmake --graphviz="$build/graphviz/targets.dot" "$build" > /dev/null
# cmake --graphviz also draws edges from _core and sasl_unit_tests to themselves, which no link
# rule of this project makes: they come with third-party targets those two link (pybind11's,
# GoogleTest's), and no target can link itself. Such edges are dropped before drawing.
grep -vE '"(node[0-9]+)" -> "\1"' "$build/graphviz/targets.dot" | dot -Tpng -Gdpi=96 -o "$png"
echo "wrote $png"
