#include "face_tracker.hpp"

#include <algorithm>
#include <cmath>

#include "sasl/error.hpp"
#include "task_pool.hpp"

namespace sasl::pipeline {

using namespace cuda::cascade;

FaceTracker::FaceTracker(const ExtractionParams& p, std::unique_ptr<FaceDetector> whole, Cascade cascade)
    : p_(p), whole_(std::move(whole)), cascade_(std::move(cascade)) {}

bool FaceTracker::detect(const GreyFrame& grey, cv::Rect& face) {
  const bool near = previous_.area() > 0 && ++since_whole_ < p_.face_track_every && !grey.host.empty();
  if (near) {
    ++local_searches_;
    if (search_near(grey.host, previous_, face)) {
      previous_ = face;
      return true;
    }
    ++local_misses_;
  }
  ++whole_searches_;
  since_whole_ = 0;
  const bool found = whole_->detect(grey, face);
  previous_ = found ? face : cv::Rect();
  return found;
}

bool FaceTracker::search_near(const cv::Mat& grey, const cv::Rect& previous, cv::Rect& face) {
  const int grow = static_cast<int>(std::lround(p_.face_track_margin * previous.width));
  const cv::Rect region =
      cv::Rect(previous.x - grow, previous.y - grow, previous.width + 2 * grow, previous.height + 2 * grow) &
      cv::Rect({0, 0}, grey.size());
  const double smallest = previous.width / p_.face_track_size, largest = previous.width * p_.face_track_size;
  return find_biggest_face(
      p_, grey.size(),
      [&](double scale, int neighbours, cv::Size min_size, cv::Size max_size) {
        // The scales the whole-frame call would search, less those far from the previous face's size.
        std::vector<Layer> layers = plan_layers(grey.size(), cascade_, scale, min_size, max_size);
        layers.erase(std::remove_if(layers.begin(), layers.end(),
                                    [&](const Layer& l) { return l.win_w < smallest || l.win_w > largest; }),
                     layers.end());
        scan(grey, layers, region);
        return group_hits(hits_, neighbours, grey.size());
      },
      face);
}

// The raw hits of the layers in the region into hits_, in the whole-frame scan's order. With a pool,
// each scale is a task of its own (scales are independent: each has its own resized image).
void FaceTracker::scan(const cv::Mat& grey, const std::vector<Layer>& layers, const cv::Rect& region) {
  const size_t n = pool_ && pool_->threads() > 1 ? layers.size() : std::min<size_t>(layers.size(), 1);
  if (buffers_.size() < std::max<size_t>(n, 1)) buffers_.resize(std::max<size_t>(n, 1));
  hits_.clear();
  if (n <= 1) {
    scan_layers(cascade_, grey, layers, region, buffers_[0], hits_);
    return;
  }
  layer_hits_.resize(n);
  std::vector<std::function<void()>> tasks;
  for (size_t i = 0; i < n; ++i)
    tasks.push_back([&, i] {
      layer_hits_[i].clear();
      scan_layers(cascade_, grey, {layers[i]}, region, buffers_[i], layer_hits_[i]);
    });
  pool_->run_urgent(tasks);
  for (const auto& h : layer_hits_) hits_.insert(hits_.end(), h.begin(), h.end());
}

}  // namespace sasl::pipeline
