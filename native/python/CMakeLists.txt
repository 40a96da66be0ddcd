# The pybind11 module for Blender's Python: the core, and the CUDA backend where the build has it
# (the module's initialisation registers it).
set(Python_EXECUTABLE ${SASL_PYTHON})
find_package(Python 3 COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG)
if(Python_FOUND AND pybind11_FOUND)
  pybind11_add_module(_core MODULE module.cpp convert.cpp model_bindings.cpp live_bindings.cpp analysis_bindings.cpp)
  target_link_libraries(_core PRIVATE sasl_core)
  if(SASL_HAVE_CUDA)
    target_link_libraries(_core PRIVATE sasl_cuda)
  endif()
  # The importable package: build/python/sasl/{__init__.py,_core*.so}
  set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/sasl)
  configure_file(sasl/__init__.py ${CMAKE_BINARY_DIR}/python/sasl/__init__.py COPYONLY)
else()
  message(WARNING "pybind11 or Python ${SASL_PYTHON} headers not found: skipping the Python module")
endif()
