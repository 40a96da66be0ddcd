// Speed measurements as the thesis made them (docs/design.md, "Measuring"): per-stage frames per
// second (Table 5.3), end-to-end mean and minimum instantaneous frames per second per video (Table 6.6,
// Figure 6.4), per-frame latency percentiles, and SVM prediction against libsvm's own path. The CLI's
// `sasl bench` is a thin layer over this; the Python module can use it the same way.
//
// Every figure comes from analyse_video() (the one pipeline) with AnalysisOptions::timing: the
// stages time themselves inside the pipeline, nothing is re-implemented for the benchmark. Only
// the SVM baselines (libsvm's svm_predict / svm_predict_probability called directly) are separate
// code, kept in bench.cpp and labelled "baseline" wherever they are printed.
#pragma once
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/params.hpp"
#include "sasl/timing.hpp"

namespace sasl {

struct MachineInfo {
  std::string cpu;          // /proc/cpuinfo "model name" (or what the platform calls it)
  int cores = 0;            // logical CPUs online
  std::string os;           // uname: system, release, machine
  double load_average = -1; // 1-minute load average when the bench started (/proc/loadavg); -1 unknown
  std::string cuda_device;  // the CUDA backend's card ("NVIDIA H100 ..., 79.1 GiB, compute 9.0"); empty on cpu
  std::string sasl_version, opencv_version, libsvm_version;
};

// The machine the figures come from; the CUDA device only for backend "cuda".
MachineInfo machine_info(const std::string& backend);

struct BenchOptions {
  std::string backend = "cpu";
  bool preload = true;   // true: frames decoded into memory first, decoding timed on its own and
                         // left out of end to end; false: streamed from the file, decoding included
  int repeat = 3;        // runs per video and preset; figures are medians over them
  int max_batch = 0;     // AnalysisOptions::max_batch (0 = the backend's choice, 1 = frame by frame)
  bool baselines = true; // SVM paths compared on the processed frames' features (needs a model)
  bool plain_baseline = true;  // each preset also through the plain per-frame pipeline (ExtractionParams::plain)
  std::function<void(const std::string&)> log;  // one line per run, for progress; may be empty
};

// One stage: frames it ran on and the time spent in it.
struct StageRate {
  std::string key;    // JSON name: decode, face, skin, motion, morphology, align_resize, svm, grey, ...
  std::string label;  // table label
  long long frames = 0;
  double seconds = 0;
  bool measured = true;  // false: this backend does not time the stage on its own
  double fps() const { return seconds > 0 ? frames / seconds : 0; }
};

// One way of predicting both wrists over the same feature vectors.
struct SvmPathRate {
  std::string key;          // libsvm_predict, ours_cells, libsvm_probability, ours_probability, ours_probability_batch
  std::string label;
  bool baseline = false;    // libsvm called directly, not our prediction path
  bool probabilities = false;
  int frames_per_call = 1;
  long long frames = 0;
  double seconds = 0;       // median over the repeats
  std::string compared_with;  // key of the baseline whose cells these are compared with ("" for baselines)
  long long equal = 0;        // frames where both wrists' cells equal compared_with's
  double fps() const { return seconds > 0 ? frames / seconds : 0; }
};

// The optimised path's answers against the plain path's on the same video, frame by frame.
struct PlainComparison {
  long long frames = 0;          // 0: no plain run
  long long faces_equal = 0;     // face found, face box and face used all equal
  long long features_equal = 0;  // processed, cleaned pixel count and 40x30 features all equal
  long long cells_equal = 0;     // both wrists' cells equal (0 cells on both without a model)
};

// One video with one preset: medians over the repeats.
struct BenchRun {
  std::string video, preset;
  int frames = 0, processed = 0, faces = 0, width = 0, height = 0;
  double video_fps = 0;
  int batch = 1;
  std::string classifier;
  double mean_fps = 0;            // frames / end-to-end seconds
  double min_instantaneous_fps = 0;  // 1 / the slowest frame's time
  double median_latency_ms = 0, p99_latency_ms = 0, first_frame_ms = 0, max_latency_ms = 0;
  double loop_seconds = 0, setup_seconds = 0, preload_seconds = 0;
  std::vector<double> run_mean_fps;  // each repeat's mean fps, in order
  std::vector<double> frame_ms;      // per-frame latencies of the repeat with the median end-to-end time
  StageTimes stages;                 // each field the median over the repeats
  std::vector<SvmPathRate> svm;      // empty without a model or with baselines off
  PlainComparison versus_plain;      // against the plain run of the same video and preset
};

struct BenchReport {
  MachineInfo machine;
  std::string backend, model;
  bool preload = true;
  int repeat = 3, max_batch = 0;
  std::vector<BenchRun> runs;  // video-major, then preset
  // The baseline: each run again through the plain per-frame OpenCV pipeline (labels "<preset> plain"),
  // in the same order as runs; empty with plain_baseline off.
  std::vector<BenchRun> plain_runs;
  std::vector<std::string> presets;
};

// All videos of one preset together: frames over the summed end-to-end times, and the median and
// 99th percentile of every frame's latency (each video's median run), as if one long video.
struct BenchSummary {
  std::string preset;
  int videos = 0;
  long long frames = 0;
  double mean_fps = 0, median_latency_ms = 0, p99_latency_ms = 0;
};
std::vector<BenchSummary> summarise(const std::vector<BenchRun>& runs);

// Presets: (label, parameters) pairs, measured in this order for each video. model may be null
// (no SVM stage); model_path is only reported. Throws sasl::Error as analyse_video does.
BenchReport run_bench(const std::vector<std::string>& videos,
                      const std::vector<std::pair<std::string, ExtractionParams>>& presets, const WristModel* model,
                      const std::string& model_path, const BenchOptions& options);

// The thesis's stages in Table 5.3's layout (decode, face, skin, motion, morphology, align + resize,
// SVM), then the rest of the extraction time: grey conversion, unsplit mask work, waits, other.
std::vector<StageRate> stage_rates(const StageTimes& t, bool preload);

std::string format_bench(const BenchReport& report);  // the human-readable tables
std::string bench_json(const BenchReport& report);
void write_bench_json(const std::string& path, const BenchReport& report);  // temporary file, then rename

}  // namespace sasl
