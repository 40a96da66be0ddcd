// The one error-check macro for CUDA calls: names the file, line and failed call.
#pragma once
#include <cuda_runtime.h>
#include <string>

#include "sasl/error.hpp"

namespace sasl::cuda {
// An allocation (device or pinned host) failed: callers that can work with less (fewer frames in
// flight, fewer SVM rows at once) catch this one and carry on; elsewhere it is an Error like any.
class OutOfMemory : public ::sasl::Error {
 public:
  using ::sasl::Error::Error;
};
}  // namespace sasl::cuda

#define SASL_CUDA_CHECK(call)                                                                  \
  do {                                                                                         \
    cudaError_t sasl_cuda_err_ = (call);                                                       \
    if (sasl_cuda_err_ != cudaSuccess) {                                                       \
      std::string sasl_cuda_msg_ = std::string("CUDA error at ") + __FILE__ + ":" +            \
                                   std::to_string(__LINE__) + ": " #call ": " +                \
                                   cudaGetErrorString(sasl_cuda_err_);                         \
      /* Reported here, so cleared (where it is not sticky): a later cudaGetLastError() after a  \
         kernel launch must not find this one, e.g. from a failed cleanup that was dropped. */  \
      cudaGetLastError();                                                                      \
      if (sasl_cuda_err_ == cudaErrorMemoryAllocation)                                         \
        throw ::sasl::cuda::OutOfMemory(sasl_cuda_msg_);                                       \
      throw ::sasl::Error(sasl_cuda_msg_);                                                     \
    }                                                                                          \
  } while (0)
