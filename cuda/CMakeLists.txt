# The CUDA backend (sasl_cuda): on top of sasl_core, which never calls into it; a program that links
# it registers it with register_cuda_backend() (include/sasl/cuda_backend.hpp). Host code outside
# cuda/ sees only that header. Files here may include the CUDA runtime (cuda_check.cuh, kernels.cuh).
add_library(sasl_cuda STATIC
  devices.cu
  kernels.cu
  cuda_backend.cpp
  # GPU Viola-Jones (CudaOptions::gpu_faces) behind the pipeline's FaceDetector interface
  face_detect.cu
  cascade_xml.cpp
  gpu_face_detector.cpp
  # the GPU SVM as the backend's classifier (Backend::make_classifier)
  svm_gpu.cu
  cuda_classifier.cpp
)
# The backend's optional parts, all built in: cuda_backend.cpp and the tests test for these.
target_compile_definitions(sasl_cuda PUBLIC SASL_CUDA_GPU_SVM=1 SASL_CUDA_GPU_FACES=1)
# Whoever links sasl_cuda may register it (SASL_HAVE_CUDA guards the call in the CLI, the module
# and the tests).
target_compile_definitions(sasl_cuda INTERFACE SASL_HAVE_CUDA=1)
target_compile_definitions(sasl_cuda PRIVATE SASL_DEFAULT_CASCADE="${SASL_DEFAULT_CASCADE}")
target_include_directories(sasl_cuda
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
# The shared pipeline, cascade scan and one-vs-one SVM come from sasl_detail (declared) and
# sasl_core (defined).
target_link_libraries(sasl_cuda
  PUBLIC sasl_core CUDA::cudart_static
  PRIVATE $<BUILD_INTERFACE:sasl_detail>)
set_target_properties(sasl_cuda PROPERTIES CUDA_SEPARABLE_COMPILATION OFF POSITION_INDEPENDENT_CODE ON)
# Bit-exact float: nvcc must not fuse multiplies and adds (the kernels also use explicitly rounded
# intrinsics where it matters), and the host compiler likewise.
target_compile_options(sasl_cuda PRIVATE
  $<$<COMPILE_LANGUAGE:CUDA>:--fmad=false>
  $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off -Wall -Wextra>)

# cuda/'s own headers (the GPU face detector, the GPU SVM), for the unit tests only.
add_library(sasl_cuda_internals INTERFACE)
target_include_directories(sasl_cuda_internals INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sasl_cuda_internals INTERFACE sasl_cuda)
