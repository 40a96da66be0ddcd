// Device discovery, so the module can report what CUDA hardware exists (Cycles-style capabilities).
#include <vector>

#include "cuda_check.cuh"
#include "sasl/extract.hpp"

namespace sasl {

std::vector<DeviceInfo> cuda_devices_impl() {
  std::vector<DeviceInfo> out;
  int n = 0;
  // No driver or no device is an answer ("none"), not an error.
  if (cudaGetDeviceCount(&n) != cudaSuccess) {
    cudaGetLastError();
    return out;
  }
  for (int i = 0; i < n; ++i) {
    cudaDeviceProp prop{};
    SASL_CUDA_CHECK(cudaGetDeviceProperties(&prop, i));
    out.push_back({i, prop.name, prop.totalGlobalMem, prop.major, prop.minor});
  }
  return out;
}

}  // namespace sasl
