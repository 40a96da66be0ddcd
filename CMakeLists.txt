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
# Sanitizer build: sasl_core, the CLI and the C++ unit tests with AddressSanitizer and
# UndefinedBehaviorSanitizer, -O1, no LTO, CPU only (CUDA and the Python module are switched off:
# nvcc's host code and a module loaded into an uninstrumented Python do not mix with ASan).
#   cmake -S . -B build-asan -DSASL_SANITIZE=ON && cmake --build build-asan -j2 && ctest --test-dir build-asan
# SASL_FUZZ builds the libFuzzer targets of tests/fuzz on top of it (clang only; tools/run_fuzzers.sh).
option(SASL_SANITIZE "Build with -fsanitize=address,undefined (-O1, CPU only, no Python module)" OFF)
option(SASL_FUZZ "Build the libFuzzer targets in tests/fuzz (clang; implies SASL_SANITIZE)" OFF)
if(SASL_FUZZ)
  set(SASL_SANITIZE ON)
endif()
if(SASL_SANITIZE)
  # Normal variables shadow the options' cache entries for the rest of the configure.
  set(SASL_WITH_CUDA OFF)
  set(SASL_WITH_PYTHON OFF)
  set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
  set(SASL_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    # Clang's "undefined" includes float-cast-overflow (a double too big for its int); GCC's does not.
    list(APPEND SASL_SANITIZER_FLAGS -fsanitize=float-cast-overflow -fno-sanitize-recover=float-cast-overflow)
  endif()
  if(SASL_FUZZ)
    if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
      message(FATAL_ERROR "SASL_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
    endif()
    # Coverage for libFuzzer in every library; the fuzz targets add -fsanitize=fuzzer (the driver).
    list(APPEND SASL_SANITIZER_FLAGS -fsanitize=fuzzer-no-link)
  endif()
  # After the build type's flags on the command line, so -O1 wins over Release's -O3.
  add_compile_options(${SASL_SANITIZER_FLAGS} -O1 -g)
  add_link_options(-fsanitize=address,undefined)
  string(JOIN " " _sasl_flags ${SASL_SANITIZER_FLAGS})
  message(STATUS "sasl: sanitizer build (${_sasl_flags} -O1): CUDA and the Python module off")
endif()

# Blender on Debian 12 runs the system Python 3.11: build the module against that interpreter,
# not whatever python3 comes first on PATH.
set(SASL_PYTHON "/usr/bin/python3" CACHE FILEPATH "Python interpreter the module is built for")

find_package(OpenCV REQUIRED COMPONENTS core imgproc objdetect video videoio imgcodecs)

# libsvm: Debian's libsvm-dev ships svm.h and libsvm.so but no CMake config.
find_path(LIBSVM_INCLUDE_DIR svm.h PATH_SUFFIXES libsvm REQUIRED)
find_library(LIBSVM_LIBRARY NAMES svm REQUIRED)

find_package(Threads REQUIRED)
# zlib: gzip-compressed model files (Debian: zlib1g-dev, which libopencv-dev already pulls in).
find_package(ZLIB REQUIRED)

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

# The layers, bottom up (docs/design.md, "Layers"): sasl_detail and sasl_core, the CUDA backend on
# top of them, then the programs that link the backends.
include(GNUInstallDirs)
set(SASL_GENERATED_INCLUDE ${CMAKE_BINARY_DIR}/generated/include)  # headers made by configure_file
add_subdirectory(native)
if(SASL_HAVE_CUDA)
  add_subdirectory(cuda)
endif()
add_subdirectory(native/cli)
if(SASL_WITH_PYTHON)
  add_subdirectory(native/python)
endif()

if(SASL_WITH_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SASL_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# Installation: the public library (sasl_core; sasl_cuda too in builds with CUDA), its headers, the
# CLI and a CMake package, so that another project can find_package(sasl_avatar) and link
# sasl::sasl_core. sasl_detail and the tests' targets stay in the build tree.
set(SASL_INSTALL_TARGETS sasl_core sasl)
if(SASL_HAVE_CUDA)
  list(APPEND SASL_INSTALL_TARGETS sasl_cuda)
endif()
install(TARGETS ${SASL_INSTALL_TARGETS} EXPORT sasl_avatarTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY native/include/sasl DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${SASL_GENERATED_INCLUDE}/sasl/version.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/sasl)
if(SASL_HAVE_CUDA)
  install(DIRECTORY cuda/include/sasl DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endif()
install(FILES LICENSE DESTINATION ${CMAKE_INSTALL_DOCDIR})

include(CMakePackageConfigHelpers)
set(SASL_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/sasl_avatar)
install(EXPORT sasl_avatarTargets NAMESPACE sasl:: DESTINATION ${SASL_CMAKE_DIR})
configure_package_config_file(cmake/sasl_avatarConfig.cmake.in ${CMAKE_BINARY_DIR}/sasl_avatarConfig.cmake
  INSTALL_DESTINATION ${SASL_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/sasl_avatarConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/sasl_avatarConfig.cmake ${CMAKE_BINARY_DIR}/sasl_avatarConfigVersion.cmake
  DESTINATION ${SASL_CMAKE_DIR})
