// The per-frame image operations of the CPU backend as free functions, so that tests can check
// each one against an independent expectation and the CUDA backend can use them as its reference.
#pragma once
#include <array>
#include <cstdint>

#include <opencv2/core.hpp>

#include "sasl/params.hpp"

namespace sasl::stages {

// Structuring-element side for a length given at the 640x480 reference, scaled, rounded to an
// odd number so the element is centred; 0 means "skip this operation".
int odd_side(double length_at_reference, double scale);

// Binary skin mask: hue histogram of the nose patch back-projected over the frame (hsv: 8-bit
// OpenCV HSV), thresholded, optionally gated by saturation and value.
cv::Mat skin_mask(const cv::Mat& hsv, const cv::Rect& nose, const ExtractionParams& p);

// skin_mask()'s decision as a table over the hue byte, before the saturation/value gate: a pixel of
// hue h is skin where table[h] is 255 (and, with skin_sv_gate, its saturation and value pass the
// gate). hsv_patch: the nose patch of the 8-bit HSV image (what skin_mask() takes as hsv(nose)).
// The CUDA backend applies this table on the device.
std::array<uint8_t, 256> skin_hue_table(const cv::Mat& hsv_patch, const ExtractionParams& p);

// |grey - reference| > threshold, as 0/255.
cv::Mat frame_difference(const cv::Mat& grey, const cv::Mat& reference, int threshold);

// Erode, open, dilate with rectangular elements of the given sides (0 skips a step). Outside the
// image counts as neither foreground nor background (OpenCV's default border for morphology).
cv::Mat clean_mask(const cv::Mat& mask, int erode_side, int open_side, int dilate_side);

// Dilate with a side x side rectangle.
cv::Mat dilate_mask(const cv::Mat& mask, int side);

// Translate by (dx, dy) pixels, filling with 0.
cv::Mat shift_image(const cv::Mat& img, int dx, int dy);

// Pixel-area resize (cv::INTER_AREA), the thesis's `convert` equivalent.
cv::Mat area_resize(const cv::Mat& img, int width, int height);

// The wrist grid's rectangle around a face (GridParams' defaults), in whole pixels.
cv::Rect grid_region(const cv::Rect& face);
// The mask inside grid_region(face) (zero outside the image), area-resized to width x height.
cv::Mat grid_area_resize(const cv::Mat& mask, const cv::Rect& face, int width, int height);
// The feature image of a cleaned mask: with p.grid_features the grid's region around face_used,
// else the whole frame, shifted by `shift` first when p.align_faces (cleaned is shifted in place).
cv::Mat feature_image(cv::Mat& cleaned, const cv::Rect& face_used, cv::Point shift, const ExtractionParams& p);

// True when cv::resize(INTER_AREA) from src to width x height takes OpenCV's integer-ratio path
// (each output pixel the rounded mean of a block_x x block_y block) and that path rounds as
// saturate_cast<uchar>(sum * (1.f / area)); false for non-integer ratios and for 2x2, where
// OpenCV's SIMD code rounds differently.
bool area_resize_is_block_mean(cv::Size src, int width, int height, int& block_x, int& block_y);
// True when cv::resize(INTER_AREA) from src to width x height takes OpenCV's general area path
// (resizeArea_: a downscale along both axes whose ratios are not both integers); the CUDA backend
// computes that path on the device (sasl/detail/pixel_ops.hpp, general_area_pixel).
bool area_resize_is_general(cv::Size src, int width, int height);

}  // namespace sasl::stages
