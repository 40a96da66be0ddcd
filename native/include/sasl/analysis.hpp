// Video -> per-frame predictions: the one pipeline that the CLI, the Python module and the tests
// all use (docs/design.md, "Overview").
#pragma once
#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "sasl/decoder.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "sasl/timing.hpp"
#include "sasl/video.hpp"

namespace sasl {

struct FramePrediction {
  FrameFeatures features;
  WristPrediction cells;  // zero cells when not processed or no model; the decoder's when one ran
  int svm_right_cell = 0, svm_left_cell = 0;  // the SVMs' own cells of this frame (= cells without a decoder)
};

// Progress: (frames done, frames expected or -1). Return false to cancel.
using ProgressFn = std::function<bool(int, int)>;

// What analyse_video measured, when asked to (AnalysisOptions::timing).
struct AnalysisTiming {
  StageTimes stages;             // per-stage totals over the video (decode, extraction stages, SVM)
  double setup_seconds = 0;      // backend, extractor (face cascade), classifier, opening the video
  double preload_seconds = 0;    // preload: reading and decoding every frame before the first is processed
  double loop_seconds = 0;       // end to end: the first frame in to the last prediction out (stream: decoding included)
  // Per frame, in order: reading it (stream: decoding), extraction, classification. A batch of
  // frames extracted together (CUDA throughput mode) gives each of its frames the batch's time / its size.
  std::vector<double> frame_seconds;
  int batch = 1;                 // frames per extraction call
  std::string classifier;        // Classifier::name(); empty without a model
  // The lead-in pass (ExtractionParams::lead_in) after the loop, outside the stage times above:
  // its time (extraction and classification) and the frames it processed.
  double lead_in_seconds = 0;
  int lead_in_frames = 0;
};

struct AnalysisOptions {
  std::string backend = "cpu";
  bool preload = false;
  int max_batch = 0;               // frames per extraction call at most; 0 = the backend's choice, 1 = frame by frame
  AnalysisTiming* timing = nullptr;  // filled when given (no clock is read otherwise)
  bool keep_features = false;      // keep the 40x30 images in the result
  bool with_probabilities = true;
  bool keep_probabilities = true;  // keep the per-cell probabilities (right_prob, left_prob) of every frame;
                                   // false: only cells and confidences (memory flat over long videos)
  DecoderParams decoder;           // over the processed frames once all are classified (decoder.hpp)
  ProgressFn progress;
  // Stage dumps: frames to dump (empty = none; {-1} = all) into dump_dir.
  std::string dump_dir;
  std::vector<int> dump_frames;
};

struct AnalysisResult {
  std::vector<FramePrediction> frames;
  double fps = 0;
  cv::Size size;
  double seconds = 0;  // wall time of extraction + prediction
  // What the backend had to change to carry on (CUDA out of device memory: fewer frames or rows at
  // once), one line each; the results are the same as without.
  std::vector<std::string> warnings;
  DecoderKind decoder = DecoderKind::None;  // what chose the cells (AnalysisOptions::decoder)
  int faces_found() const;
  int processed() const;
  // Frames without a detected face that were given the last face found (face_reuse_last).
  int frames_with_held_face() const;
};

// model may be null (extraction only). Prediction goes through the backend's classifier
// (Backend::make_classifier), one call per extraction batch with the batch's processed frames.
AnalysisResult analyse_video(const std::string& path, const ExtractionParams& params,
                             const WristModel* model, const AnalysisOptions& options);

// Writes the stage images of one frame as PNGs: DIR/frame_000012_1_face.png ... _6_features.png.
void write_stage_images(const std::string& dir, int frame, const StageImages& st);

// PRED.csv (docs/design.md, "The command line and headless contracts"), written to a temporary
// file and renamed.
void write_predictions_csv(const std::string& path, const AnalysisResult& result);

// Feature files (.saslfeat): sasl's binary format, see docs/formats.md.
void write_features_file(const std::string& path, const AnalysisResult& result,
                         const ExtractionParams& params);
struct FeatureFile {
  ExtractionParams params;
  std::vector<FrameFeatures> frames;  // every frame; features only for processed ones
};
FeatureFile read_features_file(const std::string& path);
// The same from a file's bytes in memory (the fuzz targets); `name` stands for the file in messages.
FeatureFile parse_features_file(std::string_view data, const std::string& name);
// libsvm text (docs/design.md, "Pipeline stages per frame"): one line per processed frame, label
// then 1-based index:value.
void write_libsvm_file(const std::string& path, const std::vector<FrameFeatures>& frames,
                       const std::vector<int>& labels /* per frame, or empty for 0 */);

// Labels CSV: frame,right_x,right_y,left_x,left_y (pixels) or frame,right_cell,left_cell.
struct FrameLabel {
  int frame = -1;
  bool has_pixels = false;
  double right_x = 0, right_y = 0, left_x = 0, left_y = 0;
  int right_cell = 0, left_cell = 0;
};
// Throws sasl::Error naming the file and line; cell_count > 0: cells above it are refused too.
std::vector<FrameLabel> read_labels_csv(const std::string& path, int cell_count = 0);
std::vector<FrameLabel> parse_labels_csv(std::string_view text, const std::string& name, int cell_count = 0);  // from memory

// Pairs processed frames with labels into training samples (cells from the frame's face box).
std::vector<TrainingSample> make_samples(const FeatureFile& features, const std::vector<FrameLabel>& labels,
                                         const GridParams& grid);

// Training augmentation: each sample seen in a mirror, as a signer of the other handedness would
// give it. The features are flipped left to right and the wrists swap: the right wrist's cell is
// the mirror image of the left wrist's, and the other way round. Exact only when the features are
// cut from the grid's own region (grid_features), which is centred on the face like the grid
// itself; throws sasl::Error otherwise, or when the grid is not symmetric about the face centre.
std::vector<TrainingSample> mirrored_samples(const std::vector<TrainingSample>& samples, const GridParams& grid,
                                             const ExtractionParams& params);
// The cell's mirror image about the grid's vertical centre line (same row, column cols-1-col).
int mirrored_cell(const GridParams& grid, int cell);

// Writes the file at path through fn(tmp) atomically, as sasl::write_file_atomically does
// (sasl/atomic_file.hpp): temporary file beside path, fsync, rename, fsync of the folder.
void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& fn);

}  // namespace sasl
