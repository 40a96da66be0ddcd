// The CPU backend: the thesis's pipeline on OpenCV (docs/design.md, "Pipeline stages per frame").
// Stage order and the state carried across frames are the same for every preset; the presets
// differ only in parameters.
// The per-frame decisions (faces, gate, nose patch, alignment) are shared with the CUDA backend
// (pipeline.hpp); this file holds the stage functions and the CPU's image work.
#include "cpu_backend.hpp"

#include <cfloat>
#include <cmath>
#include <deque>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

#include "sasl/detail/pipeline.hpp"
#include "sasl/error.hpp"
#include "sasl/grid.hpp"
#include "sasl/stages.hpp"

namespace sasl {

namespace stages {

int odd_side(double length_at_reference, double scale) {
  if (length_at_reference <= 0) return 0;
  int side = static_cast<int>(std::lround(length_at_reference * scale));
  if (side < 1) side = 1;
  return side | 1;
}

namespace {

cv::Mat rect_kernel(int side) { return cv::getStructuringElement(cv::MORPH_RECT, {side, side}); }

// Hue is an angle: red sits at both ends of OpenCV's 0..179, so a skin tone near red splits
// across the first and last bins. Taking the maximum over neighbouring bins, wrapping around,
// keeps such tones together.
cv::Mat spread_circularly(const cv::Mat& hist, int spread) {
  const int n = hist.rows;
  cv::Mat out(hist.size(), hist.type());
  for (int b = 0; b < n; ++b) {
    float v = 0;
    for (int d = -spread; d <= spread; ++d) v = std::max(v, hist.at<float>(((b + d) % n + n) % n));
    out.at<float>(b) = v;
  }
  return out;
}

// The saturation/value gate: 255 where a pixel's colour is trusted (skin_sv_gate).
cv::Mat sv_gate(const cv::Mat& hsv, const ExtractionParams& p) {
  cv::Mat gate;
  cv::inRange(hsv, cv::Scalar(0, p.skin_s_min, p.skin_v_min), cv::Scalar(180, 255, p.skin_v_max), gate);
  return gate;
}

// The nose patch's hue histogram as skin_mask() back-projects it: normalised to 0..255, spread.
struct HueHistogram {
  cv::Mat hist;
  float hue_range[2];
  const float* ranges[1];
};

void hue_histogram(const cv::Mat& patch, const cv::Mat& patch_gate, const ExtractionParams& p, HueHistogram& h) {
  const int bins = (180 + p.hue_bin_width - 1) / p.hue_bin_width;
  const int channels[] = {0};
  const int hist_size[] = {bins};
  h.hue_range[0] = 0.f;
  h.hue_range[1] = static_cast<float>(bins * p.hue_bin_width);
  h.ranges[0] = h.hue_range;
  cv::calcHist(&patch, 1, channels, patch_gate, h.hist, 1, hist_size, h.ranges);
  cv::normalize(h.hist, h.hist, 0, 255, cv::NORM_MINMAX);
  if (p.hue_spread > 0) h.hist = spread_circularly(h.hist, p.hue_spread);
}

}  // namespace

cv::Mat skin_mask(const cv::Mat& hsv, const cv::Rect& nose, const ExtractionParams& p) {
  cv::Mat gate;
  if (p.skin_sv_gate) gate = sv_gate(hsv, p);

  const int channels[] = {0};
  cv::Mat patch = hsv(nose), patch_gate = gate.empty() ? cv::Mat() : gate(nose);
  HueHistogram h;
  hue_histogram(patch, patch_gate, p, h);

  cv::Mat back, skin;
  cv::calcBackProject(&hsv, 1, channels, h.hist, back, h.ranges);
  cv::threshold(back, skin, p.skin_threshold, 255, cv::THRESH_BINARY);
  if (!gate.empty()) cv::bitwise_and(skin, gate, skin);
  return skin;
}

std::array<uint8_t, 256> skin_hue_table(const cv::Mat& hsv_patch, const ExtractionParams& p) {
  const cv::Mat patch_gate = p.skin_sv_gate ? sv_gate(hsv_patch, p) : cv::Mat();
  HueHistogram h;
  hue_histogram(hsv_patch, patch_gate, p, h);
  // calcBackProject of a one-channel histogram is a table lookup on the hue byte: run it on every
  // byte value once, then threshold as skin_mask() does.
  cv::Mat hues(1, 256, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int i = 0; i < 256; ++i) hues.at<cv::Vec3b>(0, i)[0] = static_cast<uchar>(i);
  const int channels[] = {0};
  cv::Mat back, skin;
  cv::calcBackProject(&hues, 1, channels, h.hist, back, h.ranges);
  cv::threshold(back, skin, p.skin_threshold, 255, cv::THRESH_BINARY);
  std::array<uint8_t, 256> table{};
  for (int i = 0; i < 256; ++i) table[i] = skin.at<uchar>(0, i);
  return table;
}

cv::Mat frame_difference(const cv::Mat& grey, const cv::Mat& reference, int threshold) {
  cv::Mat diff;
  cv::absdiff(grey, reference, diff);
  cv::threshold(diff, diff, threshold, 255, cv::THRESH_BINARY);
  return diff;
}

cv::Mat clean_mask(const cv::Mat& mask, int erode_side, int open_side, int dilate_side) {
  cv::Mat out = mask.clone();
  if (erode_side) cv::erode(out, out, rect_kernel(erode_side));
  if (open_side) cv::morphologyEx(out, out, cv::MORPH_OPEN, rect_kernel(open_side));
  if (dilate_side) cv::dilate(out, out, rect_kernel(dilate_side));
  return out;
}

cv::Mat dilate_mask(const cv::Mat& mask, int side) {
  cv::Mat out;
  cv::dilate(mask, out, rect_kernel(side));
  return out;
}

cv::Mat shift_image(const cv::Mat& img, int dx, int dy) {
  if (dx == 0 && dy == 0) return img;
  cv::Mat shifted = cv::Mat::zeros(img.size(), img.type());
  const cv::Rect src = cv::Rect(-dx, -dy, img.cols, img.rows) & cv::Rect({0, 0}, img.size());
  if (src.area() > 0) img(src).copyTo(shifted(src + cv::Point(dx, dy)));
  return shifted;
}

cv::Mat area_resize(const cv::Mat& img, int width, int height) {
  cv::Mat out;
  cv::resize(img, out, {width, height}, 0, 0, cv::INTER_AREA);
  return out;
}

cv::Rect grid_region(const cv::Rect& face) {
  const GridParams g;
  const double side = face.width * g.cell_per_face;
  const double cx = face.x + face.width / 2.0, cy = face.y + face.height / 2.0;
  const int x0 = static_cast<int>(std::lround(cx - g.origin_left * side));
  const int y0 = static_cast<int>(std::lround(cy - g.origin_up * side));
  return {x0, y0, std::max(1, static_cast<int>(std::lround(g.cols * side))),
          std::max(1, static_cast<int>(std::lround(g.rows * side)))};
}

cv::Mat grid_area_resize(const cv::Mat& mask, const cv::Rect& face, int width, int height) {
  const cv::Rect region = grid_region(face);
  cv::Mat padded = cv::Mat::zeros(region.size(), CV_8U);
  const cv::Rect inside = region & cv::Rect(0, 0, mask.cols, mask.rows);
  if (inside.area() > 0) mask(inside).copyTo(padded(inside - region.tl()));
  return area_resize(padded, width, height);
}

cv::Mat feature_image(cv::Mat& cleaned, const cv::Rect& face_used, cv::Point shift, const ExtractionParams& p) {
  if (p.grid_features) return grid_area_resize(cleaned, face_used, p.feature_width, p.feature_height);
  if (p.align_faces) cleaned = shift_image(cleaned, shift.x, shift.y);
  return area_resize(cleaned, p.feature_width, p.feature_height);
}

bool area_resize_is_block_mean(cv::Size src, int width, int height, int& block_x, int& block_y) {
  // As cv::resize and cv::hal::resize decide (OpenCV 4.6, imgproc/src/resize.cpp).
  if (width <= 0 || height <= 0 || src.width <= 0 || src.height <= 0) return false;
  const double inv_scale_x = static_cast<double>(width) / src.width;
  const double inv_scale_y = static_cast<double>(height) / src.height;
  const double scale_x = 1. / inv_scale_x, scale_y = 1. / inv_scale_y;
  const int iscale_x = cv::saturate_cast<int>(scale_x), iscale_y = cv::saturate_cast<int>(scale_y);
  const bool is_area_fast = std::abs(scale_x - iscale_x) < DBL_EPSILON && std::abs(scale_y - iscale_y) < DBL_EPSILON;
  if (!(scale_x >= 1 && scale_y >= 1) || !is_area_fast) return false;
  if (iscale_x == 2 && iscale_y == 2) return false;
  if (iscale_x * width != src.width || iscale_y * height != src.height) return false;
  block_x = iscale_x;
  block_y = iscale_y;
  return true;
}

bool area_resize_is_general(cv::Size src, int width, int height) {
  // As cv::resize decides (OpenCV 4.6, imgproc/src/resize.cpp): INTER_AREA, both scales >= 1, not is_area_fast.
  if (width <= 0 || height <= 0 || src.width <= 0 || src.height <= 0) return false;
  const double scale_x = 1. / (static_cast<double>(width) / src.width);
  const double scale_y = 1. / (static_cast<double>(height) / src.height);
  const int iscale_x = cv::saturate_cast<int>(scale_x), iscale_y = cv::saturate_cast<int>(scale_y);
  const bool is_area_fast = std::abs(scale_x - iscale_x) < DBL_EPSILON && std::abs(scale_y - iscale_y) < DBL_EPSILON;
  return scale_x >= 1 && scale_y >= 1 && !is_area_fast;
}

}  // namespace stages

namespace {

using namespace stages;

// The plain path's image work (params.plain, the benchmark's baseline): OpenCV on the host, one
// call per stage, frame by frame (results are complete when each call returns). The decisions
// around it are the shared ones (pipeline.hpp); the optimised path is cpu_fast.cpp.
class CpuStages final : public pipeline::FrameStages {
 public:
  explicit CpuStages(const ExtractionParams& p) : p_(p) {
    if (p.motion == MotionMethod::Mog2)
      mog2_ = cv::createBackgroundSubtractorMOG2(p.mog2_history, p.mog2_var_threshold, false);
  }

  void begin_frame(const cv::Mat& bgr) override {
    ++frame_index_;
    cv::cvtColor(bgr, grey_, cv::COLOR_BGR2GRAY);
    bgr_ = bgr;
  }

  pipeline::GreyFrame grey() override {
    pipeline::GreyFrame g;
    g.host = grey_;
    g.size = grey_.size();
    return g;
  }

  bool motion(int& pixels) override {
    motion_ = motion_mask(bgr_);
    bgr_ = cv::Mat();
    pixels = motion_.empty() ? 0 : cv::countNonZero(motion_);
    return !motion_.empty();
  }

  cv::Mat motion_image() override { return motion_.empty() ? cv::Mat::zeros(grey_.size(), CV_8U) : motion_; }

  void masks(const cv::Mat& bgr, const pipeline::MaskPlan& plan, FrameFeatures& out, StageImages* st) override {
    StageTimes* t = times();
    cv::Mat skin, moving_skin;
    {
      StageTimer timer(stage_slot(t, &StageTimes::skin_ns));
      cv::cvtColor(bgr, hsv_, cv::COLOR_BGR2HSV);
      skin = skin_mask(hsv_, plan.nose, p_);
      if (!plan.have_motion) {
        moving_skin = cv::Mat::zeros(bgr.size(), CV_8U);
      } else if (plan.fill_side > 0) {
        cv::bitwise_and(skin, dilate_mask(motion_, plan.fill_side), moving_skin);
      } else {
        cv::bitwise_and(skin, motion_, moving_skin);
      }
    }

    cv::Mat cleaned;
    {
      StageTimer timer(stage_slot(t, &StageTimes::morphology_ns));
      cleaned = clean_mask(moving_skin, plan.erode_side, plan.open_side, plan.dilate_side);
    }
    cv::Mat features;
    {
      StageTimer timer(stage_slot(t, &StageTimes::align_resize_ns));
      features = feature_image(cleaned, out.face_used, plan.shift, p_);
      out.cleaned_pixels = out.processed ? cv::countNonZero(cleaned) : 0;  // not processed: stage images only
    }
    if (out.processed) out.features = features;

    if (st) {
      st->skin = skin;
      st->moving_skin = moving_skin;
      st->cleaned = cleaned;
      st->features = features;
    }
  }

 private:
  cv::Mat motion_mask(const cv::Mat& bgr) {
    cv::Mat motion;
    if (p_.motion == MotionMethod::Mog2) {
      mog2_->apply(bgr, motion);
      cv::threshold(motion, motion, 0, 255, cv::THRESH_BINARY);
      if (frame_index_ == 1) motion = cv::Mat();  // the first frame has no background yet
      return motion;
    }
    if (static_cast<int>(previous_.size()) == p_.diff_span) {
      motion = frame_difference(grey_, previous_.front(), p_.diff_threshold);
      previous_.pop_front();
    }
    previous_.push_back(grey_.clone());
    return motion;
  }

  ExtractionParams p_;
  cv::Ptr<cv::BackgroundSubtractorMOG2> mog2_;
  std::deque<cv::Mat> previous_;
  cv::Mat grey_, hsv_, bgr_, motion_;
  int frame_index_ = 0;
};

}  // namespace

std::string CpuBackend::name() const { return "cpu"; }

std::unique_ptr<Extractor> CpuBackend::make_extractor(const ExtractionParams& params) const {
  if (!params.plain) return make_fast_cpu_extractor(params);
  return std::make_unique<pipeline::PipelineExtractor>(params, pipeline::make_host_face_detector(params),
                                                       std::make_unique<CpuStages>(params));
}

}  // namespace sasl
