// The backends' wrist classifiers (Backend::make_classifier): the libsvm one is WristModel::predict,
// row for row, and the CPU backend's (the batched SVM) gives its cells (test_batched_svm.cpp has
// the detailed comparison with libsvm); the CUDA one (both SVMs on the GPU,
// cuda/cuda_classifier.hpp) must give the CPU's cells on the bundled default model over the
// features of real clips (extracted with the CPU backend), on at least 99.9% of frames. It prints
// one line per clip and preset and the share:
//
//   [cuda-classifier] CLIP PRESET: N frames, cells equal a/N (right b, left c), max |p diff| d
//
// Clips: real_*.y4m[.gz] in $SASL_CUDA_CLIPS (tools/gpu-host/make_data.sh, for a GPU host
// without videoio), else the real .mp4 clips (sasl_test::real_dir()) where OpenCV can read them. The CUDA tests skip without a device.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "sasl/video.hpp"
#include "clips.hpp"
#include "test_paths.hpp"

using namespace sasl;
namespace fs = std::filesystem;
using sasl_test::read_clip;
using sasl_test::real_clips;

namespace {

const std::string kModel = sasl_test::source_dir() + "/models/default.saslmodel";

bool gpu_available() { return cuda_built() && !cuda_devices().empty(); }

// The installed default cascade, else the copy in $SASL_CUDA_CLIPS (a GPU host without
// opencv-data; test_paths.hpp).
std::string cascade_file() { return sasl_test::default_cascade(); }

// The processed frames' feature vectors (rows of 1200 floats) of a clip, extracted on the CPU.
std::vector<float> cpu_features(const std::vector<cv::Mat>& frames, ExtractionParams p, int& n) {
  if (p.cascade.empty()) p.cascade = cascade_file();
  auto ex = make_backend("cpu")->make_extractor(p);
  std::vector<float> rows;
  n = 0;
  for (const cv::Mat& f : frames) {
    const FrameFeatures out = ex->process(f);
    if (!out.processed) continue;
    const std::vector<float> v = feature_vector(out.features);
    rows.insert(rows.end(), v.begin(), v.end());
    ++n;
  }
  return rows;
}

// Feature rows like the extractor's: a few bright blobs of k/255 values, and an empty row.
std::vector<float> synthetic_rows(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<float> rows(static_cast<size_t>(n) * 1200, 0.f);
  std::uniform_int_distribution<int> x(0, 35), y(0, 25), level(100, 255);
  for (int r = 1; r < n; ++r)
    for (int b = 0; b < 3; ++b) {
      const int cx = x(rng), cy = y(rng);
      for (int dy = 0; dy < 5; ++dy)
        for (int dx = 0; dx < 5; ++dx) rows[static_cast<size_t>(r) * 1200 + (cy + dy) * 40 + cx + dx] = level(rng) / 255.f;
    }
  return rows;
}

void expect_same(const WristPrediction& a, const WristPrediction& b, const std::string& what) {
  EXPECT_EQ(a.right_cell, b.right_cell) << what;
  EXPECT_EQ(a.left_cell, b.left_cell) << what;
  EXPECT_EQ(a.right_conf, b.right_conf) << what;
  EXPECT_EQ(a.left_conf, b.left_conf) << what;
  EXPECT_EQ(a.right_prob, b.right_prob) << what;
  EXPECT_EQ(a.left_prob, b.left_prob) << what;
}

}  // namespace

namespace {

// Twelve synthetic rows through the classifier, with and without probabilities, each compared by
// `same` with WristModel::predict (libsvm) on that row; then the empty and bad calls.
void check_against_wrist_model(Classifier& classifier, const WristModel& model,
                               const std::function<void(const WristPrediction&, const WristPrediction&, const std::string&)>& same) {
  const int n = 12;
  const std::vector<float> rows = synthetic_rows(n, 5);
  for (const bool probabilities : {true, false}) {
    const std::vector<WristPrediction> batch = classifier.predict(rows.data(), n, probabilities);
    ASSERT_EQ(batch.size(), static_cast<size_t>(n));
    for (int r = 0; r < n; ++r) {
      const std::vector<float> row(rows.begin() + r * 1200, rows.begin() + (r + 1) * 1200);
      same(batch[static_cast<size_t>(r)], model.predict(row, probabilities), "row " + std::to_string(r));
    }
  }
  EXPECT_TRUE(classifier.predict(nullptr, 0, true).empty());
  EXPECT_THROW(classifier.predict(nullptr, 2, true), Error);
}

}  // namespace

TEST(Classifier, LibsvmClassifierIsWristModelPredict) {
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  auto classifier = make_libsvm_classifier(model);
  EXPECT_EQ(classifier->name(), "libsvm (CPU)");
  check_against_wrist_model(*classifier, model, expect_same);
}

TEST(Classifier, CpuBackendClassifierGivesLibsvmsCells) {
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  auto classifier = make_backend("cpu")->make_classifier(model);
  EXPECT_EQ(classifier->name(), "batched SVM (CPU)");
  check_against_wrist_model(*classifier, model, [](const WristPrediction& a, const WristPrediction& b, const std::string& row) {
    EXPECT_EQ(a.right_cell, b.right_cell) << row;
    EXPECT_EQ(a.left_cell, b.left_cell) << row;
    EXPECT_NEAR(a.right_conf, b.right_conf, 1e-6) << row;
    EXPECT_NEAR(a.left_conf, b.left_conf, 1e-6) << row;
    ASSERT_EQ(a.right_prob.size(), b.right_prob.size());
    ASSERT_EQ(a.left_prob.size(), b.left_prob.size());
    for (size_t c = 0; c < a.right_prob.size(); ++c) EXPECT_NEAR(a.right_prob[c], b.right_prob[c], 1e-9);
    for (size_t c = 0; c < a.left_prob.size(); ++c) EXPECT_NEAR(a.left_prob[c], b.left_prob[c], 1e-9);
  });
}

TEST(Classifier, RefusesAModelWithoutSvms) {
  const WristModel empty;
  const std::vector<float> row(1200, 0.f);
  for (auto make : {&make_cpu_classifier, &make_libsvm_classifier}) {
    try {
      make(empty)->predict(row.data(), 1, true);
      ADD_FAILURE() << "a CPU classifier should refuse a model without SVMs";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("no trained SVMs"), std::string::npos) << e.what();
    }
  }
  if (gpu_available()) {
    try {
      make_backend("cuda")->make_classifier(empty)->predict(row.data(), 1, true);
      FAIL() << "the CUDA classifier should refuse a model without SVMs";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("no trained SVMs"), std::string::npos) << e.what();
    }
  }
}

TEST(CudaClassifier, CellsEqualTheCpuOnRealClipFeatures) {
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device (or a build without CUDA): CUDA tests skipped";
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  auto cpu = make_cpu_classifier(model);
  auto gpu = make_backend("cuda")->make_classifier(model);
  std::printf("[cuda-classifier] classifier: %s\n", gpu->name().c_str());
  long long frames = 0, equal = 0, equal_cells_only = 0;
  int clips = 0;
  for (const fs::path& clip : real_clips()) {
    std::vector<cv::Mat> video;
    try {
      video = read_clip(clip);
    } catch (const Error& e) {
      std::printf("[cuda-classifier] %s: not readable here (%s): skipped\n", clip.string().c_str(), e.what());
      continue;
    }
    if (video.empty()) continue;
    ++clips;
    for (const Preset preset : {Preset::Default, Preset::Mod, Preset::Orig}) {
      int n = 0;
      const std::vector<float> rows = cpu_features(video, ExtractionParams::for_preset(preset), n);
      if (n == 0) continue;
      const std::vector<WristPrediction> a = cpu->predict(rows.data(), n, true);
      const std::vector<WristPrediction> b = gpu->predict(rows.data(), n, true);
      const std::vector<WristPrediction> a_cells = cpu->predict(rows.data(), n, false);
      const std::vector<WristPrediction> b_cells = gpu->predict(rows.data(), n, false);
      ASSERT_EQ(b.size(), a.size());
      ASSERT_EQ(b_cells.size(), a_cells.size());
      int same = 0, right = 0, left = 0, same_cells = 0;
      double max_diff = 0;
      for (int r = 0; r < n; ++r) {
        const WristPrediction &x = a[static_cast<size_t>(r)], &y = b[static_cast<size_t>(r)];
        right += x.right_cell == y.right_cell;
        left += x.left_cell == y.left_cell;
        same += x.right_cell == y.right_cell && x.left_cell == y.left_cell;
        same_cells += a_cells[static_cast<size_t>(r)].right_cell == b_cells[static_cast<size_t>(r)].right_cell &&
                      a_cells[static_cast<size_t>(r)].left_cell == b_cells[static_cast<size_t>(r)].left_cell;
        ASSERT_EQ(x.right_prob.size(), y.right_prob.size());
        ASSERT_EQ(x.left_prob.size(), y.left_prob.size());
        for (size_t c = 0; c < x.right_prob.size(); ++c) max_diff = std::max(max_diff, std::abs(x.right_prob[c] - y.right_prob[c]));
        for (size_t c = 0; c < x.left_prob.size(); ++c) max_diff = std::max(max_diff, std::abs(x.left_prob[c] - y.left_prob[c]));
      }
      std::printf("[cuda-classifier] %s %s: %d frames, cells equal %d/%d (right %d, left %d), cells only %d/%d, "
                  "max |p diff| %.3g\n",
                  sasl_test::clip_key(clip).c_str(), preset_name(preset), n, same, n, right, left, same_cells, n, max_diff);
      EXPECT_LT(max_diff, 1e-6) << sasl_test::clip_key(clip) << " " << preset_name(preset);
      frames += n;
      equal += same;
      equal_cells_only += same_cells;
    }
  }
  if (clips == 0)
    GTEST_SKIP() << "no real clip readable: " << sasl_test::real_missing("the real clips")
                 << " (without videoio: .y4m copies in $SASL_CUDA_CLIPS, tools/gpu-host/make_data.sh)";
  ASSERT_GT(frames, 0);
  const double share = static_cast<double>(equal) / frames, share_cells = static_cast<double>(equal_cells_only) / frames;
  std::printf("[cuda-classifier] all: %lld frames, cells equal on %.2f%% (with probabilities), %.2f%% (cells only)\n",
              frames, 100 * share, 100 * share_cells);
  EXPECT_GE(share, 0.999);
  EXPECT_GE(share_cells, 0.999);
}

TEST(CudaClassifier, AnalyseVideoPredictsOnTheGpu) {
  // analyse_video with --backend cuda classifies through the GPU classifier, a batch at a time; on
  // frames whose features equal the CPU run's, the cells must too.
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device (or a build without CUDA): CUDA tests skipped";
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  std::unique_ptr<sasl_test::PlainClip> clip_file;  // the first real clip readable here
  for (const fs::path& clip : real_clips()) {
    try {
      auto plain = std::make_unique<sasl_test::PlainClip>(clip, "analyse");
      open_video(plain->path());
      clip_file = std::move(plain);
      break;
    } catch (const Error&) {
    }
  }
  if (!clip_file) GTEST_SKIP() << "no real clip readable";
  const std::string& video = clip_file->path();
  ExtractionParams p = model.extraction;
  if (p.cascade.empty()) p.cascade = cascade_file();
  AnalysisOptions o;
  o.keep_features = true;
  const AnalysisResult a = analyse_video(video, p, &model, o);
  o.backend = "cuda";
  AnalysisTiming timing;
  o.timing = &timing;
  const AnalysisResult b = analyse_video(video, p, &model, o);
  ASSERT_EQ(a.frames.size(), b.frames.size());
  EXPECT_NE(timing.classifier.find("GPU"), std::string::npos) << timing.classifier;
  int compared = 0, equal = 0;
  for (size_t i = 0; i < a.frames.size(); ++i) {
    const FrameFeatures &fa = a.frames[i].features, &fb = b.frames[i].features;
    if (!fa.processed || !fb.processed || cv::norm(fa.features, fb.features, cv::NORM_INF) != 0) continue;
    ++compared;
    equal += a.frames[i].cells.right_cell == b.frames[i].cells.right_cell &&
             a.frames[i].cells.left_cell == b.frames[i].cells.left_cell;
  }
  std::printf("[cuda-classifier] analyse_video cuda (batches of %d): %d/%d frames with equal features have equal cells\n",
              timing.batch, equal, compared);
  ASSERT_GT(compared, 0);
  EXPECT_GE(static_cast<double>(equal) / compared, 0.999);
  EXPECT_EQ(timing.stages.predicted_frames + timing.lead_in_frames, b.processed());  // the lead-in is timed apart
}
