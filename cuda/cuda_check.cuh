// The one error-check macro for CUDA calls: names the file, line and failed call.
#pragma once
#include <cuda_runtime.h>
#include <string>

#include "sasl/error.hpp"

#define SASL_CUDA_CHECK(call)                                                                  \
  do {                                                                                         \
    cudaError_t sasl_cuda_err_ = (call);                                                       \
    if (sasl_cuda_err_ != cudaSuccess)                                                         \
      throw ::sasl::Error(std::string("CUDA error at ") + __FILE__ + ":" +                     \
                          std::to_string(__LINE__) + ": " #call ": " +                         \
                          cudaGetErrorString(sasl_cuda_err_));                                 \
  } while (0)
