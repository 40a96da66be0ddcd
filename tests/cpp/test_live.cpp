// LiveSession's threads around a source that stalls: the answer of the frames so far stays at
// hand, and stop() returns though the source's read does not.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "sasl/error.hpp"
#include "sasl/live.hpp"
#include "test_paths.hpp"

namespace {

using namespace sasl;
using Clock = std::chrono::steady_clock;

// A real clip whose read blocks for `stall` before frame `at`, as a camera or stream that stops
// delivering does.
class StallingSource final : public FrameSource {
 public:
  StallingSource(const std::string& path, int at, double stall, std::atomic<bool>* stalling)
      : inner_(open_video(path)), at_(at), stall_(stall), stalling_(stalling) {}
  bool next(cv::Mat& bgr) override {
    if (index_++ == at_) {
      *stalling_ = true;
      std::this_thread::sleep_for(std::chrono::duration<double>(stall_));
      *stalling_ = false;
    }
    return inner_->next(bgr);
  }
  double fps() const override { return inner_->fps(); }
  int frame_count() const override { return inner_->frame_count(); }
  cv::Size size() const override { return inner_->size(); }

 private:
  std::unique_ptr<FrameSource> inner_;
  int index_ = 0, at_;
  double stall_;
  std::atomic<bool>* stalling_;
};

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

TEST(LiveSession, StallingSourceKeepsTheLatestAnswerAndStopsWithoutWaitingForIt) {
  const std::string clip = sasl_test::real_clip("asl_soup_320x240.mp4");
  if (clip.empty()) GTEST_SKIP() << sasl_test::real_missing("asl_soup_320x240.mp4");
  // Shared with the source, which may outlive this test's scope on its detached capture thread.
  static std::atomic<bool> stalling{false};
  LiveOptions options;
  options.realtime = false;
  LiveSession live(std::make_unique<StallingSource>(clip, 10, 4.0, &stalling), true, nullptr,
                   ExtractionParams::for_preset(Preset::Default), options);
  const auto start = Clock::now();
  while (!stalling && seconds_since(start) < 30) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_TRUE(stalling) << "the source never reached its stall";
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the frames before it are analysed
  const LiveStats during = live.stats();
  EXPECT_TRUE(during.running);
  EXPECT_EQ(during.captured, 10);
  EXPECT_EQ(during.analysed, 10);
  EXPECT_EQ(live.latest().frame, 9);  // the last frame before the stall, at hand during it
  const auto stop_at = Clock::now();
  live.stop();
  // The read is still blocked (4 s): stop lets the capture thread go after its grace time (2 s).
  EXPECT_LT(seconds_since(stop_at), 3.5);
  EXPECT_TRUE(stalling) << "stop waited for the stalled read";
  EXPECT_FALSE(live.running());
  EXPECT_EQ(live.stats().analysed, 10);
}

TEST(LiveSession, RefusesAModelOfOtherFeatureSizes) {
  WristModel model;
  model.extraction = ExtractionParams::for_preset(Preset::Default);
  model.extraction.feature_width = 20;
  const std::string clip = sasl_test::real_clip("asl_soup_320x240.mp4");
  if (clip.empty()) GTEST_SKIP() << sasl_test::real_missing("asl_soup_320x240.mp4");
  const ExtractionParams params = ExtractionParams::for_preset(Preset::Default);
  EXPECT_THROW({ LiveSession live(clip, &model, params); }, sasl::Error);
}

}  // namespace
