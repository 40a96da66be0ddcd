// The CPU backend's per-pixel stages fused into single passes, each giving exactly the
// masks of the plain path's separate OpenCV calls (stages.hpp):
//
//   frame_difference_count   absdiff, threshold and countNonZero of the motion mask in one pass
//   binarise_count           threshold(mask, 0, 255) and countNonZero (MOG2's mask) in one pass
//   moving_skin              BGR -> hue, saturation and value, the nose patch's hue table (the
//                            back-projection and its threshold), the saturation/value gate and the
//                            AND with the motion mask in one pass, computing colour only where the
//                            motion mask is set
//   clean_within             erode, open, dilate on the part of the frame that can be non-zero
//   align_and_resize         the alignment shift, the 40x30 area resize and the pixel count on it
//
// The colour arithmetic is OpenCV 4.6's RGB2HSV_b (sasl/detail/pixel_ops.hpp has the same port for the
// GPU) with its two division tables replaced by float divisions that round to the same integers
// (checked for every table entry by the unit test), so that the compiler can vectorise the loop
// without table lookups; it is built for AVX2 and for the baseline and picked at run time.
//
// Internal to the native library; not installed.
#pragma once
#include <array>
#include <cstdint>

#include <opencv2/core.hpp>

#include "sasl/params.hpp"

namespace sasl::fused {

// |grey - reference| > threshold as 0/255 into motion (allocated afresh), returning how many pixels
// are set: stages::frame_difference and cv::countNonZero together.
int frame_difference_count(const cv::Mat& grey, const cv::Mat& reference, int threshold, cv::Mat& motion);

// Sets every non-zero pixel of an 8-bit mask to 255 and returns their count (cv::threshold(mask,
// mask, 0, 255, THRESH_BINARY) and cv::countNonZero together).
int binarise_count(cv::Mat& mask);

// What makes a pixel skin: its hue byte is skin in the nose patch's table (stages::skin_hue_table)
// and, with the gate on, its saturation and value pass the gate.
struct SkinRule {
  std::array<uint8_t, 256> hue{};  // 255 = skin hue
  int s_min = 0, v_min = 0, v_max = 255;
};
SkinRule skin_rule(const cv::Mat& bgr, const cv::Rect& nose, const ExtractionParams& p);

// The float divisions that stand in for OpenCV's tables: hdiv_table180[d] and sdiv_table[v]
// (index 0 holds 0). Exposed for the test that checks them against the tables.
int hue_divisor(int diff);
int saturation_divisor(int v);

// Moving skin: 255 where motion (0/255, the frame's size) is set and the pixel is skin, else 0 (the
// plain path's bitwise_and(skin_mask(...), motion)). out is allocated afresh. Returns the bounding
// box of the set pixels (empty when none).
cv::Rect moving_skin(const cv::Mat& bgr, const cv::Mat& motion, const SkinRule& rule, cv::Mat& out);

// The whole skin mask (stages::skin_mask's result), for stage images.
void skin_mask(const cv::Mat& bgr, const SkinRule& rule, cv::Mat& out);

// stages::clean_mask(mask, ...) for a mask that is zero outside box: the steps run on box grown by
// what they can reach, and the rest of the result is zero, as it is in the plain path's result.
// *part (if given): where the result can be non-zero.
cv::Mat clean_within(const cv::Mat& mask, const cv::Rect& box, int erode_side, int open_side, int dilate_side,
                     cv::Rect* part = nullptr);

// stages::area_resize (cv::resize, INTER_AREA) to width x height of the image that is mask inside
// region (zero where region leaves the mask) for a mask that is zero outside part, summing only the
// part: OpenCV's block means for an integer ratio, its weight tables and float sums in its order
// for other shrinks (zeros add exact zeros, so leaving them out changes no bit), the plain call for
// the rest. stages::grid_area_resize is this with region = grid_region(face).
cv::Mat area_resize_part(const cv::Mat& mask, const cv::Rect& part, const cv::Rect& region, int width, int height);

// The plain path's last step for a cleaned image that is zero outside part: stages::shift_image by
// shift, stages::area_resize to width x height and cv::countNonZero of the shifted image, on the
// part only (area_resize_part). shifted (if given) receives the shifted image.
void align_and_resize(const cv::Mat& cleaned, const cv::Rect& part, cv::Point shift, int width, int height,
                      cv::Mat& features, int& count, cv::Mat* shifted = nullptr);

}  // namespace sasl::fused
