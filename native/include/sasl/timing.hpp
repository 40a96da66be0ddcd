// Optional per-stage timing of the per-frame pipeline (docs/design.md, "Measuring"; thesis Table 5.3).
// Whoever wants figures hands a StageTimes to the extractor (Extractor::set_stage_times) or to
// analyse_video (AnalysisOptions::timing); the stages add their wall time to it. Without a pointer
// no clock is read: the pipeline then does exactly what it does untimed.
#pragma once
#include <chrono>
#include <cstdint>

namespace sasl {

// Accumulated wall time (steady clock) per stage in nanoseconds, and how many frames each ran on.
struct StageTimes {
  int64_t decode_ns = 0;        // reading and decoding frames (preload: all of them, up front)
  int64_t colour_ns = 0;        // BGR -> grey for face and motion (CUDA: upload, GPU phase A and the wait for it)
  int64_t face_ns = 0;          // Viola-Jones face detection
  int64_t motion_ns = 0;        // background subtraction (motion mask and its pixel count)
  int64_t masks_ns = 0;         // everything after the motion gate, as one: skin ... resize (CUDA: enqueue only)
  int64_t skin_ns = 0;          // within masks_ns, where the backend splits it: HSV, back-projection, AND motion
  int64_t morphology_ns = 0;    // within masks_ns: erode, open, dilate
  int64_t align_resize_ns = 0;  // within masks_ns: alignment shift, 40x30 area resize, pixel count
  int64_t finish_ns = 0;        // waiting for asynchronous work (CUDA: GPU phase B); 0 on the CPU
  int64_t extract_ns = 0;       // whole extraction calls (process / process_batch), the stages above included
  int64_t svm_ns = 0;           // wrist classification (feature vectors and both SVMs)
  int64_t frames = 0;           // frames through the extractor
  int64_t masked_frames = 0;    // frames that went through masks_ns (processed ones, and those with stage images)
  int64_t predicted_frames = 0; // frames classified

  StageTimes& operator+=(const StageTimes& o) {
    decode_ns += o.decode_ns, colour_ns += o.colour_ns, face_ns += o.face_ns, motion_ns += o.motion_ns;
    masks_ns += o.masks_ns, skin_ns += o.skin_ns, morphology_ns += o.morphology_ns;
    align_resize_ns += o.align_resize_ns, finish_ns += o.finish_ns, extract_ns += o.extract_ns, svm_ns += o.svm_ns;
    frames += o.frames, masked_frames += o.masked_frames, predicted_frames += o.predicted_frames;
    return *this;
  }
};

inline int64_t steady_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// Adds the wall time of its scope to *slot; with a null slot it reads no clock.
class StageTimer {
 public:
  explicit StageTimer(int64_t* slot) : slot_(slot), start_(slot ? steady_now_ns() : 0) {}
  ~StageTimer() {
    if (slot_) *slot_ += steady_now_ns() - start_;
  }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

 private:
  int64_t* slot_;
  int64_t start_;
};

// &times->*field, or null without times: StageTimer timer(stage_slot(times, &StageTimes::face_ns));
inline int64_t* stage_slot(StageTimes* times, int64_t StageTimes::*field) { return times ? &(times->*field) : nullptr; }

}  // namespace sasl
