// The host half of the GPU face detector: reading OpenCV cascade XML, planning the scales and
// window grid exactly as OpenCV 4.6's CascadeClassifierImpl::detectMultiScaleNoGrouping does, the
// host port of OpenCV's CPU scan, and CascadeDetector itself (face_detect.hpp).
//
// References (OpenCV 4.6, modules/objdetect/src): cascadedetect.cpp (Data::read,
// HaarEvaluator::read/setWindow/computeOptFeatures, FeatureEvaluator::updateScaleData/setImage,
// CascadeClassifierInvoker, detectMultiScaleNoGrouping, detectMultiScale, clipObjects),
// cascadedetect.hpp (predictOrdered, OptFeature::calc, CV_SUM_OFS), cascadedetect_convert.cpp
// (old-format Haar XML).
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <mutex>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "face_cascade.hpp"
#include "face_detect.hpp"
#include "sasl/error.hpp"

// The interpolation FeatureEvaluator::setImage resizes each scale with. OpenCV 4.6 uses
// INTER_LINEAR_EXACT here (measured: with INTER_LINEAR the raw hits differ on most frames).
#ifndef SASL_CASCADE_RESIZE_INTERPOLATION
#define SASL_CASCADE_RESIZE_INTERPOLATION cv::INTER_LINEAR_EXACT
#endif

namespace sasl {
namespace cuda {
namespace cascade {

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

}  // namespace cascade

// ---------------------------------------------------------------------------------------------

using namespace cascade;

struct CascadeDetector::Impl {
  Cascade cascade;
  std::unique_ptr<GpuRunner> gpu;
  void* stream = nullptr;
  std::mutex mutex;  // one GPU call at a time per detector

  GpuRunner& runner() {
    if (!gpu) {
      gpu = std::make_unique<GpuRunner>(cascade);
      gpu->set_stream(stream);
    }
    return *gpu;
  }
};

namespace {

cv::Mat as_grey(const cv::Mat& img) {
  if (img.empty()) throw Error("face detection: empty image");
  if (img.depth() != CV_8U) throw Error("face detection: the image must be 8-bit");
  if (img.channels() == 1) return img;
  if (img.channels() == 3 || img.channels() == 4) {
    cv::Mat grey;
    cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
    return grey;
  }
  throw Error("face detection: the image must have 1, 3 or 4 channels");
}

void check_scale(double scale_factor) {
  if (!(scale_factor > 1)) throw Error("face detection: the scale factor must be greater than 1");
}

}  // namespace

CascadeDetector::CascadeDetector(const std::string& xml_path) : impl_(std::make_unique<Impl>()) {
  impl_->cascade = read_cascade(xml_path);
}
CascadeDetector::~CascadeDetector() = default;
CascadeDetector::CascadeDetector(CascadeDetector&&) noexcept = default;
CascadeDetector& CascadeDetector::operator=(CascadeDetector&&) noexcept = default;

cv::Size CascadeDetector::window_size() const { return {impl_->cascade.win_w, impl_->cascade.win_h}; }

void CascadeDetector::set_stream(void* cuda_stream) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->stream = cuda_stream;
  if (impl_->gpu) impl_->gpu->set_stream(cuda_stream);
}

std::vector<cv::Rect> CascadeDetector::group(std::vector<cv::Rect> rects, int min_neighbors, cv::Size image_size) {
  // detectMultiScale: groupRectangles(objects, minNeighbors, GROUP_EPS = 0.2), then clipObjects.
  cv::groupRectangles(rects, min_neighbors, 0.2);
  const cv::Rect frame(0, 0, image_size.width, image_size.height);
  std::vector<cv::Rect> out;
  out.reserve(rects.size());
  for (const cv::Rect& r : rects) {
    const cv::Rect clipped = frame & r;
    if (clipped.area() > 0) out.push_back(clipped);
  }
  return out;
}

std::vector<cv::Rect> CascadeDetector::candidates_host(const cv::Mat& image, double scale_factor, cv::Size min_size,
                                                       cv::Size max_size) const {
  check_scale(scale_factor);
  const cv::Mat grey = as_grey(image);
  const Cascade& c = impl_->cascade;
  const std::vector<Layer> layers = plan_layers(grey.size(), c, scale_factor, min_size, max_size);
  std::vector<cv::Rect> out;
  cv::Mat resized, sum, sqsum;
  for (const Layer& l : layers) {
    resized.create(l.h, l.w, CV_8U);
    resize_layer(grey, l, resized);
    cv::integral(resized, sum, sqsum, CV_32S, CV_32S);  // HaarEvaluator::computeChannels
    const int step = static_cast<int>(sum.step1());
    if (static_cast<int>(sqsum.step1()) != step) throw Error("face detection: integral images differ in layout");
    const std::vector<OptFeature> features = c.offsets(step);
    View view{c.stages.data(), static_cast<int>(c.stages.size()), c.trees.data(), c.nodes.data(), c.leaves.data(),
              features.data(), {0, 0, 0, 0}, c.normrect_area()};
    c.normrect_offsets(step, view.nofs);
    // CascadeClassifierInvoker::operator(), all stripes in order.
    for (int y = 0; y < l.y_limit; y += l.ystep) {
      const int* srow = sum.ptr<int>(y);
      const uint32_t* qrow = reinterpret_cast<const uint32_t*>(sqsum.ptr<int>(y));
      for (int x = 0; x < l.work_w; x += l.ystep) {
        const int result = evaluate_window(view, srow + x, qrow + x);
        if (result > 0) out.push_back(hit_rect(l, x, y));
        if (result == 0) x += l.ystep;
      }
    }
  }
  return out;
}

std::vector<cv::Rect> CascadeDetector::detect_host(const cv::Mat& image, double scale_factor, int min_neighbors,
                                                   cv::Size min_size, cv::Size max_size) const {
  const cv::Mat grey = as_grey(image);
  return group(candidates_host(grey, scale_factor, min_size, max_size), min_neighbors, grey.size());
}

std::vector<cv::Rect> CascadeDetector::candidates(const cv::Mat& image, double scale_factor, cv::Size min_size,
                                                  cv::Size max_size) {
  check_scale(scale_factor);
  const cv::Mat grey = as_grey(image);
  const std::vector<Layer> layers = plan_layers(grey.size(), impl_->cascade, scale_factor, min_size, max_size);
  if (layers.empty()) return {};
  std::lock_guard<std::mutex> lock(impl_->mutex);
  GpuRunner& gpu = impl_->runner();
  uint8_t* host = gpu.prepare(layers);
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    cv::Mat dst(l.h, l.w, CV_8U, host + gpu.row_offset(static_cast<int>(i)) * gpu.stride(), gpu.stride());
    resize_layer(grey, l, dst);
  }
  const std::vector<Hit> hits = gpu.run();
  std::vector<cv::Rect> out;
  out.reserve(hits.size());
  for (const Hit& h : hits) out.push_back(hit_rect(layers[static_cast<size_t>(h.layer)], h.x, h.y));
  return out;
}

std::vector<cv::Rect> CascadeDetector::detect(const cv::Mat& image, double scale_factor, int min_neighbors,
                                              cv::Size min_size, cv::Size max_size) {
  const cv::Mat grey = as_grey(image);
  return group(candidates(grey, scale_factor, min_size, max_size), min_neighbors, grey.size());
}

std::vector<cv::Rect> CascadeDetector::detect_device(const uint8_t* device_grey, int width, int height,
                                                     size_t pitch_bytes, double scale_factor, int min_neighbors,
                                                     cv::Size min_size, cv::Size max_size) {
  if (!device_grey || width <= 0 || height <= 0 || pitch_bytes < static_cast<size_t>(width))
    throw Error("face detection: bad device image");
  cv::Mat grey(height, width, CV_8U);
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->runner().download(device_grey, width, height, pitch_bytes, grey.data, grey.step);
  }
  return detect(grey, scale_factor, min_neighbors, min_size, max_size);
}

}  // namespace cuda
}  // namespace sasl
