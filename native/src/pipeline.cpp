#include "sasl/detail/pipeline.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "sasl/detail/cascade_scan.hpp"
#include "face_tracker.hpp"
#include "input_file.hpp"
#include "task_pool.hpp"
#include "sasl/error.hpp"
#include "sasl/stages.hpp"

#ifndef SASL_DEFAULT_CASCADE
#define SASL_DEFAULT_CASCADE "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"
#endif

namespace sasl::pipeline {

// ---------------------------------------------------------------------------------------------
// Face detection

bool find_biggest_face(const ExtractionParams& p, cv::Size frame, const MultiScaleFn& detect_multiscale,
                       cv::Rect& face, const NearSearch* near, bool* chosen_near, bool near_only) {
  const int min_side = std::max(1, static_cast<int>(std::lround(p.face_min_window * frame.height)));
  const cv::Size max_size(static_cast<int>(p.face_max_window * frame.width),
                          static_cast<int>(p.face_max_window * frame.height));
  auto biggest = [](const std::vector<cv::Rect>& faces) {
    return *std::max_element(faces.begin(), faces.end(),
                             [](const cv::Rect& a, const cv::Rect& b) { return a.area() < b.area(); });
  };
  std::vector<cv::Rect> first;   // the first band's (or the one call's) faces
  std::vector<cv::Rect> inside;  // of a band's raw hits, those inside the near region
  // One band's raw hits: true when they hold a near face (then taken); otherwise their faces become
  // `first` while it is empty.
  auto band = [&](const std::vector<cv::Rect>& hits) {
    if (near) {
      inside.clear();
      for (const cv::Rect& r : hits)
        if ((r & near->region) == r) inside.push_back(r);
      std::vector<cv::Rect> faces = detail::cascade::group_hits(inside, p.face_min_neighbors, frame);
      faces.erase(std::remove_if(faces.begin(), faces.end(), [&](const cv::Rect& r) { return !near->accepts(r); }),
                  faces.end());
      if (!faces.empty()) {
        face = biggest(faces);
        if (chosen_near) *chosen_near = true;
        return true;
      }
      if (near_only) return false;
    }
    if (first.empty()) first = detail::cascade::group_hits(hits, p.face_min_neighbors, frame);
    return false;
  };
  if (chosen_near) *chosen_near = false;
  if (!p.face_first_only) {
    if (band(detect_multiscale(p.face_scale_step, {min_side, min_side}, max_size))) return true;
  } else {
    // Scan windows from the largest down in bands of a few scales (grouping needs neighbours in
    // scale too) and stop at the first band that holds a face: that face is the biggest. With a
    // preference for faces near the previous one, go on until a band holds one of those.
    const int max_side = std::min(max_size.width, max_size.height);
    const double band_ratio = std::pow(p.face_scale_step, 4);
    for (double hi = max_side; hi >= min_side; hi /= band_ratio / p.face_scale_step) {
      const int lo = std::max(min_side, static_cast<int>(hi / band_ratio));
      const cv::Size top(static_cast<int>(hi) + 1, static_cast<int>(hi) + 1);
      if (band(detect_multiscale(p.face_scale_step, {lo, lo}, top))) return true;
      if (lo == min_side || (!near && !first.empty())) break;
    }
  }
  if (first.empty()) return false;
  face = biggest(first);
  return true;
}

FaceContinuity::FaceContinuity(const ExtractionParams& p)
    : on_(p.face_track && p.face_track_every > 1),
      margin_(p.face_track_margin),
      size_ratio_(p.face_track_size),
      every_(p.face_track_every) {}

bool FaceContinuity::prefer_near(cv::Size frame) {
  if (!on_ || previous_.area() <= 0 || ++since_free_ >= every_) return false;
  const int by = static_cast<int>(std::lround(margin_ * previous_.width));
  near_.region = cv::Rect(previous_.x - by, previous_.y - by, previous_.width + 2 * by, previous_.height + 2 * by) &
                 cv::Rect({0, 0}, frame);
  near_.smallest = previous_.width / size_ratio_;
  near_.largest = previous_.width * size_ratio_;
  return true;
}

void FaceContinuity::chose(bool found, const cv::Rect& face, bool near) {
  if (!near) since_free_ = 0;
  previous_ = found ? face : cv::Rect();
}

bool FaceContinuity::find_face(const ExtractionParams& p, cv::Size frame, const MultiScaleFn& detect_multiscale,
                               cv::Rect& face) {
  bool near = false;
  const bool found = find_biggest_face(p, frame, detect_multiscale, face, prefer_near(frame) ? &near_ : nullptr, &near);
  chose(found, face, near);
  return found;
}

namespace {

// The cascade path may come from a model file anyone wrote (extraction.cascade): only a regular
// file of a sane size is opened, so a device or a pipe cannot hang or exhaust the process.
std::string cascade_path(const ExtractionParams& p) {
  const std::string path = p.cascade.empty() ? std::string(SASL_DEFAULT_CASCADE) : p.cascade;
  check_input_file(path, "the face cascade", std::uintmax_t(64) << 20);
  return path;
}

class HostCascadeDetector final : public FaceDetector {
 public:
  explicit HostCascadeDetector(const ExtractionParams& p) : p_(p) {
    const std::string path = cascade_path(p);
    if (!cascade_.load(path)) throw Error("cannot load the face cascade '" + path + "'");
  }
  bool detect(const GreyFrame& grey, cv::Rect& face) override {
    if (grey.host.empty()) throw Error("the host face detector needs the grey frame on the host");
    return continuity_.find_face(p_, grey.host.size(),
                                 [&](double scale, cv::Size min_size, cv::Size max_size) {
                                   std::vector<cv::Rect> hits;  // min neighbours 0: ungrouped
                                   cascade_.detectMultiScale(grey.host, hits, scale, 0, 0, min_size, max_size);
                                   return hits;
                                 },
                                 face);
  }

 private:
  ExtractionParams p_;
  cv::CascadeClassifier cascade_;
  FaceContinuity continuity_{p_};
};

}  // namespace

std::unique_ptr<FaceDetector> make_host_face_detector(const ExtractionParams& p) {
  if (!p.face_track || p.plain || p.face_track_every <= 1) return std::make_unique<HostCascadeDetector>(p);
  detail::cascade::Cascade cascade;
  try {
    cascade = detail::cascade::read_cascade(cascade_path(p));
  } catch (const Error&) {
    // A cascade the port cannot scan exactly (LBP, tilted features): OpenCV's whole-frame searches
    // only (HostCascadeDetector says so when the file is missing or unreadable).
    return std::make_unique<HostCascadeDetector>(p);
  }
  return std::make_unique<FaceTracker>(p, std::move(cascade));
}

namespace {

class PooledFaceDetector final : public FaceDetector {
 public:
  PooledFaceDetector(const ExtractionParams& p, int threads) : pool_(threads), inner_(make_host_face_detector(p)) {
    if (auto* tracker = dynamic_cast<FaceTracker*>(inner_.get())) tracker->share_work(&pool_);
  }
  bool detect(const GreyFrame& grey, cv::Rect& face) override { return inner_->detect(grey, face); }

 private:
  TaskPool pool_;  // before inner_: built first, destroyed last
  std::unique_ptr<FaceDetector> inner_;
};

}  // namespace

std::unique_ptr<FaceDetector> make_host_face_detector(const ExtractionParams& p, int threads) {
  if (threads <= 1) return make_host_face_detector(p);
  return std::make_unique<PooledFaceDetector>(p, threads);
}

// ---------------------------------------------------------------------------------------------
// Per-video logic

void FrameLogic::check(const cv::Mat& bgr) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw Error("frame must be a non-empty 8-bit BGR image");
  if (frame_size_.area() == 0) frame_size_ = bgr.size();
  if (bgr.size() != frame_size_) throw Error("frame size changed within the video");
}

FrameFeatures FrameLogic::begin(const cv::Mat& bgr) {
  check(bgr);
  FrameFeatures out;
  out.frame = frame_index_++;
  return out;
}

void FrameLogic::record_face(FrameFeatures& out, bool found, const cv::Rect& face) {
  out.face_found = found;
  if (found) {
    out.face = face;
    last_face_ = face;
    if (reference_face_.area() == 0) reference_face_ = face;
    steady_face_ = face;
    if (p_.face_size_window > 1) {
      // The cascade's box jumps between neighbouring scales from frame to frame (by 20 to 30 % on
      // the corpus), which would move the grid, and so a still hand's cell, with it.
      recent_sizes_.push_back(face.size());
      if (static_cast<int>(recent_sizes_.size()) > p_.face_size_window) recent_sizes_.pop_front();
      std::vector<int> w, h;
      for (const cv::Size& s : recent_sizes_) w.push_back(s.width), h.push_back(s.height);
      std::nth_element(w.begin(), w.begin() + w.size() / 2, w.end());
      std::nth_element(h.begin(), h.begin() + h.size() / 2, h.end());
      const int mw = w[w.size() / 2], mh = h[h.size() / 2];
      // Centred where the detection is centred (rounding down, as integer pixel boxes must).
      steady_face_ = cv::Rect(face.x + (face.width - mw) / 2, face.y + (face.height - mh) / 2, mw, mh);
    }
  }
  if (found || (p_.face_reuse_last && steady_face_.area() > 0)) out.face_used = steady_face_;
}

double FrameLogic::lengths_scale() const {
  if (p_.scale_to_face && reference_face_.width > 0) return reference_face_.width / p_.reference_face_width;
  return std::sqrt(frame_size_.area() / kThesisArea);
}

void FrameLogic::gate(FrameFeatures& out, bool have_motion) const {
  const bool have_face = out.face_used.area() > 0;
  const double length_scale = lengths_scale();
  const double gate = p_.min_motion_pixels * length_scale * length_scale;
  out.processed = have_face && have_motion && out.motion_pixels >= gate;
}

cv::Rect FrameLogic::nose_patch(const cv::Rect& face) const {
  const double side = std::max(2.0, p_.nose_patch_face > 0 ? p_.nose_patch_face * face.width
                                                           : p_.nose_patch * std::sqrt(frame_size_.area() / kThesisArea));
  const double cx = face.x + face.width / 2.0;
  const double cy = face.y + face.height / 2.0 + p_.nose_drop * face.height;
  cv::Rect r(static_cast<int>(std::lround(cx - side / 2)), static_cast<int>(std::lround(cy - side / 2)),
             static_cast<int>(std::lround(side)), static_cast<int>(std::lround(side)));
  return r & cv::Rect({0, 0}, frame_size_);
}

MaskPlan FrameLogic::plan(const FrameFeatures& out, bool have_motion) const {
  const double length_scale = lengths_scale();
  MaskPlan m;
  m.nose = nose_patch(out.face_used);
  m.have_motion = have_motion;
  m.fill_side = p_.motion_fill > 0 ? stages::odd_side(p_.motion_fill, length_scale) : 0;
  m.erode_side = stages::odd_side(p_.erode_size, length_scale);
  m.open_side = stages::odd_side(p_.open_size, length_scale);
  m.dilate_side = stages::odd_side(p_.dilate_size, length_scale);
  if (p_.align_faces) {
    const cv::Rect& f = out.face_used;
    m.shift = {(reference_face_.x + reference_face_.width / 2) - (f.x + f.width / 2),
               (reference_face_.y + reference_face_.height / 2) - (f.y + f.height / 2)};
  }
  return m;
}

// ---------------------------------------------------------------------------------------------
// One frame

bool run_front(FrameLogic& logic, FaceDetector& detector, FrameStages& stages, const cv::Mat& bgr,
               FrameFeatures& out, StageImages* st, StageTimes* times, MaskPlan& plan) {
  out = logic.begin(bgr);
  if (times) ++times->frames;
  GreyFrame grey;
  {
    StageTimer timer(stage_slot(times, &StageTimes::colour_ns));
    stages.begin_frame(bgr);
    grey = stages.grey();
  }

  // Face.
  cv::Rect face;
  bool found;
  {
    StageTimer timer(stage_slot(times, &StageTimes::face_ns));
    found = detector.detect(grey, face);
  }
  logic.record_face(out, found, face);
  const bool have_face = out.face_used.area() > 0;

  // Motion: always updated, so the background state follows the video whether or not a face exists.
  int pixels = 0;
  bool have_motion;
  {
    StageTimer timer(stage_slot(times, &StageTimes::motion_ns));
    have_motion = stages.motion(pixels);
  }
  out.motion_pixels = have_motion ? pixels : 0;
  logic.gate(out, have_motion);

  if (st) {
    *st = StageImages{};
    st->face = bgr.clone();
    st->motion = stages.motion_image();
  }
  if (!have_face || (!out.processed && !st)) return false;

  plan = logic.plan(out, have_motion);
  if (st) {
    if (out.face_found) cv::rectangle(st->face, out.face, {0, 255, 0}, 2);
    else cv::rectangle(st->face, out.face_used, {0, 200, 255}, 1);  // reused face
    cv::rectangle(st->face, plan.nose, {0, 0, 255}, 1);
  }
  return true;
}

void run_frame(FrameLogic& logic, FaceDetector& detector, FrameStages& stages, const cv::Mat& bgr,
               FrameFeatures& out, StageImages* st, StageTimes* times) {
  MaskPlan plan;
  if (!run_front(logic, detector, stages, bgr, out, st, times, plan)) return;
  {
    StageTimer timer(stage_slot(times, &StageTimes::masks_ns));
    stages.masks(bgr, plan, out, st);
  }
  if (times) ++times->masked_frames;
}

PipelineExtractor::PipelineExtractor(const ExtractionParams& p, std::unique_ptr<FaceDetector> detector,
                                     std::unique_ptr<FrameStages> stages)
    : logic_(p), detector_(std::move(detector)), stages_(std::move(stages)) {}

namespace {

// After a failure part-way through, work the stages started must not outlive its results.
template <typename Fn>
void finishing_on_error(FrameStages& stages, Fn&& fn) {
  try {
    fn();
  } catch (...) {
    try {
      stages.finish();
    } catch (...) {
    }
    throw;
  }
}

}  // namespace

void PipelineExtractor::set_stage_times(StageTimes* times) {
  times_ = times;
  stages_->set_stage_times(times);
}

FrameFeatures PipelineExtractor::process(const cv::Mat& bgr, StageImages* st) {
  StageTimer total(stage_slot(times_, &StageTimes::extract_ns));
  FrameFeatures out;
  finishing_on_error(*stages_, [&] { run_frame(logic_, *detector_, *stages_, bgr, out, st, times_); });
  StageTimer finishing(stage_slot(times_, &StageTimes::finish_ns));
  stages_->finish();
  return out;
}

std::vector<FrameFeatures> PipelineExtractor::process_batch(const std::vector<cv::Mat>& frames,
                                                            const std::vector<StageImages*>& stages) {
  if (!stages.empty() && stages.size() != frames.size())
    throw Error("process_batch: stage image list and frame list differ in length");
  StageTimer total(stage_slot(times_, &StageTimes::extract_ns));
  std::vector<FrameFeatures> out(frames.size());
  for (const cv::Mat& f : frames) logic_.check(f);  // refuse a bad frame before any work starts
  for (size_t start = 0, end = 0; start < frames.size(); start = end) {
    // The capacity may shrink from one chunk to the next (CUDA out of device memory).
    const size_t capacity = static_cast<size_t>(std::max(1, stages_->batch_capacity()));
    end = std::min(frames.size(), start + capacity);
    const std::vector<cv::Mat> chunk(frames.begin() + static_cast<std::ptrdiff_t>(start),
                                     frames.begin() + static_cast<std::ptrdiff_t>(end));
    finishing_on_error(*stages_, [&] {
      {
        StageTimer timer(stage_slot(times_, &StageTimes::colour_ns));  // CUDA: uploads, starts phase A
        const size_t taken = stages_->prefetch(chunk);
        if (taken < 1 || taken > chunk.size()) throw Error("process_batch: the backend took no frames");
        end = start + taken;
      }
      for (size_t i = start; i < end; ++i)
        run_frame(logic_, *detector_, *stages_, frames[i], out[i], stages.empty() ? nullptr : stages[i], times_);
    });
    StageTimer finishing(stage_slot(times_, &StageTimes::finish_ns));
    stages_->finish();
  }
  return out;
}

}  // namespace sasl::pipeline
