// Per-frame feature extraction results and the backend interface (CPU, CUDA) that
// produces them. Host code sees only these types; a backend hides how it computes them.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/model.hpp"
#include "sasl/params.hpp"
#include "sasl/timing.hpp"

namespace sasl {

struct FrameFeatures {
  int frame = 0;
  bool face_found = false;   // a face was detected in this frame
  cv::Rect face;             // detected face (empty when face_found is false)
  cv::Rect face_used;        // face the frame was processed with (detected, or the last one found)
  int motion_pixels = 0;     // pixels in the background-subtraction result
  bool processed = false;    // passed the motion gate and had a face to work with
  int cleaned_pixels = 0;    // pixels left after morphology (0 when not processed, stage images or not)
  cv::Mat features;          // feature_height x feature_width CV_8U (0..255); empty when not processed
  // No face detected, but the last one found was used (face_reuse_last).
  bool face_held() const { return !face_found && face_used.area() > 0; }
};

// Intermediate images, filled only when asked for (debug dumps, the Blender preview).
struct StageImages {
  cv::Mat face;         // input with the face box and nose patch drawn (BGR)
  cv::Mat skin;         // binary skin mask
  cv::Mat motion;       // binary motion mask (background subtraction)
  cv::Mat moving_skin;  // skin AND motion
  cv::Mat cleaned;      // after erode, open, dilate, and alignment
  cv::Mat features;     // feature_height x feature_width
};

// One per video: holds the state that carries across frames (previous frames, the GMM, the
// reference face for alignment). Frames must be fed in order.
class Extractor {
 public:
  virtual ~Extractor() = default;
  // Latency mode: one frame in, its features out.
  virtual FrameFeatures process(const cv::Mat& bgr, StageImages* stages = nullptr) = 0;
  // Throughput mode: the next frames of the video, in order; the same results as calling process()
  // on each in turn. stages is empty, or one entry per frame (null where no stage images are wanted).
  // A backend that gains from having several frames in flight (CUDA) overrides this.
  virtual std::vector<FrameFeatures> process_batch(const std::vector<cv::Mat>& frames,
                                                   const std::vector<StageImages*>& stages = {}) {
    std::vector<FrameFeatures> out;
    out.reserve(frames.size());
    for (size_t i = 0; i < frames.size(); ++i) out.push_back(process(frames[i], stages.empty() ? nullptr : stages[i]));
    return out;
  }
  // How many frames process_batch() likes at once; 1 = no gain over process().
  virtual int batch_size() const { return 1; }
  // From now on, add each stage's wall time to *times (null: stop timing). An extractor that cannot
  // time its stages leaves it untouched.
  virtual void set_stage_times(StageTimes* /*times*/) {}
  // What the extractor had to change to carry on (CUDA: fewer frames in flight after running out
  // of device memory), one line each, for the user; empty when nothing was.
  virtual std::vector<std::string> warnings() const { return {}; }
};

class Backend {
 public:
  virtual ~Backend() = default;
  virtual std::string name() const = 0;
  virtual std::unique_ptr<Extractor> make_extractor(const ExtractionParams& params) const = 0;
  // The wrist classifier this backend predicts with (model must outlive it). The default is the
  // batched SVM on the host (make_cpu_classifier); the CUDA backend evaluates both SVMs on the GPU.
  virtual std::unique_ptr<Classifier> make_classifier(const WristModel& model) const;
  // Whether analyse_video may classify one batch of frames on a thread of its own while the next
  // batch is extracted (both backends: the CPU one's classifier and extraction share the cores, the
  // CUDA one's GPU SVM has a stream of its own).
  virtual bool classify_beside_extraction() const { return false; }
};

struct DeviceInfo {
  int index;
  std::string name;
  size_t memory_bytes;
  int compute_major, compute_minor;
};

std::vector<std::string> available_backends();         // "cpu" always; "cuda" when built and a device works
std::vector<DeviceInfo> cuda_devices();                // empty without CUDA
// Whether the program has the CUDA backend: linked in and registered (sasl/cuda_backend.hpp,
// register_cuda_backend(); the CLI and the Python module do this in builds with CUDA).
bool cuda_built();
std::unique_ptr<Backend> make_backend(const std::string& name);  // throws sasl::Error

// The feature vector libsvm sees: the image row-major, scaled to [0,1].
std::vector<float> feature_vector(const cv::Mat& features8u);

}  // namespace sasl
