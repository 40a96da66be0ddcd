#include "fused_pixels.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstring>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "sasl/stages.hpp"

// Loops marked SASL_VECTOR_CLONES are compiled twice, for AVX2 and for the x86-64 baseline (SSE2),
// and the loader picks one for the machine (GCC's target_clones); elsewhere they are plain code.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define SASL_VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SASL_VECTOR_CLONES
#endif

namespace sasl::fused {

namespace {

SASL_VECTOR_CLONES
int difference_row(const uint8_t* a, const uint8_t* b, uint8_t* out, int n, int threshold) {
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const int d = a[i] > b[i] ? a[i] - b[i] : b[i] - a[i];
    const bool moving = d > threshold;
    out[i] = moving ? 255 : 0;
    count += moving;
  }
  return count;
}

SASL_VECTOR_CLONES
int binarise_row(uint8_t* row, int n) {
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const bool set = row[i] != 0;
    row[i] = set ? 255 : 0;
    count += set;
  }
  return count;
}

// OpenCV's hdiv_table180[d] = round((180 << 12) / (6. * d)) and sdiv_table[v] = round((255 << 12) / v),
// as float divisions rounded by adding one half (exact for every index 1..255: no quotient lies near
// a half, which the unit test checks entry by entry). The tables hold 0 at index 0, where these
// divide by 1 instead: without a branch the loop vectorises, and the result is only ever multiplied
// by a zero there (diff = 0 makes the hue numerator and the saturation 0; v = 0 means diff = 0).
inline int hue_div(int d) { return static_cast<int>(122880.f / static_cast<float>(std::max(d, 1)) + 0.5f); }
inline int sat_div(int v) { return static_cast<int>(1044480.f / static_cast<float>(std::max(v, 1)) + 0.5f); }

// Per pixel of one run: OpenCV's 8-bit hue (RGB2HSV_b, hue range 180) into hue[i], and 255 into
// gate[i] where motion[i] is set and saturation and value pass the gate (else 0). The skin table
// lookup on hue[] follows in moving_skin_run, as a byte lookup the vector units do not have.
SASL_VECTOR_CLONES
void hue_and_gate(const uint8_t* bgr, const uint8_t* motion, int n, int s_min, int v_min, int v_max, uint8_t* hue,
                  uint8_t* gate) {
  const int shift = 12, half = 1 << (shift - 1);
  for (int i = 0; i < n; ++i) {
    const int b = bgr[3 * i], g = bgr[3 * i + 1], r = bgr[3 * i + 2];
    const int v = std::max(b, std::max(g, r));
    const int vmin = std::min(b, std::min(g, r));
    const int diff = v - vmin;
    const int vr = v == r ? -1 : 0;
    const int vg = v == g ? -1 : 0;
    const int s = (diff * sat_div(v) + half) >> shift;
    int h = (vr & (g - b)) + (~vr & ((vg & (b - r + 2 * diff)) + ((~vg) & (r - g + 4 * diff))));
    h = (h * hue_div(diff) + half) >> shift;
    h += h < 0 ? 180 : 0;
    hue[i] = static_cast<uint8_t>(h);  // 0..180: saturate_cast<uchar> changes nothing
    gate[i] = (motion[i] != 0) & (s >= s_min) & (v >= v_min) & (v <= v_max) ? 255 : 0;
  }
}

constexpr int kBlock = 32;  // pixels per motion test: runs of blocks with motion get the colour work

// One run of pixels: out = skin AND motion. Returns whether any pixel is set, and widens [lo, hi).
bool moving_skin_run(const uint8_t* bgr, const uint8_t* motion, int n, const SkinRule& rule, uint8_t* out,
                     uint8_t* hue, uint8_t* gate, int x0, int& lo, int& hi) {
  hue_and_gate(bgr, motion, n, rule.s_min, rule.v_min, rule.v_max, hue, gate);
  int first = -1, last = -1;
  for (int i = 0; i < n; ++i) {
    out[i] = rule.hue[hue[i]] & gate[i];
    if (out[i]) {
      if (first < 0) first = i;
      last = i;
    }
  }
  if (first < 0) return false;
  lo = std::min(lo, x0 + first);
  hi = std::max(hi, x0 + last + 1);
  return true;
}

bool block_has_motion(const uint8_t* m, int n) {
  uint64_t any = 0;
  int i = 0;
  for (; i + 8 <= n; i += 8) {
    uint64_t w;
    std::memcpy(&w, m + i, 8);
    any |= w;
  }
  for (; i < n; ++i) any |= m[i];
  return any != 0;
}

}  // namespace

int hue_divisor(int diff) { return diff > 0 ? hue_div(diff) : 0; }
int saturation_divisor(int v) { return v > 0 ? sat_div(v) : 0; }

int frame_difference_count(const cv::Mat& grey, const cv::Mat& reference, int threshold, cv::Mat& motion) {
  CV_Assert(grey.type() == CV_8UC1 && reference.type() == CV_8UC1 && grey.size() == reference.size());
  motion.create(grey.size(), CV_8U);
  int count = 0;
  for (int y = 0; y < grey.rows; ++y)
    count += difference_row(grey.ptr<uint8_t>(y), reference.ptr<uint8_t>(y), motion.ptr<uint8_t>(y), grey.cols,
                            threshold);
  return count;
}

int binarise_count(cv::Mat& mask) {
  CV_Assert(mask.type() == CV_8UC1);
  int count = 0;
  for (int y = 0; y < mask.rows; ++y) count += binarise_row(mask.ptr<uint8_t>(y), mask.cols);
  return count;
}

SkinRule skin_rule(const cv::Mat& bgr, const cv::Rect& nose, const ExtractionParams& p) {
  cv::Mat hsv_patch;
  cv::cvtColor(bgr(nose), hsv_patch, cv::COLOR_BGR2HSV);  // per pixel: the patch of the frame's HSV
  SkinRule rule;
  rule.hue = stages::skin_hue_table(hsv_patch, p);
  if (p.skin_sv_gate) {
    // sv_gate: inRange(hsv, (0, s_min, v_min), (180, 255, v_max)); hue is always in 0..180.
    rule.s_min = p.skin_s_min;
    rule.v_min = p.skin_v_min;
    rule.v_max = p.skin_v_max;
  }
  return rule;
}

cv::Rect moving_skin(const cv::Mat& bgr, const cv::Mat& motion, const SkinRule& rule, cv::Mat& out) {
  CV_Assert(bgr.type() == CV_8UC3 && motion.type() == CV_8UC1 && bgr.size() == motion.size());
  out.create(bgr.size(), CV_8U);
  std::vector<uint8_t> hue(static_cast<size_t>(bgr.cols)), gate(static_cast<size_t>(bgr.cols));
  int x_lo = bgr.cols, x_hi = 0, y_lo = bgr.rows, y_hi = 0;
  for (int y = 0; y < bgr.rows; ++y) {
    const uint8_t* src = bgr.ptr<uint8_t>(y);
    const uint8_t* m = motion.ptr<uint8_t>(y);
    uint8_t* o = out.ptr<uint8_t>(y);
    bool row_set = false;
    for (int x = 0; x < bgr.cols;) {
      const int n = std::min(kBlock, bgr.cols - x);
      if (!block_has_motion(m + x, n)) {
        std::memset(o + x, 0, static_cast<size_t>(n));
        x += n;
        continue;
      }
      // A run of blocks with motion, in one call.
      int end = x + n;
      while (end < bgr.cols && block_has_motion(m + end, std::min(kBlock, bgr.cols - end)))
        end += std::min(kBlock, bgr.cols - end);
      row_set |= moving_skin_run(src + 3 * x, m + x, end - x, rule, o + x, hue.data(), gate.data(), x, x_lo, x_hi);
      x = end;
    }
    if (row_set) {
      y_lo = std::min(y_lo, y);
      y_hi = y + 1;
    }
  }
  return y_hi > y_lo ? cv::Rect(x_lo, y_lo, x_hi - x_lo, y_hi - y_lo) : cv::Rect();
}

void skin_mask(const cv::Mat& bgr, const SkinRule& rule, cv::Mat& out) {
  const cv::Mat everywhere(bgr.size(), CV_8U, cv::Scalar(255));
  moving_skin(bgr, everywhere, rule, out);
}

cv::Mat clean_within(const cv::Mat& mask, const cv::Rect& box, int erode_side, int open_side, int dilate_side,
                     cv::Rect* part_out) {
  cv::Mat out = cv::Mat::zeros(mask.size(), CV_8U);
  if (part_out) *part_out = cv::Rect();
  if (box.area() == 0) return out;  // nothing set: every step keeps it empty
  // Outside box the mask is zero, and so are the erosion's and the opening's results (they only
  // remove pixels); the last dilation reaches dilate_side / 2 beyond. The steps run on a copy of
  // box grown by more than every reach. Where a window there crosses the copy's edge, its pixel lies
  // outside box and is zero in every step's input, so an erosion gives 0 as the whole image's does
  // (which sees zeros beyond), and a dilation is unchanged by the zeros it does not see; nothing
  // the last dilation sets reaches the copy's edge. So the copy's results are the whole image's.
  const int grow = erode_side / 2 + open_side / 2 + dilate_side / 2 + 2;
  const cv::Rect part = cv::Rect(box.x - grow, box.y - grow, box.width + 2 * grow, box.height + 2 * grow) &
                        cv::Rect({0, 0}, mask.size());
  stages::clean_mask(mask(part).clone(), erode_side, open_side, dilate_side).copyTo(out(part));
  if (part_out) *part_out = part;
  return out;
}

namespace {

// cv::resize's INTER_AREA tables (imgproc/src/resize.cpp, computeResizeAreaTab, OpenCV 4.6): for
// each output pixel the input pixels it covers and their weights, in the order the resize adds them.
struct AreaTab {
  int si, di;
  float alpha;
};

std::vector<AreaTab> area_tab(int ssize, int dsize, double scale) {
  std::vector<AreaTab> tab;
  for (int dx = 0; dx < dsize; dx++) {
    const double fsx1 = dx * scale;
    const double fsx2 = fsx1 + scale;
    const double cell = std::min(scale, ssize - fsx1);
    int sx1 = cvCeil(fsx1), sx2 = cvFloor(fsx2);
    sx2 = std::min(sx2, ssize - 1);
    sx1 = std::min(sx1, sx2);
    if (sx1 - fsx1 > 1e-3) tab.push_back({sx1 - 1, dx, static_cast<float>((sx1 - fsx1) / cell)});
    for (int sx = sx1; sx < sx2; sx++) tab.push_back({sx, dx, static_cast<float>(1.0 / cell)});
    if (fsx2 - sx2 > 1e-3) tab.push_back({sx2, dx, static_cast<float>(std::min(std::min(fsx2 - sx2, 1.), cell) / cell)});
  }
  return tab;
}

// The resize of the source whose pixel (x, y) is at mask(y + at.y, x + at.x) inside nz (source
// coordinates) and 0 elsewhere, to width x height, as cv::resize(INTER_AREA) computes it for a
// shrink by a non-integer ratio (ResizeArea_Invoker, float sums): each output pixel adds up
// weight x pixel along its rows, then weight x row sum down its rows, in that order. Pixels that
// are 0 add exact zeros there, so leaving them out changes no bit: only nz is summed.
cv::Mat area_resize_general(const cv::Mat& mask, cv::Point at, cv::Size ssize, const cv::Rect& nz, int width,
                            int height) {
  cv::Mat out = cv::Mat::zeros(height, width, CV_8U);
  const double scale_x = 1. / (static_cast<double>(width) / ssize.width);
  const double scale_y = 1. / (static_cast<double>(height) / ssize.height);
  const std::vector<AreaTab> xtab = area_tab(ssize.width, width, scale_x), ytab = area_tab(ssize.height, height, scale_y);
  // The x entries that read nz's columns (si does not decrease along the table).
  size_t k0 = 0, k1 = xtab.size();
  while (k0 < k1 && xtab[k0].si < nz.x) ++k0;
  while (k1 > k0 && xtab[k1 - 1].si >= nz.br().x) --k1;
  std::vector<float> buf(static_cast<size_t>(width)), sum(static_cast<size_t>(width));
  for (size_t j = 0; j < ytab.size();) {
    const int dy = ytab[j].di;
    std::fill(sum.begin(), sum.end(), 0.f);
    bool any = false;
    for (; j < ytab.size() && ytab[j].di == dy; ++j) {
      const int sy = ytab[j].si;
      if (sy < nz.y || sy >= nz.br().y) continue;
      std::fill(buf.begin(), buf.end(), 0.f);
      const uint8_t* row = mask.ptr<uint8_t>(sy + at.y) + at.x;
      for (size_t k = k0; k < k1; ++k) buf[static_cast<size_t>(xtab[k].di)] += row[xtab[k].si] * xtab[k].alpha;
      const float beta = ytab[j].alpha;
      for (int dx = 0; dx < width; ++dx) sum[static_cast<size_t>(dx)] += beta * buf[static_cast<size_t>(dx)];
      any = true;
    }
    if (!any) continue;
    uint8_t* o = out.ptr<uint8_t>(dy);
    for (int dx = 0; dx < width; ++dx) o[dx] = cv::saturate_cast<uint8_t>(sum[static_cast<size_t>(dx)]);
  }
  return out;
}

// The same for an integer ratio (resizeAreaFast_): each output pixel the rounded mean of its block.
cv::Mat area_resize_blocks(const cv::Mat& mask, cv::Point at, const cv::Rect& nz, int bx, int by, int width,
                           int height) {
  cv::Mat out = cv::Mat::zeros(height, width, CV_8U);
  const float inv_area = 1.f / static_cast<float>(bx * by);
  for (int oy = nz.y / by; oy <= (nz.br().y - 1) / by; ++oy)
    for (int ox = nz.x / bx; ox <= (nz.br().x - 1) / bx; ++ox) {
      const cv::Rect block = cv::Rect(ox * bx, oy * by, bx, by) & nz;
      int sum = 0;
      for (int y = block.y; y < block.br().y; ++y) {
        const uint8_t* row = mask.ptr<uint8_t>(y + at.y) + (block.x + at.x);
        for (int x = 0; x < block.width; ++x) sum += row[x];
      }
      out.at<uint8_t>(oy, ox) = cv::saturate_cast<uint8_t>(static_cast<float>(sum) * inv_area);
    }
  return out;
}

}  // namespace

cv::Mat area_resize_part(const cv::Mat& mask, const cv::Rect& part, const cv::Rect& region, int width, int height) {
  const cv::Rect nz = (part & region & cv::Rect({0, 0}, mask.size())) - region.tl();  // in the source's pixels
  const cv::Size ssize = region.size();
  if (nz.area() == 0 && ssize.width >= width && ssize.height >= height) return cv::Mat::zeros(height, width, CV_8U);
  int bx = 0, by = 0;
  if (stages::area_resize_is_block_mean(ssize, width, height, bx, by))
    return area_resize_blocks(mask, region.tl(), nz, bx, by, width, height);
  const double scale_x = static_cast<double>(ssize.width) / width, scale_y = static_cast<double>(ssize.height) / height;
  const bool integer = std::abs(scale_x - cv::saturate_cast<int>(scale_x)) < DBL_EPSILON &&
                       std::abs(scale_y - cv::saturate_cast<int>(scale_y)) < DBL_EPSILON;
  if (ssize.width >= width && ssize.height >= height && !integer)
    return area_resize_general(mask, region.tl(), ssize, nz, width, height);
  // Enlarging, or the integer ratios OpenCV rounds its own way (2x2): the plain calls.
  cv::Mat source = cv::Mat::zeros(ssize, CV_8U);
  if (nz.area()) mask(nz + region.tl()).copyTo(source(nz));
  return stages::area_resize(source, width, height);
}

void align_and_resize(const cv::Mat& cleaned, const cv::Rect& part, cv::Point shift, int width, int height,
                      cv::Mat& features, int& count, cv::Mat* shifted) {
  // The shifted image's pixel (x, y) is cleaned's (x - shift.x, y - shift.y): a source region at -shift.
  const cv::Rect frame({0, 0}, cleaned.size());
  features = area_resize_part(cleaned, part, frame - shift, width, height);
  const cv::Rect kept = part & (frame - shift);  // what stays in the frame
  count = kept.area() ? cv::countNonZero(cleaned(kept)) : 0;
  if (shifted) *shifted = stages::shift_image(cleaned, shift.x, shift.y);
}

}  // namespace sasl::fused
