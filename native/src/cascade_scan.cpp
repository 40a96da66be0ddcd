// The host Haar cascade scan (cascade_scan.hpp). Moved here from cuda/cascade_xml.cpp so that every
// build has it; the reading, planning and window grid follow OpenCV 4.6, modules/objdetect/src:
// cascadedetect.cpp (Data::read, HaarEvaluator::read/setWindow/computeOptFeatures,
// FeatureEvaluator::updateScaleData/setImage, CascadeClassifierInvoker, detectMultiScaleNoGrouping,
// detectMultiScale, clipObjects), cascadedetect.hpp (predictOrdered, OptFeature::calc, CV_SUM_OFS),
// cascadedetect_convert.cpp (old-format Haar XML).
//
// Compiled with -ffp-contract=off (native/CMakeLists.txt): the window evaluation must round every
// float and double operation on its own, as OpenCV's build does.
#include "sasl/detail/cascade_scan.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define SASL_SCAN_AVX2 1
#endif

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "sasl/error.hpp"

// The interpolation FeatureEvaluator::setImage resizes each scale with. OpenCV 4.6 uses
// INTER_LINEAR_EXACT here (measured: with INTER_LINEAR the raw hits differ on most frames).
#ifndef SASL_CASCADE_RESIZE_INTERPOLATION
#define SASL_CASCADE_RESIZE_INTERPOLATION cv::INTER_LINEAR_EXACT
#endif

namespace sasl::detail::cascade {

// ---------------------------------------------------------------------------------------------
// Reading. The numbers go through cv::FileNode's own conversions ((int), (float), operator>>),
// so they are the values OpenCV's reader produces.

namespace {

[[noreturn]] void bad(const std::string& path, const std::string& what) {
  throw Error("face cascade '" + path + "': " + what);
}

// CascadeClassifierImpl::Data::read and HaarEvaluator::read (new format, written by traincascade).
Cascade read_new_format(const cv::FileNode& root, const std::string& path) {
  static const float THRESHOLD_EPS = 1e-5f;
  Cascade c;
  if (static_cast<std::string>(root["stageType"]) != "BOOST") bad(path, "stageType is not BOOST");
  const std::string feature_type = static_cast<std::string>(root["featureType"]);
  if (feature_type != "HAAR")
    bad(path, "featureType " + feature_type + " is not supported on the GPU (HAAR cascades only)");
  c.win_w = static_cast<int>(root["width"]);
  c.win_h = static_cast<int>(root["height"]);
  if (c.win_w <= 2 || c.win_h <= 2) bad(path, "bad window size");

  const cv::FileNode params = root["featureParams"];
  if (params.empty()) bad(path, "no featureParams");
  const int ncategories = static_cast<int>(params["maxCatCount"]);
  if (ncategories != 0) bad(path, "categorical features are not supported");
  const int node_step = 4;  // 3 + (ncategories > 0 ? subsetSize : 1)

  const cv::FileNode stages = root["stages"];
  if (stages.empty()) bad(path, "no stages");
  for (cv::FileNodeIterator it = stages.begin(); it != stages.end(); ++it) {
    const cv::FileNode fns = *it;
    Stage stage;
    stage.threshold = static_cast<float>(fns["stageThreshold"]) - THRESHOLD_EPS;
    const cv::FileNode weaks = fns["weakClassifiers"];
    if (weaks.empty()) bad(path, "a stage without weak classifiers");
    stage.first_tree = static_cast<int>(c.trees.size());
    stage.ntrees = static_cast<int>(weaks.size());
    for (cv::FileNodeIterator wit = weaks.begin(); wit != weaks.end(); ++wit) {
      const cv::FileNode fnw = *wit;
      const cv::FileNode internal = fnw["internalNodes"], leaf_values = fnw["leafValues"];
      if (internal.empty() || leaf_values.empty()) bad(path, "a weak classifier without nodes or leaves");
      const int node_count = static_cast<int>(internal.size()) / node_step;
      if (node_count < 1 || static_cast<int>(internal.size()) != node_count * node_step)
        bad(path, "internalNodes is not a multiple of 4 values");
      Tree tree{static_cast<int>(c.nodes.size()), static_cast<int>(c.leaves.size())};
      c.trees.push_back(tree);
      for (cv::FileNodeIterator nit = internal.begin(); nit != internal.end();) {
        Node node;
        node.left = static_cast<int>(*nit); ++nit;
        node.right = static_cast<int>(*nit); ++nit;
        node.feature = static_cast<int>(*nit); ++nit;
        node.threshold = static_cast<float>(*nit); ++nit;
        c.nodes.push_back(node);
      }
      for (cv::FileNodeIterator lit = leaf_values.begin(); lit != leaf_values.end(); ++lit)
        c.leaves.push_back(static_cast<float>(*lit));
      // The walk must stay inside this tree: child node indices and leaf indices in range.
      const int n_leaves = static_cast<int>(c.leaves.size()) - tree.leaf_offset;
      for (int k = tree.node_offset; k < static_cast<int>(c.nodes.size()); ++k)
        for (int child : {c.nodes[k].left, c.nodes[k].right})
          if ((child > 0 && child >= node_count) || (child <= 0 && -child >= n_leaves))
            bad(path, "a tree node points outside its tree");
    }
    c.stages.push_back(stage);
  }

  const cv::FileNode features = root["features"];
  if (features.empty()) bad(path, "no features");
  for (cv::FileNodeIterator it = features.begin(); it != features.end(); ++it) {
    const cv::FileNode node = *it;
    FeatureRects f{};
    const cv::FileNode rects = node["rects"];
    int ri = 0;
    for (cv::FileNodeIterator rit = rects.begin(); rit != rects.end(); ++rit, ++ri) {
      if (ri >= 3) bad(path, "a feature with more than 3 rectangles");
      cv::FileNodeIterator it2 = (*rit).begin();
      it2 >> f.x[ri] >> f.y[ri] >> f.w[ri] >> f.h[ri] >> f.weight[ri];
    }
    if (static_cast<int>(node["tilted"]) != 0) bad(path, "tilted Haar features are not supported on the GPU");
    for (int r = 0; r < 3; ++r)
      if (f.weight[r] != 0.f &&
          (f.x[r] < 0 || f.y[r] < 0 || f.w[r] < 0 || f.h[r] < 0 || f.x[r] + f.w[r] > c.win_w || f.y[r] + f.h[r] > c.win_h))
        bad(path, "a feature rectangle outside the window");
    c.features.push_back(f);
  }
  for (const Node& n : c.nodes)
    if (n.feature < 0 || n.feature >= static_cast<int>(c.features.size())) bad(path, "a node uses a missing feature");
  return c;
}

// The old Haar format (opencv-haar-classifier), converted as cascadedetect_convert.cpp does: one
// feature per node, leaves numbered in the order they appear, the third rectangle dropped when
// its weight is below FLT_EPSILON, then read back as the new format would be.
Cascade read_old_format(const cv::FileNode& root, const std::string& path) {
  static const float THRESHOLD_EPS = 1e-5f;
  Cascade c;
  const cv::FileNode size = root["size"];
  if (size.empty() || size.size() < 2) bad(path, "neither a new-format nor an old-format cascade");
  c.win_w = static_cast<int>(size[0]);
  c.win_h = static_cast<int>(size[1]);
  if (c.win_w <= 2 || c.win_h <= 2) bad(path, "bad window size");
  const cv::FileNode stages = root["stages"];
  if (stages.empty()) bad(path, "no stages");
  for (size_t i = 0; i < stages.size(); ++i) {
    const cv::FileNode stage_node = stages[static_cast<int>(i)];
    Stage stage;
    // written as a double, read back with (float) - THRESHOLD_EPS
    stage.threshold = static_cast<float>(static_cast<double>(stage_node["stage_threshold"])) - THRESHOLD_EPS;
    const cv::FileNode trees = stage_node["trees"];
    stage.first_tree = static_cast<int>(c.trees.size());
    stage.ntrees = static_cast<int>(trees.size());
    if (stage.ntrees == 0) bad(path, "a stage without trees");
    for (size_t j = 0; j < trees.size(); ++j) {
      const cv::FileNode tree_node = trees[static_cast<int>(j)];
      Tree tree{static_cast<int>(c.nodes.size()), static_cast<int>(c.leaves.size())};
      int n_leaves = 0;
      const int node_count = static_cast<int>(tree_node.size());
      for (int n = 0; n < node_count; ++n) {
        const cv::FileNode nnode = tree_node[n];
        const cv::FileNode fnode = nnode["feature"];
        FeatureRects f{};
        if (static_cast<int>(fnode["tilted"]) != 0) bad(path, "tilted Haar features are not supported on the GPU");
        const cv::FileNode rects = fnode["rects"];
        if (rects.size() > 3) bad(path, "a feature with more than 3 rectangles");
        for (size_t k = 0; k < rects.size(); ++k) {
          const cv::FileNode r = rects[static_cast<int>(k)];
          f.x[k] = static_cast<int>(r[0]);
          f.y[k] = static_cast<int>(r[1]);
          f.w[k] = static_cast<int>(r[2]);
          f.h[k] = static_cast<int>(r[3]);
          f.weight[k] = static_cast<float>(r[4]);
        }
        if (std::fabs(f.weight[2]) < FLT_EPSILON) {  // not written by the converter: read back as Rect(), 0
          f.x[2] = f.y[2] = f.w[2] = f.h[2] = 0;
          f.weight[2] = 0.f;
        }
        Node node;
        node.feature = static_cast<int>(c.features.size());
        c.features.push_back(f);
        node.threshold = static_cast<float>(nnode["threshold"]);
        const cv::FileNode left_val = nnode["left_val"], right_val = nnode["right_val"];
        if (!left_val.empty()) {
          node.left = -n_leaves++;
          c.leaves.push_back(static_cast<float>(left_val));
        } else {
          node.left = static_cast<int>(nnode["left_node"]);
        }
        if (!right_val.empty()) {
          node.right = -n_leaves++;
          c.leaves.push_back(static_cast<float>(right_val));
        } else {
          node.right = static_cast<int>(nnode["right_node"]);
        }
        c.nodes.push_back(node);
      }
      if (node_count == 0) bad(path, "an empty tree");
      for (int k = tree.node_offset; k < static_cast<int>(c.nodes.size()); ++k)
        for (int child : {c.nodes[k].left, c.nodes[k].right})
          if ((child > 0 && child >= node_count) || (child <= 0 && -child >= n_leaves))
            bad(path, "a tree node points outside its tree");
      c.trees.push_back(tree);
    }
    c.stages.push_back(stage);
  }
  for (const FeatureRects& f : c.features)
    for (int r = 0; r < 3; ++r)
      if (f.weight[r] != 0.f &&
          (f.x[r] < 0 || f.y[r] < 0 || f.w[r] < 0 || f.h[r] < 0 || f.x[r] + f.w[r] > c.win_w || f.y[r] + f.h[r] > c.win_h))
        bad(path, "a feature rectangle outside the window");
  return c;
}

}  // namespace

Cascade read_cascade(const std::string& path) {
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) bad(path, "cannot open it");
  } catch (const cv::Exception& e) {
    bad(path, std::string("cannot parse it: ") + e.what());
  }
  try {
    const cv::FileNode root = fs.getFirstTopLevelNode();
    if (root.empty()) bad(path, "empty");
    if (!root["stageType"].empty()) return read_new_format(root, path);
    return read_old_format(root, path);
  } catch (const cv::Exception& e) {
    bad(path, std::string("cannot read it: ") + e.what());
  }
}

// ---------------------------------------------------------------------------------------------
// Scale plan: detectMultiScaleNoGrouping (scale list), FeatureEvaluator::updateScaleData (sizes,
// ystep) and the stripes of the parallel loop (which rows get scanned).

std::vector<Layer> plan_layers(cv::Size imgsz, const Cascade& c, double scale_factor, cv::Size min_size,
                               cv::Size max_size) {
  const cv::Size win(c.win_w, c.win_h);
  if (max_size.height == 0 || max_size.width == 0) max_size = imgsz;
  std::vector<Layer> layers;
  if (imgsz.height < win.height || imgsz.width < win.width) return layers;

  std::vector<float> all_scales, scales;
  for (double factor = 1;; factor *= scale_factor) {
    const cv::Size ws(cvRound(win.width * factor), cvRound(win.height * factor));
    if (ws.width > imgsz.width || ws.height > imgsz.height) break;
    all_scales.push_back(static_cast<float>(factor));
  }
  for (size_t i = 0; i < all_scales.size(); ++i) {
    const cv::Size ws(cvRound(win.width * all_scales[i]), cvRound(win.height * all_scales[i]));
    if (ws.width > max_size.width || ws.height > max_size.height) break;
    if (ws.width < min_size.width || ws.height < min_size.height) continue;
    scales.push_back(all_scales[i]);
  }
  // minSize == maxSize between two scales: the closest scale (L2 on the window size).
  if (scales.empty() && !all_scales.empty()) {
    std::vector<double> distances;
    for (size_t v = 0; v < all_scales.size(); ++v) {
      const cv::Size ws(cvRound(win.width * all_scales[v]), cvRound(win.height * all_scales[v]));
      const double d = (min_size.width - ws.width) * (min_size.width - ws.width) +
                       (min_size.height - ws.height) * (min_size.height - ws.height);
      distances.push_back(d);
    }
    size_t best = 0;
    for (size_t i = 0; i < distances.size(); ++i)
      if (distances[best] > distances[i]) best = i;
    scales.push_back(all_scales[best]);
  }

  for (float sc : scales) {
    Layer l;
    l.scale = sc;
    l.w = cvRound(imgsz.width / sc);
    l.h = cvRound(imgsz.height / sc);
    l.ystep = sc >= 2 ? 1 : 2;
    l.work_w = std::max(l.w + 1 - win.width, 0);
    l.work_h = std::max(l.h + 1 - win.height, 0);
    l.win_w = cvRound(win.width * sc);
    l.win_h = cvRound(win.height * sc);
    layers.push_back(l);
  }
  if (layers.empty()) return layers;
  const int nstripes = cvCeil(layers[0].work_w / 32.);
  for (Layer& l : layers) {
    const int stripe = std::max((l.work_h / l.ystep + nstripes - 1) / std::max(nstripes, 1), 1) * l.ystep;
    l.y_limit = nstripes > 0 ? std::min(nstripes * stripe, l.work_h) : 0;
  }
  return layers;
}

// CascadeClassifierInvoker's rectangle for a hit.
cv::Rect hit_rect(const Layer& l, int x, int y) {
  const float s = l.scale;
  return cv::Rect(cvRound(x * s), cvRound(y * s), l.win_w, l.win_h);
}

void resize_layer(const cv::Mat& grey, const Layer& l, cv::Mat& dst) {
  // FeatureEvaluator::setImage: resize(image, dst, dst.size(), 1. / s.scale, 1. / s.scale, ...)
  cv::resize(grey, dst, dst.size(), 1. / l.scale, 1. / l.scale, SASL_CASCADE_RESIZE_INTERPOLATION);
}


std::vector<cv::Rect> group_hits(std::vector<cv::Rect> hits, int min_neighbors, cv::Size image_size) {
  // detectMultiScale: groupRectangles(objects, minNeighbors, GROUP_EPS = 0.2), then clipObjects.
  cv::groupRectangles(hits, min_neighbors, 0.2);
  const cv::Rect frame(0, 0, image_size.width, image_size.height);
  std::vector<cv::Rect> out;
  out.reserve(hits.size());
  for (const cv::Rect& r : hits) {
    const cv::Rect clipped = frame & r;
    if (clipped.area() > 0) out.push_back(clipped);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Scanning

namespace {

#ifdef SASL_SCAN_AVX2
#define SASL_AVX2 __attribute__((target("avx2"))) inline

SASL_AVX2 __m256i load8(const void* p, int ofs) {
  return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(static_cast<const int*>(p) + ofs));
}
// p[o0] - p[o1] - p[o2] + p[o3] for eight neighbouring windows, wrapping as the scalar code's ints
SASL_AVX2 __m256i corners8(const void* p, const int o[4]) {
  return _mm256_add_epi32(_mm256_sub_epi32(_mm256_sub_epi32(load8(p, o[0]), load8(p, o[1])), load8(p, o[2])),
                          load8(p, o[3]));
}
// OptFeature::calc * varianceNormFactor
SASL_AVX2 __m256 value8(const View& c, const Node& node, const int* sum, __m256 vnf) {
  const OptFeature& f = c.features[node.feature];
  __m256 ret = _mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(f.weight[0]), _mm256_cvtepi32_ps(corners8(sum, f.ofs[0]))),
                             _mm256_mul_ps(_mm256_set1_ps(f.weight[1]), _mm256_cvtepi32_ps(corners8(sum, f.ofs[1]))));
  if (f.weight[2] != 0.0f)
    ret = _mm256_add_ps(ret, _mm256_mul_ps(_mm256_set1_ps(f.weight[2]), _mm256_cvtepi32_ps(corners8(sum, f.ofs[2]))));
  return _mm256_mul_ps(ret, vnf);
}
// idx = val < threshold ? left : right, per lane
SASL_AVX2 __m256i branch8(const View& c, const Node& node, const int* sum, __m256 vnf) {
  const __m256 less = _mm256_cmp_ps(value8(c, node, sum, vnf), _mm256_set1_ps(node.threshold), _CMP_LT_OQ);
  return _mm256_blendv_epi8(_mm256_set1_epi32(node.right), _mm256_set1_epi32(node.left), _mm256_castps_si256(less));
}

// evaluate_window for the 8 windows at sum + 0 .. 7 and sq + 0 .. 7 (eight neighbouring positions
// of a row scanned with ystep 1), lane by lane the very operations of the scalar port: vector
// lanes round float and double arithmetic as scalar SSE does, the conversions round to nearest as
// theirs, and nothing is fused (this target has no FMA; the file is built with -ffp-contract=off).
// A lane stays in the loop after its window is decided (masked), so the eight cost what the
// deepest of them costs: near a face, where this matters, neighbouring windows go about as deep.
__attribute__((target("avx2"))) void evaluate_8(const View& c, const int* sum, const uint32_t* sq, int out[8]) {
  // HaarEvaluator::setWindow, in two halves of four doubles.
  const __m256i valsum = corners8(sum, c.nofs), valsqsum = corners8(sq, c.nofs);
  const __m256d area = _mm256_set1_pd(c.area), two32 = _mm256_set1_pd(4294967296.0), zero = _mm256_setzero_pd();
  __m128 vnf_half[2];
  int valid = 0;
  for (int h = 0; h < 2; ++h) {
    const __m128i s32 = h ? _mm256_extracti128_si256(valsum, 1) : _mm256_castsi256_si128(valsum);
    const __m128i q32 = h ? _mm256_extracti128_si256(valsqsum, 1) : _mm256_castsi256_si128(valsqsum);
    const __m256d sd = _mm256_cvtepi32_pd(s32);
    __m256d qd = _mm256_cvtepi32_pd(q32);  // as signed; the unsigned value is 2^32 more where negative
    qd = _mm256_add_pd(qd, _mm256_and_pd(_mm256_cmp_pd(qd, zero, _CMP_LT_OQ), two32));
    const __m256d nf = _mm256_sub_pd(_mm256_mul_pd(area, qd), _mm256_mul_pd(sd, sd));
    const __m256d positive = _mm256_cmp_pd(nf, zero, _CMP_GT_OQ);
    const __m128 vnf = _mm256_cvtpd_ps(_mm256_div_pd(_mm256_set1_pd(1.), _mm256_sqrt_pd(nf)));
    const __m256d small = _mm256_cmp_pd(_mm256_mul_pd(area, _mm256_cvtps_pd(vnf)), _mm256_set1_pd(1e-1), _CMP_LT_OQ);
    valid |= _mm256_movemask_pd(_mm256_and_pd(positive, small)) << (4 * h);
    vnf_half[h] = vnf;
  }
  const __m256 vnf = _mm256_set_m128(vnf_half[1], vnf_half[0]);
  for (int i = 0; i < 8; ++i) out[i] = -1;  // setWindow refuses the window
  int alive = valid;
  if (!alive) return;

  // predictOrdered: the trees of a stage in order, each lane walking its own path.
  for (int si = 0; si < c.nstages; ++si) {
    const Stage stage = c.stages[si];
    const __m256i alive_lanes = _mm256_setr_epi32(alive & 1 ? -1 : 0, alive & 2 ? -1 : 0, alive & 4 ? -1 : 0,
                                                  alive & 8 ? -1 : 0, alive & 16 ? -1 : 0, alive & 32 ? -1 : 0,
                                                  alive & 64 ? -1 : 0, alive & 128 ? -1 : 0);
    __m256d stage_sum[2] = {zero, zero};
    for (int wi = 0; wi < stage.ntrees; ++wi) {
      const Tree tree = c.trees[stage.first_tree + wi];
      // Lanes decided earlier sit on leaf 0, whose value they then add but never use.
      __m256i idx = _mm256_and_si256(branch8(c, c.nodes[tree.node_offset], sum, vnf), alive_lanes);
      for (;;) {
        const int at_node = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpgt_epi32(idx, _mm256_setzero_si256())));
        if (!at_node) break;  // every lane at a leaf
        alignas(32) int lanes[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), idx);
        const int k = lanes[__builtin_ctz(static_cast<unsigned>(at_node))];  // the lanes at node k go on
        const __m256i here = _mm256_cmpeq_epi32(idx, _mm256_set1_epi32(k));
        idx = _mm256_blendv_epi8(idx, branch8(c, c.nodes[tree.node_offset + k], sum, vnf), here);
      }
      const __m256 leaf = _mm256_i32gather_ps(c.leaves + tree.leaf_offset, _mm256_sub_epi32(_mm256_setzero_si256(), idx), 4);
      stage_sum[0] = _mm256_add_pd(stage_sum[0], _mm256_cvtps_pd(_mm256_castps256_ps128(leaf)));
      stage_sum[1] = _mm256_add_pd(stage_sum[1], _mm256_cvtps_pd(_mm256_extractf128_ps(leaf, 1)));
    }
    const __m256d threshold = _mm256_set1_pd(static_cast<double>(stage.threshold));
    const int rejected = (_mm256_movemask_pd(_mm256_cmp_pd(stage_sum[0], threshold, _CMP_LT_OQ)) |
                          _mm256_movemask_pd(_mm256_cmp_pd(stage_sum[1], threshold, _CMP_LT_OQ)) << 4) &
                         alive;
    for (int i = 0; i < 8; ++i)
      if (rejected >> i & 1) out[i] = -si;
    alive &= ~rejected;
    if (!alive) return;
  }
  for (int i = 0; i < 8; ++i)
    if (alive >> i & 1) out[i] = 1;
}

bool have_avx2() {
  static const bool yes = __builtin_cpu_supports("avx2");
  return yes;
}
#undef SASL_AVX2
#endif

// evaluate_window's result for positions x_from, x_from + step, ... < x_end of one row into out
// (out[k] for x_from + k * step).
void row_results(const View& view, const int* srow, const uint32_t* qrow, int x_from, int x_end, int step,
                 std::vector<int>& out) {
  out.clear();
#ifdef SASL_SCAN_AVX2
  if (step == 1 && x_end - x_from >= 8 && have_avx2()) {
    out.resize(static_cast<size_t>(x_end - x_from));
    int x = x_from;
    for (; x + 8 <= x_end; x += 8) evaluate_8(view, srow + x, qrow + x, out.data() + (x - x_from));
    if (x < x_end) evaluate_8(view, srow + x_end - 8, qrow + x_end - 8, out.data() + (x_end - 8 - x_from));  // the tail, overlapping
    return;
  }
#endif
  for (int x = x_from; x < x_end; x += step) out.push_back(evaluate_window(view, srow + x, qrow + x));
}

// Where replaying the whole-frame scan's rule for a row can begin so that it stands where the
// whole-frame scan stands at x_lo. That scan evaluates x unless it evaluated x - step and the first
// stage rejected it there (result 0); so a position after one with a non-zero result is always
// evaluated, and the nearest such one left of x_lo (or the row start) is a safe beginning. Returns
// that position; results[k] then holds the result at it + k * step, up to x_end.
//
// Mostly it need not look left at all. The scan evaluates x_lo - step or x_lo (it never skips two
// in a row), and from either on it evaluates every position that follows a non-zero result. So
// where the first non-zero result from x_lo - step on is a rejection (negative), the positions
// before it hold no hit whichever of them the scan evaluates, and the scan evaluates the one after
// it: starting there gives exactly the scan's hits (and with no non-zero result at all there are no
// hits either way). Only a hit as the first non-zero result depends on whether the scan evaluates
// it, which the row's positions to the left decide.
int replay_start(const View& view, const int* srow, const uint32_t* qrow, int x_lo, int x_end, int step,
                 std::vector<int>& results, std::vector<int>& chunk) {
  if (x_lo >= step) {
    const int from = x_lo - step;
    row_results(view, srow, qrow, from, x_end, step, results);
    size_t k = 0;
    while (k < results.size() && results[k] == 0) ++k;
    if (k == results.size()) return from;  // all rejected at the first stage: no hits either way
    if (results[k] < 0) {
      results.erase(results.begin(), results.begin() + static_cast<long>(k));
      return from + static_cast<int>(k) * step;
    }
    results.erase(results.begin());  // the results from x_lo on, for the walk leftwards
  } else {
    row_results(view, srow, qrow, x_lo, x_end, step, results);
  }
  // Leftwards eight positions at a time (what the vector path evaluates in one go).
  for (int to = x_lo; to > 0;) {
    const int from = std::max(0, to - 8 * step);
    row_results(view, srow, qrow, from, to, step, chunk);
    int start = from;  // the row start, where the scan begins, unless a non-zero result comes first
    for (int p = to - step; p >= from; p -= step)
      if (chunk[static_cast<size_t>((p - from) / step)] != 0) {
        start = p + step;
        break;
      }
    results.insert(results.begin(), chunk.begin() + (start - from) / step, chunk.end());
    if (start > from || from == 0) return start;
    to = from;
  }
  return 0;
}

// Window positions [lo, end) in layer pixels along one axis whose windows (win layer pixels long)
// lie inside [a, b) frame pixels; an edge on the frame border (a <= 0, b >= frame_len) takes in the
// layer up to its limit. lo is rounded up to the scan grid (multiples of step).
void window_range(int a, int b, int frame_len, float scale, int win, int limit, int step, int& lo, int& end) {
  lo = a <= 0 ? 0 : static_cast<int>(std::ceil(a / scale));
  lo = (lo + step - 1) / step * step;
  end = b >= frame_len ? limit : std::min(limit, static_cast<int>(std::floor(b / scale)) - win + 1);
}

}  // namespace

void scan_layer_part(const Cascade& c, cv::Size frame, const cv::Mat& resized, const Layer& l, const cv::Rect& region,
                     int part, int parts, ScanBuffers& buf, std::vector<cv::Rect>& hits) {
  if (parts < 1 || part < 0 || part >= parts) throw Error("face detection: bad scan part");
  if (resized.rows != l.h || resized.cols != l.w || resized.type() != CV_8U)
    throw Error("face detection: the resized layer does not match its plan");
  int x_lo, x_end, y_lo, y_end;
  window_range(region.x, region.x + region.width, frame.width, l.scale, c.win_w, l.work_w, l.ystep, x_lo, x_end);
  window_range(region.y, region.y + region.height, frame.height, l.scale, c.win_h, l.y_limit, l.ystep, y_lo, y_end);
  if (x_lo >= x_end || y_lo >= y_end) return;
  // This part's window rows: a contiguous run of the layer's rows (y_lo, y_lo + ystep, ...).
  const long rows = (y_end - y_lo + l.ystep - 1) / l.ystep;
  const int first = y_lo + static_cast<int>(rows * part / parts) * l.ystep;
  const int last = std::min(y_end, y_lo + static_cast<int>(rows * (part + 1) / parts) * l.ystep);
  if (first >= last) return;

  // HaarEvaluator::computeChannels integrates the whole layer; the rows the windows cover are
  // enough, since a window's sums are differences of its own corners (exact integers; the
  // squared sums wrap modulo 2^32 as OpenCV's int32 ones do, so the differences agree too).
  const int row0 = first, row_end = std::min(l.h, last - 1 + c.win_h);
  cv::integral(resized.rowRange(row0, row_end), buf.sum, buf.sqsum, CV_32S, CV_32S);
  const int step = static_cast<int>(buf.sum.step1());
  if (static_cast<int>(buf.sqsum.step1()) != step) throw Error("face detection: integral images differ in layout");
  if (step != buf.features_step) {
    buf.features = c.offsets(step);
    buf.features_step = step;
  }
  View view{c.stages.data(), static_cast<int>(c.stages.size()), c.trees.data(), c.nodes.data(), c.leaves.data(),
            buf.features.data(), {0, 0, 0, 0}, c.normrect_area()};
  c.normrect_offsets(step, view.nofs);

  // CascadeClassifierInvoker::operator(), the rows in order.
  for (int y = first; y < last; y += l.ystep) {
    const int* srow = buf.sum.ptr<int>(y - row0);
    const uint32_t* qrow = reinterpret_cast<const uint32_t*>(buf.sqsum.ptr<int>(y - row0));
    const int start = replay_start(view, srow, qrow, x_lo, x_end, l.ystep, buf.results, buf.chunk);
    for (int x = start; x < x_end; x += l.ystep) {
      const int result = buf.results[static_cast<size_t>((x - start) / l.ystep)];
      if (result > 0 && x >= x_lo) hits.push_back(hit_rect(l, x, y));
      if (result == 0) x += l.ystep;
    }
  }
}

bool layer_touches(const Cascade& c, cv::Size frame, const Layer& l, const cv::Rect& region) {
  int x_lo, x_end, y_lo, y_end;
  window_range(region.x, region.x + region.width, frame.width, l.scale, c.win_w, l.work_w, l.ystep, x_lo, x_end);
  window_range(region.y, region.y + region.height, frame.height, l.scale, c.win_h, l.y_limit, l.ystep, y_lo, y_end);
  return x_lo < x_end && y_lo < y_end;
}

void scan_layers(const Cascade& c, const cv::Mat& grey, const std::vector<Layer>& layers, const cv::Rect& region,
                 ScanBuffers& buf, std::vector<cv::Rect>& hits) {
  for (const Layer& l : layers) {
    if (!layer_touches(c, grey.size(), l, region)) continue;
    buf.resized.create(l.h, l.w, CV_8U);
    resize_layer(grey, l, buf.resized);
    scan_layer_part(c, grey.size(), buf.resized, l, region, 0, 1, buf, hits);
  }
}

}  // namespace sasl::detail::cascade
