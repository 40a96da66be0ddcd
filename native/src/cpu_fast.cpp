// The CPU backend's optimised path (the plain per-frame OpenCV path, p.plain, is
// CpuStages in cpu_backend.cpp): the same decisions (pipeline.hpp) and the same masks, computed
//
// - with face tracking (face_tracker.hpp, chosen by make_host_face_detector),
// - with the per-pixel stages fused into single passes (fused_pixels.hpp), and the morphology and
//   the area resize run only where the moving skin can be non-zero,
// - and with frames in parallel: each frame's ordered part (face search, background model,
//   decisions: run_front) runs on the calling thread, frame after frame, and its mask work, which
//   needs nothing from other frames, goes to a pool of threads; results come back in frame order.
//   The pool's threads help with the face search first, since every later frame waits for it.
#include <algorithm>
#include <deque>
#include <thread>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

#include "cpu_backend.hpp"
#include "face_tracker.hpp"
#include "fused_pixels.hpp"
#include "sasl/detail/pipeline.hpp"
#include "sasl/error.hpp"
#include "sasl/stages.hpp"
#include "task_pool.hpp"

namespace sasl {

namespace {

// Frames per extraction call when frames run in parallel: enough that the pool rarely waits at the
// end of a batch, few enough that results (and progress) come back often.
constexpr int kParallelBatch = 16;

// One frame's mask work (skin ... resize), with its own inputs only, so that it can run on any
// thread: the plain path's CpuStages::masks with the fused passes. Stage times go to *times.
void fast_masks(const ExtractionParams& p, const cv::Mat& bgr, const cv::Mat& motion, const pipeline::MaskPlan& plan,
                FrameFeatures& out, StageImages* st, StageTimes* times) {
  cv::Mat moving_skin;
  cv::Rect box;
  {
    StageTimer timer(stage_slot(times, &StageTimes::skin_ns));
    const fused::SkinRule rule = fused::skin_rule(bgr, plan.nose, p);
    if (!plan.have_motion) {
      moving_skin = cv::Mat::zeros(bgr.size(), CV_8U);
    } else {
      const cv::Mat fill = plan.fill_side > 0 ? stages::dilate_mask(motion, plan.fill_side) : motion;
      box = fused::moving_skin(bgr, fill, rule, moving_skin);
    }
    if (st) fused::skin_mask(bgr, rule, st->skin);
  }
  cv::Mat cleaned;
  cv::Rect part;  // where cleaned can be non-zero
  {
    StageTimer timer(stage_slot(times, &StageTimes::morphology_ns));
    cleaned = fused::clean_within(moving_skin, box, plan.erode_side, plan.open_side, plan.dilate_side, &part);
  }
  cv::Mat features;
  {
    StageTimer timer(stage_slot(times, &StageTimes::align_resize_ns));
    int count = 0;
    if (p.grid_features) {
      // stages::feature_image's grid_area_resize, on the part that can be non-zero.
      features = fused::area_resize_part(cleaned, part, stages::grid_region(out.face_used), p.feature_width,
                                         p.feature_height);
      count = part.area() ? cv::countNonZero(cleaned(part)) : 0;
    } else {
      // stages::feature_image's shift and whole-frame area resize, on the part that can be non-zero.
      const cv::Point shift = p.align_faces ? plan.shift : cv::Point();
      cv::Mat shifted;
      fused::align_and_resize(cleaned, part, shift, p.feature_width, p.feature_height, features, count,
                              st ? &shifted : nullptr);
      if (st) cleaned = shifted;
    }
    out.cleaned_pixels = out.processed ? count : 0;  // not processed: stage images only
  }
  if (out.processed) out.features = features;
  if (st) {
    st->moving_skin = moving_skin;
    st->cleaned = cleaned;
    st->features = features;
  }
}

// The ordered image work: grey, and the motion mask with its count in one pass. Every frame gets
// new grey and motion images, so that the previous frames' ones can still be read by mask work on
// other threads (and the frame-difference reference needs no copy).
class FastCpuStages final : public pipeline::FrameStages {
 public:
  explicit FastCpuStages(const ExtractionParams& p) : p_(p) {
    if (p.motion == MotionMethod::Mog2)
      mog2_ = cv::createBackgroundSubtractorMOG2(p.mog2_history, p.mog2_var_threshold, false);
  }

  void begin_frame(const cv::Mat& bgr) override {
    ++frame_index_;
    grey_ = cv::Mat();
    cv::cvtColor(bgr, grey_, cv::COLOR_BGR2GRAY);
    bgr_ = bgr;
  }

  pipeline::GreyFrame grey() override {
    pipeline::GreyFrame g;
    g.host = grey_;
    g.size = grey_.size();
    return g;
  }

  bool motion(int& pixels) override {
    motion_ = cv::Mat();
    pixels = 0;
    if (p_.motion == MotionMethod::Mog2) {
      mog2_->apply(bgr_, motion_);
      if (frame_index_ == 1) motion_ = cv::Mat();  // the first frame has no background yet
      else pixels = fused::binarise_count(motion_);
    } else {
      if (static_cast<int>(previous_.size()) == p_.diff_span) {
        pixels = fused::frame_difference_count(grey_, previous_.front(), p_.diff_threshold, motion_);
        previous_.pop_front();
      }
      previous_.push_back(grey_);
    }
    bgr_ = cv::Mat();
    return !motion_.empty();
  }

  cv::Mat motion_image() override { return motion_.empty() ? cv::Mat::zeros(grey_.size(), CV_8U) : motion_; }

  // This frame's motion mask (empty when there is none yet), for mask work on another thread.
  const cv::Mat& motion_mask() const { return motion_; }

  void masks(const cv::Mat& bgr, const pipeline::MaskPlan& plan, FrameFeatures& out, StageImages* st) override {
    fast_masks(p_, bgr, motion_, plan, out, st, times());
  }

 private:
  ExtractionParams p_;
  cv::Ptr<cv::BackgroundSubtractorMOG2> mog2_;
  std::deque<cv::Mat> previous_;
  cv::Mat grey_, bgr_, motion_;
  int frame_index_ = 0;
};

int thread_count(const ExtractionParams& p) {
  if (p.threads > 0) return p.threads;
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

// Latency mode (process) runs a frame on the calling thread; throughput mode (process_batch) runs
// the ordered part of each frame here and its mask work on the pool.
class ParallelCpuExtractor final : public Extractor {
 public:
  explicit ParallelCpuExtractor(const ExtractionParams& p)
      : p_(p), logic_(p), detector_(pipeline::make_host_face_detector(p)), stages_(p), pool_(thread_count(p)) {
    // The face search is on the ordered path that every frame waits for: the pool's threads help
    // with it first (the masks of earlier frames wait meanwhile).
    if (auto* tracker = dynamic_cast<pipeline::FaceTracker*>(detector_.get())) tracker->share_work(&pool_);
  }

  FrameFeatures process(const cv::Mat& bgr, StageImages* st) override {
    StageTimer total(stage_slot(times_, &StageTimes::extract_ns));
    FrameFeatures out;
    pipeline::run_frame(logic_, *detector_, stages_, bgr, out, st, times_);
    return out;
  }

  std::vector<FrameFeatures> process_batch(const std::vector<cv::Mat>& frames,
                                           const std::vector<StageImages*>& stages) override {
    if (!stages.empty() && stages.size() != frames.size())
      throw Error("process_batch: stage image list and frame list differ in length");
    StageTimer total(stage_slot(times_, &StageTimes::extract_ns));
    for (const cv::Mat& f : frames) logic_.check(f);  // refuse a bad frame before any work starts
    std::vector<FrameFeatures> out(frames.size());
    std::vector<StageTimes> task_times(times_ ? frames.size() : 0);
    try {
      for (size_t i = 0; i < frames.size(); ++i) {
        StageImages* st = stages.empty() ? nullptr : stages[i];
        pipeline::MaskPlan plan;
        if (!pipeline::run_front(logic_, *detector_, stages_, frames[i], out[i], st, times_, plan)) continue;
        StageTimes* t = times_ ? &task_times[i] : nullptr;
        pool_.submit([this, &frames, &out, i, st, t, plan, motion = stages_.motion_mask()] {
          {
            StageTimer timer(stage_slot(t, &StageTimes::masks_ns));
            fast_masks(p_, frames[i], motion, plan, out[i], st, t);
          }
          if (t) ++t->masked_frames;
        });
      }
    } catch (...) {
      try {
        pool_.wait();  // the tasks refer to this call's frames and results
      } catch (...) {
      }
      throw;
    }
    pool_.wait();
    if (times_) {
      for (const StageTimes& t : task_times) {
        times_->masks_ns += t.masks_ns, times_->skin_ns += t.skin_ns, times_->morphology_ns += t.morphology_ns;
        times_->align_resize_ns += t.align_resize_ns;
        times_->masked_frames += t.masked_frames;
      }
    }
    return out;
  }

  int batch_size() const override { return pool_.threads() > 1 ? kParallelBatch : 1; }

  void set_stage_times(StageTimes* times) override {
    times_ = times;
    stages_.set_stage_times(times);
  }

 private:
  ExtractionParams p_;
  StageTimes* times_ = nullptr;
  pipeline::FrameLogic logic_;
  std::unique_ptr<pipeline::FaceDetector> detector_;
  FastCpuStages stages_;
  TaskPool pool_;
};

}  // namespace

std::unique_ptr<Extractor> make_fast_cpu_extractor(const ExtractionParams& params) {
  return std::make_unique<ParallelCpuExtractor>(params);
}

}  // namespace sasl
