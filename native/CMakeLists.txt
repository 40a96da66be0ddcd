add_library(sasl_core STATIC
  src/params.cpp
  src/grid.cpp
  src/model.cpp
  src/train.cpp
  src/video.cpp
  src/pipeline.cpp
  src/cpu_backend.cpp
  src/backends.cpp
  src/analysis.cpp
  src/io.cpp
  src/bench.cpp
)
target_include_directories(sasl_core PUBLIC include ${LIBSVM_INCLUDE_DIR})
target_link_libraries(sasl_core PUBLIC ${OpenCV_LIBS} ${LIBSVM_LIBRARY} Threads::Threads)
target_compile_definitions(sasl_core PRIVATE SASL_DEFAULT_CASCADE="${SASL_DEFAULT_CASCADE}")
target_compile_options(sasl_core PRIVATE -Wall -Wextra)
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
