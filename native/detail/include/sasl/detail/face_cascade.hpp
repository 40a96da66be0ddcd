// A Haar cascade in flat arrays and the evaluation of one detection window, written once for the
// host cascade scan (cascade_scan.hpp, the CPU backend's face search) and the CUDA kernel
// (cuda/face_detect.cu).
//
// Everything here mirrors OpenCV 4.6's CPU path (modules/objdetect/src/cascadedetect.{hpp,cpp}):
// HaarEvaluator::setWindow (variance normalisation), HaarEvaluator::OptFeature::calc and
// predictOrdered (boosted trees, early exit per stage). The arithmetic is spelled out operation by
// operation with explicitly rounded intrinsics on the device, so that nvcc cannot fuse a multiply
// and an add into an FMA: the GPU then computes bit for bit what the x86-64 build of OpenCV
// computes (SSE scalar float and double, no FMA in its baseline build).
//
// No CUDA or OpenCV headers: this file compiles with g++ and nvcc alike.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sasl/detail/rounded_math.hpp"

#if defined(__CUDACC__)
#define SASL_HD __host__ __device__ __forceinline__
#else
#define SASL_HD inline
#endif

namespace sasl::detail::cascade {

// OpenCV: CascadeClassifierImpl::Data::Stage, with the threshold already lowered by
// THRESHOLD_EPS = 1e-5f in float, as Data::read does.
struct Stage {
  int first_tree;
  int ntrees;
  float threshold;
};

// One weak classifier (a small tree). OpenCV walks it with running counters nodeOfs/leafOfs;
// these are their values at the start of the tree.
struct Tree {
  int node_offset;
  int leaf_offset;
};

// OpenCV: Data::DTreeNode. left/right > 0: index of the next node within the tree;
// <= 0: minus the index of a leaf within the tree.
struct Node {
  int feature;
  float threshold;
  int left;
  int right;
};

// OpenCV: HaarEvaluator::OptFeature. Offsets (in elements) of the four corners of each rectangle
// from the window's top-left corner in an integral image with a given row stride.
struct OptFeature {
  int ofs[3][4];
  float weight[3];
};

// What evaluate_window needs, as raw pointers (host memory for the host port, device memory for
// the kernel).
struct View {
  const Stage* stages;
  int nstages;
  const Tree* trees;
  const Node* nodes;
  const float* leaves;
  const OptFeature* features;  // offsets for the stride of the integral images in use
  int nofs[4];                 // corners of normrect = (1, 1, w-2, h-2) for that stride
  double area;                 // normrect.area()
};

// The result codes of CascadeClassifierImpl::runAt: 1 = accepted by every stage, -si = rejected by
// stage si (so 0 = rejected by the first stage, which makes the scan skip the next position),
// -1 also when setWindow refuses the window (flat, low-contrast patch).
// `sum` and `sq` point at the window's top-left corner in the sum and squared-sum integrals.
SASL_HD int evaluate_window(const View& c, const int* sum, const uint32_t* sq) {
  // HaarEvaluator::setWindow
  const int valsum = sum[c.nofs[0]] - sum[c.nofs[1]] - sum[c.nofs[2]] + sum[c.nofs[3]];
  // OpenCV sums the squares in int32 (wrapping) and casts the window difference to unsigned;
  // unsigned arithmetic gives the same bits.
  const uint32_t valsqsum = sq[c.nofs[0]] - sq[c.nofs[1]] - sq[c.nofs[2]] + sq[c.nofs[3]];
  double nf = rn::dsub(rn::dmul(c.area, static_cast<double>(valsqsum)),
                    rn::dmul(static_cast<double>(valsum), static_cast<double>(valsum)));
  if (!(nf > 0.)) return -1;  // varianceNormFactor = 1, setWindow returns false
  nf = rn::dsqrt(nf);
  const float vnf = static_cast<float>(rn::ddiv(1., nf));
  if (!(rn::dmul(c.area, static_cast<double>(vnf)) < 1e-1)) return -1;

  // predictOrdered<HaarEvaluator>
  for (int si = 0; si < c.nstages; ++si) {
    const Stage stage = c.stages[si];
    double stage_sum = 0;
    for (int wi = 0; wi < stage.ntrees; ++wi) {
      const Tree tree = c.trees[stage.first_tree + wi];
      int idx = 0;
      do {
        const Node node = c.nodes[tree.node_offset + idx];
        const OptFeature& f = c.features[node.feature];
        // OptFeature::calc: weight * (int rectangle sum), in float
        const float s0 = static_cast<float>(sum[f.ofs[0][0]] - sum[f.ofs[0][1]] - sum[f.ofs[0][2]] + sum[f.ofs[0][3]]);
        const float s1 = static_cast<float>(sum[f.ofs[1][0]] - sum[f.ofs[1][1]] - sum[f.ofs[1][2]] + sum[f.ofs[1][3]]);
        float ret = rn::fadd(rn::fmul(f.weight[0], s0), rn::fmul(f.weight[1], s1));
        if (f.weight[2] != 0.0f) {
          const float s2 = static_cast<float>(sum[f.ofs[2][0]] - sum[f.ofs[2][1]] - sum[f.ofs[2][2]] + sum[f.ofs[2][3]]);
          ret = rn::fadd(ret, rn::fmul(f.weight[2], s2));
        }
        const float val = rn::fmul(ret, vnf);  // HaarEvaluator::operator(): calc * varianceNormFactor
        idx = val < node.threshold ? node.left : node.right;
      } while (idx > 0);
      stage_sum = rn::dadd(stage_sum, static_cast<double>(c.leaves[tree.leaf_offset - idx]));
    }
    if (stage_sum < static_cast<double>(stage.threshold)) return -si;
  }
  return 1;
}

// ---------------------------------------------------------------------------------------------
// Host-side pieces shared by the host scan (cascade_scan.cpp), the GPU detector's host half
// (cuda/cascade_xml.cpp) and its GPU runner (cuda/face_detect.cu). Host code only below.

// A Haar feature as read from the XML: up to three weighted rectangles in window coordinates.
struct FeatureRects {
  int x[3], y[3], w[3], h[3];
  float weight[3];
};

// The cascade, as CascadeClassifierImpl::Data and HaarEvaluator hold it after reading.
struct Cascade {
  int win_w = 0, win_h = 0;  // origWinSize
  std::vector<Stage> stages;
  std::vector<Tree> trees;
  std::vector<Node> nodes;
  std::vector<float> leaves;
  std::vector<FeatureRects> features;

  // HaarEvaluator::computeOptFeatures (OptFeature::setOffsets with CV_SUM_OFS) for integral
  // images with row stride `step` (elements).
  std::vector<OptFeature> offsets(int step) const {
    std::vector<OptFeature> out(features.size());
    for (size_t i = 0; i < features.size(); ++i)
      for (int r = 0; r < 3; ++r) {
        out[i].weight[r] = features[i].weight[r];
        sum_ofs(features[i].x[r], features[i].y[r], features[i].w[r], features[i].h[r], step, out[i].ofs[r]);
      }
    return out;
  }
  // normrect = (1, 1, win_w - 2, win_h - 2), as HaarEvaluator::read sets it.
  void normrect_offsets(int step, int nofs[4]) const { sum_ofs(1, 1, win_w - 2, win_h - 2, step, nofs); }
  double normrect_area() const { return static_cast<double>(win_w - 2) * (win_h - 2); }

 private:
  static void sum_ofs(int x, int y, int w, int h, int step, int ofs[4]) {
    ofs[0] = x + step * y;
    ofs[1] = x + w + step * y;
    ofs[2] = x + step * (y + h);
    ofs[3] = x + w + step * (y + h);
  }
};

// One scale of the search, as FeatureEvaluator::updateScaleData and detectMultiScaleNoGrouping
// set it up: the image resized to w x h, windows at x = 0, ystep, ... < work_w and
// y = 0, ystep, ... < y_limit (the rows the stripes of the parallel loop cover).
struct Layer {
  float scale;
  int w, h;
  int ystep;
  int work_w, work_h;
  int y_limit;
  int win_w, win_h;  // window size in input pixels: cvRound(origWinSize * scale)
};

struct Hit {
  int layer, x, y;  // window position in the layer's (resized) pixels
};

}  // namespace sasl::detail::cascade
