#include "face_tracker.hpp"

#include <algorithm>
#include <cmath>

#include "sasl/error.hpp"
#include "task_pool.hpp"

namespace sasl::pipeline {

using namespace detail::cascade;

namespace {

// A layer's window rows are dealt out in runs of at least this many rows, to at most two runs per
// thread: enough to share one layer between the threads, few enough that integrating each run's
// extra window height stays cheap.
constexpr int kRowsPerPart = 8;

}  // namespace

FaceTracker::FaceTracker(const ExtractionParams& p, Cascade cascade)
    : p_(p), cascade_(std::move(cascade)), continuity_(p) {}

bool FaceTracker::detect(const GreyFrame& grey, cv::Rect& face) {
  if (grey.host.empty()) throw Error("the host face detector needs the grey frame on the host");
  if (continuity_.prefer_near(grey.host.size())) {
    ++local_searches_;
    if (search(grey.host, &continuity_.near(), face)) {
      continuity_.chose(true, face, true);
      return true;
    }
    ++local_misses_;
  }
  ++whole_searches_;
  const bool found = search(grey.host, nullptr, face);
  continuity_.chose(found, face, false);
  return found;
}

bool FaceTracker::search(const cv::Mat& grey, const NearSearch* near, cv::Rect& face) {
  scanned_ = 0;  // a new region: no layer scanned yet
  const cv::Rect region = near ? near->region : cv::Rect({0, 0}, grey.size());
  // With near, near_only: a face found is a near one.
  return find_biggest_face(
      p_, grey.size(),
      [&](double scale, cv::Size min_size, cv::Size max_size) {
        // The scales the whole-frame call would search, when the band can hold a near face: all of
        // them then (a group's side is between its windows' sides, which come from every scale of
        // the band), the windows inside the region only.
        std::vector<Layer> layers = plan_layers(grey.size(), cascade_, scale, min_size, max_size);
        cv::Rect scanned = region;
        if (near && !layers.empty()) {
          const auto [lo, hi] = std::minmax_element(layers.begin(), layers.end(),
                                                    [](const Layer& a, const Layer& b) { return a.win_w < b.win_w; });
          if (hi->win_w < near->smallest || lo->win_w > near->largest) return std::vector<cv::Rect>{};
          // find_biggest_face keeps the hits whose boxes lie inside the region; the scan covers a
          // little more, since a box's corner is its window's rounded to whole pixels.
          const int by = static_cast<int>(std::ceil(std::max(1.f, hi->scale))) + 2;
          scanned = cv::Rect(region.x - by, region.y - by, region.width + 2 * by, region.height + 2 * by) &
                    cv::Rect({0, 0}, grey.size());
        }
        layers.erase(std::remove_if(layers.begin(), layers.end(),
                                    [&](const Layer& l) { return !layer_touches(cascade_, grey.size(), l, scanned); }),
                     layers.end());
        scan(grey, layers, scanned);
        return hits_;
      },
      face, near, nullptr, near != nullptr);
}

// The raw hits of the layers in the region into hits_, in the whole-frame scan's order (layer, then
// row, then column). A layer is scanned once per search: find_biggest_face's bands overlap by a
// scale, and the second band takes the first one's hits. The layers not scanned yet are resized,
// then their rows scanned in parts, each step as tasks that the pool's threads share.
void FaceTracker::scan(const cv::Mat& grey, const std::vector<Layer>& layers, const cv::Rect& region) {
  auto cached = [&](const Layer& l) {
    for (int i = 0; i < scanned_; ++i)
      if (layer_scans_[i].layer.scale == l.scale) return i;
    return -1;
  };
  const int threads = pool_ ? pool_->threads() : 1;
  const int first_new = scanned_;
  for (const Layer& l : layers) {
    if (cached(l) >= 0) continue;
    if (static_cast<int>(layer_scans_.size()) <= scanned_) layer_scans_.emplace_back();
    LayerScan& s = layer_scans_[scanned_++];
    s.layer = l;
    // Window rows inside the region, about as scan_layer_part counts them (for sharing out only).
    const int lo = std::max(0, static_cast<int>(region.y / l.scale));
    const int end = std::min(l.y_limit, static_cast<int>((region.y + region.height) / l.scale));
    const int rows = std::max(1, (end - lo) / std::max(1, l.ystep));
    s.parts = threads > 1 ? std::clamp(rows / kRowsPerPart, 1, 2 * threads) : 1;
    s.part_hits.resize(static_cast<size_t>(s.parts));
    for (auto& h : s.part_hits) h.clear();
  }
  std::vector<std::function<void()>> tasks;
  auto run = [&] {
    if (tasks.empty()) return;
    if (pool_ && threads > 1 && tasks.size() > 1) pool_->run_urgent(tasks);
    else
      for (auto& t : tasks) t();
    tasks.clear();
  };
  for (int i = first_new; i < scanned_; ++i)
    tasks.push_back([this, &grey, i] {
      LayerScan& s = layer_scans_[i];
      s.resized.create(s.layer.h, s.layer.w, CV_8U);
      resize_layer(grey, s.layer, s.resized);
    });
  run();
  size_t task_count = 0;
  for (int i = first_new; i < scanned_; ++i) task_count += static_cast<size_t>(layer_scans_[i].parts);
  if (buffers_.size() < task_count) buffers_.resize(task_count);
  size_t b = 0;
  for (int i = first_new; i < scanned_; ++i)
    for (int part = 0; part < layer_scans_[i].parts; ++part, ++b)
      tasks.push_back([this, &grey, &region, i, part, b] {
        LayerScan& s = layer_scans_[i];
        scan_layer_part(cascade_, grey.size(), s.resized, s.layer, region, part, s.parts, buffers_[b],
                        s.part_hits[static_cast<size_t>(part)]);
      });
  run();
  hits_.clear();
  for (const Layer& l : layers)
    for (const auto& h : layer_scans_[cached(l)].part_hits) hits_.insert(hits_.end(), h.begin(), h.end());
}

}  // namespace sasl::pipeline
