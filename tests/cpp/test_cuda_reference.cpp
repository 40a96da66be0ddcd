// The CUDA backend's per-pixel arithmetic (sasl/detail/pixel_ops.hpp), run on the host, against OpenCV's
// CPU functions: the kernels run exactly this code, so these tests pin down that the GPU computes
// what OpenCV computes, on any machine (no GPU needed). Also the host-side pieces the backend adds
// (the skin hue table, the integer-ratio area resize test) and the morphology identities it uses.
//
// pixel_ops.hpp has no CUDA or OpenCV headers; it is included by path so that a CPU-only build
// (where cuda/ is not on the include path) tests it too.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

#include "sasl/detail/pixel_ops.hpp"
#include "sasl/error.hpp"
#include "sasl/params.hpp"
#include "sasl/stages.hpp"
#include "sasl/video.hpp"
#include "clips.hpp"
#include "test_paths.hpp"

using namespace sasl;

namespace {

// Every 24-bit colour once: a 4096 x 4096 BGR image.
cv::Mat every_colour() {
  cv::Mat img(4096, 4096, CV_8UC3);
  for (int y = 0; y < 4096; ++y) {
    cv::Vec3b* row = img.ptr<cv::Vec3b>(y);
    for (int x = 0; x < 4096; ++x) {
      const int c = y * 4096 + x;
      row[x] = cv::Vec3b(static_cast<uchar>(c & 255), static_cast<uchar>((c >> 8) & 255), static_cast<uchar>(c >> 16));
    }
  }
  return img;
}

cv::Mat random_mask(cv::Size size, double density, unsigned seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution on(density);
  cv::Mat m(size, CV_8U);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) m.at<uchar>(y, x) = on(rng) ? 255 : 0;
  return m;
}

cv::Mat rect(int side) { return cv::getStructuringElement(cv::MORPH_RECT, {side, side}); }

// The GPU's MOG2 on the host: the same per-pixel function over an array-of-structures model.
class HostMog2 {
 public:
  HostMog2(int history, double var_threshold) : history_(history), var_threshold_(var_threshold) {}
  cv::Mat apply(const cv::Mat& bgr) {
    const int n = bgr.rows * bgr.cols;
    constexpr int M = px::kMog2Mixtures;
    if (modes_.empty()) {
      weight_.assign(static_cast<size_t>(n) * M, 0.f);
      var_.assign(static_cast<size_t>(n) * M, 0.f);
      mean_.assign(static_cast<size_t>(n) * M * 3, 0.f);
      modes_.assign(n, 0);
    }
    const px::Mog2Params p = px::mog2_params(++nframes_, history_, var_threshold_);
    cv::Mat mask(bgr.size(), CV_8U);
    for (int y = 0; y < bgr.rows; ++y)
      for (int x = 0; x < bgr.cols; ++x) {
        const int i = y * bgr.cols + x;
        const cv::Vec3b c = bgr.at<cv::Vec3b>(y, x);
        const float data[3] = {float(c[0]), float(c[1]), float(c[2])};
        int nmodes = modes_[i];
        mask.at<uchar>(y, x) = px::mog2_apply(data, &weight_[size_t(i) * M], &var_[size_t(i) * M],
                                              &mean_[size_t(i) * M * 3], nmodes, p);
        modes_[i] = static_cast<uint8_t>(nmodes);
      }
    return mask;
  }

 private:
  int history_;
  double var_threshold_;
  long long nframes_ = 0;
  std::vector<float> weight_, var_, mean_;
  std::vector<uint8_t> modes_;
};

// Frames for the background-model tests: a real clip where OpenCV can read one, always a synthetic
// sequence (a textured wall, noise, moving blocks, a sudden light change, a scene cut).
std::vector<cv::Mat> synthetic_frames(cv::Size size, int count, unsigned seed) {
  std::mt19937 rng(seed);
  cv::Mat wall(size, CV_8UC3);
  cv::randu(wall, 40, 200);
  cv::GaussianBlur(wall, wall, {9, 9}, 3);
  std::vector<cv::Mat> frames;
  for (int f = 0; f < count; ++f) {
    cv::Mat img = wall.clone();
    if (f >= count / 2) img += cv::Scalar(25, 25, 25);  // light change
    if (f == count * 3 / 4) cv::randu(img, 0, 256);     // one frame of something else entirely
    cv::Mat noise(size, CV_8UC3);
    cv::randn(noise, 0, 3);
    cv::add(img, noise, img, cv::noArray(), CV_8UC3);
    const int x = (f * 7) % std::max(1, size.width - 40), y = (f * 5) % std::max(1, size.height - 30);
    cv::rectangle(img, {x, y, 40, 30}, cv::Scalar(30 + f % 5, 120, 220 - f % 7), cv::FILLED);
    cv::circle(img, {size.width - 1 - x, y + 15}, 12, cv::Scalar(rng() % 256, rng() % 256, rng() % 256), cv::FILLED);
    frames.push_back(img);
  }
  return frames;
}

std::vector<cv::Mat> clip_frames(const std::string& path, int max_frames) {
  try {
    return sasl_test::read_frames(path, max_frames);
  } catch (const Error&) {
    return {};  // no videoio here (or no file): the synthetic frames still run
  }
}

// Mask comparisons report how many pixels differ and on which frame first.
void expect_same_masks(const std::vector<cv::Mat>& frames, int history, double var_threshold, const std::string& what) {
  auto cv_mog2 = cv::createBackgroundSubtractorMOG2(history, var_threshold, false);
  HostMog2 ours(history, var_threshold);
  long long differing = 0;
  int first_bad = -1;
  for (size_t f = 0; f < frames.size(); ++f) {
    cv::Mat want, got = ours.apply(frames[f]);
    cv_mog2->apply(frames[f], want);
    const int d = cv::countNonZero(want != got);
    if (d && first_bad < 0) first_bad = static_cast<int>(f);
    differing += d;
  }
  EXPECT_EQ(differing, 0) << what << ": first differing frame " << first_bad;
  std::printf("[mog2 port] %s: %zu frames, history %d, varThreshold %g: %lld differing mask pixels\n", what.c_str(),
              frames.size(), history, var_threshold, differing);
}

}  // namespace

TEST(CudaReference, GreyMatchesOpenCvOnEveryColour) {
  const cv::Mat img = every_colour();
  cv::Mat want;
  cv::cvtColor(img, want, cv::COLOR_BGR2GRAY);
  long long bad = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b c = img.at<cv::Vec3b>(y, x);
      bad += px::grey_of(c[0], c[1], c[2]) != want.at<uchar>(y, x);
    }
  EXPECT_EQ(bad, 0);
}

TEST(CudaReference, HsvMatchesOpenCvOnEveryColour) {
  px::HsvTables t{};
  px::fill_hsv_tables(t);
  for (int i = 1; i < 256; ++i) {  // the tables as OpenCV builds them (saturate_cast of a double)
    ASSERT_EQ(t.sdiv[i], cv::saturate_cast<int>((255 << 12) / (1. * i))) << i;
    ASSERT_EQ(t.hdiv[i], cv::saturate_cast<int>((180 << 12) / (6. * i))) << i;
  }
  const cv::Mat img = every_colour();
  cv::Mat want;
  cv::cvtColor(img, want, cv::COLOR_BGR2HSV);
  long long bad = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b c = img.at<cv::Vec3b>(y, x), w = want.at<cv::Vec3b>(y, x);
      const px::Hsv h = px::hsv_of(c[0], c[1], c[2], t.sdiv, t.hdiv);
      bad += h.h != w[0] || h.s != w[1] || h.v != w[2];
    }
  EXPECT_EQ(bad, 0);
}

// The backend converts the nose patch on the host from the patch alone; OpenCV's vector code and
// its scalar tail (small patches) must agree with the whole-image conversion.
TEST(CudaReference, HsvOfAPatchEqualsThePatchOfTheHsvImage) {
  cv::Mat img(97, 131, CV_8UC3);
  cv::randu(img, 0, 256);
  cv::Mat full;
  cv::cvtColor(img, full, cv::COLOR_BGR2HSV);
  std::mt19937 rng(5);
  for (int i = 0; i < 300; ++i) {
    const int w = 1 + static_cast<int>(rng() % 60), h = 1 + static_cast<int>(rng() % 60);
    const cv::Rect r(static_cast<int>(rng() % (img.cols - w + 1)), static_cast<int>(rng() % (img.rows - h + 1)), w, h);
    cv::Mat patch;
    cv::cvtColor(img(r), patch, cv::COLOR_BGR2HSV);
    ASSERT_EQ(cv::norm(patch, full(r), cv::NORM_INF), 0) << r;
  }
}

TEST(CudaReference, Mog2PortMatchesOpenCv) {
  // Synthetic: every branch (new modes, mode replacement at 5, pruning, the renormalisation).
  expect_same_masks(synthetic_frames({96, 72}, 60, 1), 500, 16, "synthetic 96x72");
  expect_same_masks(synthetic_frames({64, 48}, 80, 2), 10, 16, "synthetic 64x48");
  expect_same_masks(synthetic_frames({80, 60}, 40, 3), 3, 25, "synthetic 80x60");
}

TEST(CudaReference, Mog2PortMatchesOpenCvOnARealClip) {
  // Real footage, as the `orig` preset runs it (history 500, threshold 16).
  const std::string clip = sasl_test::real_clip("asl_soup_320x240.mp4");
  if (clip.empty()) GTEST_SKIP() << sasl_test::real_missing("asl_soup_320x240.mp4");
  const auto frames = clip_frames(clip, 41);
  if (frames.empty()) GTEST_SKIP() << clip << " not readable here (OpenCV without videoio)";
  expect_same_masks(frames, 500, 16, "asl_soup_320x240");
}

TEST(CudaReference, AreaBlockMeanMatchesOpenCv) {
  const struct { cv::Size src; int w, h; bool block; } cases[] = {
      {{640, 480}, 40, 30, true},  {{320, 240}, 40, 30, true},  {{640, 360}, 40, 30, true},
      {{1280, 720}, 40, 30, true}, {{360, 270}, 40, 30, true},  {{120, 90}, 40, 30, true},
      {{80, 60}, 40, 30, false},   {{336, 252}, 40, 30, false}, {{641, 480}, 40, 30, false},
      {{640, 480}, 20, 15, true},  {{640, 480}, 64, 48, true},  {{40, 30}, 40, 30, true},  // 1x1: a copy
  };
  for (const auto& c : cases) {
    int bx = 0, by = 0;
    ASSERT_EQ(stages::area_resize_is_block_mean(c.src, c.w, c.h, bx, by), c.block) << c.src;
    if (!c.block) continue;
    ASSERT_EQ(bx * c.w, c.src.width);
    ASSERT_EQ(by * c.h, c.src.height);
    const float inv_area = 1.f / static_cast<float>(bx * by);
    for (unsigned seed = 1; seed <= 3; ++seed) {
      cv::Mat img(c.src, CV_8U);
      if (seed == 1) img = random_mask(c.src, 0.5, seed);  // binary, as the backend's masks
      else cv::randu(img, 0, 256);
      const cv::Mat want = stages::area_resize(img, c.w, c.h);
      cv::Mat got(c.h, c.w, CV_8U);
      for (int oy = 0; oy < c.h; ++oy)
        for (int ox = 0; ox < c.w; ++ox) got.at<uchar>(oy, ox) = px::block_mean(img.data, img.step, ox, oy, bx, by, inv_area);
      EXPECT_EQ(cv::countNonZero(want != got), 0) << c.src << " -> " << c.w << "x" << c.h << " seed " << seed;
    }
  }
}

// The general area path (non-integer downscale) that the CUDA backend runs on the device for the
// grid's region around the face: general_area_pixel against stages::grid_area_resize (cv::resize on
// the zero-padded region) for random regions, inside the frame, across its edges and beyond it,
// on binary masks and random images; and against cv::resize on whole images of many sizes.
TEST(CudaReference, GeneralAreaResizeMatchesOpenCv) {
  std::mt19937 rng(11);
  int regions = 0;
  for (int round = 0; round < 300; ++round) {
    const cv::Size frame(std::uniform_int_distribution<int>(40, 700)(rng), std::uniform_int_distribution<int>(30, 500)(rng));
    cv::Mat img(frame, CV_8U);
    if (round % 3 == 0) cv::randu(img, 0, 256);
    else img = random_mask(frame, round % 3 == 1 ? 0.5 : 0.05, round);
    const int side = std::uniform_int_distribution<int>(12, 200)(rng);
    const cv::Rect face(std::uniform_int_distribution<int>(-side, frame.width)(rng),
                        std::uniform_int_distribution<int>(-side, frame.height)(rng), side, side);
    const cv::Rect region = stages::grid_region(face);
    const int w = 40, h = 30;
    if (!stages::area_resize_is_general(region.size(), w, h)) continue;
    ++regions;
    const cv::Mat want = stages::grid_area_resize(img, face, w, h);
    const double sx = px::area_scale(region.width, w), sy = px::area_scale(region.height, h);
    cv::Mat got(h, w, CV_8U);
    for (int dy = 0; dy < h; ++dy)
      for (int dx = 0; dx < w; ++dx)
        got.at<uchar>(dy, dx) = px::general_area_pixel(img.data, img.step, img.cols, img.rows, region.x, region.y,
                                                       region.width, region.height, sx, sy, dx, dy);
    ASSERT_EQ(cv::countNonZero(want != got), 0) << "frame " << frame << " region " << region << " round " << round;
  }
  EXPECT_GT(regions, 200);
  int whole = 0;
  for (int width = 41; width < 700; width += 37)
    for (int height = 31; height < 500; height += 29) {
      if (!stages::area_resize_is_general({width, height}, 40, 30)) continue;
      ++whole;
      cv::Mat img(height, width, CV_8U);
      cv::randu(img, 0, 256);
      cv::Mat want;
      cv::resize(img, want, {40, 30}, 0, 0, cv::INTER_AREA);
      const double sx = px::area_scale(width, 40), sy = px::area_scale(height, 30);
      cv::Mat got(30, 40, CV_8U);
      for (int dy = 0; dy < 30; ++dy)
        for (int dx = 0; dx < 40; ++dx)
          got.at<uchar>(dy, dx) = px::general_area_pixel(img.data, img.step, width, height, 0, 0, width, height, sx, sy, dx, dy);
      ASSERT_EQ(cv::countNonZero(want != got), 0) << width << "x" << height;
    }
  EXPECT_GT(whole, 100);
  EXPECT_FALSE(stages::area_resize_is_general({640, 480}, 40, 30));  // 16x16: the block mean
  EXPECT_FALSE(stages::area_resize_is_general({30, 20}, 40, 30));    // an upscale: another path
  EXPECT_TRUE(stages::area_resize_is_general({641, 480}, 40, 30));
}

// The same for every block the kernel is given, bx and by 1..32 (all but 2x2, which OpenCV rounds
// in SIMD code as (sum + 2) >> 2 and the backend resizes on the host), a few bigger ones and other
// output sizes; random images, binary ones, and ones whose block sums land on or next to the
// rounding ties (sum = (k + 1/2) area and one either side), where a different rounding would show.
TEST(CudaReference, AreaBlockMeanMatchesOpenCvForEveryBlock) {
  struct Case {
    int bx, by, w, h;
  };
  std::vector<Case> cases;
  for (int bx = 1; bx <= 32; ++bx)
    for (int by = 1; by <= 32; ++by) cases.push_back({bx, by, 8, 6});
  for (const int b : {40, 48, 64, 96, 100, 128}) cases.push_back({b, b * 3 / 4, 5, 4});
  cases.push_back({32, 24, 40, 30});  // 1280x720 -> 40x30
  cases.push_back({96, 72, 40, 30});  // 3840x2160 -> 40x30
  cases.push_back({7, 9, 13, 11});
  std::mt19937 rng(5);
  long long pixels = 0;
  int checked = 0;
  for (const Case& c : cases) {
    const cv::Size src(c.bx * c.w, c.by * c.h);
    int bx = 0, by = 0;
    const bool block = stages::area_resize_is_block_mean(src, c.w, c.h, bx, by);
    if (c.bx == 2 && c.by == 2) {
      EXPECT_FALSE(block) << "2x2 must stay on the host";
      continue;
    }
    ASSERT_TRUE(block) << src << " -> " << c.w << "x" << c.h;
    ASSERT_EQ(bx, c.bx);
    ASSERT_EQ(by, c.by);
    const int area = bx * by;
    const float inv_area = 1.f / static_cast<float>(area);
    for (int kind = 0; kind < 3; ++kind) {
      cv::Mat img(src, CV_8U);
      cv::randu(img, 0, 256);
      if (kind == 1) cv::threshold(img, img, static_cast<double>(rng() % 256), 255, cv::THRESH_BINARY);
      if (kind == 2) {
        // Each block: a random target sum near a tie, spread over the block's pixels.
        for (int oy = 0; oy < c.h; ++oy)
          for (int ox = 0; ox < c.w; ++ox) {
            const int k = static_cast<int>(rng() % 255);
            int target = area % 2 == 0 ? k * area + area / 2 : k * area + (area - 1) / 2 + static_cast<int>(rng() % 2);
            target += static_cast<int>(rng() % 3) - 1;
            target = std::max(0, std::min(255 * area, target));
            for (int y = 0; y < by; ++y)
              for (int x = 0; x < bx; ++x) {
                const int left = bx * by - (y * bx + x);  // pixels still to fill, this one included
                const int v = std::min(255, (target + left - 1) / left);
                img.at<uchar>(oy * by + y, ox * bx + x) = static_cast<uchar>(v);
                target -= v;
              }
          }
      }
      const cv::Mat want = stages::area_resize(img, c.w, c.h);
      cv::Mat got(c.h, c.w, CV_8U);
      for (int oy = 0; oy < c.h; ++oy)
        for (int ox = 0; ox < c.w; ++ox) got.at<uchar>(oy, ox) = px::block_mean(img.data, img.step, ox, oy, bx, by, inv_area);
      ASSERT_EQ(cv::countNonZero(want != got), 0) << src << " -> " << c.w << "x" << c.h << " kind " << kind;
      pixels += static_cast<long long>(want.total());
      ++checked;
    }
  }
  std::printf("[area resize] host emulation of the kernel = cv::resize(INTER_AREA) on %d images, %lld output pixels\n",
              checked, pixels);
}

// The backend's skin decision (hue table from the patch, then the gate) against skin_mask().
TEST(CudaReference, SkinHueTableReproducesSkinMask) {
  px::HsvTables t{};
  px::fill_hsv_tables(t);
  std::mt19937 rng(7);
  int cases = 0;
  for (const Preset preset : {Preset::Orig, Preset::Mod, Preset::Default}) {
    for (int variant = 0; variant < 12; ++variant) {
      ExtractionParams p = ExtractionParams::for_preset(preset);
      if (variant % 3 == 1) p.skin_sv_gate = !p.skin_sv_gate;
      if (variant % 4 == 2) p.hue_spread = 2;
      if (variant % 4 == 3) p.hue_bin_width = 5 + variant;  // bins not dividing 180
      if (variant == 5) p.skin_threshold = 0;
      if (variant == 7) p.skin_threshold = 254;
      // A frame of skin-ish tones, dark pixels, greys and saturated reds on both ends of the hue circle.
      cv::Mat bgr(120, 160, CV_8UC3);
      cv::randu(bgr, 0, 256);
      cv::Mat skin_tone(60, 80, CV_8UC3);
      cv::randu(skin_tone, cv::Scalar(60, 90, 150), cv::Scalar(120, 160, 255));
      skin_tone.copyTo(bgr(cv::Rect(40, 30, 80, 60)));
      bgr(cv::Rect(0, 0, 30, 30)).setTo(cv::Scalar(10, 10, 250));
      bgr(cv::Rect(30, 0, 30, 30)).setTo(cv::Scalar(40, 8, 250));
      bgr(cv::Rect(0, 90, 40, 30)).setTo(cv::Scalar(5, 5, 5));
      cv::Mat hsv;
      cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
      const int side = 4 + static_cast<int>(rng() % 30);
      const cv::Rect nose(static_cast<int>(rng() % (160 - side)), static_cast<int>(rng() % (120 - side)), side, side);
      const cv::Mat want = stages::skin_mask(hsv, nose, p);

      cv::Mat patch;
      cv::cvtColor(bgr(nose), patch, cv::COLOR_BGR2HSV);
      const auto table = stages::skin_hue_table(patch, p);
      cv::Mat got(bgr.size(), CV_8U);
      for (int y = 0; y < bgr.rows; ++y)
        for (int x = 0; x < bgr.cols; ++x) {
          const cv::Vec3b c = bgr.at<cv::Vec3b>(y, x);
          const px::Hsv h = px::hsv_of(c[0], c[1], c[2], t.sdiv, t.hdiv);
          const bool gate = !p.skin_sv_gate || (h.s >= p.skin_s_min && h.v >= p.skin_v_min && h.v <= p.skin_v_max);
          got.at<uchar>(y, x) = gate ? table[h.h] : 0;
        }
      EXPECT_EQ(cv::countNonZero(want != got), 0) << preset_name(preset) << " variant " << variant << " nose " << nose;
      ++cases;
    }
  }
  EXPECT_EQ(cases, 36);
}

// van Herk / Gil-Werman with the border ignored, against OpenCV's erode and dilate.
TEST(CudaReference, VanHerkGilWermanMatchesErodeAndDilate) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 60; ++trial) {
    const cv::Size size(1 + static_cast<int>(rng() % 90), 1 + static_cast<int>(rng() % 70));
    const int k = 1 + 2 * static_cast<int>(rng() % 20);
    const bool max = trial % 2;
    cv::Mat img(size, CV_8U);
    if (trial % 3) img = random_mask(size, 0.3 + 0.4 * (trial % 2), trial);
    else cv::randu(img, 0, 256);
    // Separable: rows, then columns, as the kernels do (P and H per line, segments of k).
    auto pass = [&](const cv::Mat& in, bool rows) {
      cv::Mat out(in.size(), CV_8U);
      const int lines = rows ? in.rows : in.cols, n = rows ? in.cols : in.rows, r = k / 2, L = n + k - 1;
      std::vector<uint8_t> P(L), H(L);
      for (int line = 0; line < lines; ++line) {
        for (int q = 0; q < L; ++q) {
          const int i = q - r;
          P[q] = i < 0 || i >= n ? (max ? 0 : 255) : (rows ? in.at<uchar>(line, i) : in.at<uchar>(i, line));
        }
        const int segments = (L + k - 1) / k;
        for (int s = 0; s < segments; ++s) {
          if (max) px::vhgw_segment<true>(P.data(), H.data(), 1, L, k, s);
          else px::vhgw_segment<false>(P.data(), H.data(), 1, L, k, s);
        }
        for (int i = 0; i < n; ++i) {
          const uint8_t v = max ? px::vhgw_output<true>(P.data(), H.data(), 1, k, i)
                                : px::vhgw_output<false>(P.data(), H.data(), 1, k, i);
          (rows ? out.at<uchar>(line, i) : out.at<uchar>(i, line)) = v;
        }
      }
      return out;
    };
    // The column kernel's layout: tiles of TW columns interleaved in one buffer, P[q * TW + c],
    // a partial last tile, the phases (load, segments, output) as the kernel runs them.
    auto column_tiles = [&](const cv::Mat& in, int TW) {
      cv::Mat out(in.size(), CV_8U);
      const int width = in.cols, height = in.rows, r = k / 2, L = height + k - 1;
      std::vector<uint8_t> smem(2 * static_cast<size_t>(L) * TW);
      for (int tile = 0; tile * TW < width; ++tile) {
        uint8_t* P = smem.data();
        uint8_t* H = smem.data() + static_cast<size_t>(L) * TW;
        for (int c = 0; c < TW; ++c) {
          const int x = tile * TW + c;
          for (int q = 0; q < L; ++q) {
            const int y = q - r;
            P[q * TW + c] = x < width && y >= 0 && y < height ? in.at<uchar>(y, x) : (max ? 0 : 255);
          }
        }
        const int segments = (L + k - 1) / k;
        for (int c = 0; c < TW; ++c)
          for (int sgm = 0; sgm < segments; ++sgm) {
            if (max) px::vhgw_segment<true>(P + c, H + c, TW, L, k, sgm);
            else px::vhgw_segment<false>(P + c, H + c, TW, L, k, sgm);
          }
        for (int c = 0; c < TW; ++c) {
          const int x = tile * TW + c;
          if (x >= width) continue;
          for (int y = 0; y < height; ++y)
            out.at<uchar>(y, x) = max ? px::vhgw_output<true>(P + c, H + c, TW, k, y)
                                      : px::vhgw_output<false>(P + c, H + c, TW, k, y);
        }
      }
      return out;
    };
    const cv::Mat got = pass(pass(img, true), false);
    const cv::Mat rows_only = pass(img, true);
    for (const int TW : {32, 8, 1})
      ASSERT_EQ(cv::countNonZero(column_tiles(rows_only, TW) != got), 0) << size << " k " << k << " TW " << TW;
    cv::Mat want;
    if (max) cv::dilate(img, want, rect(k));
    else cv::erode(img, want, rect(k));
    ASSERT_EQ(cv::countNonZero(want != got), 0) << size << " k " << k << (max ? " dilate" : " erode");
  }
}

// The backend runs erode (e + o - 1) then dilate (o + d - 1) for erode e, open o, dilate d.
TEST(CudaReference, MorphologyStepsComposeIntoOneErodeAndOneDilate) {
  const struct { int e, o, d; } sides[] = {{17, 21, 13}, {5, 7, 13}, {3, 5, 3}, {0, 5, 0}, {7, 0, 9},
                                           {0, 0, 5}, {9, 0, 0}, {1, 1, 1}, {0, 0, 0}, {31, 41, 25}};
  unsigned seed = 20;
  for (const auto& s : sides) {
    for (const cv::Size size : {cv::Size(80, 60), cv::Size(33, 97), cv::Size(160, 120)}) {
      for (const double density : {0.5, 0.85, 0.97}) {
        const cv::Mat m = random_mask(size, density, seed++);
        const cv::Mat want = stages::clean_mask(m, s.e, s.o, s.d);
        cv::Mat got;
        cv::erode(m, got, rect(px::composed_erode_side(s.e, s.o)));
        cv::dilate(got, got, rect(px::composed_dilate_side(s.o, s.d)));
        ASSERT_EQ(cv::countNonZero(want != got), 0) << "e " << s.e << " o " << s.o << " d " << s.d << " " << size;
      }
    }
  }
}
