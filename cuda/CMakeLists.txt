# The CUDA backend. Host code never includes CUDA headers: it sees sasl/extract.hpp and
# cuda_backend.hpp only. Files here may include the CUDA runtime (cuda_check.cuh, kernels.cuh).
add_library(sasl_cuda STATIC
  devices.cu
  kernels.cu
  cuda_backend.cpp
)
# GPU Viola-Jones and GPU SVM prediction (their own issue, written beside this one): built in when
# their sources are there. Their tests (tests/cpp/test_cuda_face.cpp, test_cuda_svm.cpp) switch
# themselves on with __has_include of these headers.
foreach(optional face_detect.cu cascade_xml.cpp svm_gpu.cu)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${optional})
    target_sources(sasl_cuda PRIVATE ${optional})
  endif()
endforeach()
# The GPU SVM as the backend's classifier (Backend::make_classifier).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/svm_gpu.cu)
  target_sources(sasl_cuda PRIVATE cuda_classifier.cpp)
  target_compile_definitions(sasl_cuda PUBLIC SASL_CUDA_GPU_SVM=1)
endif()
# The GPU face detector behind the backend's FaceDetector interface (CudaOptions::gpu_faces).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/face_detect.cu AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cascade_xml.cpp)
  target_sources(sasl_cuda PRIVATE gpu_face_detector.cpp)
  target_compile_definitions(sasl_cuda PUBLIC SASL_CUDA_GPU_FACES=1)
endif()
target_compile_definitions(sasl_cuda PRIVATE SASL_DEFAULT_CASCADE="${SASL_DEFAULT_CASCADE}")
target_include_directories(sasl_cuda PUBLIC ${CMAKE_SOURCE_DIR}/native/include ${CMAKE_CURRENT_SOURCE_DIR})
# pipeline.hpp (the per-frame logic shared with the CPU backend) lives with the native sources.
target_include_directories(sasl_cuda PRIVATE ${OpenCV_INCLUDE_DIRS} ${LIBSVM_INCLUDE_DIR} ${CMAKE_SOURCE_DIR}/native/src)
target_link_libraries(sasl_cuda PUBLIC CUDA::cudart_static ${OpenCV_LIBS})
# sasl_cuda uses the stage functions and the shared pipeline of sasl_core, and sasl_core registers
# the CUDA backend: a cycle of static libraries, which CMake links by repeating them.
target_link_libraries(sasl_cuda PRIVATE sasl_core)
set_target_properties(sasl_cuda PROPERTIES CUDA_SEPARABLE_COMPILATION OFF POSITION_INDEPENDENT_CODE ON)
# Bit-exact float: nvcc must not fuse multiplies and adds (the kernels also use explicitly rounded
# intrinsics where it matters), and the host compiler likewise.
target_compile_options(sasl_cuda PRIVATE
  $<$<COMPILE_LANGUAGE:CUDA>:--fmad=false>
  $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off -Wall -Wextra>)
