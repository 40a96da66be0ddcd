// CascadeDetector (face_detect.hpp): the host half of the GPU face detector. Reading the cascade,
// planning the scales and window grid exactly as OpenCV 4.6's CascadeClassifierImpl does, and the
// host port of OpenCV's CPU scan are sasl_detail's (sasl/detail/cascade_scan.hpp, defined in
// sasl_core, since the CPU backend's face tracking scans with them too); this file puts them
// together with the GPU runner (gpu_cascade_runner.hpp).
#include <algorithm>
#include <mutex>

#include <opencv2/imgproc.hpp>

#include "sasl/detail/cascade_scan.hpp"
#include "sasl/detail/face_cascade.hpp"
#include "face_detect.hpp"
#include "gpu_cascade_runner.hpp"
#include "sasl/error.hpp"

namespace sasl {
namespace cuda {

using namespace detail::cascade;
using cascade::GpuRunner;

struct CascadeDetector::Impl {
  Cascade cascade;
  std::unique_ptr<GpuRunner> gpu;
  void* stream = nullptr;
  std::mutex mutex;  // one GPU call at a time per detector

  GpuRunner& runner() {
    if (!gpu) {
      gpu = std::make_unique<GpuRunner>(cascade);
      gpu->set_stream(stream);
    }
    return *gpu;
  }
};

namespace {

cv::Mat as_grey(const cv::Mat& img) {
  if (img.empty()) throw Error("face detection: empty image");
  if (img.depth() != CV_8U) throw Error("face detection: the image must be 8-bit");
  if (img.channels() == 1) return img;
  if (img.channels() == 3 || img.channels() == 4) {
    cv::Mat grey;
    cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
    return grey;
  }
  throw Error("face detection: the image must have 1, 3 or 4 channels");
}

void check_scale(double scale_factor) {
  if (!(scale_factor > 1)) throw Error("face detection: the scale factor must be greater than 1");
}

}  // namespace

CascadeDetector::CascadeDetector(const std::string& xml_path) : impl_(std::make_unique<Impl>()) {
  impl_->cascade = read_cascade(xml_path);
}
CascadeDetector::~CascadeDetector() = default;
CascadeDetector::CascadeDetector(CascadeDetector&&) noexcept = default;
CascadeDetector& CascadeDetector::operator=(CascadeDetector&&) noexcept = default;

cv::Size CascadeDetector::window_size() const { return {impl_->cascade.win_w, impl_->cascade.win_h}; }

void CascadeDetector::set_stream(void* cuda_stream) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->stream = cuda_stream;
  if (impl_->gpu) impl_->gpu->set_stream(cuda_stream);
}

std::vector<cv::Rect> CascadeDetector::group(std::vector<cv::Rect> rects, int min_neighbors, cv::Size image_size) {
  return group_hits(std::move(rects), min_neighbors, image_size);
}

std::vector<cv::Rect> CascadeDetector::candidates_host(const cv::Mat& image, double scale_factor, cv::Size min_size,
                                                       cv::Size max_size) const {
  check_scale(scale_factor);
  const cv::Mat grey = as_grey(image);
  const Cascade& c = impl_->cascade;
  std::vector<cv::Rect> out;
  ScanBuffers buffers;
  scan_layers(c, grey, plan_layers(grey.size(), c, scale_factor, min_size, max_size), cv::Rect({0, 0}, grey.size()),
              buffers, out);
  return out;
}

std::vector<cv::Rect> CascadeDetector::detect_host(const cv::Mat& image, double scale_factor, int min_neighbors,
                                                   cv::Size min_size, cv::Size max_size) const {
  const cv::Mat grey = as_grey(image);
  return group(candidates_host(grey, scale_factor, min_size, max_size), min_neighbors, grey.size());
}

std::vector<cv::Rect> CascadeDetector::candidates(const cv::Mat& image, double scale_factor, cv::Size min_size,
                                                  cv::Size max_size) {
  check_scale(scale_factor);
  const cv::Mat grey = as_grey(image);
  const std::vector<Layer> layers = plan_layers(grey.size(), impl_->cascade, scale_factor, min_size, max_size);
  if (layers.empty()) return {};
  std::lock_guard<std::mutex> lock(impl_->mutex);
  GpuRunner& gpu = impl_->runner();
  uint8_t* host = gpu.prepare(layers);
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    cv::Mat dst(l.h, l.w, CV_8U, host + gpu.row_offset(static_cast<int>(i)) * gpu.stride(), gpu.stride());
    resize_layer(grey, l, dst);
  }
  const std::vector<Hit> hits = gpu.run();
  std::vector<cv::Rect> out;
  out.reserve(hits.size());
  for (const Hit& h : hits) out.push_back(hit_rect(layers[static_cast<size_t>(h.layer)], h.x, h.y));
  return out;
}

std::vector<cv::Rect> CascadeDetector::detect(const cv::Mat& image, double scale_factor, int min_neighbors,
                                              cv::Size min_size, cv::Size max_size) {
  const cv::Mat grey = as_grey(image);
  return group(candidates(grey, scale_factor, min_size, max_size), min_neighbors, grey.size());
}

std::vector<cv::Rect> CascadeDetector::detect_device(const uint8_t* device_grey, int width, int height,
                                                     size_t pitch_bytes, double scale_factor, int min_neighbors,
                                                     cv::Size min_size, cv::Size max_size) {
  if (!device_grey || width <= 0 || height <= 0 || pitch_bytes < static_cast<size_t>(width))
    throw Error("face detection: bad device image");
  cv::Mat grey(height, width, CV_8U);
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->runner().download(device_grey, width, height, pitch_bytes, grey.data, grey.step);
  }
  return detect(grey, scale_factor, min_neighbors, min_size, max_size);
}

}  // namespace cuda
}  // namespace sasl
