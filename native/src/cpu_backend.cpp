// The CPU backend: the thesis's pipeline on OpenCV (design section 2). Stage order and the state
// carried across frames are the same for every preset; the presets differ only in parameters.
#include "cpu_backend.hpp"

#include <cmath>
#include <deque>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>
#include <opencv2/video/background_segm.hpp>

#include "sasl/error.hpp"
#include "sasl/stages.hpp"

#ifndef SASL_DEFAULT_CASCADE
#define SASL_DEFAULT_CASCADE "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"
#endif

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

}  // namespace

cv::Mat skin_mask(const cv::Mat& hsv, const cv::Rect& nose, const ExtractionParams& p) {
  cv::Mat gate;
  if (p.skin_sv_gate)
    cv::inRange(hsv, cv::Scalar(0, p.skin_s_min, p.skin_v_min), cv::Scalar(180, 255, p.skin_v_max), gate);

  const int bins = (180 + p.hue_bin_width - 1) / p.hue_bin_width;
  const int channels[] = {0};
  const int hist_size[] = {bins};
  const float hue_range[] = {0.f, static_cast<float>(bins * p.hue_bin_width)};
  const float* ranges[] = {hue_range};
  cv::Mat patch = hsv(nose), patch_gate = gate.empty() ? cv::Mat() : gate(nose);
  cv::Mat hist;
  cv::calcHist(&patch, 1, channels, patch_gate, hist, 1, hist_size, ranges);
  cv::normalize(hist, hist, 0, 255, cv::NORM_MINMAX);
  if (p.hue_spread > 0) hist = spread_circularly(hist, p.hue_spread);

  cv::Mat back, skin;
  cv::calcBackProject(&hsv, 1, channels, hist, back, ranges);
  cv::threshold(back, skin, p.skin_threshold, 255, cv::THRESH_BINARY);
  if (!gate.empty()) cv::bitwise_and(skin, gate, skin);
  return skin;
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

}  // namespace stages

namespace {

using namespace stages;
constexpr double kThesisArea = 640.0 * 480.0;

class CpuExtractor final : public Extractor {
 public:
  explicit CpuExtractor(const ExtractionParams& p) : p_(p) {
    const std::string path = p.cascade.empty() ? std::string(SASL_DEFAULT_CASCADE) : p.cascade;
    if (!cascade_.load(path)) throw Error("cannot load the face cascade '" + path + "'");
    if (p.motion == MotionMethod::Mog2)
      mog2_ = cv::createBackgroundSubtractorMOG2(p.mog2_history, p.mog2_var_threshold, false);
  }

  FrameFeatures process(const cv::Mat& bgr, StageImages* stages) override {
    if (bgr.empty() || bgr.type() != CV_8UC3) throw Error("frame must be a non-empty 8-bit BGR image");
    if (frame_size_.area() == 0) frame_size_ = bgr.size();
    if (bgr.size() != frame_size_) throw Error("frame size changed within the video");

    FrameFeatures out;
    out.frame = frame_index_++;
    cv::cvtColor(bgr, grey_, cv::COLOR_BGR2GRAY);

    // Face.
    cv::Rect face;
    out.face_found = detect_face(grey_, face);
    if (out.face_found) {
      out.face = face;
      last_face_ = face;
      if (reference_face_.area() == 0) reference_face_ = face;
    }
    if (out.face_found || (p_.face_reuse_last && last_face_.area() > 0)) out.face_used = last_face_;
    const bool have_face = out.face_used.area() > 0;

    // Motion: always updated, so the background state follows the video whether or not a face exists.
    cv::Mat motion = motion_mask(bgr);
    out.motion_pixels = motion.empty() ? 0 : cv::countNonZero(motion);

    const double length_scale = lengths_scale();
    const double gate = p_.min_motion_pixels * length_scale * length_scale;
    out.processed = have_face && !motion.empty() && out.motion_pixels >= gate;

    if (stages) {
      *stages = StageImages{};
      stages->face = bgr.clone();
      stages->motion = motion.empty() ? cv::Mat::zeros(bgr.size(), CV_8U) : motion;
    }
    if (!have_face || (!out.processed && !stages)) return out;

    cv::Rect nose = nose_patch(out.face_used);
    cv::cvtColor(bgr, hsv_, cv::COLOR_BGR2HSV);
    const cv::Mat skin = skin_mask(hsv_, nose, p_);
    cv::Mat moving_skin;
    if (motion.empty()) {
      moving_skin = cv::Mat::zeros(bgr.size(), CV_8U);
    } else if (p_.motion_fill > 0) {
      cv::bitwise_and(skin, dilate_mask(motion, odd_side(p_.motion_fill, length_scale)), moving_skin);
    } else {
      cv::bitwise_and(skin, motion, moving_skin);
    }

    cv::Mat cleaned = clean_mask(moving_skin, odd_side(p_.erode_size, length_scale), odd_side(p_.open_size, length_scale),
                                 odd_side(p_.dilate_size, length_scale));
    if (p_.align_faces) cleaned = align_to_reference(cleaned, out.face_used);
    const cv::Mat features = area_resize(cleaned, p_.feature_width, p_.feature_height);
    out.cleaned_pixels = cv::countNonZero(cleaned);
    if (out.processed) out.features = features;

    if (stages) {
      if (out.face_found) cv::rectangle(stages->face, out.face, {0, 255, 0}, 2);
      else cv::rectangle(stages->face, out.face_used, {0, 200, 255}, 1);  // reused face
      cv::rectangle(stages->face, nose, {0, 0, 255}, 1);
      stages->skin = skin;
      stages->moving_skin = moving_skin;
      stages->cleaned = cleaned;
      stages->features = features;
    }
    return out;
  }

 private:
  double lengths_scale() const {
    if (p_.scale_to_face && reference_face_.width > 0) return reference_face_.width / p_.reference_face_width;
    return std::sqrt(frame_size_.area() / kThesisArea);
  }

  bool detect_face(const cv::Mat& grey, cv::Rect& face) {
    const int min_side = std::max(1, static_cast<int>(std::lround(p_.face_min_window * grey.rows)));
    const cv::Size max_size(static_cast<int>(p_.face_max_window * grey.cols),
                            static_cast<int>(p_.face_max_window * grey.rows));
    std::vector<cv::Rect> faces;
    if (!p_.face_first_only) {
      cascade_.detectMultiScale(grey, faces, p_.face_scale_step, p_.face_min_neighbors, 0,
                                {min_side, min_side}, max_size);
    } else {
      // Scan windows from the largest down in bands of a few scales (grouping needs neighbours in
      // scale too) and stop at the first band that holds a face: that face is the biggest.
      const int max_side = std::min(max_size.width, max_size.height);
      const double band = std::pow(p_.face_scale_step, 4);
      for (double hi = max_side; hi >= min_side && faces.empty(); hi /= band / p_.face_scale_step) {
        const int lo = std::max(min_side, static_cast<int>(hi / band));
        cascade_.detectMultiScale(grey, faces, p_.face_scale_step, p_.face_min_neighbors, 0, {lo, lo},
                                  {static_cast<int>(hi) + 1, static_cast<int>(hi) + 1});
        if (lo == min_side) break;
      }
    }
    if (faces.empty()) return false;
    face = *std::max_element(faces.begin(), faces.end(),
                             [](const cv::Rect& a, const cv::Rect& b) { return a.area() < b.area(); });
    return true;
  }

  cv::Rect nose_patch(const cv::Rect& face) const {
    const double side = std::max(2.0, p_.nose_patch_face > 0 ? p_.nose_patch_face * face.width
                                                             : p_.nose_patch * std::sqrt(frame_size_.area() / kThesisArea));
    const double cx = face.x + face.width / 2.0;
    const double cy = face.y + face.height / 2.0 + p_.nose_drop * face.height;
    cv::Rect r(static_cast<int>(std::lround(cx - side / 2)), static_cast<int>(std::lround(cy - side / 2)),
               static_cast<int>(std::lround(side)), static_cast<int>(std::lround(side)));
    return r & cv::Rect({0, 0}, frame_size_);
  }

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

  cv::Mat align_to_reference(const cv::Mat& img, const cv::Rect& face) const {
    return shift_image(img, (reference_face_.x + reference_face_.width / 2) - (face.x + face.width / 2),
                       (reference_face_.y + reference_face_.height / 2) - (face.y + face.height / 2));
  }

  ExtractionParams p_;
  cv::CascadeClassifier cascade_;
  cv::Ptr<cv::BackgroundSubtractorMOG2> mog2_;
  std::deque<cv::Mat> previous_;
  cv::Mat grey_, hsv_;
  cv::Size frame_size_;
  cv::Rect last_face_, reference_face_;
  int frame_index_ = 0;
};

}  // namespace

std::string CpuBackend::name() const { return "cpu"; }

std::unique_ptr<Extractor> CpuBackend::make_extractor(const ExtractionParams& params) const {
  return std::make_unique<CpuExtractor>(params);
}

}  // namespace sasl
