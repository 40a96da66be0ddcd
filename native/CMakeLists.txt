# The product's C++ layers (docs/design.md, "Layers"):
#   sasl_detail  INTERFACE, detail/include/sasl/detail: the private headers both backends use (the
#                cascade and its scan, the per-pixel and rounded arithmetic, the shared per-frame
#                pipeline, libsvm's one-vs-one, the backend registry). Not installed.
#   sasl_core    STATIC: the public API (include/sasl) with the CPU backend. Links only third-party
#                libraries and sasl_detail.
#   sasl_cuda    STATIC (cuda/, CUDA builds): the CUDA backend, on top of sasl_core; registers
#                itself with the core's backend registry (sasl/cuda_backend.hpp).
# The CLI (cli/) and the Python module (python/) link sasl_core and, where built, sasl_cuda.

# Headers only. Those that declare functions (cascade_scan, pipeline, svm_ovo, backend_registry)
# are defined in sasl_core, which every user of sasl_detail links as well; the rest is inline code
# compiled by g++ and nvcc alike. They use the public headers' types.
add_library(sasl_detail INTERFACE)
target_include_directories(sasl_detail INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/detail/include
                                                 ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(sasl_detail INTERFACE ${OpenCV_LIBS})

# sasl/version.hpp from the project's version, into the build tree.
configure_file(version.hpp.in ${SASL_GENERATED_INCLUDE}/sasl/version.hpp @ONLY)

add_library(sasl_core STATIC
  src/params.cpp
  src/grid.cpp
  src/model.cpp
  src/svm_ovo.cpp
  src/batched_svm.cpp
  src/train.cpp
  src/grid_search.cpp
  src/video.cpp
  src/pipeline.cpp
  src/cascade_scan.cpp
  src/face_tracker.cpp
  src/fused_pixels.cpp
  src/task_pool.cpp
  src/cpu_fast.cpp
  src/cpu_backend.cpp
  src/backends.cpp
  src/analysis.cpp
  src/decoder.cpp
  src/signer.cpp
  src/batch.cpp
  src/live.cpp
  src/io.cpp
  src/atomic_file.cpp
  src/bench.cpp
)
target_include_directories(sasl_core
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<BUILD_INTERFACE:${SASL_GENERATED_INCLUDE}>
         $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}> ${LIBSVM_INCLUDE_DIR}
  PRIVATE src)
# sasl_detail only while building: an installed sasl_core needs none of its headers.
target_link_libraries(sasl_core
  PUBLIC ${OpenCV_LIBS} ${LIBSVM_LIBRARY} Threads::Threads ZLIB::ZLIB
  PRIVATE $<BUILD_INTERFACE:sasl_detail>)
target_compile_definitions(sasl_core PRIVATE SASL_DEFAULT_CASCADE="${SASL_DEFAULT_CASCADE}")
target_compile_options(sasl_core PRIVATE -Wall -Wextra)
# libsvm's arithmetic, operation by operation: no fused multiply-add (with -march=native or the like,
# GCC would otherwise contract a * b + c), since these files must round as libsvm does.
set_source_files_properties(src/svm_ovo.cpp src/batched_svm.cpp src/grid_search.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The host cascade scan rounds every float operation on its own, as OpenCV's build does: no
# contraction of multiply-add (the window evaluation is shared with the GPU kernel, see
# detail/include/sasl/detail/face_cascade.hpp).
set_source_files_properties(src/cascade_scan.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The fused per-pixel loops: GCC if-converts (and so vectorises) the colour loop only when it may
# assume float division does not trap, which it never does there (divisors 1..255); no result changes.
set_source_files_properties(src/fused_pixels.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)

# The core's private headers (src/) and the shared ones, for the unit tests and fuzzers, which look
# at internals (the batched SVM, the grid search's pieces, the face tracker). No product target
# links this.
add_library(sasl_core_internals INTERFACE)
target_include_directories(sasl_core_internals INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(sasl_core_internals INTERFACE sasl_core sasl_detail)

# Fuzz build (SASL_FUZZ, tests/fuzz): the cascade scan's inner loop is comparisons, which libFuzzer's
# comparison tracing would slow down about twice for the frame fuzzer; its edges are still traced.
if(SASL_FUZZ)
  set_property(SOURCE src/cascade_scan.cpp APPEND PROPERTY COMPILE_OPTIONS -fno-sanitize-coverage=trace-cmp)
endif()
