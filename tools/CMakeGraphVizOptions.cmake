# Options for tools/target_graph.sh (cmake --graphviz reads them from the build folder): the
# project's own targets only (third-party ones are named with "::", by path, or are OpenCV's
# libraries or libdl), one graph, no per-target files.
set(GRAPHVIZ_GRAPH_NAME "sasl_avatar targets")
set(GRAPHVIZ_IGNORE_TARGETS "::" "^/" "^opencv_" "^-" "^dl$")
set(GRAPHVIZ_GENERATE_PER_TARGET FALSE)
set(GRAPHVIZ_GENERATE_DEPENDERS FALSE)
