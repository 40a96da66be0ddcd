// Each extraction stage against an independent expectation (not against OpenCV calling itself).
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/stages.hpp"

using namespace sasl;

namespace {

cv::Mat random_mask(int rows, int cols, double density, unsigned seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution on(density);
  cv::Mat m(rows, cols, CV_8U);
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) m.at<uchar>(y, x) = on(rng) ? 255 : 0;
  return m;
}

// Min (erode) or max (dilate) over the in-image part of a side x side window.
cv::Mat naive_morph(const cv::Mat& m, int side, bool erode) {
  const int r = side / 2;
  cv::Mat out(m.size(), CV_8U);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) {
      int v = erode ? 255 : 0;
      for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) {
          const int yy = y + dy, xx = x + dx;
          if (yy < 0 || xx < 0 || yy >= m.rows || xx >= m.cols) continue;
          const int p = m.at<uchar>(yy, xx);
          v = erode ? std::min(v, p) : std::max(v, p);
        }
      out.at<uchar>(y, x) = static_cast<uchar>(v);
    }
  return out;
}

cv::Mat naive_clean(const cv::Mat& m, int e, int o, int d) {
  cv::Mat out = m.clone();
  if (e) out = naive_morph(out, e, true);
  if (o) out = naive_morph(naive_morph(out, o, true), o, false);
  if (d) out = naive_morph(out, d, false);
  return out;
}

cv::Mat bgr_of_hsv(int rows, int cols, int h, int s, int v) {
  cv::Mat hsv(rows, cols, CV_8UC3, cv::Scalar(h, s, v)), bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  return bgr;
}

}  // namespace

TEST(Morphology, MatchesNaiveReferenceOnRandomMasks) {
  const struct { int e, o, d; double density; } cases[] = {{3, 5, 3, 0.5}, {5, 7, 3, 0.7}, {17, 21, 13, 0.85}, {0, 5, 0, 0.6}, {7, 0, 9, 0.3}};
  unsigned seed = 1;
  for (const auto& c : cases) {
    const cv::Mat m = random_mask(60, 80, c.density, seed++);
    const cv::Mat got = stages::clean_mask(m, c.e, c.o, c.d), want = naive_clean(m, c.e, c.o, c.d);
    EXPECT_EQ(cv::countNonZero(got != want), 0) << "erode " << c.e << " open " << c.o << " dilate " << c.d;
  }
}

TEST(Morphology, ThesisSizesScaleWithTheFrameAndStayOdd) {
  EXPECT_EQ(stages::odd_side(17, 1.0), 17);
  EXPECT_EQ(stages::odd_side(21, 0.5), 11);  // 10.5 rounds to 11
  EXPECT_EQ(stages::odd_side(13, 0.5), 7);   // 6.5 -> 7 (odd)
  EXPECT_EQ(stages::odd_side(16, 1.0), 17);  // even sides become odd so the element is centred
  EXPECT_EQ(stages::odd_side(0, 1.0), 0);    // 0 skips the step
  EXPECT_EQ(stages::odd_side(1, 0.1), 1);
}

TEST(AreaResize, EqualsBlockAveraging) {
  for (auto size : {cv::Size(640, 480), cv::Size(320, 240)}) {
    cv::Mat img(size, CV_8U);
    cv::randu(img, 0, 256);
    const cv::Mat got = stages::area_resize(img, 40, 30);
    const int bw = size.width / 40, bh = size.height / 30;
    int worst = 0;
    for (int y = 0; y < 30; ++y)
      for (int x = 0; x < 40; ++x) {
        const double mean = cv::mean(img(cv::Rect(x * bw, y * bh, bw, bh)))[0];
        worst = std::max(worst, std::abs(got.at<uchar>(y, x) - static_cast<int>(std::lround(mean))));
      }
    EXPECT_LE(worst, 1) << size;  // rounding of the mean only
  }
}

TEST(SkinBackProjection, KnownHuesAreSkinOrNot) {
  ExtractionParams p = ExtractionParams::for_preset(Preset::Mod);
  cv::Mat bgr(100, 200, CV_8UC3);
  bgr_of_hsv(100, 100, 10, 150, 200).copyTo(bgr(cv::Rect(0, 0, 100, 100)));     // skin hue
  bgr_of_hsv(100, 100, 100, 150, 200).copyTo(bgr(cv::Rect(100, 0, 100, 100)));  // blue
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  const cv::Mat skin = stages::skin_mask(hsv, cv::Rect(40, 40, 10, 10), p);
  EXPECT_EQ(cv::countNonZero(skin(cv::Rect(0, 0, 100, 100))), 100 * 100);
  EXPECT_EQ(cv::countNonZero(skin(cv::Rect(100, 0, 100, 100))), 0);
}

TEST(SkinBackProjection, SaturationValueGateDropsDarkPixelsOfSkinHue) {
  ExtractionParams p = ExtractionParams::for_preset(Preset::Mod);
  cv::Mat bgr(100, 200, CV_8UC3);
  bgr_of_hsv(100, 100, 10, 150, 200).copyTo(bgr(cv::Rect(0, 0, 100, 100)));
  bgr_of_hsv(100, 100, 10, 150, 30).copyTo(bgr(cv::Rect(100, 0, 100, 100)));  // same hue, near black
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  const cv::Rect nose(40, 40, 10, 10);
  const cv::Mat dark_right = hsv(cv::Rect(100, 0, 100, 100));
  const int hue_right = dark_right.at<cv::Vec3b>(50, 50)[0];
  ASSERT_EQ(hue_right / 8, hsv.at<cv::Vec3b>(50, 50)[0] / 8);  // same bin: only value tells them apart
  EXPECT_EQ(cv::countNonZero(stages::skin_mask(hsv, nose, p)(cv::Rect(100, 0, 100, 100))), 100 * 100);
  p.skin_sv_gate = true;  // v_min 50
  EXPECT_EQ(cv::countNonZero(stages::skin_mask(hsv, nose, p)(cv::Rect(100, 0, 100, 100))), 0);
  EXPECT_EQ(cv::countNonZero(stages::skin_mask(hsv, nose, p)(cv::Rect(0, 0, 100, 100))), 100 * 100);
}

TEST(SkinBackProjection, HueSpreadWrapsAroundRed) {
  ExtractionParams p = ExtractionParams::for_preset(Preset::Mod);
  cv::Mat hsv(50, 100, CV_8UC3);
  hsv(cv::Rect(0, 0, 50, 50)).setTo(cv::Scalar(178, 150, 200));  // nose: red just below 180
  hsv(cv::Rect(50, 0, 50, 50)).setTo(cv::Scalar(2, 150, 200));   // hand: red just above 0
  const cv::Rect nose(20, 20, 10, 10), hand(50, 0, 50, 50);
  EXPECT_EQ(cv::countNonZero(stages::skin_mask(hsv, nose, p)(hand)), 0);
  p.hue_spread = 1;
  EXPECT_EQ(cv::countNonZero(stages::skin_mask(hsv, nose, p)(hand)), 50 * 50);
}

TEST(FrameDifference, CountsPixelsAboveThreshold) {
  cv::Mat a(48, 64, CV_8U, cv::Scalar(100)), b = a.clone();
  b(cv::Rect(10, 10, 20, 5)).setTo(130);  // +30
  b(cv::Rect(40, 30, 4, 4)).setTo(110);   // +10, below threshold 20
  const cv::Mat d = stages::frame_difference(b, a, 20);
  EXPECT_EQ(cv::countNonZero(d), 20 * 5);
  EXPECT_EQ(cv::countNonZero(stages::frame_difference(a, b, 20)), 20 * 5);  // absolute difference
  EXPECT_EQ(cv::countNonZero(stages::frame_difference(b, a, 30)), 0);       // strictly above
}

TEST(Alignment, ShiftMovesContentAndFillsWithZero) {
  cv::Mat m = cv::Mat::zeros(30, 40, CV_8U);
  m.at<uchar>(10, 10) = 255;
  const cv::Mat s = stages::shift_image(m, 5, -3);
  EXPECT_EQ(s.at<uchar>(7, 15), 255);
  EXPECT_EQ(cv::countNonZero(s), 1);
  EXPECT_EQ(cv::countNonZero(stages::shift_image(m, 100, 0)), 0);
}

// Motion gate: frames whose background-subtraction result has fewer than 7000 pixels (at 640x480)
// are not processed. The frame holds a real face so that detection succeeds on every frame.
TEST(MotionGate, SevenThousandPixelsAt640x480) {
  const cv::Mat astronaut = cv::imread(SASL_ASTRONAUT_PNG);
  if (astronaut.empty()) GTEST_SKIP() << "astronaut.png not found (python3-skimage)";
  cv::Mat base(480, 640, CV_8UC3, cv::Scalar(40, 40, 40));
  cv::Mat face;
  cv::resize(astronaut(cv::Rect(150, 30, 200, 200)), face, {200, 200});
  face.copyTo(base(cv::Rect(220, 20, 200, 200)));

  for (const int moving : {6999, 7000}) {
    auto ex = make_backend("cpu")->make_extractor(ExtractionParams::for_preset(Preset::Mod));
    const FrameFeatures f0 = ex->process(base);
    EXPECT_TRUE(f0.face_found);
    EXPECT_FALSE(f0.processed);  // no previous frame, no motion
    cv::Mat next = base.clone();
    // A bright block in the lower, faceless part: `moving` pixels change by 100 grey levels.
    cv::Mat flat = next(cv::Rect(0, 300, 640, 180)).clone().reshape(3, 1);
    flat.colRange(0, moving).setTo(cv::Scalar(200, 200, 200));
    flat.reshape(3, 180).copyTo(next(cv::Rect(0, 300, 640, 180)));
    const FrameFeatures f1 = ex->process(next);
    EXPECT_TRUE(f1.face_found);
    EXPECT_EQ(f1.motion_pixels, moving);
    EXPECT_EQ(f1.processed, moving >= 7000) << moving;
  }
}

TEST(FaceDetection, FindsTheAstronaut) {
  const cv::Mat img = cv::imread(SASL_ASTRONAUT_PNG);
  if (img.empty()) GTEST_SKIP() << "astronaut.png not found (python3-skimage)";
  for (Preset preset : {Preset::Orig, Preset::Mod, Preset::Default}) {
    auto ex = make_backend("cpu")->make_extractor(ExtractionParams::for_preset(preset));
    const FrameFeatures f = ex->process(img);
    ASSERT_TRUE(f.face_found) << preset_name(preset);
    // The astronaut's face is around x 170..290, y 60..200 in the 512x512 picture.
    const cv::Point c = (f.face.tl() + f.face.br()) / 2;
    EXPECT_NEAR(c.x, 230, 40) << preset_name(preset);
    EXPECT_NEAR(c.y, 125, 40) << preset_name(preset);
  }
}

TEST(Backends, CpuAlwaysThereUnknownRefused) {
  EXPECT_EQ(make_backend("cpu")->name(), "cpu");
  EXPECT_THROW(make_backend("tpu"), Error);
  if (cuda_built() && !cuda_devices().empty()) {
    EXPECT_EQ(make_backend("cuda")->name(), "cuda");
    return;
  }
  try {
    make_backend("cuda");
    FAIL() << "make_backend(\"cuda\") must refuse without a CUDA build or device";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cuda"), std::string::npos);
  }
}

// process_batch gives what process() gives frame by frame (the CPU uses the default loop; the
// CUDA backend's own version is checked in test_cuda_equivalence.cpp).
TEST(Backends, BatchEqualsFrameByFrame) {
  const cv::Mat astronaut = cv::imread(SASL_ASTRONAUT_PNG);
  if (astronaut.empty()) GTEST_SKIP() << "astronaut.png not found (python3-skimage)";
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 7; ++i) {
    cv::Mat f(240, 320, CV_8UC3, cv::Scalar(60, 70, 80));
    cv::Mat face;
    cv::resize(astronaut(cv::Rect(150, 30, 200, 200)), face, {90, 90});
    face.copyTo(f(cv::Rect(115, 10, 90, 90)));
    cv::circle(f, {60 + 25 * i, 180}, 25, cv::Scalar(90, 130, 200), cv::FILLED);
    frames.push_back(f);
  }
  auto one = make_backend("cpu")->make_extractor(ExtractionParams::for_preset(Preset::Default));
  auto batch = make_backend("cpu")->make_extractor(ExtractionParams::for_preset(Preset::Default));
  const auto got = batch->process_batch(frames);
  ASSERT_EQ(got.size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    const FrameFeatures want = one->process(frames[i]);
    EXPECT_EQ(got[i].frame, want.frame);
    EXPECT_EQ(got[i].face, want.face);
    EXPECT_EQ(got[i].processed, want.processed);
    EXPECT_EQ(got[i].motion_pixels, want.motion_pixels);
    EXPECT_EQ(got[i].cleaned_pixels, want.cleaned_pixels);
    EXPECT_EQ(got[i].features.empty(), want.features.empty());
    if (!want.features.empty()) EXPECT_EQ(cv::norm(got[i].features, want.features, cv::NORM_INF), 0);
  }
}
