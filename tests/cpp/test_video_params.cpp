#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include <opencv2/imgproc.hpp>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/params.hpp"
#include "sasl/video.hpp"
#include "test_paths.hpp"

using namespace sasl;

namespace {

std::string temp_path(const std::string& name) { return ::testing::TempDir() + "sasl_" + name; }

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

const std::string kRealClip = sasl_test::real_dir() + "/sgbfss_signer_640x480.mp4";

bool exists(const std::string& p) { return std::ifstream(p).good(); }

}  // namespace

TEST(Params, PresetsFollowTheThesis) {
  const auto mod = ExtractionParams::for_preset(Preset::Mod);
  EXPECT_EQ(mod.motion, MotionMethod::FrameDiff);
  EXPECT_EQ(mod.hue_bin_width, 8);
  EXPECT_EQ(mod.skin_threshold, 60);
  EXPECT_DOUBLE_EQ(mod.nose_patch, 10);
  EXPECT_DOUBLE_EQ(mod.min_motion_pixels, 7000);
  EXPECT_DOUBLE_EQ(mod.erode_size, 17);
  EXPECT_DOUBLE_EQ(mod.open_size, 21);
  EXPECT_DOUBLE_EQ(mod.dilate_size, 13);
  EXPECT_TRUE(mod.face_first_only);
  EXPECT_NEAR(mod.face_max_window, std::sqrt(1.0 / 8), 1e-6);
  EXPECT_FALSE(mod.skin_sv_gate);
  EXPECT_EQ(mod.feature_width * mod.feature_height, 1200);

  const auto orig = ExtractionParams::for_preset(Preset::Orig);
  EXPECT_EQ(orig.motion, MotionMethod::Mog2);
  EXPECT_EQ(orig.hue_bin_width, 16);
  EXPECT_FALSE(orig.face_first_only);
  EXPECT_DOUBLE_EQ(orig.face_max_window, 1.0);
  EXPECT_EQ(describe_differences(orig, mod).find("erode"), std::string::npos);  // same morphology

  const auto def = ExtractionParams::for_preset(Preset::Default);
  EXPECT_TRUE(def.skin_sv_gate);
  EXPECT_TRUE(def.scale_to_face);
  EXPECT_GT(def.motion_fill, 0);
}

TEST(Params, TextRoundTripAndErrors) {
  ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  set_param(p, "erode_size", "9");
  set_param(p, "motion", "mog2");
  set_param(p, "skin_sv_gate", "false");
  const ExtractionParams q = from_map(Preset::Mod, to_map(p));
  EXPECT_EQ(describe_differences(p, q), "");
  EXPECT_DOUBLE_EQ(q.erode_size, 9);
  EXPECT_EQ(q.motion, MotionMethod::Mog2);
  EXPECT_NE(error_of([&] { set_param(p, "no_such", "1"); }).find("unknown parameter"), std::string::npos);
  EXPECT_NE(error_of([&] { set_param(p, "skin_threshold", "300"); }).find("outside"), std::string::npos);
  EXPECT_NE(error_of([&] { set_param(p, "diff_span", "1.5"); }).find("integer"), std::string::npos);
  EXPECT_NE(error_of([&] { set_param(p, "skin_sv_gate", "maybe"); }).find("true/false"), std::string::npos);
  EXPECT_NE(error_of([] { parse_preset("fast"); }).find("unknown preset"), std::string::npos);
  for (const auto& info : param_table()) EXPECT_NO_THROW(get_param(p, info.name)) << info.name;
}

TEST(Video, Y4mRoundTripAndPreload) {
  const std::string path = temp_path("clip.y4m");
  std::vector<cv::Mat> frames;
  {
    Y4mWriter w(path, {64, 48}, 15);
    for (int i = 0; i < 5; ++i) {
      cv::Mat f(48, 64, CV_8UC3, cv::Scalar(20 * i, 100, 200 - 20 * i));
      cv::circle(f, {10 + 8 * i, 24}, 6, {255, 255, 255}, -1);
      frames.push_back(f);
      w.write(f);
    }
    w.close();
  }
  for (bool preload : {false, true}) {
    auto src = open_video(path, preload);
    EXPECT_EQ(src->size(), cv::Size(64, 48));
    EXPECT_NEAR(src->fps(), 15, 1e-6);
    EXPECT_EQ(src->frame_count(), 5);
    cv::Mat f;
    int n = 0;
    while (src->next(f)) {
      cv::Mat diff;
      cv::absdiff(f, frames[n], diff);
      double worst;
      cv::minMaxLoc(diff.reshape(1), nullptr, &worst);
      EXPECT_LE(worst, 3) << "frame " << n;  // YCrCb rounding only
      ++n;
    }
    EXPECT_EQ(n, 5);
  }
  std::remove(path.c_str());
}

TEST(Video, BadInputsGiveOneClearLine) {
  const std::string empty = temp_path("empty.mp4"), text = temp_path("text.mp4"), cut = temp_path("cut.y4m");
  std::ofstream(empty).close();
  std::ofstream(text) << "not a video\n";
  std::ofstream(cut) << "YUV4MPEG2 W64 H48 F15:1 C444\nFRAME\nabc";
  EXPECT_NE(error_of([] { open_video("/nonexistent/clip.mp4"); }).find("file not found"), std::string::npos);
  EXPECT_NE(error_of([&] { open_video(empty); }).find("empty"), std::string::npos);
  EXPECT_NE(error_of([&] { open_video(text); }).find("not a video"), std::string::npos);
  EXPECT_NE(error_of([&] { open_video(cut); }).find("truncated"), std::string::npos);
  EXPECT_NE(error_of([] { open_video(::testing::TempDir()); }).find("folder"), std::string::npos);
  for (const auto& p : {empty, text, cut}) std::remove(p.c_str());
}

TEST(Video, StreamingAndPreloadedGiveTheSameFeatures) {
  if (!exists(kRealClip)) GTEST_SKIP() << sasl_test::real_missing("sgbfss_signer_640x480.mp4");
  const auto p = ExtractionParams::for_preset(Preset::Default);
  AnalysisOptions streamed, preloaded;
  streamed.keep_features = preloaded.keep_features = true;
  preloaded.preload = true;
  const auto a = analyse_video(kRealClip, p, nullptr, streamed);
  const auto b = analyse_video(kRealClip, p, nullptr, preloaded);
  ASSERT_EQ(a.frames.size(), 133u);
  ASSERT_EQ(b.frames.size(), 133u);
  for (size_t i = 0; i < a.frames.size(); ++i) {
    EXPECT_EQ(a.frames[i].features.processed, b.frames[i].features.processed);
    if (a.frames[i].features.processed)
      EXPECT_EQ(cv::countNonZero(a.frames[i].features.features != b.frames[i].features.features), 0);
  }
}

TEST(FaceDetection, RealClipFaceInAtLeast95PercentOfFrames) {
  if (!exists(kRealClip)) GTEST_SKIP() << sasl_test::real_missing("sgbfss_signer_640x480.mp4");
  for (Preset preset : {Preset::Mod, Preset::Default}) {
    const auto r = analyse_video(kRealClip, ExtractionParams::for_preset(preset), nullptr, {});
    EXPECT_GE(r.faces_found(), 0.95 * r.frames.size()) << preset_name(preset);
  }
}

TEST(RealFootage, DefaultPresetLeavesMovingSkinWhereModDoesNot) {
  if (!exists(kRealClip)) GTEST_SKIP() << sasl_test::real_missing("sgbfss_signer_640x480.mp4");
  auto nonempty_share = [](const AnalysisResult& r) {
    int processed = 0, nonempty = 0;
    for (const auto& f : r.frames) {
      processed += f.features.processed;
      nonempty += f.features.processed && f.features.cleaned_pixels > 0;
    }
    return processed ? double(nonempty) / processed : 0.0;
  };
  const double def = nonempty_share(analyse_video(kRealClip, ExtractionParams::for_preset(Preset::Default), nullptr, {}));
  const double mod = nonempty_share(analyse_video(kRealClip, ExtractionParams::for_preset(Preset::Mod), nullptr, {}));
  EXPECT_GE(def, 0.90);
  EXPECT_LT(mod, 0.5);  // the thesis's literal defaults remove almost everything on this footage
}

TEST(LeadIn, FirstFramesDifferencedForwardTheRestUnchanged) {
  const std::string clip = sasl_test::source_dir() + "/examples/demo_signer.mp4";
  ASSERT_TRUE(exists(clip)) << clip;
  ExtractionParams on = ExtractionParams::for_preset(Preset::Default);
  on.diff_span = 3;
  ASSERT_TRUE(on.lead_in);
  ExtractionParams off = on;
  off.lead_in = false;
  AnalysisOptions keep;
  keep.keep_features = true;
  const auto a = analyse_video(clip, on, nullptr, keep);
  const auto b = analyse_video(clip, off, nullptr, keep);
  ASSERT_EQ(a.frames.size(), b.frames.size());
  ASSERT_GT(a.frames.size(), 10u);
  // The demo signer moves from the first frame: without the lead-in the first span frames have no
  // motion image at all, with it every one of them is processed.
  for (int t = 0; t < on.diff_span; ++t) {
    EXPECT_FALSE(b.frames[t].features.processed) << t;
    EXPECT_EQ(b.frames[t].features.motion_pixels, 0) << t;
    EXPECT_TRUE(a.frames[t].features.processed) << t;
    EXPECT_EQ(a.frames[t].features.frame, t);
    EXPECT_FALSE(a.frames[t].features.features.empty()) << t;
    EXPECT_GT(cv::countNonZero(a.frames[t].features.features), 0) << t;
    EXPECT_EQ(a.frames[t].features.face_found, b.frames[t].features.face_found) << t;
  }
  for (size_t i = on.diff_span; i < a.frames.size(); ++i) {
    ASSERT_EQ(a.frames[i].features.processed, b.frames[i].features.processed) << i;
    EXPECT_EQ(a.frames[i].features.motion_pixels, b.frames[i].features.motion_pixels) << i;
    if (a.frames[i].features.processed)
      EXPECT_EQ(cv::countNonZero(a.frames[i].features.features != b.frames[i].features.features), 0) << i;
  }
  // The thesis's presets stay as they were.
  EXPECT_FALSE(ExtractionParams::for_preset(Preset::Mod).lead_in);
  EXPECT_FALSE(ExtractionParams::for_preset(Preset::Orig).lead_in);
}
