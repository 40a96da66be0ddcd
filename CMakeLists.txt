cmake_minimum_required(VERSION 3.18)
project(sasl_avatar VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

option(SASL_WITH_CUDA "Build the CUDA backend when nvcc is found" ON)
option(SASL_WITH_PYTHON "Build the pybind11 module for Blender's Python" ON)
option(SASL_WITH_TESTS "Build the GoogleTest tests" ON)
# Blender on Debian 12 runs the system Python 3.11: build the module against that interpreter,
# not whatever python3 comes first on PATH.
set(SASL_PYTHON "/usr/bin/python3" CACHE FILEPATH "Python interpreter the module is built for")

find_package(OpenCV REQUIRED COMPONENTS core imgproc objdetect video videoio imgcodecs)

# libsvm: Debian's libsvm-dev ships svm.h and libsvm.so but no CMake config.
find_path(LIBSVM_INCLUDE_DIR svm.h PATH_SUFFIXES libsvm REQUIRED)
find_library(LIBSVM_LIBRARY NAMES svm REQUIRED)

find_package(Threads REQUIRED)

# Where OpenCV's own Haar cascades live (Debian: opencv-data); compiled in as the default.
find_file(SASL_DEFAULT_CASCADE haarcascade_frontalface_alt2.xml
  PATHS /usr/share/opencv4/haarcascades /usr/share/opencv/haarcascades /usr/local/share/opencv4/haarcascades
  NO_DEFAULT_PATH)
if(NOT SASL_DEFAULT_CASCADE)
  message(FATAL_ERROR "haarcascade_frontalface_alt2.xml not found: install Debian's opencv-data")
endif()

set(SASL_HAVE_CUDA OFF)
if(SASL_WITH_CUDA)
  if(NOT CMAKE_CUDA_COMPILER AND EXISTS /usr/local/cuda/bin/nvcc)
    set(CMAKE_CUDA_COMPILER /usr/local/cuda/bin/nvcc)
  endif()
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    # The kernels' architectures (Ampere and Hopper; the backend needs compute capability 8.0).
    # Set before enable_language(CUDA), which would otherwise pick nvcc's own default (75 for
    # CUDA 13), and as a normal variable so that it also wins over a value such an earlier
    # configure left in the cache. Change it with -DSASL_CUDA_ARCHITECTURES="...".
    set(SASL_CUDA_ARCHITECTURES "80;90" CACHE STRING "CUDA architectures of the CUDA backend")
    set(CMAKE_CUDA_ARCHITECTURES ${SASL_CUDA_ARCHITECTURES})
    enable_language(CUDA)
    find_package(CUDAToolkit REQUIRED)
    set(SASL_HAVE_CUDA ON)
  else()
    message(STATUS "nvcc not found: building the CPU backend only")
  endif()
endif()
if(SASL_HAVE_CUDA)
  message(STATUS "sasl: CUDA backend ON (architectures ${CMAKE_CUDA_ARCHITECTURES})")
else()
  message(STATUS "sasl: CUDA backend OFF")
endif()

add_subdirectory(native)
if(SASL_HAVE_CUDA)
  add_subdirectory(cuda)
endif()

if(SASL_WITH_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
