// The CUDA backend (sasl_cuda), as host code sees it: no CUDA headers here. A program that links
// sasl_cuda calls register_cuda_backend() once at start-up; make_backend("cuda") and the other
// backend functions of sasl/extract.hpp then offer it whenever a device answers.
//
// What runs where (see cuda_backend.cpp for the design):
//   GPU   BGR -> grey, frame differencing against a ring of grey frames (or the Gaussian-mixture
//         model), motion dilation, skin (HSV, hue table, saturation/value gate) AND motion,
//         erode / open / dilate, alignment shift, pixel counts, 40x30 area resize; with
//         CudaOptions::gpu_faces (or the gpu_faces parameter), face detection too
//   host  face detection otherwise (the CPU backend's detector on the downloaded grey frame: the
//         same faces), the nose-patch hue histogram (a 256-entry table), the shared per-frame
//         decisions (sasl/detail/pipeline.hpp); the area resize for ratios OpenCV does not treat
//         as integer block means
#pragma once
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/extract.hpp"

namespace sasl {

struct CudaOptions {
  int device = 0;           // CUDA device index
  bool use_graphs = true;   // each per-frame phase captured once as a CUDA graph (latency: few launches)
  int slots = 8;            // frames in flight in process_batch() (throughput mode), 1..64
  // Face detection: false = OpenCV's cascade on the host grey frame (the CPU backend's detector, so
  // face boxes are the CPU's); true = the GPU cascade (face_detect.hpp) on the device grey frame,
  // where this build has it (refused with sasl::Error otherwise).
  bool gpu_faces = false;
};

// Throws sasl::Error with one clear line when CUDA cannot be used (no device, device too old,
// driver problem).
std::unique_ptr<Backend> make_cuda_backend(const CudaOptions& options = {});

// Registers the backend as "cuda" / "cuda:N" with the core's backend registry
// (sasl/detail/backend_registry.hpp), with the default CudaOptions on device N. Idempotent.
void register_cuda_backend();

// Single kernels on host images, for the tests (each throws sasl::Error without a usable device).
namespace cuda_kernels {
// BGR -> grey and BGR -> HSV (8-bit, hue 0..179) with the backend's kernels.
void colour(const cv::Mat& bgr, cv::Mat& grey, cv::Mat& hsv, int device = 0);
// Erode by erode_side then dilate by dilate_side (rectangles, sides odd >= 1; windows clipped to the image).
cv::Mat erode_dilate(const cv::Mat& mask, int erode_side, int dilate_side, int device = 0);
// Integer-ratio area resize (stages::area_resize_is_block_mean must hold).
cv::Mat area_resize(const cv::Mat& img, int width, int height, int device = 0);
// The region (pixels outside img count as 0) resized on OpenCV's general area path
// (stages::area_resize_is_general(region.size(), width, height) must hold).
cv::Mat general_area_resize(const cv::Mat& img, const cv::Rect& region, int width, int height, int device = 0);

// Takes device memory until about keep_free_bytes are left free on the device, and gives it back
// when destroyed: the tests of running out of device memory. Throws sasl::Error without a device.
class DeviceMemoryBallast {
 public:
  DeviceMemoryBallast(size_t keep_free_bytes, int device = 0);
  ~DeviceMemoryBallast();
  DeviceMemoryBallast(const DeviceMemoryBallast&) = delete;
  DeviceMemoryBallast& operator=(const DeviceMemoryBallast&) = delete;
  size_t held_bytes() const { return held_; }
  static size_t free_bytes(int device = 0);  // cudaMemGetInfo's free memory now

 private:
  std::vector<void*> blocks_;
  size_t held_ = 0;
  int device_;
};
}  // namespace cuda_kernels

}  // namespace sasl
