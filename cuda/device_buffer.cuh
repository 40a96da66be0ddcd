// A grow-only device buffer, shared by the CUDA sources that keep scratch memory between calls.
#pragma once
#include <cuda_runtime.h>

#include <cstddef>

#include "cuda_check.cuh"

namespace sasl {
namespace cuda {

template <typename T>
class DeviceBuffer {
 public:
  DeviceBuffer() = default;
  ~DeviceBuffer() {
    if (ptr_) cudaFree(ptr_);  // no throwing from a destructor
  }
  DeviceBuffer(const DeviceBuffer&) = delete;
  DeviceBuffer& operator=(const DeviceBuffer&) = delete;

  void ensure(size_t n) {
    if (n <= capacity_) return;
    if (ptr_) {
      SASL_CUDA_CHECK(cudaFree(ptr_));
      ptr_ = nullptr;
      capacity_ = 0;
    }
    SASL_CUDA_CHECK(cudaMalloc(reinterpret_cast<void**>(&ptr_), std::max<size_t>(n, 1) * sizeof(T)));
    capacity_ = n;
  }
  void upload(const T* host, size_t n, cudaStream_t stream) {
    ensure(n);
    if (n) SASL_CUDA_CHECK(cudaMemcpyAsync(ptr_, host, n * sizeof(T), cudaMemcpyHostToDevice, stream));
  }
  T* get() const { return ptr_; }
  void release() noexcept {
    if (ptr_) cudaFree(ptr_);
    ptr_ = nullptr;
    capacity_ = 0;
  }

 private:
  T* ptr_ = nullptr;
  size_t capacity_ = 0;
};

}  // namespace cuda
}  // namespace sasl
