// Viola-Jones face detection on the GPU that gives the same boxes as OpenCV 4.6's
// cv::CascadeClassifier::detectMultiScale(grey, faces, scale_factor, min_neighbors, 0, min_size,
// max_size) on the CPU.
//
// How it stays identical: the cascade is read from the same XML with cv::FileStorage (new format,
// and the old Haar format converted the way OpenCV converts it), the scales and window grid are
// planned exactly as OpenCV plans them, each scale's image is made by the call OpenCV makes
// (cv::resize, INTER_LINEAR_EXACT, on the host), the integral images are exact integers on the
// GPU, each window is evaluated with OpenCV's own
// sequence of float/double operations (face_cascade.hpp, shared with a host port), the row-wise
// "skip the next position after a first-stage rejection" rule is applied as the CPU scan applies
// it, and the raw hits are grouped by cv::groupRectangles itself.
//
// Host-only header (no CUDA headers). Supported: HAAR cascades without tilted features (every
// OpenCV frontal-face cascade); LBP cascades and tilted features are refused with sasl::Error.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace sasl {
namespace cuda {

class CascadeDetector {
 public:
  // Reads the cascade (throws sasl::Error when it is missing, unreadable or unsupported). Needs
  // no GPU: the device copy is made on the first GPU call.
  explicit CascadeDetector(const std::string& xml_path);
  ~CascadeDetector();
  CascadeDetector(CascadeDetector&&) noexcept;
  CascadeDetector& operator=(CascadeDetector&&) noexcept;

  // Grouped and clipped faces, as detectMultiScale returns them. grey8u: CV_8UC1 (CV_8UC3/4 are
  // converted with COLOR_BGR2GRAY, as detectMultiScale does). max_size 0x0 = the image size.
  // Throws sasl::Error (bad arguments, CUDA failures).
  std::vector<cv::Rect> detect(const cv::Mat& grey8u, double scale_factor, int min_neighbors, cv::Size min_size,
                               cv::Size max_size);

  // The same from a grey image already on the device (pitch in bytes). The image is copied back
  // once: the per-scale resize runs on the host, where it is OpenCV's own cv::resize.
  std::vector<cv::Rect> detect_device(const uint8_t* device_grey, int width, int height, size_t pitch_bytes,
                                      double scale_factor, int min_neighbors, cv::Size min_size, cv::Size max_size);

  // Raw window hits before grouping (what detectMultiScale collects before groupRectangles, in the
  // order a single-threaded scan finds them: scale, then y, then x). Not clipped.
  std::vector<cv::Rect> candidates(const cv::Mat& grey8u, double scale_factor, cv::Size min_size, cv::Size max_size);

  // The host port of OpenCV's CPU scan (the same window evaluation code, no GPU involved): the
  // reference the GPU path is tested against, and a CPU fallback.
  std::vector<cv::Rect> candidates_host(const cv::Mat& grey8u, double scale_factor, cv::Size min_size,
                                        cv::Size max_size) const;
  std::vector<cv::Rect> detect_host(const cv::Mat& grey8u, double scale_factor, int min_neighbors, cv::Size min_size,
                                    cv::Size max_size) const;

  // What detectMultiScale does after the scan: cv::groupRectangles(candidates, min_neighbors, 0.2),
  // then clipping to the image (boxes left empty are dropped).
  static std::vector<cv::Rect> group(std::vector<cv::Rect> candidates, int min_neighbors, cv::Size image_size);

  cv::Size window_size() const;  // the cascade's origWinSize

  void set_stream(void* cuda_stream);  // a cudaStream_t for the GPU work; nullptr = default stream

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cuda
}  // namespace sasl
