// Per-stage timing inside the pipeline (AnalysisOptions::timing, sasl/timing.hpp) and the benchmark
// (sasl/bench.hpp) on a real clip with the CPU backend: timing must not change any result, the
// figures must add up, and the report must carry the machine and every stage.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <numeric>
#include <string>

#include "sasl/analysis.hpp"
#include "sasl/bench.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "test_paths.hpp"

using namespace sasl;
namespace fs = std::filesystem;

namespace {

const std::string kModel = sasl_test::source_dir() + "/models/default.saslmodel";
const std::string kSmallClip = sasl_test::real_dir() + "/asl_soup_320x240.mp4";

// The clip when OpenCV can read it here (a GPU host may have no videoio).
bool readable(const std::string& path) {
  try {
    open_video(path);
    return true;
  } catch (const Error&) {
    return false;
  }
}

#define NEEDS_CLIP_AND_MODEL()                                                                       \
  if (sasl_test::real_clip("asl_soup_320x240.mp4").empty())                                         \
    GTEST_SKIP() << sasl_test::real_missing("asl_soup_320x240.mp4");                                \
  if (!readable(kSmallClip)) GTEST_SKIP() << kSmallClip << " not readable here";                    \
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found"

}  // namespace

TEST(Timing, LeavesResultsUnchangedAndAddsUp) {
  NEEDS_CLIP_AND_MODEL();
  const WristModel model = WristModel::load(kModel);
  // The plain per-frame path, and the optimised one (frames in parallel, classification beside).
  for (const bool plain_path : {true, false})
  for (const bool preload : {false, true}) {
    ExtractionParams params = model.extraction;
    params.plain = plain_path;
    AnalysisOptions plain;
    plain.preload = preload;
    plain.keep_features = true;
    const AnalysisResult a = analyse_video(kSmallClip, params, &model, plain);
    AnalysisTiming timing;
    AnalysisOptions timed = plain;
    timed.timing = &timing;
    const AnalysisResult b = analyse_video(kSmallClip, params, &model, timed);

    ASSERT_EQ(a.frames.size(), b.frames.size());
    for (size_t i = 0; i < a.frames.size(); ++i) {
      const FramePrediction &x = a.frames[i], &y = b.frames[i];
      EXPECT_EQ(x.features.face_used, y.features.face_used);
      EXPECT_EQ(x.features.processed, y.features.processed);
      EXPECT_EQ(x.features.cleaned_pixels, y.features.cleaned_pixels);
      if (x.features.processed) EXPECT_EQ(cv::norm(x.features.features, y.features.features, cv::NORM_INF), 0);
      EXPECT_EQ(x.cells.right_cell, y.cells.right_cell);
      EXPECT_EQ(x.cells.left_cell, y.cells.left_cell);
      EXPECT_EQ(x.cells.right_prob, y.cells.right_prob);
    }

    const StageTimes& t = timing.stages;
    const auto frames = static_cast<int64_t>(b.frames.size());
    EXPECT_EQ(t.frames, frames);
    // No stage images asked for: masks run on processed frames; the lead-in pass's are timed apart.
    EXPECT_EQ(t.masked_frames + timing.lead_in_frames, b.processed());
    EXPECT_EQ(t.predicted_frames + timing.lead_in_frames, b.processed());
    EXPECT_GE(timing.lead_in_seconds, 0);
    if (timing.lead_in_frames > 0) EXPECT_GT(timing.lead_in_seconds, 0);
    EXPECT_GT(b.processed(), 0);
    for (const int64_t ns : {t.decode_ns, t.colour_ns, t.face_ns, t.motion_ns, t.masks_ns, t.skin_ns, t.morphology_ns,
                             t.align_resize_ns, t.extract_ns, t.svm_ns})
      EXPECT_GT(ns, 0);
    EXPECT_LE(t.skin_ns + t.morphology_ns + t.align_resize_ns, t.masks_ns);
    // With frames in parallel the mask work's time is summed over the threads that did it.
    EXPECT_LE(t.colour_ns + t.face_ns + t.motion_ns + (plain_path ? t.masks_ns + t.finish_ns : 0), t.extract_ns);
    EXPECT_EQ(timing.batch, make_backend("cpu")->make_extractor(params)->batch_size());
    if (plain_path) EXPECT_EQ(timing.batch, 1);
    EXPECT_EQ(timing.classifier, "batched SVM (CPU)");
    ASSERT_EQ(timing.frame_seconds.size(), b.frames.size());
    const double per_frame = std::accumulate(timing.frame_seconds.begin(), timing.frame_seconds.end(), 0.0);
    EXPECT_GT(per_frame, 0);
    EXPECT_LE(per_frame, timing.loop_seconds);
    if (timing.batch == 1) EXPECT_LE((t.extract_ns + t.svm_ns) * 1e-9, timing.loop_seconds);
    else EXPECT_LE(std::max(t.extract_ns, t.svm_ns) * 1e-9, timing.loop_seconds);  // classified beside extraction
    EXPECT_GT(timing.setup_seconds, 0);
    if (preload) {
      EXPECT_GT(timing.preload_seconds, 0);
      EXPECT_NEAR(timing.preload_seconds, t.decode_ns * 1e-9, 1e-3);
    } else {
      EXPECT_EQ(timing.preload_seconds, 0);
      EXPECT_LE(t.decode_ns * 1e-9, timing.loop_seconds);  // streaming: decoding is inside end to end
    }
  }
}

TEST(Bench, ReportsEveryStageAndTheMachine) {
  NEEDS_CLIP_AND_MODEL();
  const WristModel model = WristModel::load(kModel);
  BenchOptions o;
  o.repeat = 2;
  o.preload = true;
  const BenchReport rep = run_bench({kSmallClip},
                                    {{"mod", ExtractionParams::for_preset(Preset::Mod)},
                                     {"default", ExtractionParams::for_preset(Preset::Default)}},
                                    &model, kModel, o);
  EXPECT_FALSE(rep.machine.cpu.empty());
  EXPECT_GT(rep.machine.cores, 0);
  EXPECT_TRUE(rep.machine.cuda_device.empty());
  ASSERT_EQ(rep.runs.size(), 2u);
  for (const BenchRun& r : rep.runs) {
    EXPECT_EQ(r.frames, 41);
    EXPECT_GT(r.mean_fps, 0);
    EXPECT_GT(r.min_instantaneous_fps, 0);
    EXPECT_LE(r.median_latency_ms, r.p99_latency_ms);
    EXPECT_LE(r.p99_latency_ms, r.max_latency_ms);
    EXPECT_NEAR(r.min_instantaneous_fps, 1e3 / r.max_latency_ms, 1e-6 * r.min_instantaneous_fps + 1e-9);
    EXPECT_EQ(r.run_mean_fps.size(), 2u);
    EXPECT_EQ(r.frame_ms.size(), static_cast<size_t>(r.frames));
    EXPECT_EQ(r.stages.frames, r.frames);
    for (const StageRate& s : stage_rates(r.stages, true))
      if (s.key == "decode" || s.key == "face" || s.key == "skin" || s.key == "motion" || s.key == "morphology" ||
          s.key == "align_resize" || s.key == "svm")
        EXPECT_GT(s.fps(), 0) << s.key;
    ASSERT_EQ(r.svm.size(), 5u);
    for (const SvmPathRate& s : r.svm) {
      EXPECT_EQ(s.frames, r.processed) << s.key;
      EXPECT_GT(s.fps(), 0) << s.key;
      if (!s.compared_with.empty()) EXPECT_EQ(s.equal, s.frames) << s.key;  // the CPU path is libsvm's
    }
    // The batched SVM's speed against libsvm's, printed (a figure, not a pass/fail condition).
    auto fps = [&r](const std::string& key) {
      for (const SvmPathRate& s : r.svm)
        if (s.key == key) return s.fps();
      return 0.0;
    };
    std::printf("[bench svm] %s, %d frames, both wrists per frame: cells only x%.2f libsvm's speed, with "
                "probabilities x%.2f\n",
                r.preset.c_str(), r.processed, fps("ours_cells") / fps("libsvm_predict"),
                fps("ours_probability") / fps("libsvm_probability"));
  }
  // The baseline: each preset again through the plain per-frame pipeline, with the same answers.
  ASSERT_EQ(rep.plain_runs.size(), 2u);
  for (size_t i = 0; i < rep.runs.size(); ++i) {
    EXPECT_EQ(rep.plain_runs[i].preset, rep.runs[i].preset + " plain");
    EXPECT_EQ(rep.plain_runs[i].batch, 1);
    EXPECT_GT(rep.plain_runs[i].mean_fps, 0);
    const PlainComparison& c = rep.runs[i].versus_plain;
    EXPECT_EQ(c.frames, 41);
    EXPECT_GE(c.cells_equal * 1000, c.frames * 999) << rep.runs[i].preset;
    EXPECT_LE(c.cells_equal, c.frames);
  }
  const std::string table = format_bench(rep);
  EXPECT_NE(table.find("Baseline: the plain per-frame OpenCV pipeline"), std::string::npos) << table;
  EXPECT_NE(table.find("speed-up"), std::string::npos) << table;
  EXPECT_NE(bench_json(rep).find("\"plain_runs\": [\n    {"), std::string::npos);
  EXPECT_NE(bench_json(rep).find("\"versus_plain\""), std::string::npos);
  for (const char* part : {"Table 5.3", "Table 6.6", rep.machine.cpu.c_str(), "face detection", "skin detection",
                           "background subtraction", "morphology", "align + resize", "SVM (both wrists)", "baseline: libsvm",
                           "default/mod"})
    EXPECT_NE(table.find(part), std::string::npos) << part << "\n" << table;
  const std::string json = bench_json(rep);
  for (const char* part : {"\"machine\"", "\"cpu\"", "\"cores\"", "\"min_instantaneous_fps\"", "\"p99_latency_ms\"",
                           "\"align_resize\"", "\"libsvm_predict\"", "\"mode\": \"preload\"", "\"all_videos\": [{"})
    EXPECT_NE(json.find(part), std::string::npos) << part;
}

// A set of videos as one: frames over summed times, latencies pooled (not a median of medians).
TEST(Bench, SummarisesEveryPresetOverAllVideos) {
  auto run = [](const char* preset, std::vector<double> ms, double seconds) {
    BenchRun r;
    r.preset = preset;
    r.frames = static_cast<int>(ms.size());
    r.frame_ms = std::move(ms);
    r.loop_seconds = seconds;
    return r;
  };
  const std::vector<BenchSummary> all = summarise({run("default", {1, 1, 1}, 0.003), run("mod", {5}, 0.005),
                                                   run("default", {9, 9, 2, 2, 2}, 0.024)});
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].preset, "default");
  EXPECT_EQ(all[0].videos, 2);
  EXPECT_EQ(all[0].frames, 8);
  EXPECT_DOUBLE_EQ(all[0].mean_fps, 8 / 0.027);
  EXPECT_DOUBLE_EQ(all[0].median_latency_ms, 2);  // 1 1 1 2 2 2 9 9 (the medians 1 and 2 would give 1.5)
  EXPECT_DOUBLE_EQ(all[0].p99_latency_ms, 9);
  EXPECT_EQ(all[1].preset, "mod");
  EXPECT_EQ(all[1].frames, 1);
  EXPECT_DOUBLE_EQ(all[1].median_latency_ms, 5);
}

TEST(Bench, RefusesBadInput) {
  BenchOptions o;
  EXPECT_THROW(run_bench({}, {{"default", ExtractionParams()}}, nullptr, "", o), Error);
  EXPECT_THROW(run_bench({"/nonexistent/clip.mp4"}, {{"default", ExtractionParams()}}, nullptr, "", o), Error);
  o.repeat = 0;
  EXPECT_THROW(run_bench({kSmallClip}, {{"default", ExtractionParams()}}, nullptr, "", o), Error);
}
