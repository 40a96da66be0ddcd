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
  if (model && model->feature_size() != params.feature_width * params.feature_height)
    throw Error("model expects " + std::to_string(model->feature_size()) + " features but the extraction makes " +
                std::to_string(params.feature_width * params.feature_height));
  auto backend = make_backend(options.backend);
  auto source = open_video(path, options.preload);
  auto extractor = backend->make_extractor(params);

  AnalysisResult result;
  result.fps = source->fps();
  result.size = source->size();
  const int expected = source->frame_count();
  const bool dump_all = options.dump_frames.size() == 1 && options.dump_frames[0] == -1;
  const std::set<int> dump(options.dump_frames.begin(), options.dump_frames.end());

  auto wants_stages = [&](int index) { return !options.dump_dir.empty() && (dump_all || dump.count(index)); };
  // Everything after extraction, per frame and in frame order.
  auto finish_frame = [&](int index, FrameFeatures&& features, const StageImages* stages) {
    if (stages) write_stage_images(options.dump_dir, index, *stages);
    FramePrediction fp;
    fp.features = std::move(features);
    if (model && fp.features.processed)
      fp.cells = model->predict(feature_vector(fp.features.features), options.with_probabilities);
    if (!options.keep_features) fp.features.features.release();
    result.frames.push_back(std::move(fp));
    if (options.progress && !options.progress(index + 1, expected)) throw Cancelled();
  };

  const int batch = std::max(1, extractor->batch_size());
  if (batch == 1) {
    cv::Mat frame;
    StageImages stages;
    for (int index = 0; source->next(frame); ++index) {
      const bool want_stages = wants_stages(index);
      finish_frame(index, extractor->process(frame, want_stages ? &stages : nullptr), want_stages ? &stages : nullptr);
    }
  } else {
    // Throughput mode: several frames in flight in the backend; results come back in order and
    // are the same as frame by frame.
    std::vector<cv::Mat> frames;
    std::vector<StageImages> stages;
    std::vector<StageImages*> wanted;
    for (int index = 0;;) {
      frames.clear();
      cv::Mat frame;
      while (static_cast<int>(frames.size()) < batch && source->next(frame)) frames.push_back(frame.clone());
      if (frames.empty()) break;
      stages.assign(frames.size(), StageImages{});
      wanted.assign(frames.size(), nullptr);
      bool any = false;
      for (size_t i = 0; i < frames.size(); ++i)
        if (wants_stages(index + static_cast<int>(i))) wanted[i] = &stages[i], any = true;
      std::vector<FrameFeatures> features = extractor->process_batch(frames, any ? wanted : std::vector<StageImages*>{});
      for (size_t i = 0; i < frames.size(); ++i, ++index) finish_frame(index, std::move(features[i]), wanted[i]);
    }
  }
  if (result.frames.empty()) throw Error("video '" + path + "' has no frames");
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace sasl
