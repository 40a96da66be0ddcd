// The CPU backend's optimised path (face tracking, fused per-pixel passes, frames in
// parallel) against the plain per-frame OpenCV path (ExtractionParams::plain), which stays the
// reference:
//
// - each fused pass against the separate OpenCV calls it replaces (every 8-bit colour for the skin
//   decision), the region cascade scan against OpenCV's own raw hits;
// - whole videos, every preset: faces, processed flags, counts and 40x30 features frame by frame,
//   the stage masks on some frames, and the predicted cells with the default model, which must be
//   the plain path's on at least 99.9% of frames. Each clip and preset prints one line:
//
//   [fast-vs-plain] CLIP PRESET: N frames, faces equal a/N, features equal b/N, cells equal c/N (P%)
//
// Clips: the real ones in sasl_test::real_dir() (skipped when absent) and one drawn by
// tools/make_procedural_clip.py (skipped when it cannot run here).
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "sasl/detail/cascade_scan.hpp"
#include "face_tracker.hpp"
#include "fused_pixels.hpp"
#include "task_pool.hpp"
#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "sasl/stages.hpp"
#include "sasl/video.hpp"
#include "clips.hpp"
#include "test_paths.hpp"

using namespace sasl;
namespace fs = std::filesystem;
namespace cc = sasl::detail::cascade;

namespace {

const std::string kModel = sasl_test::source_dir() + "/models/default.saslmodel";
const std::string kCascade = SASL_TEST_CASCADE;

using sasl_test::read_frames;

// The real clips OpenCV can read here, sorted.
std::vector<std::string> real_clips() {
  std::vector<std::string> out;
  const std::string dir = sasl_test::real_dir();
  std::error_code ec;
  if (dir.empty() || !fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() != ".mp4") continue;
    try {
      open_video(e.path().string());
      out.push_back(e.path().string());
    } catch (const Error&) {
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// A clip from tools/make_procedural_clip.py (made once per machine and kept in the temporary
// folder; the test processes run in parallel, so it is written under another name and renamed).
// Empty when the generator cannot run here.
std::string procedural_clip() {
  const fs::path dir = fs::temp_directory_path() / ("sasl_test_cpu_fast_" + std::to_string(getuid()));
  const fs::path clip = dir / "procedural_640x480_s7_48.mp4";
  std::error_code ec;
  if (fs::exists(clip, ec)) return clip.string();
  fs::create_directories(dir, ec);
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  const fs::path tmp = dir / ("tmp_" + std::to_string(getpid()) + ".mp4");
  const std::string cmd = python + " '" + sasl_test::source_dir() + "/tools/make_procedural_clip.py' --out '" +
                          tmp.string() + "' --frames 48 --seed 7 --background textured --quiet > /dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0 || !fs::exists(tmp, ec)) return "";
  fs::rename(tmp, clip, ec);
  return fs::exists(clip, ec) ? clip.string() : "";
}

std::string stem(const std::string& path) { return fs::path(path).stem().string(); }

long long mismatches(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() && b.empty()) return 0;
  if (a.size() != b.size() || a.type() != b.type()) return static_cast<long long>(std::max(a.total(), b.total()));
  cv::Mat d;
  cv::compare(a, b, d, cv::CMP_NE);
  return cv::countNonZero(d.reshape(1));
}

ExtractionParams plain_of(ExtractionParams p) {
  p.plain = true;
  return p;
}

// Per clip and preset: the optimised path's answers against the plain path's.
struct Tally {
  long long frames = 0, faces = 0, features = 0, cells = 0;
  void add(const AnalysisResult& plain, const AnalysisResult& fast) {
    ASSERT_EQ(plain.frames.size(), fast.frames.size());
    for (size_t i = 0; i < plain.frames.size(); ++i) {
      const FrameFeatures &a = plain.frames[i].features, &b = fast.frames[i].features;
      ++frames;
      const bool face = a.face_found == b.face_found && a.face == b.face && a.face_used == b.face_used;
      faces += face;
      const bool same = a.processed == b.processed && a.motion_pixels == b.motion_pixels &&
                        a.cleaned_pixels == b.cleaned_pixels && mismatches(a.features, b.features) == 0;
      features += same;
      // Where both worked with the same face the masks must be the same, bit for bit.
      if (a.face_used == b.face_used) EXPECT_TRUE(same) << "frame " << i;
      const WristPrediction &x = plain.frames[i].cells, &y = fast.frames[i].cells;
      cells += x.right_cell == y.right_cell && x.left_cell == y.left_cell;
    }
  }
  double cells_share() const { return frames ? 100.0 * cells / frames : 100.0; }
};

void print(const std::string& clip, const std::string& what, const Tally& t) {
  std::printf("[fast-vs-plain] %s %s: %lld frames, faces equal %lld/%lld, features equal %lld/%lld, cells equal "
              "%lld/%lld (%.2f%%)\n",
              clip.c_str(), what.c_str(), t.frames, t.faces, t.frames, t.features, t.frames, t.cells, t.frames,
              t.cells_share());
}

// One preset on a clip: the optimised path in throughput mode (frames in parallel) and, with
// frame_by_frame, in latency mode too, each against the plain path. Adds the throughput run to all.
void compare_preset(const std::string& clip, Preset preset, const WristModel* model, bool frame_by_frame, Tally& all) {
  const ExtractionParams p = ExtractionParams::for_preset(preset);
  AnalysisOptions o;
  o.preload = true;
  o.keep_features = true;
  const AnalysisResult plain = analyse_video(clip, plain_of(p), model, o);
  Tally t;
  t.add(plain, analyse_video(clip, p, model, o));
  print(stem(clip), preset_name(preset), t);
  all.frames += t.frames, all.faces += t.faces, all.features += t.features, all.cells += t.cells;
  if (frame_by_frame) {
    AnalysisOptions one = o;
    one.max_batch = 1;  // latency mode: one frame per call
    Tally l;
    l.add(plain, analyse_video(clip, p, model, one));
    print(stem(clip), std::string(preset_name(preset)) + ", frame by frame", l);
    EXPECT_EQ(l.features, t.features);
  }
}

// The real clips with one preset; at least 99.9% of their frames must get the plain path's cells.
void real_clips_preset(Preset preset) {
  const std::vector<std::string> clips = real_clips();
  if (clips.empty()) {
    const std::string dir = sasl_test::real_dir();
    GTEST_SKIP() << (dir.empty() ? sasl_test::real_missing("the real clips") : "no real clip readable in " + dir);
  }
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  Tally all;
  for (const std::string& clip : clips) compare_preset(clip, preset, &model, preset == Preset::Default, all);
  print("real clips", preset_name(preset), all);
  EXPECT_GE(all.cells_share(), 99.9);
}

cv::Mat astronaut() { return std::string(SASL_ASTRONAUT_PNG).empty() ? cv::Mat() : cv::imread(SASL_ASTRONAUT_PNG); }

// Grey test frames: real clip frames (a few per clip) and the astronaut photograph pasted into
// frames of two sizes over noise.
std::vector<cv::Mat> grey_frames() {
  std::vector<cv::Mat> out;
  for (const std::string& clip : real_clips()) {
    const std::vector<cv::Mat> f = read_frames(clip, 40);
    for (size_t i = 0; i < f.size(); i += 13) {
      cv::Mat g;
      cv::cvtColor(f[i], g, cv::COLOR_BGR2GRAY);
      out.push_back(g);
    }
  }
  const cv::Mat photo = astronaut();
  if (!photo.empty()) {
    std::mt19937 rng(3);
    for (const cv::Size size : {cv::Size(640, 480), cv::Size(352, 288)}) {
      cv::Mat bgr(size, CV_8UC3);
      cv::randu(bgr, 0, 256);
      cv::GaussianBlur(bgr, bgr, {0, 0}, 3);
      cv::Mat head;
      const int side = size.height * 2 / 3;
      cv::resize(photo(cv::Rect(100, 0, 300, 300)), head, {side, side}, 0, 0, cv::INTER_AREA);
      head.copyTo(bgr(cv::Rect(size.width / 3, size.height / 8, side, side)));
      cv::Mat g;
      cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
      out.push_back(g);
    }
  }
  return out;
}

std::vector<cv::Rect> sorted(std::vector<cv::Rect> v) {
  std::sort(v.begin(), v.end(), [](const cv::Rect& a, const cv::Rect& b) {
    return std::tie(a.x, a.y, a.width, a.height) < std::tie(b.x, b.y, b.width, b.height);
  });
  return v;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Fused passes

TEST(FusedPixels, DivisionsRoundToOpenCVsTables) {
  // color_hsv.simd.hpp: sdiv_table[i] = saturate_cast<int>((255 << 12) / (1. * i)),
  // hdiv_table180[i] = saturate_cast<int>((180 << 12) / (6. * i)), 0 at index 0.
  for (int i = 0; i < 256; ++i) {
    const int sdiv = i ? cv::saturate_cast<int>((255 << 12) / (1. * i)) : 0;
    const int hdiv = i ? cv::saturate_cast<int>((180 << 12) / (6. * i)) : 0;
    EXPECT_EQ(fused::saturation_divisor(i), sdiv) << i;
    EXPECT_EQ(fused::hue_divisor(i), hdiv) << i;
  }
}

TEST(FusedPixels, SkinOfEveryColourIsThePlainPathsSkin) {
  // Every 8-bit BGR colour once: a 4096 x 4096 image. The nose patches are places in it, so their
  // histograms differ; the motion mask has blobs and speckle.
  cv::Mat bgr(4096, 4096, CV_8UC3);
  for (int y = 0; y < 4096; ++y) {
    cv::Vec3b* row = bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < 4096; ++x) {
      const int c = y * 4096 + x;
      row[x] = cv::Vec3b(static_cast<uchar>(c & 255), static_cast<uchar>(c >> 8 & 255), static_cast<uchar>(c >> 16));
    }
  }
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  cv::Mat motion(bgr.size(), CV_8U);
  cv::randu(motion, 0, 256);
  cv::threshold(motion, motion, 200, 255, cv::THRESH_BINARY);
  cv::rectangle(motion, cv::Rect(100, 100, 2000, 300), 255, cv::FILLED);

  struct Case {
    Preset preset;
    cv::Rect nose;
    int hue_bin_width;  // 0: the preset's
  };
  const Case cases[] = {{Preset::Default, {2040, 1500, 36, 36}, 0},
                        {Preset::Mod, {600, 3000, 10, 10}, 0},
                        {Preset::Orig, {3000, 200, 10, 10}, 0},
                        {Preset::Default, {10, 4000, 30, 30}, 128}};
  for (const Case& k : cases) {
    ExtractionParams p = ExtractionParams::for_preset(k.preset);
    if (k.hue_bin_width) p.hue_bin_width = k.hue_bin_width;
    const cv::Mat skin = stages::skin_mask(hsv, k.nose, p);
    cv::Mat moving;
    cv::bitwise_and(skin, motion, moving);
    const fused::SkinRule rule = fused::skin_rule(bgr, k.nose, p);
    cv::Mat fast_skin, fast_moving;
    fused::skin_mask(bgr, rule, fast_skin);
    const cv::Rect box = fused::moving_skin(bgr, motion, rule, fast_moving);
    EXPECT_EQ(mismatches(skin, fast_skin), 0) << preset_name(k.preset) << " " << k.nose;
    EXPECT_EQ(mismatches(moving, fast_moving), 0) << preset_name(k.preset) << " " << k.nose;
    EXPECT_GT(cv::countNonZero(skin), 0);
    EXPECT_EQ(box, cv::boundingRect(moving));
  }
}

TEST(FusedPixels, DifferenceAndCountsArePlainPaths) {
  std::mt19937 rng(5);
  for (const cv::Size size : {cv::Size(640, 480), cv::Size(333, 77), cv::Size(1, 1)}) {
    cv::Mat a(size, CV_8U), b(size, CV_8U);
    cv::randu(a, 0, 256);
    cv::randu(b, 0, 256);
    for (const int threshold : {0, 20, 128, 254, 255}) {
      cv::Mat motion;
      const int n = fused::frame_difference_count(a, b, threshold, motion);
      const cv::Mat want = stages::frame_difference(a, b, threshold);
      EXPECT_EQ(mismatches(motion, want), 0) << size << " " << threshold;
      EXPECT_EQ(n, cv::countNonZero(want));
    }
    // A view into a wider image (rows not contiguous), and values other than 0 and 255.
    cv::Mat wide(size.height, size.width + 7, CV_8U);
    cv::randu(wide, 0, 3);
    cv::Mat view = wide(cv::Rect(3, 0, size.width, size.height)), want;
    cv::threshold(view, want, 0, 255, cv::THRESH_BINARY);
    const int expected = cv::countNonZero(want);
    EXPECT_EQ(fused::binarise_count(view), expected);
    EXPECT_EQ(mismatches(view, want), 0);
  }
}

TEST(FusedPixels, MorphologyWithinTheBoxIsThePlainPaths) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> coord(0, 639), radius(2, 40);
  const struct { int e, o, d; } sides[] = {{5, 7, 13}, {17, 21, 13}, {0, 5, 0}, {7, 0, 9}, {25, 31, 41}};
  for (int trial = 0; trial < 12; ++trial) {
    cv::Mat mask = cv::Mat::zeros(480, 640, CV_8U);
    const int blobs = trial % 4 == 0 ? 0 : 1 + trial % 5;
    for (int k = 0; k < blobs; ++k)
      cv::circle(mask, {coord(rng), coord(rng) * 480 / 640}, radius(rng), 255, cv::FILLED);
    if (trial % 3 == 1) cv::rectangle(mask, cv::Rect(0, 0, 30, 480), 255, cv::FILLED);  // on the border
    cv::Mat speckle(mask.size(), CV_8U);
    cv::randu(speckle, 0, 256);
    mask.setTo(255, speckle > 252);
    const cv::Rect box = blobs || trial % 3 == 1 ? cv::boundingRect(mask) : cv::Rect();
    for (const auto& s : sides) {
      const cv::Mat want = stages::clean_mask(box.area() ? mask : cv::Mat::zeros(mask.size(), CV_8U), s.e, s.o, s.d);
      const cv::Mat got =
          fused::clean_within(box.area() ? mask : cv::Mat::zeros(mask.size(), CV_8U), box, s.e, s.o, s.d);
      EXPECT_EQ(mismatches(want, got), 0) << "trial " << trial << " sides " << s.e << "/" << s.o << "/" << s.d;
    }
  }
}

TEST(FusedPixels, AlignAndResizeOnThePartIsThePlainPaths) {
  std::mt19937 rng(13);
  // 16x16 and 8x8 block means, a 16x12 block (640x360), 2x2 and a non-integer ratio (the plain calls).
  for (const cv::Size size : {cv::Size(640, 480), cv::Size(320, 240), cv::Size(640, 360), cv::Size(80, 60),
                              cv::Size(336, 252)}) {
    std::uniform_int_distribution<int> x(0, size.width - 1), y(0, size.height - 1), d(-size.width / 3, size.width / 3);
    for (int trial = 0; trial < 8; ++trial) {
      cv::Mat cleaned = cv::Mat::zeros(size, CV_8U);
      cv::Rect part(cv::Point(x(rng), y(rng)), cv::Point(x(rng), y(rng)));
      if (trial == 0) part = cv::Rect();  // nothing set
      cv::Mat noise(part.size(), CV_8U);
      if (part.area()) {
        cv::randu(noise, 0, 256);
        cleaned(part).setTo(255, noise > 120);
      }
      const cv::Point shift = trial == 1 ? cv::Point() : cv::Point(d(rng), d(rng) * size.height / size.width);
      const cv::Mat moved = stages::shift_image(cleaned, shift.x, shift.y);
      const cv::Mat want = stages::area_resize(moved, 40, 30);
      cv::Mat features, shifted;
      int count = -1;
      fused::align_and_resize(cleaned, part, shift, 40, 30, features, count, &shifted);
      EXPECT_EQ(mismatches(features, want), 0) << size << " part " << part << " shift " << shift;
      EXPECT_EQ(count, cv::countNonZero(moved)) << size << " part " << part << " shift " << shift;
      EXPECT_EQ(mismatches(shifted, moved), 0);
    }
  }
}

TEST(FusedPixels, GridResizeOnThePartIsThePlainPaths) {
  // grid_features: the grid's region around the face (mostly beyond the frame for a big face).
  std::mt19937 rng(19);
  std::uniform_int_distribution<int> x(0, 639), y(0, 479), side(20, 200);
  for (int trial = 0; trial < 30; ++trial) {
    cv::Mat cleaned = cv::Mat::zeros(480, 640, CV_8U);
    cv::Rect part = cv::Rect(cv::Point(x(rng), y(rng)), cv::Point(x(rng), y(rng)));
    cv::Mat noise(part.size(), CV_8U);
    if (part.area()) {
      cv::randu(noise, 0, 256);
      cleaned(part).setTo(255, noise > 100);
    }
    const int s = side(rng);
    const cv::Rect face(x(rng) - s / 2, y(rng) - s / 2, s, s);
    const cv::Mat want = stages::grid_area_resize(cleaned, face, 40, 30);
    const cv::Mat got = fused::area_resize_part(cleaned, part, stages::grid_region(face), 40, 30);
    EXPECT_EQ(mismatches(want, got), 0) << "face " << face << " part " << part;
  }
}

// ---------------------------------------------------------------------------------------------
// The region scan of the face cascade

TEST(CascadeScan, WholeFrameHitsAreOpenCVs) {
  const std::vector<cv::Mat> frames = grey_frames();
  if (frames.empty()) GTEST_SKIP() << "no real clips and no astronaut.png";
  cv::CascadeClassifier opencv(kCascade);
  ASSERT_FALSE(opencv.empty());
  const cc::Cascade cascade = cc::read_cascade(kCascade);
  cc::ScanBuffers buffers;
  int runs = 0;
  for (const cv::Mat& g : frames) {
    const int h = g.rows;
    // The presets' searches: a band of default/mod, and orig's all scales (small scales: ystep 2).
    const struct { double scale; cv::Size min, max; } settings[] = {
        {1.1, {h * 12 / 100, h * 12 / 100}, {h * 35 / 100, h * 35 / 100}},
        {1.1, {h / 3, h / 3}, {h, h}},
        {1.2, {24, 24}, {h / 4, h / 4}}};
    for (const auto& s : settings) {
      std::vector<cv::Rect> theirs, hits;
      opencv.detectMultiScale(g, theirs, s.scale, 0, 0, s.min, s.max);  // 0 neighbours: the raw hits, clipped
      cc::scan_layers(cascade, g, cc::plan_layers(g.size(), cascade, s.scale, s.min, s.max), cv::Rect({0, 0}, g.size()),
                      buffers, hits);
      EXPECT_EQ(sorted(theirs), sorted(cc::group_hits(hits, 0, g.size()))) << g.size() << " scale " << s.scale;
      ++runs;
    }
  }
  std::printf("[cascade scan] whole-frame raw hits compared with OpenCV's on %d frame/setting runs\n", runs);
}

TEST(CascadeScan, RegionHitsAreTheWholeFramesHitsInTheRegion) {
  const std::vector<cv::Mat> frames = grey_frames();
  if (frames.empty()) GTEST_SKIP() << "no real clips and no astronaut.png";
  const cc::Cascade cascade = cc::read_cascade(kCascade);
  cc::ScanBuffers buffers;
  std::mt19937 rng(17);
  long long checked = 0;
  size_t frames_with_hits = 0;
  for (const cv::Mat& g : frames) {
    const auto layers = cc::plan_layers(g.size(), cascade, 1.1, {g.rows / 8, g.rows / 8}, {g.rows, g.rows});
    std::vector<cv::Rect> whole;
    cc::scan_layers(cascade, g, layers, cv::Rect({0, 0}, g.size()), buffers, whole);
    // A frame without a face as large as an eighth of its height (a signer standing far off, an end
    // card) has nothing to compare; the checked count below makes sure most frames do.
    if (whole.empty()) continue;
    ++frames_with_hits;
    cv::Rect all = whole.front();
    for (const cv::Rect& h : whole) all |= h;
    std::vector<cv::Rect> regions = {all};  // around everything found
    std::uniform_int_distribution<int> x(0, g.cols - 1), y(0, g.rows - 1);
    for (int k = 0; k < 6; ++k) {
      const cv::Point a(x(rng), y(rng)), b(x(rng), y(rng));
      regions.emplace_back(cv::Rect(a, b));
    }
    for (const cv::Rect& r : regions) {
      std::vector<cv::Rect> near;
      cc::scan_layers(cascade, g, layers, r, buffers, near);
      // Every region hit is a whole-frame hit, in the same order; every whole-frame hit well inside
      // the region is a region hit (at the region's edge the window grid decides).
      size_t j = 0;
      for (const cv::Rect& h : near) {
        while (j < whole.size() && whole[j] != h) ++j;
        EXPECT_LT(j, whole.size()) << "region " << r << ": hit " << h << " is not one of the whole frame's";
        ++j;
      }
      const cv::Rect inner(r.x + 12, r.y + 12, r.width - 24, r.height - 24);
      for (const cv::Rect& h : whole)
        if ((h & inner) == h && inner.area() > 0) {
          EXPECT_NE(std::find(near.begin(), near.end(), h), near.end()) << "region " << r << " misses " << h;
          ++checked;
        }
    }
  }
  EXPECT_GT(checked, 0);
  EXPECT_GE(frames_with_hits * 4, frames.size() * 3) << frames_with_hits << " of " << frames.size() << " frames have hits";
}

TEST(CascadeScan, LayerPartsJoinedAreTheLayersHits) {
  const std::vector<cv::Mat> frames = grey_frames();
  if (frames.empty()) GTEST_SKIP() << "no real clips and no astronaut.png";
  const cc::Cascade cascade = cc::read_cascade(kCascade);
  cc::ScanBuffers buffers, part_buffers;
  long long hits = 0;
  for (const cv::Mat& g : frames) {
    const auto layers = cc::plan_layers(g.size(), cascade, 1.1, {g.rows / 8, g.rows / 8}, {g.rows, g.rows});
    const cv::Rect regions[] = {cv::Rect({0, 0}, g.size()), cv::Rect(g.cols / 5, g.rows / 7, g.cols / 2, g.rows / 2)};
    for (const cv::Rect& r : regions)
      for (const cc::Layer& l : layers) {
        std::vector<cv::Rect> whole;
        cc::scan_layers(cascade, g, {l}, r, buffers, whole);
        if (!whole.empty()) EXPECT_TRUE(cc::layer_touches(cascade, g.size(), l, r));
        cv::Mat resized(l.h, l.w, CV_8U);
        cc::resize_layer(g, l, resized);
        for (int parts : {1, 2, 3, 7}) {
          std::vector<cv::Rect> joined;
          for (int part = 0; part < parts; ++part)
            cc::scan_layer_part(cascade, g.size(), resized, l, r, part, parts, part_buffers, joined);
          EXPECT_EQ(joined, whole) << "layer " << l.win_w << " region " << r << " in " << parts << " parts";
        }
        hits += static_cast<long long>(whole.size());
      }
  }
  EXPECT_GT(hits, 0);
  std::vector<cv::Rect> unused;
  const cc::Layer first = cc::plan_layers(frames[0].size(), cascade, 1.1, {60, 60}, {}).front();
  EXPECT_THROW(cc::scan_layer_part(cascade, frames[0].size(), cv::Mat(3, 3, CV_8U), first, cv::Rect({0, 0}, frames[0].size()),
                                   0, 1, buffers, unused),
               Error);  // a resized layer that is not the planned one
}

TEST(FaceTracker, SearchesNearTheFaceAndTheWholeFrameWhenItIsGone) {
  const cv::Mat photo = astronaut();
  if (photo.empty()) GTEST_SKIP() << "astronaut.png not found";
  // The face stays, then jumps across the frame (the local search loses it), then is gone.
  const cv::Size size(640, 480);
  cv::Mat head;
  cv::resize(photo(cv::Rect(140, 20, 180, 180)), head, {200, 200}, 0, 0, cv::INTER_AREA);  // the face, 108 px
  std::vector<cv::Mat> greys;
  for (int f = 0; f < 40; ++f) {
    cv::Mat bgr(size, CV_8UC3, cv::Scalar(90, 110, 120));
    if (f < 30) head.copyTo(bgr(cv::Rect(f < 20 ? 60 + f : 400, 100 + (f % 3), 200, 200)));
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    greys.push_back(g);
  }
  ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  p.face_track_every = 12;
  auto tracked = pipeline::make_host_face_detector(p);
  auto whole = pipeline::make_host_face_detector(plain_of(p));
  auto pooled = pipeline::make_host_face_detector(p, 3);  // the CUDA backend's: searches on a pool of its own
  auto* tracker = dynamic_cast<pipeline::FaceTracker*>(tracked.get());
  ASSERT_NE(tracker, nullptr);
  EXPECT_EQ(dynamic_cast<pipeline::FaceTracker*>(whole.get()), nullptr);  // plain: whole-frame searches only
  int equal = 0, found = 0;
  for (const cv::Mat& g : greys) {
    pipeline::GreyFrame gf;
    gf.host = g;
    gf.size = g.size();
    cv::Rect a, b, c;
    const bool fa = whole->detect(gf, a), fb = tracked->detect(gf, b), fc = pooled->detect(gf, c);
    const bool same = fa == fb && (!fa || a == b) && fc == fb && c == b;
    equal += same;
    found += fa;
    if (!same) ADD_FAILURE() << "frame " << &g - &greys[0] << ": whole " << fa << " " << a << ", tracked " << fb << " " << b;
  }
  EXPECT_EQ(equal, 40);
  EXPECT_GE(found, 28);
  // Frame 0: whole (no face yet); 1..11 near; 12 whole; 13..19 near; 20: near, misses, whole;
  // 21..29 near; 30: near, misses, whole (nothing); 31..39 whole (no previous face).
  EXPECT_GE(tracker->local_searches(), 25);
  EXPECT_GE(tracker->local_misses(), 2);
  EXPECT_GE(tracker->whole_searches(), 12);
  EXPECT_EQ(tracker->local_searches() - tracker->local_misses() + tracker->whole_searches(), 40);
}

// Narrow searches (a small margin, a small size range) put the face at the search region's edge
// and its group's windows across the band's size limits: the tracker's near faces are still the
// whole-frame search's, since both group only the windows inside the region and the tracker scans
// every scale of a band that reaches the sizes. The face moves 3 px a frame and grows.
TEST(FaceTracker, NarrowSearchesFindTheWholeFrameSearchesFaces) {
  const cv::Mat photo = astronaut();
  if (photo.empty()) GTEST_SKIP() << "astronaut.png not found";
  const cv::Size size(640, 480);
  std::vector<cv::Mat> greys;
  std::mt19937 rng(5);
  for (int f = 0; f < 36; ++f) {
    cv::Mat bgr(size, CV_8UC3);
    cv::randu(bgr, 60, 160);
    cv::GaussianBlur(bgr, bgr, {0, 0}, 2);
    const int side = 150 + 2 * f;
    cv::Mat head;
    cv::resize(photo(cv::Rect(140, 20, 180, 180)), head, {side, side}, 0, 0, cv::INTER_AREA);
    head.copyTo(bgr(cv::Rect(80 + 3 * f, 60 + 2 * f, side, side)));
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    greys.push_back(g);
  }
  for (const double margin : {0.08, 0.15, 0.25})
    for (const double ratio : {1.1, 1.2, 1.4}) {
      ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
      p.face_track_margin = margin;
      p.face_track_size = ratio;
      auto tracked = pipeline::make_host_face_detector(p);
      auto whole = pipeline::make_host_face_detector(plain_of(p));
      auto* tracker = dynamic_cast<pipeline::FaceTracker*>(tracked.get());
      ASSERT_NE(tracker, nullptr);
      int found = 0;
      for (size_t f = 0; f < greys.size(); ++f) {
        pipeline::GreyFrame gf;
        gf.host = greys[f];
        gf.size = gf.host.size();
        cv::Rect a, b;
        const bool fa = whole->detect(gf, a), fb = tracked->detect(gf, b);
        found += fa;
        EXPECT_TRUE(fa == fb && (!fa || a == b))
            << "margin " << margin << " size " << ratio << " frame " << f << ": whole " << fa << " " << a << ", tracked "
            << fb << " " << b;
      }
      EXPECT_GE(found, 30) << "margin " << margin << " size " << ratio;
      EXPECT_GT(tracker->local_searches() - tracker->local_misses(), 0) << "margin " << margin << " size " << ratio;
    }
}

// A bigger face far from the one followed (a false detection, as on the corpus's shirts and hands):
// every detector keeps the followed face until a free choice (face_track_every), then takes the
// bigger one; with face_track off the plain search takes the bigger one at once.
TEST(FaceContinuity, EveryDetectorPrefersTheFaceNearThePreviousOne) {
  const cv::Mat photo = astronaut();
  if (photo.empty()) GTEST_SKIP() << "astronaut.png not found";
  cv::Mat small, big;
  cv::resize(photo(cv::Rect(140, 20, 180, 180)), small, {200, 200}, 0, 0, cv::INTER_AREA);  // a 108 px face
  cv::resize(photo(cv::Rect(140, 20, 180, 180)), big, {280, 280}, 0, 0, cv::INTER_AREA);    // a 151 px face
  auto frame = [&](int f) {
    cv::Mat bgr(480, 640, CV_8UC3, cv::Scalar(90, 110, 120));
    small.copyTo(bgr(cv::Rect(30 + f % 2, 140, 200, 200)));
    const bool with_big = (f >= 5 && f <= 7) || f >= 11;
    if (with_big) big.copyTo(bgr(cv::Rect(350, 100, 280, 280)));
    cv::Mat g;
    cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
    return g;
  };
  ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  p.face_track_every = 12;
  ExtractionParams off = plain_of(p);
  off.face_track = false;
  auto tracked = pipeline::make_host_face_detector(p);
  auto whole = pipeline::make_host_face_detector(plain_of(p));
  auto pooled = pipeline::make_host_face_detector(p, 3);
  auto biggest = pipeline::make_host_face_detector(off);
  for (int f = 0; f < 15; ++f) {
    pipeline::GreyFrame gf;
    gf.host = frame(f);
    gf.size = gf.host.size();
    cv::Rect a, b, c, d;
    ASSERT_TRUE(whole->detect(gf, a)) << "frame " << f;
    ASSERT_TRUE(tracked->detect(gf, b)) << "frame " << f;
    ASSERT_TRUE(pooled->detect(gf, c)) << "frame " << f;
    ASSERT_TRUE(biggest->detect(gf, d)) << "frame " << f;
    EXPECT_EQ(a, b) << "frame " << f;
    EXPECT_EQ(c, b) << "frame " << f;
    const bool big_taken = f >= 12;  // frame 12: the first free choice with the big face there
    EXPECT_EQ(b.x > 320, big_taken) << "frame " << f << ": " << b;
    EXPECT_EQ(d.x > 320, (f >= 5 && f <= 7) || f >= 11) << "frame " << f << ": " << d;
    EXPECT_GT(b.width, 90);
  }
}

// ---------------------------------------------------------------------------------------------
// The pool

TEST(TaskPool, RunsEveryTaskAndRethrowsTheFirstError) {
  for (const int threads : {1, 2, 4}) {
    TaskPool pool(threads);
    EXPECT_EQ(pool.threads(), threads);
    std::atomic<int> sum{0};
    for (int i = 1; i <= 100; ++i) pool.submit([&sum, i] { sum += i; });
    pool.wait();
    EXPECT_EQ(sum.load(), 5050);
    for (int i = 0; i < 10; ++i)
      pool.submit([&sum, i] {
        if (i == 3) throw std::runtime_error("task 3");
        ++sum;
      });
    EXPECT_THROW(pool.wait(), std::runtime_error);
    EXPECT_EQ(sum.load(), 5059);  // the others still ran
    pool.wait();                  // and the error is reported once
  }
}

// ---------------------------------------------------------------------------------------------
// Whole videos

TEST(CpuFast, RealClipsDefaultPresetGiveThePlainPathsAnswers) { real_clips_preset(Preset::Default); }
TEST(CpuFast, RealClipsModPresetGiveThePlainPathsAnswers) { real_clips_preset(Preset::Mod); }
TEST(CpuFast, RealClipsOrigPresetGiveThePlainPathsAnswers) { real_clips_preset(Preset::Orig); }

TEST(CpuFast, GeneratedClipEveryPresetGivesThePlainPathsAnswers) {
  const std::string clip = procedural_clip();
  if (clip.empty()) GTEST_SKIP() << "tools/make_procedural_clip.py could not make a clip here";
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " not found";
  const WristModel model = WristModel::load(kModel);
  Tally all;
  for (const Preset preset : {Preset::Default, Preset::Mod, Preset::Orig})
    compare_preset(clip, preset, &model, preset == Preset::Default, all);
  EXPECT_GE(all.cells_share(), 99.9);
  EXPECT_GE(all.faces, all.frames * 99 / 100);  // one face, always in view: the tracker finds the same one
}

// Stage images (every mask) and results do not depend on how many threads work or how many frames
// go into a call.
TEST(CpuFast, ThreadsBatchesAndStageImagesAgree) {
  std::string clip = procedural_clip();
  const std::vector<std::string> real = real_clips();
  if (!real.empty()) clip = real.front();
  if (clip.empty()) GTEST_SKIP() << "no clip";
  const std::vector<cv::Mat> frames = read_frames(clip, 36);
  const auto backend = make_backend("cpu");
  for (const Preset preset : {Preset::Default, Preset::Orig}) {
    const ExtractionParams p = ExtractionParams::for_preset(preset);
    auto plain = backend->make_extractor(plain_of(p));
    std::vector<StageImages> want(frames.size());
    std::vector<FrameFeatures> want_out;
    for (size_t i = 0; i < frames.size(); ++i) want_out.push_back(plain->process(frames[i], &want[i]));
    for (const int threads : {1, 2, 3}) {
      ExtractionParams q = p;
      q.threads = threads;
      auto fast = backend->make_extractor(q);
      EXPECT_EQ(fast->batch_size() > 1, threads > 1);
      std::vector<StageImages> got(frames.size());
      std::vector<FrameFeatures> got_out;
      for (size_t start = 0; start < frames.size(); start += 7) {  // batches of 7 (and a shorter last one)
        const size_t end = std::min(frames.size(), start + 7);
        const std::vector<cv::Mat> chunk(frames.begin() + static_cast<long>(start), frames.begin() + static_cast<long>(end));
        std::vector<StageImages*> st;
        for (size_t i = start; i < end; ++i) st.push_back(&got[i]);
        for (FrameFeatures& f : fast->process_batch(chunk, st)) got_out.push_back(std::move(f));
      }
      ASSERT_EQ(got_out.size(), want_out.size());
      for (size_t i = 0; i < frames.size(); ++i) {
        const std::string where = std::string(preset_name(preset)) + " threads " + std::to_string(threads) +
                                  " frame " + std::to_string(i);
        EXPECT_EQ(got_out[i].frame, want_out[i].frame) << where;
        EXPECT_EQ(got_out[i].face_used, want_out[i].face_used) << where;
        EXPECT_EQ(got_out[i].processed, want_out[i].processed) << where;
        EXPECT_EQ(got_out[i].motion_pixels, want_out[i].motion_pixels) << where;
        EXPECT_EQ(got_out[i].cleaned_pixels, want_out[i].cleaned_pixels) << where;
        EXPECT_EQ(mismatches(got_out[i].features, want_out[i].features), 0) << where;
        const cv::Mat* a[] = {&want[i].face, &want[i].skin, &want[i].motion, &want[i].moving_skin, &want[i].cleaned,
                              &want[i].features};
        const cv::Mat* b[] = {&got[i].face, &got[i].skin, &got[i].motion, &got[i].moving_skin, &got[i].cleaned,
                              &got[i].features};
        for (int k = 0; k < 6; ++k) EXPECT_EQ(mismatches(*a[k], *b[k]), 0) << where << " stage image " << k;
      }
    }
  }
}

TEST(CpuFast, StreamingReadsAheadAndRefusesBadFrames) {
  std::string clip = procedural_clip();
  const std::vector<std::string> real = real_clips();
  if (!real.empty()) clip = real.front();
  if (clip.empty()) GTEST_SKIP() << "no clip";
  // Streaming (read ahead on a thread) and preloaded give the same results.
  const ExtractionParams p = ExtractionParams::for_preset(Preset::Default);
  AnalysisOptions stream, preload;
  preload.preload = true;
  stream.keep_features = preload.keep_features = true;
  const AnalysisResult a = analyse_video(clip, p, nullptr, stream), b = analyse_video(clip, p, nullptr, preload);
  ASSERT_EQ(a.frames.size(), b.frames.size());
  for (size_t i = 0; i < a.frames.size(); ++i) {
    EXPECT_EQ(a.frames[i].features.face_used, b.frames[i].features.face_used) << i;
    EXPECT_EQ(mismatches(a.frames[i].features.features, b.frames[i].features.features), 0) << i;
  }
  // A bad frame in a batch is refused before any work starts.
  auto fast = make_backend("cpu")->make_extractor(p);
  std::vector<cv::Mat> frames = read_frames(clip, 3);
  frames.push_back(cv::Mat(10, 10, CV_8UC1));
  EXPECT_THROW(fast->process_batch(frames), Error);
  // A read-ahead source passes on the frames in order and ends.
  auto src = read_ahead(open_video(clip), 3);
  cv::Mat f;
  int n = 0;
  while (src->next(f)) ++n;
  EXPECT_EQ(n, static_cast<int>(a.frames.size()));
  EXPECT_FALSE(src->next(f));
}
