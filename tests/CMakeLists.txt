# C++ unit tests (GoogleTest): every tests/cpp/*.cpp goes into one executable, and CTest lists each
# test case separately.
find_package(GTest REQUIRED)
include(GoogleTest)

# What the tests need beyond the public API: the core's and the CUDA backend's private headers
# (sasl_core_internals, sasl_cuda_internals), the backends registered as the CLI registers them, and
# the clips found and read in one place (support/clips.hpp). An object library, so that the
# registration's object file is always linked in.
add_library(sasl_test_support OBJECT support/register_backends.cpp support/clips.cpp)
target_include_directories(sasl_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support
                                             PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)  # test_paths.hpp
target_link_libraries(sasl_test_support PUBLIC sasl_core_internals)
if(SASL_HAVE_CUDA)
  target_link_libraries(sasl_test_support PUBLIC sasl_cuda_internals)
endif()

file(GLOB SASL_UNIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/*.cpp)
add_executable(sasl_unit_tests ${SASL_UNIT_TEST_SOURCES})
target_link_libraries(sasl_unit_tests PRIVATE sasl_test_support GTest::gtest_main)

# scikit-image's astronaut photograph (Debian python3-skimage) gives the face-detection tests a real
# face; they skip when it is missing (then the path is empty).
find_file(SASL_ASTRONAUT_PNG_FILE astronaut.png
  PATHS /usr/lib/python3/dist-packages/skimage/data /usr/share/skimage/data NO_DEFAULT_PATH)
set(SASL_ASTRONAUT_PNG "")
if(SASL_ASTRONAUT_PNG_FILE)
  set(SASL_ASTRONAUT_PNG "${SASL_ASTRONAUT_PNG_FILE}")
endif()

# The project's shared folder (design notes, the real clips in real/): beside the checkout or inside
# it. Tests that need its files skip when they are missing; at run time $SASL_SHARED_DIR, when set,
# takes this one's place (sasl_test::real_dir(), cpp/test_paths.hpp; the Python tests read the same
# variable).
set(SASL_SHARED_DIR "" CACHE PATH "Folder holding real/ (the sample clips); empty = look beside the source")
set(SASL_SHARED "${SASL_SHARED_DIR}")
if(NOT SASL_SHARED)
  foreach(candidate "${PROJECT_SOURCE_DIR}/shared" "${PROJECT_SOURCE_DIR}/../shared")
    if(NOT SASL_SHARED AND EXISTS "${candidate}/real")
      get_filename_component(SASL_SHARED "${candidate}" ABSOLUTE)
    endif()
  endforeach()
endif()

# On the support library, for its own files and the tests linking it.
target_compile_definitions(sasl_test_support PUBLIC
  SASL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"  # for tests that read files of the source tree
  SASL_SHARED_DIR="${SASL_SHARED}"
  SASL_ASTRONAUT_PNG="${SASL_ASTRONAUT_PNG}"
  SASL_TEST_CASCADE="${SASL_DEFAULT_CASCADE}")  # the face cascade the library uses by default

# CUDA tests: test_cuda_reference.cpp checks the kernels' per-pixel code on the host (every build);
# test_cuda_equivalence.cpp compares the CUDA backend with the CPU one and skips without a device.
# The host reference must round like the GPU code: no contraction of multiply-add.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/cpp/test_cuda_reference.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# Test clips may come gzip-compressed (.y4m.gz, see tools/gpu-host/make_data.sh).
find_package(ZLIB)
if(ZLIB_FOUND)
  target_compile_definitions(sasl_test_support PUBLIC SASL_HAVE_ZLIB=1)
  target_link_libraries(sasl_test_support PUBLIC ZLIB::ZLIB)
endif()
# Sanitizer build (SASL_SANITIZE): the sanitizers' default options and the committed LeakSanitizer
# suppressions (third-party reports only) are compiled into the test binary.
# SASL_SANITIZE_BUILD tells the few speed comparisons with (uninstrumented) libsvm to stand down.
# OPENCV_VIDEOIO_PRIORITY_GPHOTO2=0: opening a file that is no video makes OpenCV's CAP_ANY probe
# ask libgphoto2 for USB cameras, which leaks memory in libusb and in a libgphoto2 plugin that is
# unloaded before LeakSanitizer looks (so no suppression can name it); see sanitizers/lsan.supp.
if(SASL_SANITIZE)
  target_sources(sasl_unit_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/sanitizers/sanitizer_options.cpp)
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/sanitizers/sanitizer_options.cpp PROPERTIES
    COMPILE_DEFINITIONS SASL_LSAN_SUPPRESSIONS="${CMAKE_CURRENT_SOURCE_DIR}/sanitizers/lsan.supp")
  target_compile_definitions(sasl_unit_tests PRIVATE SASL_SANITIZE_BUILD=1)
  gtest_discover_tests(sasl_unit_tests DISCOVERY_TIMEOUT 120 PROPERTIES ENVIRONMENT "OPENCV_VIDEOIO_PRIORITY_GPHOTO2=0")
else()
  gtest_discover_tests(sasl_unit_tests DISCOVERY_TIMEOUT 60)
endif()
# CTest labels (unit, cuda, model, real), given by name once the tests are discovered.
set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_SOURCE_DIR}/ctest_labels.cmake)
