// The GPU half of the GPU face detector (face_detect.cu), used by its host half (cascade_xml.cpp):
// the cascade's device copy, the stacked layer buffers and the window scan. Host-only header (no
// CUDA headers).
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "sasl/detail/face_cascade.hpp"

namespace sasl::cuda::cascade {

using detail::cascade::Cascade;
using detail::cascade::Hit;
using detail::cascade::Layer;

// The GPU half of CascadeDetector (face_detect.cu). Keeps device copies of the cascade and buffers
// for one image size; a detector uses one runner from one thread at a time.
class GpuRunner {
 public:
  explicit GpuRunner(const Cascade& cascade);  // uploads the cascade; throws sasl::Error
  ~GpuRunner();
  GpuRunner(const GpuRunner&) = delete;
  GpuRunner& operator=(const GpuRunner&) = delete;

  void set_stream(void* cuda_stream);  // a cudaStream_t; nullptr = the default stream

  // Sizes the buffers for these layers and returns pinned host memory for the resized 8-bit
  // layers: layer i's row r starts at host + (row_offset(i) + r) * stride().
  uint8_t* prepare(const std::vector<Layer>& layers);
  size_t stride() const;
  size_t row_offset(int layer) const;

  // Uploads the layers, builds the integral images, evaluates every window and applies the
  // row-wise skip rule of the CPU scan. Hits come back sorted by (layer, y, x), the order a
  // single-threaded OpenCV scan produces them.
  std::vector<Hit> run();

  // Copies a device image (pitch in bytes) into host memory (step in bytes).
  void download(const uint8_t* device, int width, int height, size_t pitch, uint8_t* host, size_t host_step);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sasl::cuda::cascade
