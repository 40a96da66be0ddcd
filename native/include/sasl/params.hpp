// Extraction parameters: one struct, one table describing every field (name, unit, help, default
// per preset). The CLI's --set, the Python module, the Blender panel and the model file all go
// through the table, so a parameter is added in exactly one place (params.cpp).
#pragma once
#include <map>
#include <string>
#include <vector>

namespace sasl {

enum class Preset { Orig, Mod, Default };
enum class MotionMethod { Mog2 = 0, FrameDiff = 1 };

const char* preset_name(Preset p);
Preset parse_preset(const std::string& name);  // throws sasl::Error on an unknown name

// Pixel sizes are given for a 640x480 frame (the thesis's) and scaled with the frame: lengths by
// sqrt(frame area / 640x480), pixel counts by the area ratio. With scale_to_face on, lengths scale
// with the first detected face width relative to reference_face_width instead (counts by its square).
struct ExtractionParams {
  // face (Viola-Jones)
  std::string cascade;               // cascade XML path; empty = OpenCV's haarcascade_frontalface_alt2.xml
  bool face_first_only = true;       // stop at the first (biggest) face, scanning windows from large to small
  double face_max_window = 0.353553; // largest search window side / frame side (sqrt(1/8))
  double face_min_window = 0.12;     // smallest search window side / frame height
  double face_scale_step = 1.1;      // scale factor between search window sizes
  int face_min_neighbors = 3;        // detections to group before a face counts
  bool face_reuse_last = true;       // a frame without a face uses the last face found
  int face_size_window = 0;          // frames: the face box's size for the grid and the nose patch is the
                                     // median over the last this many detections (0, 1: the detection's own)
  // face tracking: search near the previous frame's face instead of the whole frame (not with plain)
  bool face_track = true;            // on; a whole-frame search when the local one finds no face
  double face_track_margin = 0.3;    // search region: the previous face grown by this many face widths per side
  double face_track_size = 1.3;      // near faces' sides: from the previous face width / this to x this
  int face_track_every = 30;         // a whole-frame search at least every this many frames (1 = every frame)
  // skin (nose hue histogram back-projection)
  double nose_patch = 10;            // nose patch side, px at 640x480
  double nose_patch_face = 0;        // nose patch side as a fraction of face width; 0 = use nose_patch
  double nose_drop = 0.08;           // nose centre below the face centre, fraction of face height
  int hue_bin_width = 8;             // histogram bin width in OpenCV hue units (0..179)
  int hue_spread = 0;                // widen each histogram bin to this many neighbours, circularly (hue 179 is next to 0)
  int skin_threshold = 60;           // back-projection value above which a pixel is skin (0..255)
  bool skin_sv_gate = false;         // ignore low-saturation / dark / blown-out pixels
  int skin_s_min = 40;               // saturation floor (0..255)
  int skin_v_min = 50;               // value floor (0..255)
  int skin_v_max = 250;              // value ceiling (0..255)
  // motion
  MotionMethod motion = MotionMethod::FrameDiff;
  int diff_threshold = 20;           // grey-level difference that counts as motion (0..255)
  int diff_span = 1;                 // difference against the frame this many frames back
  bool lead_in = false;              // frames before the first processed one differenced against the frame diff_span later
  int mog2_history = 500;            // frames in the Gaussian-mixture background model
  double mog2_var_threshold = 16;    // squared Mahalanobis distance for foreground
  double motion_fill = 0;            // dilate motion by this side (px at 640x480) before AND with skin; 0 = off
  // gate
  double min_motion_pixels = 7000;   // fewer moving pixels (at 640x480) -> frame not processed
  // morphology (rectangular structuring elements, px at 640x480)
  double erode_size = 17;
  double open_size = 21;
  double dilate_size = 13;
  bool scale_to_face = false;        // scale lengths with the face instead of the frame
  double reference_face_width = 120; // face width (px at 640x480) that the sizes above are meant for
  // normalisation and features
  bool align_faces = true;           // shift so the face lines up with the first frame's face
  bool grid_features = false;        // features from the wrist grid's area around the face (scaled with the
                                     // face) instead of the whole frame; align_faces is then not needed
  int feature_width = 40;
  int feature_height = 30;
  // speed: how the answers are computed
  bool plain = false;                // the plain per-frame OpenCV pipeline (the benchmark's baseline): whole-frame
                                     // face search every frame, one OpenCV call per stage, one frame at a time
  int threads = 0;                   // CPU backend: threads working on frames in parallel; 0 = one per core
  bool gpu_faces = false;            // CUDA backend: the face cascade on the GPU (same boxes as the host's)

  static ExtractionParams for_preset(Preset p);
  Preset preset = Preset::Default;   // what for_preset() started from (informational)
};

enum class ParamKind { Bool, Int, Float, Enum, String };

struct ParamInfo {
  const char* name;
  ParamKind kind;
  const char* unit;
  const char* group;    // face, skin, motion, gate, morphology, features, speed
  const char* help;
  double min, max;      // numeric range (ignored for Bool/String)
  const char* choices;  // Enum only: "mog2,diff" (index = value)
};

const std::vector<ParamInfo>& param_table();
// A numeric value of a table's parameter, checked against its range and kind (sasl::Error naming it).
double parse_param_number(const ParamInfo& info, const std::string& text);

// Values as text, keyed by ParamInfo::name ("true"/"false", integers, floats, enum names).
std::map<std::string, std::string> to_map(const ExtractionParams& p);
void set_param(ExtractionParams& p, const std::string& name, const std::string& value);  // throws
std::string get_param(const ExtractionParams& p, const std::string& name);
ExtractionParams from_map(Preset base, const std::map<std::string, std::string>& values);
std::string describe_differences(const ExtractionParams& a, const ExtractionParams& b);  // "" if equal

}  // namespace sasl
