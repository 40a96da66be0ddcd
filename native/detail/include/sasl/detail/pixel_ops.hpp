// Per-pixel arithmetic of the CUDA backend, written once for the kernels (nvcc) and for a host
// reference (g++), so that the host unit tests can check exactly the code the GPU runs against
// OpenCV 4.6's CPU functions:
//
//   grey_of      cv::cvtColor(COLOR_BGR2GRAY), 8-bit fixed point (color_rgb.simd.hpp, RGB2Gray<uchar>)
//   hsv_of       cv::cvtColor(COLOR_BGR2HSV), 8-bit, hue 0..179 (color_hsv.simd.hpp, RGB2HSV_b)
//   Mog2::apply  one pixel of cv::BackgroundSubtractorMOG2::apply (bgfg_gaussmix2.cpp, MOG2Invoker),
//                3 channels, no shadow detection
//   area_mean    one output pixel of cv::resize(INTER_AREA) for an integer ratio other than 2x2
//                (resize.cpp, resizeAreaFast_Invoker, scalar path)
//
// Floating point: the CPU code is x86-64 SSE scalar float (OpenCV's baseline build, no FMA), so
// every operation rounds to nearest on its own. On the device each operation is spelled with an
// explicitly rounded intrinsic (__fadd_rn, ...), which nvcc never fuses into an FMA; on the host the
// plain operators are used (the file that includes this for the host reference is compiled with
// -ffp-contract=off as well).
//
// No CUDA or OpenCV headers.
#pragma once
#include "sasl/detail/rounded_math.hpp"
#include <cstddef>
#include <cstdint>

#if defined(__CUDACC__)
#define SASL_PX_HD __host__ __device__ __forceinline__
#else
#define SASL_PX_HD inline
#endif

namespace sasl::px {

// Rounded float arithmetic, shared with the face cascade.
using rn::fadd;
using rn::fsub;
using rn::fmul;
using rn::fdiv;
// cvRound(float): round to nearest, ties to even (SSE cvtss2si in the default rounding mode).
SASL_PX_HD int round_even(float v) {
#if defined(__CUDA_ARCH__)
  return __float2int_rn(v);
#else
  return static_cast<int>(__builtin_lrintf(v));
#endif
}

SASL_PX_HD uint8_t sat_u8(int v) { return static_cast<uint8_t>(v < 0 ? 0 : v > 255 ? 255 : v); }

// ---------------------------------------------------------------------------------------------
// BGR -> grey. OpenCV 4.6's 8-bit RGB2Gray uses 15-bit coefficients (BY15 3735, GY15 19235,
// RY15 9798, which sum to 1 << 15) and rounds by adding half: (B*3735 + G*19235 + R*9798 + 2^14) >> 15.
// (The 14-bit set 1868 / 9617 / 4899 of older OpenCV differs on 43864 of the 2^24 colours; the
// unit test over every colour pins this down.)
SASL_PX_HD uint8_t grey_of(int b, int g, int r) {
  return static_cast<uint8_t>((b * 3735 + g * 19235 + r * 9798 + (1 << 14)) >> 15);
}

// ---------------------------------------------------------------------------------------------
// BGR -> HSV, 8 bit, hue range 180. OpenCV's division tables, hsv_shift 12:
//   sdiv_table[i] = saturate_cast<int>((255 << 12) / (1. * i)), hdiv_table180[i] = saturate_cast<int>((180 << 12) / (6. * i))
// (index 0 holds 0). Filled on the host by fill_hsv_tables() and uploaded for the kernels.
struct HsvTables {
  int sdiv[256];
  int hdiv[256];
};

inline void fill_hsv_tables(HsvTables& t) {
  t.sdiv[0] = t.hdiv[0] = 0;
  for (int i = 1; i < 256; ++i) {
    // saturate_cast<int>(double) is cvRound: nearest, ties to even (no ties occur in these tables).
    t.sdiv[i] = static_cast<int>(__builtin_lrint((255 << 12) / (1. * i)));
    t.hdiv[i] = static_cast<int>(__builtin_lrint((180 << 12) / (6. * i)));
  }
}

struct Hsv {
  int h, s, v;
};

SASL_PX_HD Hsv hsv_of(int b, int g, int r, const int* sdiv, const int* hdiv) {
  const int hsv_shift = 12;
  int v = b, vmin = b;
  v = v > g ? v : g;
  v = v > r ? v : r;
  vmin = vmin < g ? vmin : g;
  vmin = vmin < r ? vmin : r;
  const int diff = v - vmin;  // 0..255: saturate_cast<uchar> is a no-op
  const int vr = v == r ? -1 : 0;
  const int vg = v == g ? -1 : 0;
  const int s = (diff * sdiv[v] + (1 << (hsv_shift - 1))) >> hsv_shift;
  int h = (vr & (g - b)) + (~vr & ((vg & (b - r + 2 * diff)) + ((~vg) & (r - g + 4 * diff))));
  h = (h * hdiv[diff] + (1 << (hsv_shift - 1))) >> hsv_shift;
  h += h < 0 ? 180 : 0;
  return {static_cast<int>(sat_u8(h)), s, v};
}

// ---------------------------------------------------------------------------------------------
// Gaussian mixture background model, one pixel. Port of OpenCV 4.6 MOG2Invoker::operator() for
// nchannels == 3 and detectShadows == false, operation for operation (the order of the float
// operations is the CPU's; see the note at the top). Mode m of the pixel: weight[m], var[m],
// mean[3m .. 3m+2]; nmodes is the pixel's bgmodelUsedModes entry.
constexpr int kMog2Mixtures = 5;  // OpenCV's default nmixtures

struct Mog2Params {
  float alphaT;    // (float) learning rate, 1 / min(2 * nframes, history)
  float alpha1;    // 1.f - alphaT (float)
  float prune;     // float(-learningRate * fCT), fCT = 0.05f, product in double
  float Tb;        // (float) varThreshold
  float TB;        // backgroundRatio 0.9f
  float Tg;        // varThresholdGen 9.f
  float varInit;   // 15.f
  float varMin;    // min(fVarMin, fVarMax) = 4.f
  float varMax;    // max(fVarMin, fVarMax) = 75.f
};

// The values BackgroundSubtractorMOG2::apply(image, mask, learningRate = -1) uses for its
// nframes-th frame (1 = the first), for a model made by createBackgroundSubtractorMOG2(history,
// varThreshold, false) with the other parameters at their defaults. Host only.
inline Mog2Params mog2_params(long long nframes, int history, double var_threshold) {
  // The constructor: history <= 0 -> 500; the threshold arrives as float, is kept as double,
  // and reaches the invoker as float again; <= 0 -> 4 * 4.
  const int hist = history > 0 ? history : 500;
  const float vt = static_cast<float>(var_threshold);
  const double var_threshold_kept = vt > 0 ? static_cast<double>(vt) : static_cast<double>(4.0f * 4.0f);
  const long long twice = 2 * nframes;
  const double learning_rate = 1. / static_cast<double>(twice < hist ? twice : hist);
  const float fCT = 0.05f, var_init = 15.0f, var_min = 4.0f, var_max = 5 * var_init;
  Mog2Params p;
  p.alphaT = static_cast<float>(learning_rate);
  p.alpha1 = 1.f - p.alphaT;
  p.prune = static_cast<float>(-learning_rate * fCT);
  p.Tb = static_cast<float>(var_threshold_kept);
  p.TB = 0.9f;
  p.Tg = 3.0f * 3.0f;
  p.varInit = var_init;
  p.varMin = var_min < var_max ? var_min : var_max;
  p.varMax = var_min < var_max ? var_max : var_min;
  return p;
}

template <typename T>
SASL_PX_HD void px_swap(T& a, T& b) {
  T t = a;
  a = b;
  b = t;
}

// Returns the foreground mask value (0 background, 255 foreground) and updates the model.
SASL_PX_HD uint8_t mog2_apply(const float data[3], float weight[kMog2Mixtures], float var[kMog2Mixtures],
                              float mean[3 * kMog2Mixtures], int& nmodes_io, const Mog2Params& p) {
  const int nmixtures = kMog2Mixtures;
  const float alphaT = p.alphaT, alpha1 = p.alpha1, prune = p.prune;
  bool background = false;
  bool fitsPDF = false;
  int nmodes = nmodes_io;
  float totalWeight = 0.f;

  for (int mode = 0; mode < nmodes; mode++) {
    float* mean_m = mean + 3 * mode;
    float w = fadd(fmul(alpha1, weight[mode]), prune);
    int swap_count = 0;
    if (!fitsPDF) {
      const float v = var[mode];
      float dData[3];
      dData[0] = fsub(mean_m[0], data[0]);
      dData[1] = fsub(mean_m[1], data[1]);
      dData[2] = fsub(mean_m[2], data[2]);
      const float dist2 = fadd(fadd(fmul(dData[0], dData[0]), fmul(dData[1], dData[1])), fmul(dData[2], dData[2]));

      if (totalWeight < p.TB && dist2 < fmul(p.Tb, v)) background = true;

      if (dist2 < fmul(p.Tg, v)) {
        fitsPDF = true;
        w = fadd(w, alphaT);
        const float k = fdiv(alphaT, w);
        for (int c = 0; c < 3; c++) mean_m[c] = fsub(mean_m[c], fmul(k, dData[c]));
        float varnew = fadd(v, fmul(k, fsub(dist2, v)));
        varnew = varnew > p.varMin ? varnew : p.varMin;  // MAX(varnew, varMin)
        varnew = varnew < p.varMax ? varnew : p.varMax;  // MIN(varnew, varMax)
        var[mode] = varnew;

        for (int i = mode; i > 0; i--) {
          if (w < weight[i - 1]) break;
          swap_count++;
          px_swap(weight[i], weight[i - 1]);
          px_swap(var[i], var[i - 1]);
          for (int c = 0; c < 3; c++) px_swap(mean[i * 3 + c], mean[(i - 1) * 3 + c]);
        }
      }
    }

    if (w < -prune) {
      w = 0.0f;
      nmodes--;
    }

    weight[mode - swap_count] = w;
    totalWeight = fadd(totalWeight, w);
  }

  // FLT_EPSILON
  float invWeight = 0.f;
  const float abs_total = totalWeight < 0.f ? -totalWeight : totalWeight;
  if (abs_total > 1.19209290e-07F) invWeight = fdiv(1.f, totalWeight);
  for (int mode = 0; mode < nmodes; mode++) weight[mode] = fmul(weight[mode], invWeight);

  if (!fitsPDF && alphaT > 0.f) {
    const int mode = nmodes == nmixtures ? nmixtures - 1 : nmodes++;
    if (nmodes == 1) {
      weight[mode] = 1.f;
    } else {
      weight[mode] = alphaT;
      for (int i = 0; i < nmodes - 1; i++) weight[i] = fmul(weight[i], alpha1);
    }
    for (int c = 0; c < 3; c++) mean[mode * 3 + c] = data[c];
    var[mode] = p.varInit;

    for (int i = nmodes - 1; i > 0; i--) {
      if (alphaT < weight[i - 1]) break;
      px_swap(weight[i], weight[i - 1]);
      px_swap(var[i], var[i - 1]);
      for (int c = 0; c < 3; c++) px_swap(mean[i * 3 + c], mean[(i - 1) * 3 + c]);
    }
  }

  nmodes_io = nmodes;
  return background ? 0 : 255;
}

// ---------------------------------------------------------------------------------------------
// INTER_AREA, integer ratio (the "fast" area path when both ratios are integers): the block sum
// times the float 1.f / area, rounded with cvRound and saturated. OpenCV's 2x2 case goes through a
// SIMD routine that rounds (sum + 2) >> 2 instead; the backend does not use this function for it.
// (OpenCV 4.6 resizeAreaFast_Invoker, scalar loop: WT sum = int; D[dx] = saturate_cast<uchar>(sum * scale)
// with float scale = 1.f / area.)
SASL_PX_HD uint8_t area_mean(int sum, float inv_area) { return sat_u8(round_even(fmul(static_cast<float>(sum), inv_area))); }

// One output pixel (ox, oy) of that resize: the block_x x block_y block at (ox * block_x, oy * block_y)
// of an 8-bit image with `step` bytes a row, summed in int (at most 255 * area: no overflow below
// 8 million pixels a block), then area_mean. The kernel and the host reference both call this.
SASL_PX_HD uint8_t block_mean(const uint8_t* in, size_t step, int ox, int oy, int block_x, int block_y,
                              float inv_area) {
  int sum = 0;
  for (int y = 0; y < block_y; ++y) {
    const uint8_t* row = in + static_cast<size_t>(oy * block_y + y) * step + static_cast<size_t>(ox) * block_x;
    for (int x = 0; x < block_x; ++x) sum += row[x];
  }
  return area_mean(sum, inv_area);
}

// ---------------------------------------------------------------------------------------------
// INTER_AREA, general downscale (both ratios >= 1, not both integers): OpenCV 4.6 resizeArea_ with
// the weights of computeResizeAreaTab. Along each axis, destination index d covers source
// [d * scale, d * scale + scale) with scale = 1. / (dsize / (double)ssize); its weights are a
// partial first pixel, whole pixels 1 / cell, a partial last pixel (cell: the covered length, at
// most what is left of the source). Each output pixel sums, per source row in order, the row's
// weighted pixels in float (buf += S * alpha), then the rows (sum += beta * buf), and rounds with
// cvRound and saturation. Here one output pixel computes its own weights (in double, as OpenCV
// does, then rounded to float), which is the same table entry for entry.
struct AreaWeights {
  int first = 0, last = 0;           // source indices [first, last] with non-zero weight
  float head = 0, whole = 0, tail = 0;  // weight of `first` when has_head, of inner pixels, of `last` when has_tail
  bool has_head = false, has_tail = false;
};

SASL_PX_HD AreaWeights area_weights(int ssize, double scale, int d) {
  using rn::dadd;
  using rn::ddiv;
  using rn::dmul;
  using rn::dsub;
  const double fs1 = dmul(static_cast<double>(d), scale);
  const double fs2 = dadd(fs1, scale);
  const double left = dsub(static_cast<double>(ssize), fs1);
  const double cell = scale < left ? scale : left;
  int s1 = static_cast<int>(ceil(fs1)), s2 = static_cast<int>(floor(fs2));
  if (s2 > ssize - 1) s2 = ssize - 1;
  if (s1 > s2) s1 = s2;
  AreaWeights w;
  w.whole = static_cast<float>(ddiv(1.0, cell));
  w.has_head = dsub(static_cast<double>(s1), fs1) > 1e-3;
  if (w.has_head) w.head = static_cast<float>(ddiv(dsub(static_cast<double>(s1), fs1), cell));
  w.first = w.has_head ? s1 - 1 : s1;
  const double over = dsub(fs2, static_cast<double>(s2));
  w.has_tail = over > 1e-3;
  if (w.has_tail) {
    double part = over < 1.0 ? over : 1.0;
    if (cell < part) part = cell;
    w.tail = static_cast<float>(ddiv(part, cell));
  }
  w.last = w.has_tail ? s2 : s2 - 1;  // whole pixels are [s1, s2)
  return w;
}

SASL_PX_HD float area_weight(const AreaWeights& w, int s) {
  if (w.has_head && s == w.first) return w.head;
  if (w.has_tail && s == w.last) return w.tail;
  return w.whole;
}

// cv::resize(INTER_AREA) scale for src -> dst pixels along one axis, as cv::resize computes it.
SASL_PX_HD double area_scale(int ssize, int dsize) {
  return rn::ddiv(1.0, rn::ddiv(static_cast<double>(dsize), static_cast<double>(ssize)));
}

// Output pixel (dx, dy) of resizing the region (rx, ry, rw, rh) of an 8-bit image (width x height,
// `step` bytes a row; pixels of the region outside the image count as 0) to dw x dh, on the general
// downscale path. scale_x = area_scale(rw, dw), scale_y = area_scale(rh, dh).
SASL_PX_HD uint8_t general_area_pixel(const uint8_t* img, size_t step, int width, int height, int rx, int ry, int rw,
                                      int rh, double scale_x, double scale_y, int dx, int dy) {
  const AreaWeights wx = area_weights(rw, scale_x, dx), wy = area_weights(rh, scale_y, dy);
  float sum = 0.f;
  for (int sy = wy.first; sy <= wy.last; ++sy) {
    const int y = ry + sy;
    float buf = 0.f;
    if (y >= 0 && y < height) {
      const uint8_t* row = img + static_cast<size_t>(y) * step;
      for (int sx = wx.first; sx <= wx.last; ++sx) {
        const int x = rx + sx;
        const float v = x >= 0 && x < width ? static_cast<float>(row[x]) : 0.f;
        buf = fadd(buf, fmul(v, area_weight(wx, sx)));
      }
    }
    sum = fadd(sum, fmul(area_weight(wy, sy), buf));
  }
  return sat_u8(round_even(sum));
}

// ---------------------------------------------------------------------------------------------
// Running min / max over windows of k = 2r + 1 values along a line of n values (van Herk /
// Gil-Werman). The line is padded with r neutral values on each side (255 for min, 0 for max:
// pixels outside the image are ignored, as OpenCV's erode and dilate do by default), giving a
// padded line P of L = n + k - 1 values, P[q] = line[q - r]. P is cut into segments of k values,
// [s k, s k + k). Within each segment, H holds the suffix extremum and P is overwritten with the
// prefix extremum (G). Output x covers P[x .. x + k - 1] and is op(H[x], G[x + k - 1]): the window
// either is one segment or spans the end of one and the start of the next. Elements sit at
// P[q * stride] so a block can keep several lines (columns) interleaved in shared memory.
template <bool kMax>
SASL_PX_HD uint8_t extremum(uint8_t a, uint8_t b) {
  return kMax ? (a > b ? a : b) : (a < b ? a : b);
}

template <bool kMax>
SASL_PX_HD void vhgw_segment(uint8_t* P, uint8_t* H, int stride, int L, int k, int s) {
  const int q0 = s * k;
  const int q1 = q0 + k < L ? q0 + k : L;  // one past the segment's last value
  uint8_t acc = P[(q1 - 1) * stride];
  H[(q1 - 1) * stride] = acc;
  for (int q = q1 - 2; q >= q0; --q) {
    acc = extremum<kMax>(acc, P[q * stride]);
    H[q * stride] = acc;
  }
  acc = P[q0 * stride];
  for (int q = q0 + 1; q < q1; ++q) {
    acc = extremum<kMax>(acc, P[q * stride]);
    P[q * stride] = acc;
  }
}

template <bool kMax>
SASL_PX_HD uint8_t vhgw_output(const uint8_t* G, const uint8_t* H, int stride, int k, int x) {
  return extremum<kMax>(H[x * stride], G[(x + k - 1) * stride]);
}

// The four morphology steps erode e, open o (erode o, dilate o), dilate d on rectangles, with
// windows clipped to the image, equal erode (e + o - 1) then dilate (o + d - 1): an erosion of an
// erosion by k1 and k2 is one by k1 + k2 - 1 (and likewise for dilation), also with clipped
// windows, because the image is convex along each axis. A side of 0 (step skipped) counts as 1.
SASL_PX_HD int composed_erode_side(int e, int o) { return (e > 0 ? e : 1) + (o > 0 ? o : 1) - 1; }
SASL_PX_HD int composed_dilate_side(int o, int d) { return (o > 0 ? o : 1) + (d > 0 ? d : 1) - 1; }

}  // namespace sasl::px
