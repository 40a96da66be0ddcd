#include "sasl/params.hpp"

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <variant>

#include "sasl/error.hpp"

namespace sasl {

const char* preset_name(Preset p) {
  switch (p) {
    case Preset::Orig: return "orig";
    case Preset::Mod: return "mod";
    case Preset::Default: return "default";
  }
  return "default";
}

Preset parse_preset(const std::string& name) {
  if (name == "orig") return Preset::Orig;
  if (name == "mod") return Preset::Mod;
  if (name == "default") return Preset::Default;
  throw Error("unknown preset '" + name + "' (use default, mod or orig)");
}

ExtractionParams ExtractionParams::for_preset(Preset preset) {
  ExtractionParams p;  // the struct's initialisers are the thesis's `mod`
  p.preset = preset;
  if (preset == Preset::Orig) {
    // Achmed: every face at every scale from the full frame down, biggest kept; GMM motion;
    // hue bin width not stated in the thesis: 16 (see docs/parameters.md).
    p.face_first_only = false;
    p.face_max_window = 1.0;
    p.hue_bin_width = 16;
    p.motion = MotionMethod::Mog2;
  } else if (preset == Preset::Default) {
    // `mod` plus the real-footage adjustments (docs/parameters.md says why each one).
    p.skin_sv_gate = true;
    p.nose_patch_face = 0.3;
    p.skin_s_min = 15;
    p.hue_spread = 1;
    p.motion_fill = 15;
    p.diff_span = 2;
    // The first diff_span frames have no earlier frame to difference against, and a nearly still
    // start falls under the gate: the avatar would have no pose there (docs/parameters.md).
    p.lead_in = true;
    p.scale_to_face = true;
    // No erosion and a small opening: real signers' hands in long sleeves are the only moving skin,
    // a thin region the 5 px erosion and 7 px opening halved (docs/parameters.md).
    p.erode_size = 0;
    p.open_size = 3;
    p.dilate_size = 13;
    p.min_motion_pixels = 3000;
    p.face_size_window = 15;
    p.grid_features = true;
  }
  return p;
}

namespace {

using Field = std::variant<bool ExtractionParams::*, int ExtractionParams::*, double ExtractionParams::*,
                           std::string ExtractionParams::*, MotionMethod ExtractionParams::*>;

struct Entry {
  ParamInfo info;
  Field field;
};

const std::vector<Entry>& entries() {
  using P = ExtractionParams;
  constexpr double inf = 1e9;
  static const std::vector<Entry> table = {
      {{"cascade", ParamKind::String, "", "face", "Haar cascade XML (empty: OpenCV's haarcascade_frontalface_alt2.xml)", 0, 0, ""}, &P::cascade},
      {{"face_first_only", ParamKind::Bool, "", "face", "Stop at the first (biggest) face, scanning from the largest window down (mod)", 0, 1, ""}, &P::face_first_only},
      {{"face_max_window", ParamKind::Float, "frame fraction", "face", "Largest search window side as a fraction of the frame side", 0.05, 1, ""}, &P::face_max_window},
      {{"face_min_window", ParamKind::Float, "frame fraction", "face", "Smallest search window side as a fraction of the frame height", 0.02, 1, ""}, &P::face_min_window},
      {{"face_scale_step", ParamKind::Float, "ratio", "face", "Scale factor between successive search window sizes", 1.01, 2, ""}, &P::face_scale_step},
      {{"face_min_neighbors", ParamKind::Int, "detections", "face", "Overlapping detections needed before a face counts", 0, 50, ""}, &P::face_min_neighbors},
      {{"face_reuse_last", ParamKind::Bool, "", "face", "A frame without a face is processed with the last face found", 0, 1, ""}, &P::face_reuse_last},
      {{"face_size_window", ParamKind::Int, "frames", "face", "The face box's width and height (the grid's scale, the nose patch) are the medians over the last this many detections, centred on the current one; steadies the grid against the detector's frame-to-frame scale jumps (0 or 1: each detection as it is)", 0, 1000, ""}, &P::face_size_window},
      {{"face_track", ParamKind::Bool, "", "face", "Follow the face: take the biggest face near the previous frame's (searching near it only, unless plain), the biggest anywhere when none is near and every face_track_every frames", 0, 1, ""}, &P::face_track},
      {{"face_track_margin", ParamKind::Float, "face widths", "face", "Face tracking: the search region, the previous face grown by this much on every side; a near face is one grouped from the windows inside it", 0.05, 5, ""}, &P::face_track_margin},
      {{"face_track_size", ParamKind::Float, "ratio", "face", "Face tracking: a near face's side is from the previous face width divided by this to times this", 1.05, 10, ""}, &P::face_track_size},
      {{"face_track_every", ParamKind::Int, "frames", "face", "Face tracking: the biggest face anywhere at least every this many frames (1: every frame)", 1, 100000, ""}, &P::face_track_every},
      {{"nose_patch", ParamKind::Float, "px@640x480", "skin", "Side of the square nose patch whose hues form the skin histogram", 2, 100, ""}, &P::nose_patch},
      {{"nose_patch_face", ParamKind::Float, "face width", "skin", "Nose patch side as a fraction of the face width (0: use nose_patch)", 0, 1, ""}, &P::nose_patch_face},
      {{"nose_drop", ParamKind::Float, "face height", "skin", "Nose patch centre below the face centre, as a fraction of face height", -0.5, 0.5, ""}, &P::nose_drop},
      {{"hue_bin_width", ParamKind::Int, "hue units (0..179)", "skin", "Hue histogram bin width (thesis: 8 for mod; orig unstated, 16)", 1, 180, ""}, &P::hue_bin_width},
      {{"hue_spread", ParamKind::Int, "bins", "skin", "Spread each hue bin to this many neighbours on both sides, wrapping at red (hue 179 is next to 0)", 0, 90, ""}, &P::hue_spread},
      {{"skin_threshold", ParamKind::Int, "0..255", "skin", "Back-projection value above which a pixel is skin", 0, 255, ""}, &P::skin_threshold},
      {{"skin_sv_gate", ParamKind::Bool, "", "skin", "Ignore low-saturation, dark and blown-out pixels in the histogram and the back-projection", 0, 1, ""}, &P::skin_sv_gate},
      {{"skin_s_min", ParamKind::Int, "0..255", "skin", "Saturation floor of the skin gate", 0, 255, ""}, &P::skin_s_min},
      {{"skin_v_min", ParamKind::Int, "0..255", "skin", "Value (brightness) floor of the skin gate", 0, 255, ""}, &P::skin_v_min},
      {{"skin_v_max", ParamKind::Int, "0..255", "skin", "Value (brightness) ceiling of the skin gate", 0, 255, ""}, &P::skin_v_max},
      {{"motion", ParamKind::Enum, "", "motion", "Background subtraction: Gaussian mixture (orig) or frame differencing (mod)", 0, 1, "mog2,diff"}, &P::motion},
      {{"diff_threshold", ParamKind::Int, "grey levels", "motion", "Grey-level difference that counts as motion", 0, 255, ""}, &P::diff_threshold},
      {{"diff_span", ParamKind::Int, "frames", "motion", "Difference against the frame this many frames back", 1, 30, ""}, &P::diff_span},
      {{"lead_in", ParamKind::Bool, "", "motion", "Frame differencing: the frames before the first processed one (the first diff_span have no frame that far back; a nearly still start falls under the motion gate) are differenced against the frame diff_span later instead, in a second pass run backwards over them (at most 120 frames)", 0, 1, ""}, &P::lead_in},
      {{"mog2_history", ParamKind::Int, "frames", "motion", "Frames in the Gaussian-mixture background model", 1, 10000, ""}, &P::mog2_history},
      {{"mog2_var_threshold", ParamKind::Float, "squared sigma", "motion", "Squared Mahalanobis distance beyond which a pixel is foreground", 1, 1000, ""}, &P::mog2_var_threshold},
      {{"motion_fill", ParamKind::Float, "px@640x480", "motion", "Dilate the motion mask by this side before AND with skin (0: off), so moving limbs are filled, not outlined", 0, 200, ""}, &P::motion_fill},
      {{"min_motion_pixels", ParamKind::Float, "px@640x480", "gate", "Frames with fewer moving pixels are not processed (no keyframe)", 0, inf, ""}, &P::min_motion_pixels},
      {{"erode_size", ParamKind::Float, "px@640x480", "morphology", "Erosion structuring element side (rectangular)", 0, 200, ""}, &P::erode_size},
      {{"open_size", ParamKind::Float, "px@640x480", "morphology", "Opening structuring element side (rectangular)", 0, 200, ""}, &P::open_size},
      {{"dilate_size", ParamKind::Float, "px@640x480", "morphology", "Dilation structuring element side (rectangular)", 0, 200, ""}, &P::dilate_size},
      {{"scale_to_face", ParamKind::Bool, "", "morphology", "Scale pixel sizes and the gate with the face width instead of the frame size", 0, 1, ""}, &P::scale_to_face},
      {{"reference_face_width", ParamKind::Float, "px@640x480", "morphology", "Face width the pixel sizes are meant for (with scale_to_face)", 10, 1000, ""}, &P::reference_face_width},
      {{"align_faces", ParamKind::Bool, "", "features", "Shift each frame so its face lines up with the first frame's face", 0, 1, ""}, &P::align_faces},
      {{"grid_features", ParamKind::Bool, "", "features", "Features from the wrist grid's area around the face (7 x 6 face widths, so they scale with the face: the same cell is the same feature pixels for any camera distance) instead of the whole frame; replaces align_faces", 0, 1, ""}, &P::grid_features},
      {{"feature_width", ParamKind::Int, "px", "features", "Feature image width (area resize)", 1, 640, ""}, &P::feature_width},
      {{"feature_height", ParamKind::Int, "px", "features", "Feature image height (area resize)", 1, 480, ""}, &P::feature_height},
      {{"plain", ParamKind::Bool, "", "speed", "The plain per-frame OpenCV pipeline, the baseline sasl bench compares with: whole-frame face search every frame, one OpenCV call per stage, one frame at a time", 0, 1, ""}, &P::plain},
      {{"threads", ParamKind::Int, "threads", "speed", "CPU backend: threads working on frames in parallel (0: one per core; 1: one frame at a time)", 0, 256, ""}, &P::threads},
      {{"gpu_faces", ParamKind::Bool, "", "speed", "CUDA backend: run the Viola-Jones cascade on the GPU (cuda/face_detect.cu; the same boxes as OpenCV's on every test frame) instead of on the host; ignored by the CPU backend", 0, 1, ""}, &P::gpu_faces},
  };
  return table;
}

const Entry& find_entry(const std::string& name) {
  for (const auto& e : entries())
    if (name == e.info.name) return e;
  throw Error("unknown parameter '" + name + "'");
}

std::string format_double(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

double parse_number(const Entry& e, const std::string& text) { return parse_param_number(e.info, text); }

}  // namespace

double parse_param_number(const ParamInfo& info, const std::string& text) {
  char* end = nullptr;
  double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(v))
    throw Error(std::string("parameter ") + info.name + ": '" + text + "' is not a number");
  if (v < info.min || v > info.max)
    throw Error(std::string("parameter ") + info.name + ": " + text + " is outside " + format_double(info.min) + ".." +
                format_double(info.max));
  if (info.kind == ParamKind::Int && v != std::floor(v))
    throw Error(std::string("parameter ") + info.name + ": '" + text + "' is not an integer");
  return v;
}

const std::vector<ParamInfo>& param_table() {
  static const std::vector<ParamInfo> infos = [] {
    std::vector<ParamInfo> v;
    for (const auto& e : entries()) v.push_back(e.info);
    return v;
  }();
  return infos;
}

std::string get_param(const ExtractionParams& p, const std::string& name) {
  const Entry& e = find_entry(name);
  return std::visit(
      [&](auto member) -> std::string {
        const auto& value = p.*member;
        using T = std::decay_t<decltype(value)>;
        if constexpr (std::is_same_v<T, bool>) return value ? "true" : "false";
        else if constexpr (std::is_same_v<T, int>) return std::to_string(value);
        else if constexpr (std::is_same_v<T, double>) return format_double(value);
        else if constexpr (std::is_same_v<T, std::string>) return value;
        else return value == MotionMethod::Mog2 ? "mog2" : "diff";
      },
      e.field);
}

void set_param(ExtractionParams& p, const std::string& name, const std::string& text) {
  const Entry& e = find_entry(name);
  std::visit(
      [&](auto member) {
        auto& value = p.*member;
        using T = std::decay_t<decltype(value)>;
        if constexpr (std::is_same_v<T, bool>) {
          if (text == "true" || text == "1" || text == "on") value = true;
          else if (text == "false" || text == "0" || text == "off") value = false;
          else throw Error("parameter " + name + ": '" + text + "' is not true/false");
        } else if constexpr (std::is_same_v<T, int>) {
          value = static_cast<int>(parse_number(e, text));
        } else if constexpr (std::is_same_v<T, double>) {
          value = parse_number(e, text);
        } else if constexpr (std::is_same_v<T, std::string>) {
          value = text;
        } else {
          if (text == "mog2" || text == "0") value = MotionMethod::Mog2;
          else if (text == "diff" || text == "1") value = MotionMethod::FrameDiff;
          else throw Error("parameter " + name + ": '" + text + "' is not mog2 or diff");
        }
      },
      e.field);
}

std::map<std::string, std::string> to_map(const ExtractionParams& p) {
  std::map<std::string, std::string> m;
  for (const auto& e : entries()) m[e.info.name] = get_param(p, e.info.name);
  m["preset"] = preset_name(p.preset);
  return m;
}

ExtractionParams from_map(Preset base, const std::map<std::string, std::string>& values) {
  auto it = values.find("preset");
  ExtractionParams p = ExtractionParams::for_preset(it != values.end() ? parse_preset(it->second) : base);
  for (const auto& [k, v] : values)
    if (k != "preset") set_param(p, k, v);
  return p;
}

std::string describe_differences(const ExtractionParams& a, const ExtractionParams& b) {
  std::string out;
  for (const auto& e : entries()) {
    std::string va = get_param(a, e.info.name), vb = get_param(b, e.info.name);
    if (va != vb) out += (out.empty() ? "" : ", ") + std::string(e.info.name) + " " + va + " vs " + vb;
  }
  return out;
}

}  // namespace sasl
