# The CUDA backend. Host code never includes CUDA headers: it sees sasl/extract.hpp only.
add_library(sasl_cuda STATIC devices.cu)
target_include_directories(sasl_cuda PUBLIC ${CMAKE_SOURCE_DIR}/native/include ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(sasl_cuda PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(sasl_cuda PUBLIC CUDA::cudart_static)
set_target_properties(sasl_cuda PROPERTIES CUDA_SEPARABLE_COMPILATION OFF POSITION_INDEPENDENT_CODE ON)
