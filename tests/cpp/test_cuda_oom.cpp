// Running out of device memory: the CUDA backend keeps fewer frames in flight and the GPU
// SVM takes fewer rows at once, says so in warnings(), and gives the same answers as with memory to
// spare. The device really is full: DeviceMemoryBallast takes all but a few megabytes of it.
// Skips without a CUDA device.
#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "sasl/params.hpp"
#include "test_paths.hpp"

#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"
#endif

using namespace sasl;

namespace {

#ifdef SASL_HAVE_CUDA
bool gpu_available() { return cuda_built() && !cuda_devices().empty(); }

// A face (the astronaut photograph) drifting over a noisy wall, 640x480: frames with faces, motion
// and skin, so that every stage runs.
std::vector<cv::Mat> drifting_face_frames(int count) {
  cv::Mat photo = cv::imread(SASL_ASTRONAUT_PNG);
  if (photo.empty() && !sasl_test::carried_dir().empty()) photo = cv::imread(sasl_test::carried_dir() + "/astronaut.png");
  std::vector<cv::Mat> frames;
  if (photo.empty()) return frames;
  cv::Mat face;
  cv::resize(photo(cv::Rect(150, 30, 200, 200)), face, {150, 150}, 0, 0, cv::INTER_AREA);
  std::mt19937 rng(7);
  for (int i = 0; i < count; ++i) {
    cv::Mat img(480, 640, CV_8UC3);
    cv::randu(img, cv::Scalar(110, 120, 130), cv::Scalar(170, 175, 185));
    face.copyTo(img(cv::Rect(240 + (i % 9) * 3, 40 + (i % 5) * 2, 150, 150)));
    cv::circle(img, {150 + 12 * (i % 20), 330}, 30, cv::Scalar(95, 130, 190), cv::FILLED);  // a moving hand
    frames.push_back(img);
  }
  return frames;
}

std::string cascade_param() { return sasl_test::default_cascade(); }

void expect_same_features(const std::vector<FrameFeatures>& a, const std::vector<FrameFeatures>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].face, b[i].face) << "frame " << i;
    EXPECT_EQ(a[i].processed, b[i].processed) << "frame " << i;
    EXPECT_EQ(a[i].motion_pixels, b[i].motion_pixels) << "frame " << i;
    EXPECT_EQ(a[i].cleaned_pixels, b[i].cleaned_pixels) << "frame " << i;
    ASSERT_EQ(a[i].features.empty(), b[i].features.empty()) << "frame " << i;
    if (!a[i].features.empty()) EXPECT_EQ(cv::norm(a[i].features, b[i].features, cv::NORM_INF), 0) << "frame " << i;
  }
}
#endif

}  // namespace

TEST(CudaOutOfMemory, ExtractorCarriesOnWithFewerFramesInFlight) {
#ifndef SASL_HAVE_CUDA
  GTEST_SKIP() << "a build without CUDA";
#else
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device: CUDA tests skipped";
  const std::vector<cv::Mat> frames = drifting_face_frames(48);
  if (frames.empty()) GTEST_SKIP() << "no astronaut.png";
  ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  p.cascade = cascade_param();
  CudaOptions o;
  o.slots = 16;
  const auto backend = make_cuda_backend(o);

  auto plenty = backend->make_extractor(p);
  ASSERT_EQ(plenty->batch_size(), 16);
  const std::vector<FrameFeatures> reference = plenty->process_batch(frames);
  EXPECT_TRUE(plenty->warnings().empty());
  int processed = 0;
  for (const auto& f : reference) processed += f.processed;
  ASSERT_GT(processed, 10) << "the clip must exercise the mask stages";
  plenty.reset();

  // The first frame alone sets up the video's state and one slot; then the device is filled to
  // within a few slots' worth (a 640x480 slot holds about 3 MB) and the other 47 frames go in.
  auto tight = backend->make_extractor(p);
  std::vector<FrameFeatures> got;
  got.push_back(tight->process(frames[0]));
  {
    cuda_kernels::DeviceMemoryBallast ballast(12u << 20);
    std::printf("[cuda-oom] ballast %.0f MB, %.1f MB left free\n", ballast.held_bytes() / 1048576.0,
                cuda_kernels::DeviceMemoryBallast::free_bytes() / 1048576.0);
    const std::vector<cv::Mat> rest(frames.begin() + 1, frames.end());
    const std::vector<FrameFeatures> more = tight->process_batch(rest);
    got.insert(got.end(), more.begin(), more.end());
  }
  const std::vector<std::string> warnings = tight->warnings();
  std::printf("[cuda-oom] frames in flight: 16 asked, %d after running out of memory\n", tight->batch_size());
  for (const auto& w : warnings) std::printf("[cuda-oom] warning: %s\n", w.c_str());
  EXPECT_LT(tight->batch_size(), 16);
  EXPECT_GE(tight->batch_size(), 1);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("ran out of memory"), std::string::npos);
  for (size_t i = 0; i < got.size(); ++i) got[i].frame = reference[i].frame;
  expect_same_features(reference, got);

  // The CPU backend gives the same boxes and processed flags (the reference of the CUDA suite).
  const std::vector<FrameFeatures> cpu = make_backend("cpu")->make_extractor(p)->process_batch(frames);
  for (size_t i = 0; i < cpu.size(); ++i) {
    EXPECT_EQ(cpu[i].face, got[i].face) << "frame " << i;
    EXPECT_EQ(cpu[i].processed, got[i].processed) << "frame " << i;
  }
#endif
}

TEST(CudaOutOfMemory, NotEvenOneFrameIsAClearError) {
#ifndef SASL_HAVE_CUDA
  GTEST_SKIP() << "a build without CUDA";
#else
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device: CUDA tests skipped";
  const std::vector<cv::Mat> frames = drifting_face_frames(4);
  if (frames.empty()) GTEST_SKIP() << "no astronaut.png";
  ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  p.cascade = cascade_param();
  const auto backend = make_cuda_backend({});
  auto extractor = backend->make_extractor(p);
  cuda_kernels::DeviceMemoryBallast ballast(1u << 20);
  try {
    extractor->process_batch(frames);
    FAIL() << "expected an error with the device full";
  } catch (const Error& e) {
    std::printf("[cuda-oom] device full: %s\n", e.what());
    EXPECT_NE(std::string(e.what()).find("out of device memory"), std::string::npos) << e.what();
  }
#endif
}

TEST(CudaOutOfMemory, GpuSvmTakesFewerRowsAndAnswersTheSame) {
#ifndef SASL_HAVE_CUDA
  GTEST_SKIP() << "a build without CUDA";
#else
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device: CUDA tests skipped";
  const WristModel model = WristModel::load(sasl_test::source_dir() + "/models/default.saslmodel");
  const int dim = model.feature_size(), rows = 3000;
  std::vector<float> x(static_cast<size_t>(rows) * dim);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (float& v : x) v = u(rng) < 0.8f ? 0.f : u(rng);  // mostly empty, like the cleaned masks
  const auto backend = make_cuda_backend({});

  const std::vector<WristPrediction> reference = backend->make_classifier(model)->predict(x.data(), rows, true);
  auto tight = backend->make_classifier(model);
  tight->predict(x.data(), 1, true);  // uploads both SVMs (about 100 MB) before the device is filled
  std::vector<WristPrediction> got;
  {
    cuda_kernels::DeviceMemoryBallast ballast(48u << 20);
    std::printf("[cuda-oom] SVM: ballast %.0f MB, %.1f MB left free\n", ballast.held_bytes() / 1048576.0,
                cuda_kernels::DeviceMemoryBallast::free_bytes() / 1048576.0);
    got = tight->predict(x.data(), rows, true);
  }
  const std::vector<std::string> warnings = tight->warnings();
  for (const auto& w : warnings) std::printf("[cuda-oom] warning: %s\n", w.c_str());
  ASSERT_FALSE(warnings.empty());
  ASSERT_EQ(got.size(), reference.size());
  for (int r = 0; r < rows; ++r) {
    ASSERT_EQ(got[r].right_cell, reference[r].right_cell) << "row " << r;
    ASSERT_EQ(got[r].left_cell, reference[r].left_cell) << "row " << r;
    ASSERT_EQ(got[r].right_prob, reference[r].right_prob) << "row " << r;
    ASSERT_EQ(got[r].left_prob, reference[r].left_prob) << "row " << r;
  }
#endif
}
