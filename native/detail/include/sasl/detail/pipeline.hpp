// The per-frame orchestration that every backend shares (docs/design.md, "Pipeline stages per
// frame"): face selection and reuse, the reference face, the length scale, the motion gate, the
// nose patch, the alignment shift and the stage images. A backend supplies only the image work
// (FrameStages) and a face detector (FaceDetector); run_frame() calls them in one fixed order, so
// the CPU and CUDA backends take the same decisions from the same intermediate results.
//
// Part of sasl_detail (shared by the backends, not installed); defined in sasl_core
// (native/src/pipeline.cpp).
#pragma once
#include <deque>
#include <functional>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/extract.hpp"
#include "sasl/params.hpp"
#include "sasl/timing.hpp"

namespace sasl::pipeline {

constexpr double kThesisArea = 640.0 * 480.0;

// A grey frame as a face detector gets it: on the host (always filled by the current backends) and,
// where the backend keeps it there, on the device too, so that a GPU detector can skip the copy.
struct GreyFrame {
  cv::Mat host;                              // CV_8UC1; may be empty where a backend has only the device copy
  const unsigned char* device = nullptr;     // row-major, device_step bytes per row; null on the CPU backend
  size_t device_step = 0;
  cv::Size size;
  void* ready_event = nullptr;               // cudaEvent_t after which the device copy is valid (null: already valid)
};

// Viola-Jones with the preset's search (all faces from max to min window and the biggest kept, or
// bands of window sizes from the largest down, stopping at the first band with a face).
class FaceDetector {
 public:
  virtual ~FaceDetector() = default;
  virtual bool detect(const GreyFrame& grey, cv::Rect& face) = 0;
};

// The search strategy on top of a cascade's raw hits for a scale step and min and max window
// (detectMultiScale with min neighbours 0, which leaves them ungrouped), shared by the host cascade
// and a GPU cascade; it groups them itself as detectMultiScale would (cascade::group_hits).
using MultiScaleFn = std::function<std::vector<cv::Rect>(double scale_factor, cv::Size min_size, cv::Size max_size)>;
// Faces near the previous one: the groups of the raw hits whose windows lie inside `region`, with a
// side in [smallest, largest]. Only the windows there count, so a search that scans the region
// alone (the face tracker) finds exactly the near faces a whole-frame search finds.
struct NearSearch {
  cv::Rect region;
  double smallest = 0, largest = 0;
  bool accepts(const cv::Rect& face) const { return face.width >= smallest && face.width <= largest; }
};
// With `near`, a near face is preferred: the bands go on past one without a near face, and the
// biggest near face of the first band with one is taken (*chosen_near = true); with none near in
// any band, the biggest face of the first band with a face, as without `near` (unless near_only:
// then none).
bool find_biggest_face(const ExtractionParams& p, cv::Size frame, const MultiScaleFn& detect_multiscale,
                       cv::Rect& face, const NearSearch* near = nullptr, bool* chosen_near = nullptr,
                       bool near_only = false);

// Which face a frame takes, the same for every detector (the plain whole-frame search, the face
// tracker and the GPU cascade), so that the tracker's saving (searching near the previous face
// only) keeps the faces: while the previous frame had a face (p.face_track on), the biggest face
// near it is taken, however big a face elsewhere; with none near, and at least every
// face_track_every frames, the biggest face anywhere. The tracker searches the previous face
// grown by face_track_margin face widths on every side, with window sides from the previous side
// / face_track_size to x face_track_size; a near face is one grouped from the windows there
// (NearSearch).
// A face that jumps across the frame from one frame to the next is a false detection far more
// often than a face (docs/benchmarks.md, "Which face a frame takes": a shirt, the top of the head,
// a hand).
class FaceContinuity {
 public:
  explicit FaceContinuity(const ExtractionParams& p);
  // Starts a frame of size `frame`: true when it prefers a face near the previous one; near() is
  // then where a search for it must look.
  bool prefer_near(cv::Size frame);
  const NearSearch& near() const { return near_; }
  // Ends the frame: its face, if found, and whether it was taken for being near.
  void chose(bool found, const cv::Rect& face, bool near);
  // One frame with whole-frame searches (the plain and GPU detectors): prefer_near, then
  // find_biggest_face keeping the near faces first, then chose.
  bool find_face(const ExtractionParams& p, cv::Size frame, const MultiScaleFn& detect_multiscale, cv::Rect& face);

 private:
  bool on_;
  double margin_, size_ratio_;
  int every_;
  cv::Rect previous_;    // the previous frame's face; empty when it had none
  int since_free_ = 0;   // frames since the last free choice (the biggest face anywhere)
  NearSearch near_;
};

// OpenCV's cv::CascadeClassifier on the host grey image (p.cascade, or the default cascade). With
// p.face_track (and not p.plain) it searches near the previous face (FaceTracker, face_tracker.hpp)
// and the whole frame only now and then: keep one detector per video, fed the frames in order.
std::unique_ptr<FaceDetector> make_host_face_detector(const ExtractionParams& p);
// The same, with the face tracker's searches shared out over a pool of `threads` host threads of
// its own (the same faces; for backends whose frames wait on the host's face search, as CUDA's do).
std::unique_ptr<FaceDetector> make_host_face_detector(const ExtractionParams& p, int threads);

// What the mask stages of one frame need, decided by FrameLogic.
struct MaskPlan {
  cv::Rect nose;             // nose patch (inside the frame)
  bool have_motion = false;  // false: moving skin is empty (no background model yet)
  int fill_side = 0;         // dilate motion by this side before AND with skin; 0 = off
  int erode_side = 0, open_side = 0, dilate_side = 0;  // 0 = skip the step
  cv::Point shift;           // alignment translation (0, 0 when align_faces is off)
};

// Per-video state and decisions; no image work.
class FrameLogic {
 public:
  explicit FrameLogic(const ExtractionParams& p) : p_(p) {}
  const ExtractionParams& params() const { return p_; }
  cv::Size frame_size() const { return frame_size_; }

  // Throws sasl::Error for a frame that is not 8-bit BGR or changes size within the video.
  void check(const cv::Mat& bgr);
  FrameFeatures begin(const cv::Mat& bgr);             // check() and number the frame
  void record_face(FrameFeatures& out, bool found, const cv::Rect& face);
  void gate(FrameFeatures& out, bool have_motion) const;  // out.motion_pixels must be set: sets out.processed
  MaskPlan plan(const FrameFeatures& out, bool have_motion) const;
  double lengths_scale() const;
  cv::Rect nose_patch(const cv::Rect& face) const;

 private:
  ExtractionParams p_;
  cv::Size frame_size_;
  cv::Rect last_face_, reference_face_;
  cv::Rect steady_face_;                   // last_face_ with the median size of recent_sizes_
  std::deque<cv::Size> recent_sizes_;      // the last face_size_window detections' sizes
  int frame_index_ = 0;
};

// The image work of a backend, per frame in this order: begin_frame, grey, motion, then, when the
// frame has a face and is processed or its stage images are wanted, masks. A backend may finish
// the mask work later (asynchronously): finish() completes everything started so far, and the
// FrameFeatures given to masks() must stay alive until then.
class FrameStages {
 public:
  virtual ~FrameStages() = default;
  // Throughput mode: the frames that will come next (in order, already checked), so a backend can
  // start on them early. begin_frame() is still called for each. Returns how many of them (from the
  // front, at least one) it took: fewer when it could not hold them all (CUDA out of device memory);
  // the rest come in the next prefetch.
  virtual size_t prefetch(const std::vector<cv::Mat>& frames) { return frames.size(); }
  virtual int batch_capacity() const { return 1; }
  virtual void begin_frame(const cv::Mat& bgr) = 0;
  virtual GreyFrame grey() = 0;
  // Updates the background model with the frame. false: no motion mask yet (pixels left 0).
  virtual bool motion(int& pixels) = 0;
  virtual cv::Mat motion_image() = 0;  // the binary motion mask (zeros when there is none); stage images only
  // Skin, moving skin, morphology, alignment, area resize. Sets out.cleaned_pixels and out.features
  // when out.processed; with st, also st->skin, moving_skin, cleaned, features. A frame that is not
  // processed gets here only for its stage images and its FrameFeatures stay as they are (cleaned
  // pixels 0): a frame's results must not depend on whether its stage images were asked for.
  virtual void masks(const cv::Mat& bgr, const MaskPlan& plan, FrameFeatures& out, StageImages* st) = 0;
  virtual void finish() {}
  virtual std::vector<std::string> warnings() const { return {}; }  // see Extractor::warnings

  // Per-stage timing (null: none). run_frame() times each call above as a whole; a backend that
  // can split masks() adds its parts to times()->skin_ns, morphology_ns and align_resize_ns.
  void set_stage_times(StageTimes* times) { times_ = times; }
  StageTimes* times() const { return times_; }

 private:
  StageTimes* times_ = nullptr;
};

// One frame through the shared logic (the CPU backend's process()). With times, each stage's wall
// time is added to it (StageTimes); without, no clock is read.
void run_frame(FrameLogic& logic, FaceDetector& detector, FrameStages& stages, const cv::Mat& bgr,
               FrameFeatures& out, StageImages* st, StageTimes* times = nullptr);

// run_frame's part up to masks(): the part that must see the frames in order (the face search, the
// background model, the decisions), and the stage images that need no masks. Returns true when the
// frame needs masks() (with plan set); run_frame then calls it, while a backend that works on
// several frames at once (the CPU backend's parallel extractor) can hand that part to another thread.
bool run_front(FrameLogic& logic, FaceDetector& detector, FrameStages& stages, const cv::Mat& bgr,
               FrameFeatures& out, StageImages* st, StageTimes* times, MaskPlan& plan);

// An Extractor made of the shared logic, a face detector and a backend's stages.
class PipelineExtractor final : public Extractor {
 public:
  PipelineExtractor(const ExtractionParams& p, std::unique_ptr<FaceDetector> detector,
                    std::unique_ptr<FrameStages> stages);
  FrameFeatures process(const cv::Mat& bgr, StageImages* st) override;
  std::vector<FrameFeatures> process_batch(const std::vector<cv::Mat>& frames,
                                           const std::vector<StageImages*>& stages) override;
  int batch_size() const override { return stages_->batch_capacity(); }
  void set_stage_times(StageTimes* times) override;
  std::vector<std::string> warnings() const override { return stages_->warnings(); }

 private:
  StageTimes* times_ = nullptr;
  FrameLogic logic_;
  std::unique_ptr<FaceDetector> detector_;
  std::unique_ptr<FrameStages> stages_;
};

}  // namespace sasl::pipeline
