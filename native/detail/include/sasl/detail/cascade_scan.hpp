// OpenCV 4.6's CPU Haar cascade scan on the host, bit for bit: reading the cascade XML, planning the
// scales as detectMultiScale plans them, and scanning the windows of a whole frame or only those
// inside a region. The window evaluation is the port in face_cascade.hpp (plain C++, shared with the
// GPU kernel and tested against OpenCV there); this is host code in every build, so that the CPU
// backend's face tracking (native/src/face_tracker.cpp) can scan the region around the previous face
// and get exactly the hits the whole-frame scan finds in that region. The GPU detector
// (cuda/cascade_xml.cpp) uses the same reading, planning and scanning.
//
// Part of sasl_detail (shared by the backends, not installed); defined in sasl_core
// (native/src/cascade_scan.cpp).
#pragma once
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/detail/face_cascade.hpp"

namespace sasl::detail::cascade {

// Reads a new-format (traincascade) or old-format (opencv-haar-classifier) HAAR cascade as
// OpenCV's reader does. Throws sasl::Error when it is missing, unreadable or unsupported (LBP,
// tilted features, categorical features).
Cascade read_cascade(const std::string& path);

// The scales detectMultiScale(image of size imgsz, scale_factor, min_size, max_size) searches, with
// their window grids (FeatureEvaluator::updateScaleData, the stripes of the parallel loop).
// max_size 0x0 = the image size.
std::vector<Layer> plan_layers(cv::Size imgsz, const Cascade& c, double scale_factor, cv::Size min_size,
                               cv::Size max_size);

// CascadeClassifierInvoker's rectangle (frame pixels) for a hit at layer position (x, y).
cv::Rect hit_rect(const Layer& l, int x, int y);

// FeatureEvaluator::setImage's resize of the frame to one layer (dst already sized l.w x l.h).
void resize_layer(const cv::Mat& grey, const Layer& l, cv::Mat& dst);

// What detectMultiScale does after the scan: cv::groupRectangles(hits, min_neighbors, 0.2), then
// clipping to the image (boxes left empty are dropped).
std::vector<cv::Rect> group_hits(std::vector<cv::Rect> hits, int min_neighbors, cv::Size image_size);

// Reused between scans (one per detector and thread).
struct ScanBuffers {
  cv::Mat resized, sum, sqsum;
  std::vector<OptFeature> features;  // the cascade's feature offsets for integral stride features_step
  int features_step = -1;
  std::vector<int> results, chunk;   // one row's window results
};

// Appends to hits the raw hits of the layers (planned for grey's size) whose windows lie inside
// region (frame pixels; an edge on the frame border takes in the whole layer on that side), in the
// whole-frame scan's order (layer, then y, then x). They are exactly the whole-frame scan's hits
// there: each row's "skip the position after a first-stage rejection" rule is picked up where the
// whole-frame scan would stand at the region's left edge. Only the rows the region needs are
// integrated, so a small region costs a small part of a whole-frame scan. Rows scanned with ystep 1
// evaluate eight neighbouring windows at once where the machine has AVX2 (the same arithmetic).
void scan_layers(const Cascade& c, const cv::Mat& grey, const std::vector<Layer>& layers, const cv::Rect& region,
                 ScanBuffers& buffers, std::vector<cv::Rect>& hits);

// Whether any of layer l's windows lies inside region (frame pixels) of a frame of this size.
bool layer_touches(const Cascade& c, cv::Size frame, const Layer& l, const cv::Rect& region);

// scan_layers for one layer split into parts for threads: the layer already resized (resize_layer),
// and only the part-th of `parts` contiguous runs of its window rows scanned. The parts' hits,
// joined in part order, are scan_layers' hits for the layer; each part integrates only its own rows
// (plus a window's height), so parts cost little more than the whole.
void scan_layer_part(const Cascade& c, cv::Size frame, const cv::Mat& resized, const Layer& l, const cv::Rect& region,
                     int part, int parts, ScanBuffers& buffers, std::vector<cv::Rect>& hits);

}  // namespace sasl::detail::cascade
