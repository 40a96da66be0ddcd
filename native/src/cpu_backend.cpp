// The CPU backend: the thesis's pipeline on OpenCV (design section 2). Stage order and the state
// carried across frames are the same for every preset; the presets differ only in parameters.
#include "cpu_backend.hpp"

#include <cmath>
#include <deque>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>
#include <opencv2/video/background_segm.hpp>

#include "sasl/error.hpp"

#ifndef SASL_DEFAULT_CASCADE
#define SASL_DEFAULT_CASCADE "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"
#endif

namespace sasl {

namespace {

constexpr double kThesisArea = 640.0 * 480.0;

// Structuring-element side from a length in 640x480 pixels: scaled, rounded to an odd number so
// the element is centred; 0 means "skip this operation".
int odd_side(double length_at_reference, double scale) {
  if (length_at_reference <= 0) return 0;
  int side = static_cast<int>(std::lround(length_at_reference * scale));
  if (side < 1) side = 1;
  return side | 1;
}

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

cv::Mat rect_kernel(int side) { return cv::getStructuringElement(cv::MORPH_RECT, {side, side}); }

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
    cv::Mat skin = skin_mask(bgr, nose);
    cv::Mat moving_skin;
    if (motion.empty()) {
      moving_skin = cv::Mat::zeros(bgr.size(), CV_8U);
    } else if (p_.motion_fill > 0) {
      cv::Mat filled;
      cv::dilate(motion, filled, rect_kernel(odd_side(p_.motion_fill, length_scale)));
      cv::bitwise_and(skin, filled, moving_skin);
    } else {
      cv::bitwise_and(skin, motion, moving_skin);
    }

    cv::Mat cleaned = moving_skin.clone();
    if (int k = odd_side(p_.erode_size, length_scale)) cv::erode(cleaned, cleaned, rect_kernel(k));
    if (int k = odd_side(p_.open_size, length_scale)) cv::morphologyEx(cleaned, cleaned, cv::MORPH_OPEN, rect_kernel(k));
    if (int k = odd_side(p_.dilate_size, length_scale)) cv::dilate(cleaned, cleaned, rect_kernel(k));
    if (p_.align_faces) cleaned = align_to_reference(cleaned, out.face_used);

    cv::Mat features;
    cv::resize(cleaned, features, {p_.feature_width, p_.feature_height}, 0, 0, cv::INTER_AREA);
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

  cv::Mat skin_mask(const cv::Mat& bgr, const cv::Rect& nose) {
    cv::cvtColor(bgr, hsv_, cv::COLOR_BGR2HSV);
    cv::Mat gate;
    if (p_.skin_sv_gate)
      cv::inRange(hsv_, cv::Scalar(0, p_.skin_s_min, p_.skin_v_min), cv::Scalar(180, 255, p_.skin_v_max), gate);

    const int bins = (180 + p_.hue_bin_width - 1) / p_.hue_bin_width;
    const int channels[] = {0};
    const int hist_size[] = {bins};
    const float hue_range[] = {0.f, static_cast<float>(bins * p_.hue_bin_width)};
    const float* ranges[] = {hue_range};
    cv::Mat patch = hsv_(nose), patch_gate = gate.empty() ? cv::Mat() : gate(nose);
    cv::Mat hist;
    cv::calcHist(&patch, 1, channels, patch_gate, hist, 1, hist_size, ranges);
    cv::normalize(hist, hist, 0, 255, cv::NORM_MINMAX);
    if (p_.hue_spread > 0) hist = spread_circularly(hist, p_.hue_spread);

    cv::Mat back, skin;
    cv::calcBackProject(&hsv_, 1, channels, hist, back, ranges);
    cv::threshold(back, skin, p_.skin_threshold, 255, cv::THRESH_BINARY);
    if (!gate.empty()) cv::bitwise_and(skin, gate, skin);
    return skin;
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
      cv::absdiff(grey_, previous_.front(), motion);
      cv::threshold(motion, motion, p_.diff_threshold, 255, cv::THRESH_BINARY);
      previous_.pop_front();
    }
    previous_.push_back(grey_.clone());
    return motion;
  }

  cv::Mat align_to_reference(const cv::Mat& img, const cv::Rect& face) const {
    const int dx = (reference_face_.x + reference_face_.width / 2) - (face.x + face.width / 2);
    const int dy = (reference_face_.y + reference_face_.height / 2) - (face.y + face.height / 2);
    if (dx == 0 && dy == 0) return img;
    cv::Mat shifted = cv::Mat::zeros(img.size(), img.type());
    const cv::Rect src = cv::Rect(-dx, -dy, img.cols, img.rows) & cv::Rect({0, 0}, img.size());
    if (src.area() > 0) img(src).copyTo(shifted(src + cv::Point(dx, dy)));
    return shifted;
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
