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
  src/bench.cpp
)
target_include_directories(sasl_core PUBLIC include ${LIBSVM_INCLUDE_DIR})
target_link_libraries(sasl_core PUBLIC ${OpenCV_LIBS} ${LIBSVM_LIBRARY} Threads::Threads ZLIB::ZLIB)
target_compile_definitions(sasl_core PRIVATE SASL_DEFAULT_CASCADE="${SASL_DEFAULT_CASCADE}")
target_compile_options(sasl_core PRIVATE -Wall -Wextra)
# libsvm's arithmetic, operation by operation: no fused multiply-add (with -march=native or the like,
# GCC would otherwise contract a * b + c), since these files must round as libsvm does.
set_source_files_properties(src/svm_ovo.cpp src/batched_svm.cpp src/grid_search.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The host cascade scan rounds every float operation on its own, as OpenCV's build does: no
# contraction of multiply-add (the window evaluation is shared with the GPU kernel, see
# cuda/face_cascade.hpp).
set_source_files_properties(src/cascade_scan.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The fused per-pixel loops: GCC if-converts (and so vectorises) the colour loop only when it may
# assume float division does not trap, which it never does there (divisors 1..255); no result changes.
set_source_files_properties(src/fused_pixels.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
if(SASL_HAVE_CUDA)
  target_compile_definitions(sasl_core PRIVATE SASL_HAVE_CUDA=1)
  target_link_libraries(sasl_core PUBLIC sasl_cuda)
endif()

add_executable(sasl cli/main.cpp)
target_link_libraries(sasl PRIVATE sasl_core)

if(SASL_WITH_PYTHON)
  set(Python_EXECUTABLE ${SASL_PYTHON})
  find_package(Python 3 COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG)
  if(Python_FOUND AND pybind11_FOUND)
    pybind11_add_module(_core MODULE python/module.cpp)
    target_link_libraries(_core PRIVATE sasl_core)
    # The importable package: build/python/sasl/{__init__.py,_core*.so}
    set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/sasl)
    configure_file(python/sasl/__init__.py ${CMAKE_BINARY_DIR}/python/sasl/__init__.py COPYONLY)
  else()
    message(WARNING "pybind11 or Python ${SASL_PYTHON} headers not found: skipping the Python module")
  endif()
endif()
# Fuzz build (SASL_FUZZ, tests/fuzz): the cascade scan's inner loop is comparisons, which libFuzzer's
# comparison tracing would slow down about twice for the frame fuzzer; its edges are still traced.
if(SASL_FUZZ)
  set_property(SOURCE src/cascade_scan.cpp APPEND PROPERTY COMPILE_OPTIONS -fno-sanitize-coverage=trace-cmp)
endif()
