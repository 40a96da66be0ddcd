// The benchmark (sasl/bench.hpp): runs analyse_video() with timing on, takes medians over repeats,
// and compares SVM prediction paths on the processed frames' features.
#include "sasl/bench.hpp"

#include <svm.h>
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <numeric>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>

#include <opencv2/core/version.hpp>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/version.hpp"

namespace sasl {

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}

// Nearest rank: the smallest value with at least q of the values at or below it.
double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t rank = static_cast<size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::min(v.size(), std::max<size_t>(rank, 1)) - 1];
}

std::string base_name(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t");
  const auto e = s.find_last_not_of(" \t\r\n");
  return b == std::string::npos ? "" : s.substr(b, e - b + 1);
}

// The median of each field of StageTimes over the repeats.
StageTimes median_times(const std::vector<StageTimes>& runs) {
  static const std::vector<int64_t StageTimes::*> fields = {
      &StageTimes::decode_ns,   &StageTimes::colour_ns,     &StageTimes::face_ns,         &StageTimes::motion_ns,
      &StageTimes::masks_ns,    &StageTimes::skin_ns,       &StageTimes::morphology_ns,   &StageTimes::align_resize_ns,
      &StageTimes::finish_ns,   &StageTimes::extract_ns,    &StageTimes::svm_ns,          &StageTimes::frames,
      &StageTimes::masked_frames, &StageTimes::predicted_frames};
  StageTimes out;
  for (auto f : fields) {
    std::vector<double> v;
    for (const auto& r : runs) v.push_back(static_cast<double>(r.*f));
    out.*f = static_cast<int64_t>(std::llround(median(v)));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// SVM paths. The baselines call libsvm directly, as a program using libsvm on its own would: per
// frame, the sparse vector (1-based indices, zeros left out), then svm_predict (cells only) or
// svm_predict_probability (cells and probabilities) on each wrist's SVM.

using Cells = std::vector<std::pair<int, int>>;  // (right, left) per frame

Cells baseline_libsvm(const WristModel& model, const std::vector<float>& rows, int n, int dim, bool probabilities) {
  Cells cells(static_cast<size_t>(n));
  std::vector<svm_node> x;
  x.reserve(static_cast<size_t>(dim) + 1);
  std::vector<double> p(static_cast<size_t>(std::max(svm_get_nr_class(model.right()), svm_get_nr_class(model.left()))));
  const bool prob_right = probabilities && svm_check_probability_model(model.right());
  const bool prob_left = probabilities && svm_check_probability_model(model.left());
  for (int r = 0; r < n; ++r) {
    const float* f = rows.data() + static_cast<size_t>(r) * dim;
    x.clear();
    for (int k = 0; k < dim; ++k)
      if (f[k] != 0) x.push_back({k + 1, f[k]});
    x.push_back({-1, 0});
    const double right = prob_right ? svm_predict_probability(model.right(), x.data(), p.data())
                                    : svm_predict(model.right(), x.data());
    const double left = prob_left ? svm_predict_probability(model.left(), x.data(), p.data())
                                  : svm_predict(model.left(), x.data());
    cells[static_cast<size_t>(r)] = {static_cast<int>(std::lround(right)), static_cast<int>(std::lround(left))};
  }
  return cells;
}

// Ours: the backend's classifier (what analyse_video predicts with), frames_per_call rows per call.
Cells ours(Classifier& classifier, const std::vector<float>& rows, int n, int dim, bool probabilities,
           int frames_per_call) {
  Cells cells;
  cells.reserve(static_cast<size_t>(n));
  for (int r = 0; r < n; r += frames_per_call) {
    const int m = std::min(frames_per_call, n - r);
    for (const auto& w : classifier.predict(rows.data() + static_cast<size_t>(r) * dim, m, probabilities))
      cells.emplace_back(w.right_cell, w.left_cell);
  }
  return cells;
}

std::vector<SvmPathRate> compare_svm_paths(const WristModel& model, Classifier& classifier,
                                           const std::vector<float>& rows, int n, int repeat) {
  const int dim = model.feature_size();
  std::vector<SvmPathRate> out;
  if (n == 0) return out;
  (void)classifier.predict(rows.data(), 1, true);  // warm-up, untimed (the GPU copies the model on first use)
  const std::string name = classifier.name();
  struct Path {
    std::string key, label;
    bool baseline, probabilities;
    int per_call;
    std::string compared_with;
  };
  const std::vector<Path> paths = {
      {"libsvm_predict", "baseline: libsvm svm_predict, per frame", true, false, 1, ""},
      {"ours_cells", "ours: " + name + ", cells only, per frame", false, false, 1, "libsvm_predict"},
      {"libsvm_probability", "baseline: libsvm svm_predict_probability, per frame", true, true, 1, ""},
      {"ours_probability", "ours: " + name + ", with probabilities, per frame", false, true, 1, "libsvm_probability"},
      {"ours_probability_batch", "ours: " + name + ", with probabilities, all frames in one call", false, true, n,
       "libsvm_probability"},
  };
  std::map<std::string, Cells> answers;
  for (const Path& p : paths) {
    std::vector<double> seconds;
    Cells cells;
    for (int k = 0; k < std::max(1, repeat); ++k) {
      const int64_t t0 = steady_now_ns();
      cells = p.baseline ? baseline_libsvm(model, rows, n, dim, p.probabilities)
                         : ours(classifier, rows, n, dim, p.probabilities, p.per_call);
      seconds.push_back((steady_now_ns() - t0) * 1e-9);
    }
    SvmPathRate r;
    r.key = p.key;
    r.label = p.label;
    r.baseline = p.baseline;
    r.probabilities = p.probabilities;
    r.frames_per_call = p.per_call;
    r.frames = n;
    r.seconds = median(seconds);
    r.compared_with = p.compared_with;
    if (!p.compared_with.empty()) {
      const Cells& ref = answers.at(p.compared_with);
      for (size_t i = 0; i < cells.size() && i < ref.size(); ++i) r.equal += cells[i] == ref[i];
    }
    answers[p.key] = std::move(cells);
    out.push_back(std::move(r));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Output helpers

std::string fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

std::string pad(const std::string& s, size_t width, bool right_align = true) {
  if (s.size() >= width) return s;
  return right_align ? std::string(width - s.size(), ' ') + s : s + std::string(width - s.size(), ' ');
}

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (const unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      case '\r': out += "\\r"; break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

std::string json_number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

MachineInfo machine_info(const std::string& backend) {
  MachineInfo m;
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string key = trim(line.substr(0, colon));
    if (key == "model name" || key == "Model" || key == "Hardware" || key == "cpu model") {
      m.cpu = trim(line.substr(colon + 1));
      if (key == "model name") break;
    }
  }
  if (m.cpu.empty()) m.cpu = "unknown CPU";
  const long cores = sysconf(_SC_NPROCESSORS_ONLN);
  m.cores = cores > 0 ? static_cast<int>(cores) : 0;
  std::ifstream loadavg("/proc/loadavg");
  double load = -1;
  if (loadavg >> load) m.load_average = load;
  struct utsname u {};
  if (uname(&u) == 0) m.os = std::string(u.sysname) + " " + u.release + " " + u.machine;
  m.sasl_version = SASL_VERSION;
  m.opencv_version = CV_VERSION;
  m.libsvm_version = std::to_string(LIBSVM_VERSION / 100) + "." + std::to_string(LIBSVM_VERSION % 100);
  if (backend == "cuda") {
    const std::vector<DeviceInfo> devices = cuda_devices();
    if (!devices.empty()) {  // the backend's default device
      const DeviceInfo& d = devices.front();
      m.cuda_device = d.name + ", " + fmt("%.1f", d.memory_bytes / 1073741824.0) + " GiB, compute " +
                      std::to_string(d.compute_major) + "." + std::to_string(d.compute_minor);
    }
  }
  return m;
}

std::vector<StageRate> stage_rates(const StageTimes& t, bool preload) {
  const double s = 1e-9;
  const bool split = t.skin_ns + t.morphology_ns + t.align_resize_ns > 0 || t.masked_frames == 0;
  std::vector<StageRate> r;
  r.push_back({"decode", preload ? "decode (preloaded, not in end to end)" : "decode", t.frames, t.decode_ns * s, true});
  r.push_back({"face", "face detection", t.frames, t.face_ns * s, true});
  r.push_back({"skin", "skin detection", t.masked_frames, t.skin_ns * s, split});
  r.push_back({"motion", "background subtraction", t.frames, t.motion_ns * s, true});
  r.push_back({"morphology", "morphology", t.masked_frames, t.morphology_ns * s, split});
  r.push_back({"align_resize", "align + resize", t.masked_frames, t.align_resize_ns * s, split});
  r.push_back({"svm", "SVM (both wrists)", t.predicted_frames, t.svm_ns * s, true});
  // The rest of the extraction time.
  r.push_back({"grey", "  grey conversion (face, motion)", t.frames, t.colour_ns * s, true});
  const int64_t unsplit = t.masks_ns - (t.skin_ns + t.morphology_ns + t.align_resize_ns);
  r.push_back({"masks_unsplit", split ? "  mask work outside the stages" : "  skin .. resize (not split)",
               t.masked_frames, std::max<int64_t>(unsplit, 0) * s, true});
  r.push_back({"finish", "  waiting for asynchronous work (CUDA)", t.frames, t.finish_ns * s, true});
  const int64_t other = t.extract_ns - (t.colour_ns + t.face_ns + t.motion_ns + t.masks_ns + t.finish_ns);
  r.push_back({"other", "  other (shared decisions, copies)", t.frames, std::max<int64_t>(other, 0) * s, true});
  r.push_back({"extract", "extraction, all stages", t.frames, t.extract_ns * s, true});
  return r;
}

namespace {

// One video with one set of parameters, options.repeat times: medians, and the last run's results
// (with features) in *last.
BenchRun measure(const std::string& video, const std::string& label, const ExtractionParams& params,
                 const WristModel* model, const BenchOptions& options, AnalysisResult& last) {
  BenchRun run;
  run.video = video;
  run.preset = label;
  std::vector<StageTimes> stage_runs;
  std::vector<double> mean_fps, median_ms, p99_ms, first_ms, max_ms, loop_s, setup_s, preload_s;
  std::vector<std::vector<double>> frame_ms;
  for (int k = 0; k < options.repeat; ++k) {
    if (options.log)
      options.log("bench: " + base_name(video) + " " + label + " run " + std::to_string(k + 1) + "/" +
                  std::to_string(options.repeat));
    AnalysisTiming timing;
    AnalysisOptions o;
    o.backend = options.backend;
    o.preload = options.preload;
    o.max_batch = options.max_batch;
    o.timing = &timing;
    o.keep_features = k + 1 == options.repeat;  // the last run's features feed the SVM comparison
    AnalysisResult r = analyse_video(video, params, model, o);
    const std::vector<double>& fs = timing.frame_seconds;
    const double slowest = fs.empty() ? 0 : *std::max_element(fs.begin(), fs.end());
    mean_fps.push_back(timing.loop_seconds > 0 ? r.frames.size() / timing.loop_seconds : 0);
    median_ms.push_back(median(fs) * 1e3);
    p99_ms.push_back(percentile(fs, 0.99) * 1e3);
    first_ms.push_back(fs.empty() ? 0 : fs.front() * 1e3);
    max_ms.push_back(slowest * 1e3);
    frame_ms.emplace_back(fs.size());
    std::transform(fs.begin(), fs.end(), frame_ms.back().begin(), [](double x) { return x * 1e3; });
    loop_s.push_back(timing.loop_seconds);
    setup_s.push_back(timing.setup_seconds);
    preload_s.push_back(timing.preload_seconds);
    stage_runs.push_back(timing.stages);
    run.run_mean_fps.push_back(mean_fps.back());
    run.batch = timing.batch;
    run.classifier = timing.classifier;
    if (k + 1 == options.repeat) last = std::move(r);
  }
  run.frames = static_cast<int>(last.frames.size());
  run.processed = last.processed();
  run.faces = last.faces_found();
  run.width = last.size.width;
  run.height = last.size.height;
  run.video_fps = last.fps;
  // Rates from the median times, so that they agree with the times also for an even number of runs.
  run.loop_seconds = median(loop_s);
  if (!loop_s.empty()) {  // the frames of the run with the (lower) median time
    std::vector<size_t> order(loop_s.size());
    std::iota(order.begin(), order.end(), size_t{0});
    const auto mid = order.begin() + static_cast<long>((order.size() - 1) / 2);
    std::nth_element(order.begin(), mid, order.end(), [&](size_t a, size_t b) { return loop_s[a] < loop_s[b]; });
    run.frame_ms = std::move(frame_ms[*mid]);
  }
  run.max_latency_ms = median(max_ms);
  run.mean_fps = run.loop_seconds > 0 ? run.frames / run.loop_seconds : 0;
  run.min_instantaneous_fps = run.max_latency_ms > 0 ? 1e3 / run.max_latency_ms : 0;
  run.median_latency_ms = median(median_ms);
  run.p99_latency_ms = median(p99_ms);
  run.first_frame_ms = median(first_ms);
  run.setup_seconds = median(setup_s);
  run.preload_seconds = median(preload_s);
  run.stages = median_times(stage_runs);
  return run;
}

// How the optimised run's answers compare with the plain path's, frame by frame.
PlainComparison compare_answers(const AnalysisResult& ours, const AnalysisResult& plain) {
  PlainComparison c;
  const size_t n = std::min(ours.frames.size(), plain.frames.size());
  c.frames = static_cast<long long>(n);
  for (size_t i = 0; i < n; ++i) {
    const FramePrediction &a = ours.frames[i], &b = plain.frames[i];
    c.faces_equal += a.features.face_found == b.features.face_found && a.features.face == b.features.face &&
                     a.features.face_used == b.features.face_used;
    const bool same_features = a.features.processed == b.features.processed &&
                               a.features.cleaned_pixels == b.features.cleaned_pixels &&
                               a.features.features.size() == b.features.features.size() &&
                               (a.features.features.empty() ||
                                cv::norm(a.features.features, b.features.features, cv::NORM_INF) == 0);
    c.features_equal += same_features;
    c.cells_equal += a.cells.right_cell == b.cells.right_cell && a.cells.left_cell == b.cells.left_cell;
  }
  return c;
}

}  // namespace

BenchReport run_bench(const std::vector<std::string>& videos,
                      const std::vector<std::pair<std::string, ExtractionParams>>& presets, const WristModel* model,
                      const std::string& model_path, const BenchOptions& options) {
  if (videos.empty()) throw Error("bench: no videos");
  if (presets.empty()) throw Error("bench: no presets");
  if (options.repeat < 1) throw Error("bench: repeat must be 1 or more");
  BenchReport report;
  report.machine = machine_info(options.backend);
  report.backend = options.backend;
  report.model = model ? model_path : "";
  report.preload = options.preload;
  report.repeat = options.repeat;
  report.max_batch = options.max_batch;
  for (const auto& p : presets) report.presets.push_back(p.first);

  std::unique_ptr<Classifier> classifier;
  if (model && options.baselines) classifier = make_backend(options.backend)->make_classifier(*model);

  for (const std::string& video : videos) {
    for (const auto& [label, params] : presets) {
      AnalysisResult last;
      BenchRun run = measure(video, label, params, model, options, last);
      // The baseline: the same parameters through the plain per-frame OpenCV pipeline.
      if (options.plain_baseline && !params.plain) {
        ExtractionParams plain = params;
        plain.plain = true;
        AnalysisResult plain_last;
        report.plain_runs.push_back(measure(video, label + " plain", plain, model, options, plain_last));
        run.versus_plain = compare_answers(last, plain_last);
      }

      if (classifier) {
        std::vector<float> rows;
        int n = 0;
        for (const auto& f : last.frames) {
          if (!f.features.processed) continue;
          const std::vector<float> v = feature_vector(f.features.features);
          rows.insert(rows.end(), v.begin(), v.end());
          ++n;
        }
        run.svm = compare_svm_paths(*model, *classifier, rows, n, options.repeat);
      }
      report.runs.push_back(std::move(run));
    }
  }
  return report;
}

// ---------------------------------------------------------------------------------------------

std::string format_bench(const BenchReport& rep) {
  std::ostringstream o;
  const MachineInfo& m = rep.machine;
  o << "sasl bench: sasl " << m.sasl_version << ", OpenCV " << m.opencv_version << ", libsvm " << m.libsvm_version << "\n";
  o << "machine: " << m.cpu << ", " << m.cores << " cores, " << m.os;
  if (m.load_average >= 0) o << ", load average " << fmt("%.2f", m.load_average) << " at the start";
  o << "\n";
  if (!m.cuda_device.empty()) o << "CUDA device: " << m.cuda_device << "\n";
  const int batch = rep.runs.empty() ? 1 : rep.runs.front().batch;
  o << "backend " << rep.backend << ", "
    << (rep.preload ? "frames preloaded (decoding timed on its own, not in end to end)"
                    : "streamed from the file (decoding in end to end)")
    << ", " << (batch > 1 ? "batches of " + std::to_string(batch) + " frames" : std::string("frame by frame")) << ", "
    << rep.repeat << (rep.repeat == 1 ? " run" : " runs") << " per video and preset (medians)\n";
  o << "model: " << (rep.model.empty() ? "none (no SVM stage)" : rep.model);
  if (!rep.runs.empty() && !rep.runs.front().classifier.empty()) o << ", classifier " << rep.runs.front().classifier;
  o << "\n";

  // Per-stage tables: each preset's stage times summed over the videos.
  std::vector<StageTimes> totals(rep.presets.size());
  std::vector<double> loop_seconds(rep.presets.size(), 0.0);
  long long all_frames = 0;
  for (const BenchRun& r : rep.runs) {
    const size_t i = static_cast<size_t>(std::find(rep.presets.begin(), rep.presets.end(), r.preset) - rep.presets.begin());
    if (i < totals.size()) totals[i] += r.stages, loop_seconds[i] += r.loop_seconds;
    if (i == 0) all_frames += r.frames;
  }
  const size_t videos = rep.presets.empty() ? 0 : rep.runs.size() / rep.presets.size();
  o << "\nPer-stage frames per second (thesis Table 5.3), " << videos << (videos == 1 ? " video, " : " videos, ")
    << all_frames << " frames\n";
  const size_t label_width = 40, col = 11;
  auto header = [&](const char* first) {
    o << pad(first, label_width, false);
    for (const auto& p : rep.presets) o << pad(p, col);
  };
  header("stage");
  const bool ratio = rep.presets.size() == 2;
  if (ratio) o << pad(rep.presets[1] + "/" + rep.presets[0], col + 4);
  o << "\n";
  std::vector<std::vector<StageRate>> rates;
  for (const auto& t : totals) rates.push_back(stage_rates(t, rep.preload));
  const std::vector<std::string> thesis_rows = {"decode", "face", "skin", "motion", "morphology", "align_resize", "svm",
                                                "extract"};
  auto find = [](const std::vector<StageRate>& r, const std::string& key) -> const StageRate* {
    for (const auto& s : r)
      if (s.key == key) return &s;
    return nullptr;
  };
  for (const std::string& key : thesis_rows) {
    if (key == "svm" && rep.model.empty()) continue;
    const StageRate* first = find(rates.front(), key);
    o << pad(key == "extract" ? "extraction, all stages together" : first->label, label_width, false);
    std::vector<double> values;
    for (const auto& r : rates) {
      const StageRate* s = find(r, key);
      const bool shown = s && s->measured && s->frames > 0 && s->seconds > 0;
      o << pad(shown ? fmt("%.1f", s->fps()) : "-", col);
      values.push_back(shown ? s->fps() : 0);
    }
    if (ratio) o << pad(values[0] > 0 && values[1] > 0 ? fmt("%.2f", values[1] / values[0]) : "-", col + 4);
    o << "\n";
  }
  o << pad("frames through skin .. resize", label_width, false);
  for (const auto& t : totals) o << pad(std::to_string(t.masked_frames), col);
  o << "\n";
  o << "(a stage's frames per second = frames it ran on / time in it; skin, morphology and align + resize run on\n"
       " processed frames only, SVM on processed frames with a model; '-' = not timed on its own by this backend)\n";

  // Where a frame's time goes: ms per video frame, adding up to end to end.
  o << "\nTime per video frame, ms (medians over the runs; the rows below 'decode' add up to end to end)\n";
  header("stage");
  o << "\n";
  for (size_t row = 0; !rates.empty() && row < rates.front().size(); ++row) {
    const std::string& key = rates.front()[row].key;
    if (key == "extract" || (key == "svm" && rep.model.empty())) continue;
    std::string label = rates.front()[row].label;
    if (label.rfind("  ", 0) == 0) label = label.substr(2);
    o << pad(label, label_width, false);
    for (size_t i = 0; i < rates.size(); ++i) {
      const StageRate* s = find(rates[i], key);
      const long long frames = totals[i].frames;
      const bool shown = s && s->measured && frames > 0;
      o << pad(shown ? fmt("%.3f", s->seconds * 1e3 / frames) : "-", col);
    }
    o << "\n";
  }
  o << pad("rest of the loop (frame copies, results)", label_width, false);
  for (size_t i = 0; i < totals.size(); ++i) {
    const StageTimes& t = totals[i];
    const double rest = loop_seconds[i] - (t.extract_ns + t.svm_ns + (rep.preload ? 0 : t.decode_ns)) * 1e-9;
    o << pad(t.frames > 0 ? fmt("%.3f", std::max(rest, 0.0) * 1e3 / t.frames) : "-", col);
  }
  o << "\n" << pad("end to end", label_width, false);
  for (size_t i = 0; i < totals.size(); ++i)
    o << pad(totals[i].frames > 0 ? fmt("%.3f", loop_seconds[i] * 1e3 / totals[i].frames) : "-", col);
  o << "\n";

  // End to end.
  o << "\nEnd to end (thesis Table 6.6, Figure 6.4), median of " << rep.repeat
    << (rep.repeat == 1 ? " run" : " runs") << (rep.preload ? ", decoding excluded" : ", decoding included") << "\n";
  o << pad("video", 32, false) << pad("preset", 8, false) << pad("frames", 7) << pad("proc", 6) << pad("mean fps", 10)
    << pad("min inst", 10) << pad("median ms", 11) << pad("p99 ms", 9) << pad("1st ms", 9) << pad("seconds", 9) << "\n";
  for (const BenchRun& r : rep.runs) {
    o << pad(base_name(r.video), 32, false) << pad(r.preset, 8, false) << pad(std::to_string(r.frames), 7)
      << pad(std::to_string(r.processed), 6) << pad(fmt("%.1f", r.mean_fps), 10)
      << pad(fmt("%.1f", r.min_instantaneous_fps), 10) << pad(fmt("%.2f", r.median_latency_ms), 11)
      << pad(fmt("%.2f", r.p99_latency_ms), 9) << pad(fmt("%.2f", r.first_frame_ms), 9)
      << pad(fmt("%.3f", r.loop_seconds), 9) << "\n";
  }
  if (rep.runs.size() > rep.presets.size())
    for (const BenchSummary& a : summarise(rep.runs))
      o << pad("all " + std::to_string(a.videos) + " videos", 32, false) << pad(a.preset, 8, false)
        << pad(std::to_string(a.frames), 7) << pad("", 6) << pad(fmt("%.1f", a.mean_fps), 10) << pad("", 10)
        << pad(fmt("%.2f", a.median_latency_ms), 11) << pad(fmt("%.2f", a.p99_latency_ms), 9) << "\n";
  o << "(min inst = 1 / the slowest frame's time; latency per frame = reading it"
    << (rep.preload ? "" : " (decoding)") << ", extraction, classification"
    << (batch > 1 ? "; a batch's time is shared out over its frames" : "") << ")\n";

  // The plain per-frame pipeline against ours, per video and preset.
  if (!rep.plain_runs.empty()) {
    o << "\nBaseline: the plain per-frame OpenCV pipeline (plain=true) against the optimised one, median of "
      << rep.repeat << (rep.repeat == 1 ? " run" : " runs") << "\n";
    o << pad("video", 32, false) << pad("preset", 9, false) << pad("path", 10, false) << pad("mean fps", 10)
      << pad("median ms", 11) << pad("p99 ms", 9) << pad("extract fps", 13) << pad("face fps", 10) << "\n";
    auto stage_fps = [&](const BenchRun& r, const std::string& key) {
      for (const StageRate& s : stage_rates(r.stages, rep.preload))
        if (s.key == key) return s.fps();
      return 0.0;
    };
    auto ratio = [](double ours, double theirs) { return theirs > 0 && ours > 0 ? fmt("x%.2f", ours / theirs) : "-"; };
    for (size_t i = 0; i < rep.runs.size() && i < rep.plain_runs.size(); ++i) {
      const BenchRun &r = rep.runs[i], &b = rep.plain_runs[i];
      for (const BenchRun* x : {&b, &r}) {
        o << pad(x == &b ? base_name(r.video) : "", 32, false) << pad(x == &b ? r.preset : "", 9, false)
          << pad(x == &b ? "plain" : "optimised", 10, false) << pad(fmt("%.1f", x->mean_fps), 10)
          << pad(fmt("%.2f", x->median_latency_ms), 11) << pad(fmt("%.2f", x->p99_latency_ms), 9)
          << pad(fmt("%.1f", stage_fps(*x, "extract")), 13) << pad(fmt("%.1f", stage_fps(*x, "face")), 10) << "\n";
      }
      o << pad("", 41, false) << pad("speed-up", 10, false) << pad(ratio(r.mean_fps, b.mean_fps), 10)
        << pad(ratio(b.median_latency_ms, r.median_latency_ms), 11) << pad(ratio(b.p99_latency_ms, r.p99_latency_ms), 9)
        << pad(ratio(stage_fps(r, "extract"), stage_fps(b, "extract")), 13)
        << pad(ratio(stage_fps(r, "face"), stage_fps(b, "face")), 10) << "\n";
      const PlainComparison& c = r.versus_plain;
      const double share = c.frames ? 100.0 * c.cells_equal / c.frames : 0;
      o << pad("", 41, false) << "answers equal to the plain path's: faces " << c.faces_equal << "/" << c.frames
        << ", features " << c.features_equal << "/" << c.frames << ", cells " << c.cells_equal << "/" << c.frames
        << " (" << fmt("%.2f", share) << "%)\n";
    }
    o << "(speed-up: optimised / plain for frames per second, plain / optimised for times)\n";
  }

  // SVM paths, per preset summed over the videos.
  bool any_svm = false;
  for (const BenchRun& r : rep.runs) any_svm = any_svm || !r.svm.empty();
  if (any_svm) {
    o << "\nSVM prediction, both wrists, on each run's processed frames (median of " << rep.repeat
      << (rep.repeat == 1 ? " run" : " runs") << ")\n";
    o << pad("preset", 8, false) << pad("path", 72, false) << pad("frames", 7) << pad("frames/s", 11)
      << pad("ms/frame", 10) << "  cells equal\n";
    for (const auto& preset : rep.presets) {
      std::vector<SvmPathRate> sum;
      for (const BenchRun& r : rep.runs) {
        if (r.preset != preset) continue;
        for (size_t i = 0; i < r.svm.size(); ++i) {
          if (sum.size() <= i) {
            sum.push_back(r.svm[i]);
          } else {
            sum[i].frames += r.svm[i].frames;
            sum[i].seconds += r.svm[i].seconds;
            sum[i].equal += r.svm[i].equal;
          }
        }
      }
      for (const SvmPathRate& s : sum) {
        std::string label = s.label;
        if (s.frames_per_call > 1 && rep.runs.size() > rep.presets.size()) label += " (per video)";
        o << pad(preset, 8, false) << pad(label, 72, false) << pad(std::to_string(s.frames), 7)
          << pad(fmt("%.1f", s.fps()), 11) << pad(fmt("%.3f", s.frames ? s.seconds * 1e3 / s.frames : 0), 10);
        if (!s.compared_with.empty())
          o << "  " << s.equal << "/" << s.frames << " with " << s.compared_with;
        o << "\n";
      }
    }
  }
  return o.str();
}

namespace {

void run_json(std::ostringstream& o, const BenchRun& r, bool preload) {
  o << "\n    {\n";
  o << "      \"video\": " << json_string(r.video) << ", \"preset\": " << json_string(r.preset) << ",\n";
  o << "      \"frames\": " << r.frames << ", \"processed\": " << r.processed << ", \"faces\": " << r.faces
    << ", \"width\": " << r.width << ", \"height\": " << r.height << ", \"video_fps\": " << json_number(r.video_fps)
    << ",\n";
  o << "      \"batch\": " << r.batch << ", \"classifier\": "
    << (r.classifier.empty() ? std::string("null") : json_string(r.classifier)) << ",\n";
  o << "      \"end_to_end\": {\"mean_fps\": " << json_number(r.mean_fps)
    << ", \"min_instantaneous_fps\": " << json_number(r.min_instantaneous_fps)
    << ", \"median_latency_ms\": " << json_number(r.median_latency_ms)
    << ", \"p99_latency_ms\": " << json_number(r.p99_latency_ms)
    << ", \"max_latency_ms\": " << json_number(r.max_latency_ms)
    << ", \"first_frame_ms\": " << json_number(r.first_frame_ms) << ", \"seconds\": " << json_number(r.loop_seconds)
    << ", \"setup_seconds\": " << json_number(r.setup_seconds)
    << ", \"preload_seconds\": " << json_number(r.preload_seconds) << ", \"per_run_mean_fps\": [";
  for (size_t k = 0; k < r.run_mean_fps.size(); ++k) o << (k ? ", " : "") << json_number(r.run_mean_fps[k]);
  o << "]},\n";
  o << "      \"stages\": {";
  const std::vector<StageRate> rates = stage_rates(r.stages, preload);
  for (size_t k = 0; k < rates.size(); ++k) {
    const StageRate& s = rates[k];
    o << (k ? "," : "") << "\n        " << json_string(s.key) << ": {\"frames\": " << s.frames
      << ", \"seconds\": " << json_number(s.seconds) << ", \"fps\": "
      << (s.measured && s.seconds > 0 ? json_number(s.fps()) : std::string("null"))
      << ", \"measured\": " << (s.measured ? "true" : "false") << "}";
  }
  o << "\n      },\n";
  if (r.versus_plain.frames > 0) {
    const PlainComparison& c = r.versus_plain;
    o << "      \"versus_plain\": {\"frames\": " << c.frames << ", \"faces_equal\": " << c.faces_equal
      << ", \"features_equal\": " << c.features_equal << ", \"cells_equal\": " << c.cells_equal << "},\n";
  }
  o << "      \"svm\": [";
  for (size_t k = 0; k < r.svm.size(); ++k) {
    const SvmPathRate& s = r.svm[k];
    o << (k ? "," : "") << "\n        {\"path\": " << json_string(s.key) << ", \"label\": " << json_string(s.label)
      << ", \"baseline\": " << (s.baseline ? "true" : "false")
      << ", \"probabilities\": " << (s.probabilities ? "true" : "false")
      << ", \"frames_per_call\": " << s.frames_per_call << ", \"frames\": " << s.frames
      << ", \"seconds\": " << json_number(s.seconds) << ", \"fps\": " << json_number(s.fps());
    if (!s.compared_with.empty())
      o << ", \"compared_with\": " << json_string(s.compared_with) << ", \"cells_equal\": " << s.equal;
    o << "}";
  }
  o << (r.svm.empty() ? "]\n" : "\n      ]\n");
  o << "    }";
}

}  // namespace

std::vector<BenchSummary> summarise(const std::vector<BenchRun>& runs) {
  std::vector<BenchSummary> out;
  std::vector<std::vector<double>> latencies;
  std::vector<double> seconds;
  for (const BenchRun& r : runs) {
    size_t i = 0;
    while (i < out.size() && out[i].preset != r.preset) ++i;
    if (i == out.size()) {
      out.push_back({r.preset});
      latencies.emplace_back();
      seconds.push_back(0);
    }
    ++out[i].videos;
    out[i].frames += r.frames;
    seconds[i] += r.loop_seconds;
    latencies[i].insert(latencies[i].end(), r.frame_ms.begin(), r.frame_ms.end());
  }
  for (size_t i = 0; i < out.size(); ++i) {
    out[i].mean_fps = seconds[i] > 0 ? out[i].frames / seconds[i] : 0;
    out[i].median_latency_ms = median(latencies[i]);
    out[i].p99_latency_ms = percentile(latencies[i], 0.99);
  }
  return out;
}

std::string bench_json(const BenchReport& rep) {
  std::ostringstream o;
  const MachineInfo& m = rep.machine;
  o << "{\n";
  o << "  \"sasl_version\": " << json_string(m.sasl_version) << ",\n";
  o << "  \"opencv_version\": " << json_string(m.opencv_version) << ",\n";
  o << "  \"libsvm_version\": " << json_string(m.libsvm_version) << ",\n";
  o << "  \"machine\": {\"cpu\": " << json_string(m.cpu) << ", \"cores\": " << m.cores
    << ", \"os\": " << json_string(m.os) << ", \"load_average\": "
    << (m.load_average >= 0 ? json_number(m.load_average) : std::string("null")) << ", \"cuda_device\": "
    << (m.cuda_device.empty() ? std::string("null") : json_string(m.cuda_device)) << "},\n";
  o << "  \"backend\": " << json_string(rep.backend) << ",\n";
  o << "  \"mode\": " << json_string(rep.preload ? "preload" : "stream") << ",\n";
  o << "  \"repeat\": " << rep.repeat << ",\n";
  o << "  \"max_batch\": " << rep.max_batch << ",\n";
  o << "  \"model\": " << (rep.model.empty() ? std::string("null") : json_string(rep.model)) << ",\n";
  o << "  \"presets\": [";
  for (size_t i = 0; i < rep.presets.size(); ++i) o << (i ? ", " : "") << json_string(rep.presets[i]);
  o << "],\n";
  o << "  \"runs\": [";
  for (size_t i = 0; i < rep.runs.size(); ++i) {
    if (i) o << ",";
    run_json(o, rep.runs[i], rep.preload);
  }
  o << "\n  ],\n";
  o << "  \"all_videos\": [";
  const std::vector<BenchSummary> all = summarise(rep.runs);
  for (size_t i = 0; i < all.size(); ++i)
    o << (i ? ", " : "") << "{\"preset\": " << json_string(all[i].preset) << ", \"videos\": " << all[i].videos
      << ", \"frames\": " << all[i].frames << ", \"mean_fps\": " << json_number(all[i].mean_fps)
      << ", \"median_latency_ms\": " << json_number(all[i].median_latency_ms)
      << ", \"p99_latency_ms\": " << json_number(all[i].p99_latency_ms) << "}";
  o << "],\n";
  o << "  \"plain_runs\": [";
  for (size_t i = 0; i < rep.plain_runs.size(); ++i) {
    if (i) o << ",";
    run_json(o, rep.plain_runs[i], rep.preload);
  }
  o << (rep.plain_runs.empty() ? "]\n}\n" : "\n  ]\n}\n");
  return o.str();
}

void write_bench_json(const std::string& path, const BenchReport& report) {
  const std::string text = bench_json(report);
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp);
    if (!out) throw Error("cannot write '" + path + "'");
    out << text;
    out.close();
    if (!out) throw Error("cannot write '" + path + "' (disk full?)");
  });
}

}  // namespace sasl
