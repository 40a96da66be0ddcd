#include "sasl/analysis.hpp"

#include <algorithm>
#include <chrono>
#include <future>
#include <memory>
#include <set>

#include "sasl/error.hpp"

namespace sasl {

namespace {

// Whether sampled frames have colour: the share of pixels (every 4th of every 4th row) whose
// channels differ by more than a little (compression leaves a few levels on grey content).
class ColourSample {
 public:
  void add(const cv::Mat& bgr) {
    if (bgr.type() != CV_8UC3) return;
    for (int y = 0; y < bgr.rows; y += 4) {
      const uint8_t* row = bgr.ptr<uint8_t>(y);
      for (int x = 0; x < bgr.cols; x += 4) {
        const uint8_t* p = row + 3 * x;
        const int hi = std::max({p[0], p[1], p[2]}), lo = std::min({p[0], p[1], p[2]});
        coloured_ += hi - lo > 8;
        ++sampled_;
      }
    }
  }
  // No colour to speak of: fewer than 1 in 1000 sampled pixels.
  bool grey() const { return sampled_ > 0 && coloured_ * 1000 < sampled_; }

 private:
  long long sampled_ = 0, coloured_ = 0;
};

// Frame differencing has no frame diff_span back for the first diff_span frames, so they are never
// processed, and a signer who starts nearly still leaves more frames under the motion gate: the
// avatar would have no pose before the first processed frame. A fresh extractor fed the first
// frames backwards differences each one against the frame span later (motion between the two marks
// the hands where they are in the current frame, as forwards); a frame before the first processed
// one that it processes replaces the forward pass's result. Every frame from the first processed
// one on is the forward pass's.
template <typename Classify>
int run_lead_in(const Backend& backend, const ExtractionParams& params, const std::vector<cv::Mat>& lead_frames,
                int first_processed, AnalysisResult& result, Classify& classify, bool keep_features, bool keep_probabilities) {
  const int span = params.diff_span;
  // The forward pass's first processed frame (the video's length if none).
  const int first = first_processed >= 0 ? first_processed : static_cast<int>(result.frames.size());
  const int n = std::min(static_cast<int>(lead_frames.size()), first + span);
  if (first == 0 || n <= span) return 0;
  auto reversed = backend.make_extractor(params);
  std::vector<FramePrediction> found;
  for (int t = n - 1; t >= 0; --t) {
    FrameFeatures f = reversed->process(lead_frames[static_cast<size_t>(t)]);
    if (t >= first || t + span >= n || !f.processed) continue;
    f.frame = t;
    FramePrediction p;
    p.features = std::move(f);
    found.push_back(std::move(p));
  }
  if (found.empty()) return 0;
  classify(found, false);
  for (FramePrediction& p : found) {
    if (!keep_features) p.features.features.release();
    if (!keep_probabilities) {
      std::vector<double>().swap(p.cells.right_prob);
      std::vector<double>().swap(p.cells.left_prob);
    }
    FramePrediction& slot = result.frames[static_cast<size_t>(p.features.frame)];
    // The detection of the forward pass stays (faces found counts the video's detections once).
    p.features.face_found = slot.features.face_found;
    p.features.face = slot.features.face;
    slot = std::move(p);
  }
  return static_cast<int>(found.size());
}

}  // namespace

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

int AnalysisResult::frames_with_held_face() const {
  int n = 0;
  for (const auto& f : frames) n += f.features.face_held();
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

  // Viterbi and posterior decode the whole video once it is classified, so every processed frame's
  // probabilities are kept until then (2.7 KB a frame) even where keep_probabilities is off.
  const bool decoder_needs_probabilities = classifier && (options.decoder.decoder == DecoderKind::Viterbi ||
                                                          options.decoder.decoder == DecoderKind::Posterior);
  const std::string decoder = decoder_name(options.decoder.decoder);
  if (decoder_needs_probabilities && !model->has_probabilities())
    throw Error("the " + decoder + " decoder needs the SVMs' per-cell probabilities, and this model was trained "
                "without them (train it without --no-probability, or use the smooth decoder)");
  if (decoder_needs_probabilities && !options.with_probabilities)
    throw Error("the " + decoder + " decoder needs the SVMs' probabilities (with_probabilities is off)");
  auto drop_probabilities = [](FramePrediction& f) {
    std::vector<double>().swap(f.cells.right_prob);
    std::vector<double>().swap(f.cells.left_prob);
  };
  auto wants_stages = [&](int index) { return !options.dump_dir.empty() && (dump_all || dump.count(index)); };
  // Streaming: decoding is part of reading a frame (preloaded frames were decoded up front).
  auto read = [&](cv::Mat& frame) {
    StageTimer timer(options.preload ? nullptr : stage_slot(times, &StageTimes::decode_ns));
    return source->next(frame);
  };
  // Both wrists for the processed frames of a batch, in one classifier call.
  std::vector<float> rows;
  std::vector<size_t> which;
  // timed: counted in the stage times (the lead-in pass is timed on its own).
  auto classify = [&](std::vector<FramePrediction>& batch_out, bool timed = true) {
    if (!classifier) return;
    StageTimer timer(timed ? stage_slot(times, &StageTimes::svm_ns) : nullptr);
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
    if (!model->signer.empty())
      for (size_t k = 0; k < which.size(); ++k)
        model->signer.apply(&rows[k * static_cast<size_t>(model->feature_size())], model->grid, cells[k]);
    for (size_t k = 0; k < which.size(); ++k) batch_out[which[k]].cells = std::move(cells[k]);
    if (times && timed) times->predicted_frames += static_cast<int64_t>(which.size());
  };

  // Frame by frame (latency mode), or several frames in flight in the backend (throughput mode):
  // results come back in order and are the same either way. In throughput mode on a backend that
  // allows it, a batch is classified on a thread of its own while the next batch is extracted; a
  // streamed video is decoded ahead on another thread (read_ahead) but with the plain pipeline, the
  // benchmark's baseline, which stays as it was.
  const bool beside = batch > 1 && classifier && backend->classify_beside_extraction();
  if (!options.preload && !params.plain) source = read_ahead(std::move(source), 2 * batch);  // plain: as it was
  const int64_t loop_start = timing ? steady_now_ns() : 0;
  int64_t last_done = loop_start;

  // A batch between extraction and output.
  struct Batch {
    std::vector<FramePrediction> out;
    std::vector<StageImages> stages;
    std::vector<StageImages*> wanted;
    std::future<void> classified;  // classification running beside the next extraction
    int first = 0;                 // index of the first frame
    int64_t start_ns = 0;          // when reading its first frame began
  };
  // Everything after prediction, per frame and in frame order. A frame's time: its batch's from
  // reading to classification (shared out over the batch); with classification beside extraction,
  // the time since the previous batch was done, shared out (so the times add up to end to end).
  int seen_processed = -1;  // the first processed frame handed out so far (finish() sets it)
  auto finish = [&](Batch& b) {
    if (b.classified.valid()) b.classified.get();
    if (timing) {
      const int64_t now = steady_now_ns();
      const double each = (now - (beside ? last_done : b.start_ns)) * 1e-9 / static_cast<double>(b.out.size());
      timing->frame_seconds.insert(timing->frame_seconds.end(), b.out.size(), each);
      last_done = now;
    }
    for (size_t i = 0; i < b.out.size(); ++i) {
      const int index = b.first + static_cast<int>(i);
      if (b.wanted[i]) write_stage_images(options.dump_dir, index, *b.wanted[i]);
      if (!options.keep_features) b.out[i].features.features.release();
      if (!options.keep_probabilities && !decoder_needs_probabilities) drop_probabilities(b.out[i]);
      if (seen_processed < 0 && b.out[i].features.processed) seen_processed = index;
      result.frames.push_back(std::move(b.out[i]));
      if (options.progress && !options.progress(index + 1, expected)) throw Cancelled();
    }
  };

  // Grey-scale footage (luma only, or colour formats holding grey): skin detection works from the
  // nose's hue, so it finds nothing and the cells mean nothing. Every 15th frame is sampled.
  ColourSample colour;

  // The lead-in pass needs the frames before the first processed one again, and span more: kept
  // until then, at most kLeadInFrames of them and kLeadInBytes in all.
  const bool lead_in = params.lead_in && params.motion == MotionMethod::FrameDiff;
  constexpr size_t kLeadInFrames = 120, kLeadInBytes = size_t(256) << 20;
  std::vector<cv::Mat> lead_frames;
  size_t lead_bytes = 0;
  bool lead_full = !lead_in;
  auto keep_for_lead_in = [&](const cv::Mat& frame) {
    if (lead_full) return;
    const size_t bytes = frame.total() * frame.elemSize();
    if ((seen_processed >= 0 && static_cast<int>(lead_frames.size()) >= seen_processed + params.diff_span) ||
        lead_frames.size() >= kLeadInFrames || lead_bytes + bytes > kLeadInBytes) {
      lead_full = true;
      return;
    }
    lead_frames.push_back(frame.clone());
    lead_bytes += bytes;
  };

  std::vector<cv::Mat> frames;
  std::unique_ptr<Batch> pending;  // extracted, being classified beside the next extraction
  for (int index = 0;;) {
    Batch b;
    b.first = index;
    b.start_ns = timing ? steady_now_ns() : 0;
    frames.clear();
    while (static_cast<int>(frames.size()) < batch) {
      cv::Mat frame;  // a new one per frame: a source may reuse the memory of the Mat it is given
      if (!read(frame)) break;
      frames.push_back(std::move(frame));
    }
    if (frames.empty()) break;
    for (size_t i = 0; i < frames.size(); ++i) {
      if ((index + static_cast<int>(i)) % 15 == 0) colour.add(frames[i]);
      keep_for_lead_in(frames[i]);
    }
    index += static_cast<int>(frames.size());
    b.stages.assign(frames.size(), StageImages{});
    b.wanted.assign(frames.size(), nullptr);
    bool any = false;
    for (size_t i = 0; i < frames.size(); ++i)
      if (wants_stages(b.first + static_cast<int>(i))) b.wanted[i] = &b.stages[i], any = true;
    b.out.assign(frames.size(), FramePrediction{});
    if (batch == 1) {
      b.out[0].features = extractor->process(frames[0], b.wanted[0]);
    } else {
      std::vector<FrameFeatures> features =
          extractor->process_batch(frames, any ? b.wanted : std::vector<StageImages*>{});
      for (size_t i = 0; i < frames.size(); ++i) b.out[i].features = std::move(features[i]);
    }
    if (pending) {
      finish(*pending);
      pending.reset();
    }
    if (!beside) {
      classify(b.out);
      finish(b);
      continue;
    }
    pending = std::make_unique<Batch>(std::move(b));
    Batch& p = *pending;
    p.classified = std::async(std::launch::async, [&classify, &p] { classify(p.out); });
  }
  if (pending) finish(*pending);
  if (timing) timing->loop_seconds = (steady_now_ns() - loop_start) * 1e-9;
  if (result.frames.empty()) throw Error("video '" + path + "' has no frames");
  if (lead_in) {
    const int64_t lead_start = timing ? steady_now_ns() : 0;
    const int replaced = run_lead_in(*backend, params, lead_frames, seen_processed, result, classify, options.keep_features,
                                     options.keep_probabilities || decoder_needs_probabilities);
    if (timing) {
      timing->lead_in_seconds = (steady_now_ns() - lead_start) * 1e-9;
      timing->lead_in_frames = replaced;
    }
  }
  if (classifier) {
    decode_result(result, model->grid, options.decoder);
    result.decoder = options.decoder.decoder;
    if (!options.keep_probabilities && decoder_needs_probabilities)
      for (FramePrediction& f : result.frames) drop_probabilities(f);
  }
  result.warnings = extractor->warnings();
  if (colour.grey())
    result.warnings.push_back("the video has no colour (grey-scale): skin detection works from the nose's hue, so it "
                              "finds no skin and the predicted cells mean nothing");
  if (classifier)
    for (std::string& w : classifier->warnings()) result.warnings.push_back(std::move(w));
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace sasl
