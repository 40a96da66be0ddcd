#include "sasl/analysis.hpp"

#include <algorithm>
#include <chrono>
#include <set>

#include "sasl/error.hpp"

namespace sasl {

int AnalysisResult::faces_found() const {
  int n = 0;
  for (const auto& f : frames) n += f.features.face_found;
  return n;
}

int AnalysisResult::processed() const {
  int n = 0;
  for (const auto& f : frames) n += f.features.processed;
  return n;
}

AnalysisResult analyse_video(const std::string& path, const ExtractionParams& params, const WristModel* model,
                             const AnalysisOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  AnalysisTiming* timing = options.timing;
  if (timing) *timing = AnalysisTiming{};
  StageTimes* times = timing ? &timing->stages : nullptr;
  const int64_t setup_start = timing ? steady_now_ns() : 0;
  int64_t preload_ns = 0;

  if (model && model->feature_size() != params.feature_width * params.feature_height)
    throw Error("model expects " + std::to_string(model->feature_size()) + " features but the extraction makes " +
                std::to_string(params.feature_width * params.feature_height));
  auto backend = make_backend(options.backend);
  std::unique_ptr<FrameSource> source;
  {
    StageTimer timer(options.preload ? stage_slot(times, &StageTimes::decode_ns) : nullptr);
    StageTimer preload(options.preload && timing ? &preload_ns : nullptr);
    source = open_video(path, options.preload);
  }
  auto extractor = backend->make_extractor(params);
  extractor->set_stage_times(times);
  const std::unique_ptr<Classifier> classifier = model ? backend->make_classifier(*model) : nullptr;

  AnalysisResult result;
  result.fps = source->fps();
  result.size = source->size();
  const int expected = source->frame_count();
  const bool dump_all = options.dump_frames.size() == 1 && options.dump_frames[0] == -1;
  const std::set<int> dump(options.dump_frames.begin(), options.dump_frames.end());
  int batch = std::max(1, extractor->batch_size());
  if (options.max_batch > 0) batch = std::min(batch, options.max_batch);
  if (timing) {
    timing->batch = batch;
    timing->classifier = classifier ? classifier->name() : "";
    timing->preload_seconds = preload_ns * 1e-9;
    timing->setup_seconds = (steady_now_ns() - setup_start - preload_ns) * 1e-9;
  }

  auto wants_stages = [&](int index) { return !options.dump_dir.empty() && (dump_all || dump.count(index)); };
  // Streaming: decoding is part of reading a frame (preloaded frames were decoded up front).
  auto read = [&](cv::Mat& frame) {
    StageTimer timer(options.preload ? nullptr : stage_slot(times, &StageTimes::decode_ns));
    return source->next(frame);
  };
  // Both wrists for the processed frames of a batch, in one classifier call.
  std::vector<float> rows;
  std::vector<size_t> which;
  auto classify = [&](std::vector<FramePrediction>& batch_out) {
    if (!classifier) return;
    StageTimer timer(stage_slot(times, &StageTimes::svm_ns));
    rows.clear();
    which.clear();
    for (size_t i = 0; i < batch_out.size(); ++i) {
      if (!batch_out[i].features.processed) continue;
      const std::vector<float> v = feature_vector(batch_out[i].features.features);
      rows.insert(rows.end(), v.begin(), v.end());
      which.push_back(i);
    }
    if (which.empty()) return;
    std::vector<WristPrediction> cells = classifier->predict(rows.data(), static_cast<int>(which.size()),
                                                             options.with_probabilities);
    if (cells.size() != which.size()) throw Error("the classifier returned a wrong number of predictions");
    for (size_t k = 0; k < which.size(); ++k) batch_out[which[k]].cells = std::move(cells[k]);
    if (times) times->predicted_frames += static_cast<int64_t>(which.size());
  };

  // Frame by frame (latency mode), or several frames in flight in the backend (throughput mode):
  // results come back in order and are the same either way.
  const int64_t loop_start = timing ? steady_now_ns() : 0;
  std::vector<cv::Mat> frames;
  std::vector<StageImages> stages;
  std::vector<StageImages*> wanted;
  std::vector<FramePrediction> out;
  for (int index = 0;;) {
    const int64_t batch_start = timing ? steady_now_ns() : 0;
    frames.clear();
    cv::Mat frame;
    while (static_cast<int>(frames.size()) < batch && read(frame)) frames.push_back(batch == 1 ? frame : frame.clone());
    if (frames.empty()) break;
    stages.assign(frames.size(), StageImages{});
    wanted.assign(frames.size(), nullptr);
    bool any = false;
    for (size_t i = 0; i < frames.size(); ++i)
      if (wants_stages(index + static_cast<int>(i))) wanted[i] = &stages[i], any = true;
    out.assign(frames.size(), FramePrediction{});
    if (batch == 1) {
      out[0].features = extractor->process(frames[0], wanted[0]);
    } else {
      std::vector<FrameFeatures> features = extractor->process_batch(frames, any ? wanted : std::vector<StageImages*>{});
      for (size_t i = 0; i < frames.size(); ++i) out[i].features = std::move(features[i]);
    }
    classify(out);
    if (timing) {
      const double each = (steady_now_ns() - batch_start) * 1e-9 / static_cast<double>(frames.size());
      timing->frame_seconds.insert(timing->frame_seconds.end(), frames.size(), each);
    }
    // Everything after prediction, per frame and in frame order.
    for (size_t i = 0; i < frames.size(); ++i, ++index) {
      if (wanted[i]) write_stage_images(options.dump_dir, index, *wanted[i]);
      if (!options.keep_features) out[i].features.features.release();
      result.frames.push_back(std::move(out[i]));
      if (options.progress && !options.progress(index + 1, expected)) throw Cancelled();
    }
  }
  if (timing) timing->loop_seconds = (steady_now_ns() - loop_start) * 1e-9;
  if (result.frames.empty()) throw Error("video '" + path + "' has no frames");
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace sasl
