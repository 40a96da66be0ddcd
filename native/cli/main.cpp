// sasl: the command-line front end. Every subcommand is a thin layer over sasl_core; errors are
// one line on stderr and a non-zero exit (1 bad input, 2 bad usage).
#include <malloc.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core/utils/logger.hpp>

#include "sasl/analysis.hpp"
#include "sasl/batch.hpp"
#include "sasl/bench.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/grid_search.hpp"
#include "sasl/live.hpp"
#include "sasl/model.hpp"
#include "sasl/version.hpp"
#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"  // linked in builds with CUDA (SASL_HAVE_CUDA comes with sasl_cuda)
#endif

namespace {

using namespace sasl;

struct UsageError : Error {
  using Error::Error;
};

const char* kUsage = R"(usage: sasl <command> [options]

commands:
  extract VIDEO --out FEATURES   extract 40x30 moving-skin features (.saslfeat, or libsvm text
                                 with --format libsvm); --dump-stages DIR [--frames LIST] writes
                                 each stage as PNG
  train --data FEATURES|VIDEO LABELS [--data ...] --out MODEL
                                 train both wrist SVMs; --grid-search for C and gamma
  grid-search --libsvm FILE | --data FEATURES|VIDEO LABELS [--data ...] [--wrist right|left]
                                 one SVM's cross-validated search over C and gamma, grid.py's
                                 jobs, folds and choice (faster: the kernel shared per gamma)
  predict VIDEO --model MODEL --out PRED.csv
                                 predict the wrist cells of every frame; --decoder viterbi|...
                                 decodes them over the video (see predict options)
  batch VIDEO... --model MODEL --out-dir DIR
                                 predict many videos (DIR/<name>.csv each) on every GPU or core:
                                 --devices all|0,1,...|cpu (default cpu), --jobs N workers per device
  bench VIDEO...                 per-stage frames per second (thesis Table 5.3), end-to-end mean and
                                 minimum instantaneous frames per second and latency per video
                                 (Table 6.6), SVM prediction against libsvm's own path; --json FILE
  live SOURCE --model MODEL      analyse a camera (index, e.g. 0), a stream URL or a video file
                                 played at its own rate as the frames come; a line per second
                                 (frames/s in and analysed, dropped, latency); --out PRED.csv
                                 writes every analysed frame; --seconds N stops after N s; Ctrl-C
                                 stops and writes what was analysed
  params [--preset P]            list every extraction parameter with its value, unit and help, then
                                 the decoder's
  info                           version, backends and CUDA devices

common options:
  --preset default|mod|orig      extraction preset (predict: the model's unless given)
  --set NAME=VALUE               override one parameter (repeatable; see `sasl params`); e.g.
                                 --set plain=true for the plain per-frame OpenCV pipeline (no face
                                 tracking, fused passes or parallel frames), --set threads=1
  --backend cpu|cuda             compute backend (default cpu)
  --preload                      read every frame into memory first (the thesis's timing mode)
  --quiet                        no summary or progress

predict and batch options:
  --decoder none|viterbi|posterior|smooth
                                 how each frame's cells are chosen (default none: each frame's SVM
                                 answer, the thesis's method); viterbi: the most likely path through
                                 the SVMs' probabilities under a motion prior; posterior: each
                                 frame's most likely cell given the whole video under that prior
                                 (both need a model with probabilities, as the bundled one);
                                 smooth: a majority filter that keeps holds. With a decoder PRED.csv
                                 also has the SVMs' own cells (svm_right_cell, svm_left_cell)
  --decoder-set NAME=VALUE       a decoder parameter (repeatable): prior_sigma, prior_jump,
                                 smooth_window (see `sasl params`)

batch options:
  --devices all|0,1,...|cpu      CUDA devices to share the videos out over (all: every one), or cpu
  --jobs N                       workers (videos in flight) per device (default 1)
  (results are the ones `sasl predict` gives each video; a video that fails is named and the others
   go on; exit status 1 if any failed)

bench options:
  --preset P[,P...]              presets to compare (orig,mod: the thesis's columns); default the
                                 model's settings, or default
  --preload | --stream           frames decoded into memory first, decoding timed on its own (default),
                                 or streamed from the file with decoding in end to end
  --repeat N                     runs per video and preset, figures are medians (default 3)
  --batch N                      frames per extraction call at most (0: the backend's; 1: frame by frame)
  --model M                      time the SVM stage too and compare with libsvm's svm_predict
  --no-baselines                 skip the baselines: the SVM path comparison and the runs through the
                                 plain per-frame pipeline (--set plain=true) printed beside ours
  --json FILE                    also write every figure as JSON (temporary file, then rename)

train options:
  --C X --gamma X                SVM parameters (default 512, 0.000122: the thesis's)
  --grid-search                  k-fold cross-validated search over log2 C and log2 gamma
  --log2c BEGIN,END,STEP --log2g BEGIN,END,STEP --folds K --threads N
                                 (--threads: the grid search's, and without it the two wrists train
                                 at once on 2+ threads; default all cores; 1: one after the other)
  --every N                      train on every Nth labelled frame of each input (default 1)
  --grid-every N                 grid search on every Nth training frame, final fit on all
  --mirror                       also train on every frame seen in a mirror, the wrists swapped (a
                                 signer of the other handedness; needs grid_features)
  --no-probability               skip libsvm's probability model (faster training)
  --compress                     write the model gzip-compressed (about a quarter of the size; every
                                 reader of models takes either form)
  --info TEXT                    free text stored in the model
  --kept-every K                 the inputs keep every K-th frame of their motion (the corpus's
                                 make_corpus.py --keep-every K): the model records diff_span times K,
                                 the span that looks as far back on the whole video at its own rate
  --verbose                      also show libsvm's own output
  --base MODEL                   calibrate MODEL to one signer instead of training SVMs: the labelled
                                 processed frames of --data (a few corrected frames of that signer's
                                 video) become exemplars the model consults beside its SVMs; the
                                 data must be extracted as MODEL was (its parameters are used for
                                 videos); seconds, not minutes (docs/design.md, "Calibrating to one
                                 signer")

grid-search options (and --log2c, --log2g, --folds, --threads, --every as for train):
  --kernel auto|rbf              auto: the kernel precomputed per gamma while it fits in 2 GiB
                                 (32 bytes x samples^2), else libsvm's own RBF kernel; rbf: always
  --write-libsvm FILE            also write the data searched on as libsvm text (svm-train and
                                 grid.py read back exactly these values); --no-search: only that
)";

struct Args {
  std::string command;
  std::vector<std::string> positional;
  std::multimap<std::string, std::string> options;  // --name value (flags have "")
  bool has(const std::string& k) const { return options.count(k) > 0; }
  std::string get(const std::string& k, const std::string& def = "") const {
    auto it = options.find(k);
    return it == options.end() ? def : it->second;
  }
  std::vector<std::string> all(const std::string& k) const {
    std::vector<std::string> v;
    for (auto [a, b] = options.equal_range(k); a != b; ++a) v.push_back(a->second);
    return v;
  }
};

const std::vector<std::string> kFlags = {"--preload", "--stream", "--quiet", "--verbose", "--grid-search", "--no-probability",
                                         "--no-baselines", "--no-search", "--mirror", "--compress", "--help",
                                         "--no-realtime"};

Args parse_args(int argc, char** argv) {
  Args a;
  if (argc < 2) throw UsageError("no command given (try sasl --help)");
  a.command = argv[1];
  for (int i = 2; i < argc; ++i) {
    std::string s = argv[i];
    if (s.rfind("--", 0) == 0) {
      if (std::find(kFlags.begin(), kFlags.end(), s) != kFlags.end()) {
        a.options.emplace(s, "");
      } else if (s == "--data") {
        if (i + 2 >= argc) throw UsageError("--data needs two values: FEATURES|VIDEO LABELS");
        a.options.emplace(s, std::string(argv[i + 1]) + '\n' + argv[i + 2]);
        i += 2;
      } else {
        if (i + 1 >= argc) throw UsageError(s + " needs a value");
        a.options.emplace(s, argv[++i]);
      }
    } else {
      a.positional.push_back(s);
    }
  }
  return a;
}

void check_options(const Args& a, const std::vector<std::string>& allowed) {
  for (const auto& [k, v] : a.options)
    if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
      throw UsageError("sasl " + a.command + ": unknown option " + k);
}

double parse_double(const std::string& name, const std::string& text) {
  char* end = nullptr;
  double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end || !std::isfinite(v)) throw UsageError(name + ": '" + text + "' is not a number");
  return v;
}

// A whole-number option from lo to hi, or `fallback` when it is absent; `range` words the bounds
// in the message where they need more than "lo to hi".
int whole_option(const Args& a, const std::string& name, int lo, int hi, int fallback, const std::string& range = "") {
  if (!a.has(name)) return fallback;
  const double n = parse_double(name, a.get(name));
  if (n < lo || n > hi || n != std::floor(n))
    throw UsageError(name + " needs a whole number from " +
                     (range.empty() ? std::to_string(lo) + " to " + std::to_string(hi) : range));
  return static_cast<int>(n);
}

void parse_range(const std::string& name, const std::string& text, double& b, double& e, double& s) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string part;
  while (std::getline(ss, part, ',')) v.push_back(parse_double(name, part));
  if (v.size() != 3 || v[2] == 0 || (v[1] - v[0]) * v[2] < 0)
    throw UsageError(name + " needs BEGIN,END,STEP with STEP moving from BEGIN towards END");
  b = v[0], e = v[1], s = v[2];
}

std::vector<int> parse_frames(const std::string& text) {
  if (text.empty() || text == "all") return {-1};
  std::vector<int> out;
  std::stringstream ss(text);
  std::string part;
  while (std::getline(ss, part, ',')) {
    const auto dash = part.find('-');
    try {
      if (dash == std::string::npos) {
        out.push_back(std::stoi(part));
      } else {
        const int lo = std::stoi(part.substr(0, dash)), hi = std::stoi(part.substr(dash + 1));
        if (hi < lo) throw UsageError("");
        for (int f = lo; f <= hi; ++f) out.push_back(f);
      }
    } catch (const std::exception&) {
      throw UsageError("--frames: '" + text + "' is not a list like 0,10,20-25");
    }
  }
  return out;
}

// Extraction parameters: a preset (or a base), then --set overrides.
ExtractionParams extraction_params(const Args& a, const ExtractionParams& base) {
  ExtractionParams p = a.has("--preset") ? ExtractionParams::for_preset(parse_preset(a.get("--preset"))) : base;
  for (const auto& kv : a.all("--set")) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw UsageError("--set needs NAME=VALUE, got '" + kv + "'");
    set_param(p, kv.substr(0, eq), kv.substr(eq + 1));
  }
  return p;
}

DecoderParams decoder_params(const Args& a) {
  DecoderParams d;
  if (a.has("--decoder")) d.decoder = parse_decoder(a.get("--decoder"));
  for (const auto& kv : a.all("--decoder-set")) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw UsageError("--decoder-set needs NAME=VALUE, got '" + kv + "'");
    const std::string name = kv.substr(0, eq);
    if (name == "decoder") throw UsageError("choose the decoder with --decoder");
    set_decoder_param(d, name, kv.substr(eq + 1));
  }
  return d;
}

ProgressFn progress_printer(const Args& a, const std::string& what) {
  if (a.has("--quiet") || !isatty(STDERR_FILENO)) return {};
  return [what](int done, int total) {
    if (done % 10 == 0 || done == total) {
      if (total > 0) std::fprintf(stderr, "\r%s: frame %d / %d", what.c_str(), done, total);
      else std::fprintf(stderr, "\r%s: frame %d", what.c_str(), done);
      if (done == total) std::fputc('\n', stderr);
    }
    return true;
  };
}

void ensure_dir(const std::string& dir) {
  struct stat st {};
  if (stat(dir.c_str(), &st) == 0) {
    if (!S_ISDIR(st.st_mode)) throw Error("'" + dir + "' exists and is not a folder");
    return;
  }
  if (mkdir(dir.c_str(), 0755) != 0) throw Error("cannot create folder '" + dir + "': " + std::strerror(errno));
}

AnalysisOptions analysis_options(const Args& a, const std::string& what) {
  AnalysisOptions o;
  o.backend = a.get("--backend", "cpu");
  o.preload = a.has("--preload");
  o.progress = progress_printer(a, what);
  if (a.has("--dump-stages")) {
    o.dump_dir = a.get("--dump-stages");
    ensure_dir(o.dump_dir);
    o.dump_frames = parse_frames(a.get("--frames", "all"));
  } else if (a.has("--frames")) {
    throw UsageError("--frames only goes with --dump-stages");
  }
  return o;
}

// What the backend changed to carry on (out of device memory), on stderr whether or not --quiet.
void print_warnings(const std::string& video, const AnalysisResult& r) {
  for (const std::string& w : r.warnings) std::fprintf(stderr, "warning: %s: %s\n", video.c_str(), w.c_str());
}

void print_summary(const std::string& video, const AnalysisResult& r, const char* preset) {
  int nonempty = 0, processed = r.processed();
  for (const auto& f : r.frames) nonempty += f.features.processed && f.features.cleaned_pixels > 0;
  std::printf("%s: %zu frames %dx%d @ %.2f fps, preset %s\n", video.c_str(), r.frames.size(), r.size.width,
              r.size.height, r.fps, preset);
  std::printf("  faces found %d/%zu (%.1f%%), held face (face_reuse_last) %d, processed (motion gate) %d, "
              "non-empty cleaned image %d/%d (%.1f%%)\n",
              r.faces_found(), r.frames.size(), 100.0 * r.faces_found() / r.frames.size(), r.frames_with_held_face(),
              processed, nonempty, processed, processed ? 100.0 * nonempty / processed : 0.0);
  std::printf("  %.2f s, %.1f frames/s end to end\n", r.seconds, r.frames.size() / std::max(r.seconds, 1e-9));
}

int cmd_extract(const Args& a) {
  check_options(a, {"--out", "--format", "--preset", "--set", "--backend", "--preload", "--quiet", "--dump-stages", "--frames"});
  if (a.positional.size() != 1) throw UsageError("sasl extract needs exactly one VIDEO");
  if (!a.has("--out") && !a.has("--dump-stages")) throw UsageError("sasl extract needs --out FEATURES or --dump-stages DIR");
  const std::string format = a.get("--format", "saslfeat");
  if (format != "saslfeat" && format != "libsvm") throw UsageError("--format is saslfeat or libsvm");
  const ExtractionParams p = extraction_params(a, ExtractionParams::for_preset(Preset::Default));
  AnalysisOptions o = analysis_options(a, "extract");
  o.keep_features = true;
  const AnalysisResult r = analyse_video(a.positional[0], p, nullptr, o);
  if (a.has("--out")) {
    if (format == "libsvm") {
      std::vector<FrameFeatures> frames;
      for (const auto& f : r.frames) frames.push_back(f.features);
      write_libsvm_file(a.get("--out"), frames, {});
    } else {
      write_features_file(a.get("--out"), r, p);
    }
  }
  if (!a.has("--quiet")) print_summary(a.positional[0], r, preset_name(p.preset));
  print_warnings(a.positional[0], r);
  return 0;
}

// The labelled processed frames of every --data FEATURES|VIDEO LABELS pair (every Nth of each),
// and the extraction settings they share (train, grid-search).
std::vector<TrainingSample> load_samples(const Args& a, int every, const GridParams& grid, ExtractionParams& params,
                                         const ExtractionParams* base = nullptr) {
  const auto data = a.all("--data");
  const ExtractionParams wanted = base ? *base : extraction_params(a, ExtractionParams::for_preset(Preset::Default));
  std::vector<TrainingSample> samples;
  bool have_params = false;
  params = wanted;
  for (const auto& pair : data) {
    const auto nl = pair.find('\n');
    const std::string source = pair.substr(0, nl), labels_path = pair.substr(nl + 1);
    const auto labels = read_labels_csv(labels_path, grid.cell_count());
    FeatureFile ff;
    if (source.size() > 9 && source.substr(source.size() - 9) == ".saslfeat") {
      ff = read_features_file(source);
    } else {
      AnalysisOptions o = analysis_options(a, "extract " + source);
      o.keep_features = true;
      const AnalysisResult r = analyse_video(source, wanted, nullptr, o);
      print_warnings(source, r);
      ff.params = wanted;
      for (const auto& f : r.frames) ff.frames.push_back(f.features);
    }
    if (base) {
      const std::string diff = describe_differences(*base, ff.params);
      if (!diff.empty()) throw Error("'" + source + "' was extracted with other settings than the base model: " + diff);
    }
    if (have_params) {
      const std::string diff = describe_differences(params, ff.params);
      if (!diff.empty()) throw Error("'" + source + "' was extracted with other settings than the first input: " + diff);
    }
    params = ff.params;
    have_params = true;
    const size_t beyond = std::count_if(labels.begin(), labels.end(), [&](const FrameLabel& l) {
      return l.frame >= static_cast<int>(ff.frames.size());
    });
    if (beyond && !a.has("--quiet"))
      std::fprintf(stderr, "note: labels '%s': %zu of %zu labelled frames lie beyond the %zu frames of '%s' (not used)\n",
                   labels_path.c_str(), beyond, labels.size(), ff.frames.size(), source.c_str());
    auto s = make_samples(ff, labels, grid);
    const size_t labelled = s.size();
    if (every > 1) {
      std::vector<TrainingSample> kept;
      for (size_t i = 0; i < s.size(); i += every) kept.push_back(std::move(s[i]));
      s = std::move(kept);
    }
    if (!a.has("--quiet")) {
      if (every > 1)
        std::printf("%s: %zu labelled processed frames, %zu kept (every %d)\n", source.c_str(), labelled, s.size(), every);
      else
        std::printf("%s: %zu labelled processed frames\n", source.c_str(), s.size());
    }
    samples.insert(samples.end(), std::make_move_iterator(s.begin()), std::make_move_iterator(s.end()));
  }
  return samples;
}

// sasl train --base MODEL: the base model with the labelled frames of --data as signer exemplars.
int cmd_calibrate(const Args& a) {
  for (const char* o : {"--preset", "--set", "--C", "--gamma", "--grid-search", "--log2c", "--log2g", "--folds",
                        "--no-probability", "--every", "--grid-every", "--mirror", "--kept-every"})
    if (a.has(o)) throw UsageError(std::string("sasl train --base: ") + o + " does not apply (the base model's "
                                   "settings and SVMs are kept)");
  const auto start = std::chrono::steady_clock::now();
  WristModel model = WristModel::load(a.get("--base"));
  if (model.grid != GridParams{}) throw Error("sasl train --base: the base model's grid is not the 14x12 grid");
  ExtractionParams params;
  const std::vector<TrainingSample> samples = load_samples(a, 1, model.grid, params, &model.extraction);
  if (samples.empty()) throw Error("sasl train --base: no labelled processed frame in the data (nothing to calibrate with)");
  SignerExemplars signer;
  signer.features = model.feature_size();
  for (const TrainingSample& t : samples) {
    if (static_cast<int>(t.features.size()) != signer.features)
      throw Error("sasl train --base: a frame has " + std::to_string(t.features.size()) + " features, the model " +
                  std::to_string(signer.features));
    signer.add(t.features.data(), t.right_cell, t.left_cell);
  }
  signer.set_scales();
  model.signer = std::move(signer);
  model.info = a.get("--info", "calibrated by sasl train --base on " + std::to_string(samples.size()) +
                                   " frames; base: " + model.info);
  model.save(a.get("--out"), a.has("--compress"));
  if (!a.has("--quiet")) {
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("calibrated on %zu frames in %.1f s (exemplar distance scales: right %.3g, left %.3g)\nwrote %s\n",
                samples.size(), seconds, model.signer.scale_right, model.signer.scale_left, a.get("--out").c_str());
  }
  return 0;
}

int cmd_train(const Args& a) {
  check_options(a, {"--data", "--out", "--preset", "--set", "--backend", "--preload", "--quiet", "--C", "--gamma",
                    "--grid-search", "--log2c", "--log2g", "--folds", "--threads", "--no-probability", "--info",
                    "--verbose", "--every", "--grid-every", "--mirror", "--compress", "--kept-every", "--base"});
  if (!a.positional.empty()) throw UsageError("sasl train takes its inputs as --data FEATURES|VIDEO LABELS");
  const auto data = a.all("--data");
  if (data.empty()) throw UsageError("sasl train needs at least one --data FEATURES|VIDEO LABELS");
  if (!a.has("--out")) throw UsageError("sasl train needs --out MODEL");
  if (a.has("--base")) return cmd_calibrate(a);

  SvmParams svm;
  if (a.has("--C")) svm.C = parse_double("--C", a.get("--C"));
  if (a.has("--gamma")) svm.gamma = parse_double("--gamma", a.get("--gamma"));
  svm.probability = !a.has("--no-probability");
  GridSearch search;
  search.enabled = a.has("--grid-search");
  if (a.has("--log2c")) parse_range("--log2c", a.get("--log2c"), search.log2c_begin, search.log2c_end, search.log2c_step);
  if (a.has("--log2g")) parse_range("--log2g", a.get("--log2g"), search.log2g_begin, search.log2g_end, search.log2g_step);
  if (a.has("--folds")) search.folds = static_cast<int>(parse_double("--folds", a.get("--folds")));
  if (a.has("--threads")) search.threads = static_cast<int>(parse_double("--threads", a.get("--threads")));
  if (search.folds < 2) throw UsageError("--folds must be 2 or more");
  // Consecutive video frames are nearly alike, and libsvm's training time grows about with the
  // square of the sample count: every Nth frame keeps most of the information for a fraction of the time.
  const int every = a.has("--every") ? static_cast<int>(parse_double("--every", a.get("--every"))) : 1;
  const int grid_every = a.has("--grid-every") ? static_cast<int>(parse_double("--grid-every", a.get("--grid-every"))) : 1;
  if (every < 1 || grid_every < 1) throw UsageError("--every and --grid-every must be 1 or more");
  if (a.has("--grid-every") && !search.enabled) throw UsageError("--grid-every needs --grid-search");
  const int kept_every = whole_option(a, "--kept-every", 1, 100, 1);

  const GridParams grid;
  ExtractionParams params;
  std::vector<TrainingSample> samples = load_samples(a, every, grid, params);
  const bool quiet = a.has("--quiet"), verbose = a.has("--verbose");
  if (a.has("--mirror")) {
    const std::vector<TrainingSample> mirrored = mirrored_samples(samples, grid, params);
    samples.insert(samples.end(), mirrored.begin(), mirrored.end());
    if (!quiet) std::printf("mirrored: %zu frames and as many mirror images (wrists swapped)\n", mirrored.size());
  }
  TrainReport report;
  // sasl's own lines always (unless --quiet); libsvm's optimiser chatter only with --verbose.
  auto log = [quiet, verbose](const std::string& line) {
    const bool ours = line.rfind("grid search", 0) == 0 || line.rfind("training ", 0) == 0;
    if (!quiet && (ours || verbose)) std::fprintf(stderr, "%s", line.c_str());
  };
  search.subsample = grid_every;
  WristModel model = train_model(samples, params, grid, svm, search, log, &report);
  // Features of videos that keep every K-th frame saw each difference span K times as long as the
  // same span on the whole video: the model records the span that looks as far back in time there.
  model.extraction.diff_span *= kept_every;
  model.info = a.get("--info", "trained by sasl train on " + std::to_string(samples.size()) + " frames");
  model.save(a.get("--out"), a.has("--compress"));
  if (!quiet) {
    std::printf("trained on %zu frames in %.1f s: right C=%g gamma=%g (%d SVs), left C=%g gamma=%g (%d SVs)\n",
                samples.size(), report.seconds, model.svm_right.C, model.svm_right.gamma, model.support_vectors_right(),
                model.svm_left.C, model.svm_left.gamma, model.support_vectors_left());
    if (report.right_cv_accuracy >= 0)
      std::printf("cross-validation accuracy: right %.1f%%, left %.1f%%\n", report.right_cv_accuracy, report.left_cv_accuracy);
    std::printf("wrote %s\n", a.get("--out").c_str());
  }
  return 0;
}

// One SVM's grid search on its own, as grid.py would run it on the same data: the libsvm text
// given, or the frames of --data pairs with one wrist's cells as labels.
int cmd_grid_search(const Args& a) {
  check_options(a, {"--data", "--libsvm", "--wrist", "--preset", "--set", "--backend", "--preload", "--quiet",
                    "--log2c", "--log2g", "--folds", "--threads", "--every", "--kernel", "--write-libsvm", "--no-search"});
  if (!a.positional.empty()) throw UsageError("sasl grid-search takes its input as --libsvm FILE or --data FEATURES|VIDEO LABELS");
  if (a.has("--libsvm") == !a.all("--data").empty())
    throw UsageError("sasl grid-search needs either --libsvm FILE or --data FEATURES|VIDEO LABELS [--data ...]");
  GridSearch search;
  if (a.has("--log2c")) parse_range("--log2c", a.get("--log2c"), search.log2c_begin, search.log2c_end, search.log2c_step);
  if (a.has("--log2g")) parse_range("--log2g", a.get("--log2g"), search.log2g_begin, search.log2g_end, search.log2g_step);
  if (a.has("--folds")) search.folds = static_cast<int>(parse_double("--folds", a.get("--folds")));
  if (a.has("--threads")) search.threads = static_cast<int>(parse_double("--threads", a.get("--threads")));
  if (search.folds < 2) throw UsageError("--folds must be 2 or more");
  const std::string kernel = a.get("--kernel", "auto");
  if (kernel != "auto" && kernel != "rbf") throw UsageError("--kernel is auto or rbf");
  if (kernel == "rbf") search.kernel_memory_mb = 0;
  const int every = a.has("--every") ? static_cast<int>(parse_double("--every", a.get("--every"))) : 1;
  if (every < 1) throw UsageError("--every must be 1 or more");
  const std::string wrist = a.get("--wrist", "right");
  if (wrist != "right" && wrist != "left") throw UsageError("--wrist is right or left");

  SparseRows rows;
  std::vector<double> labels;
  std::string what;
  if (a.has("--libsvm")) {
    if (a.has("--wrist") || a.has("--every")) throw UsageError("--wrist and --every go with --data");
    read_libsvm_data(a.get("--libsvm"), rows, labels);
    what = a.get("--libsvm");
  } else {
    const GridParams grid;
    ExtractionParams params;
    for (const TrainingSample& s : load_samples(a, every, grid, params)) {
      rows.add_row(s.features.data(), static_cast<int>(s.features.size()));
      labels.push_back(wrist == "right" ? s.right_cell : s.left_cell);
    }
    what = wrist + " wrist";
    if (labels.size() < 2) throw Error("grid search needs at least 2 labelled frames, got " + std::to_string(labels.size()));
  }
  if (a.has("--write-libsvm")) write_libsvm_data(a.get("--write-libsvm"), rows, labels);
  if (a.has("--no-search")) {
    if (!a.has("--write-libsvm")) throw UsageError("--no-search goes with --write-libsvm");
    if (!a.has("--quiet")) std::printf("wrote %zu rows to %s\n", labels.size(), a.get("--write-libsvm").c_str());
    return 0;
  }
  const bool quiet = a.has("--quiet");
  auto log = [quiet](const std::string& line) {
    if (!quiet) std::fprintf(stderr, "%s", line.c_str());
  };
  const GridSearchResult r = grid_search(rows, labels, SvmParams(), search, what, log);
  const std::set<double> classes(labels.begin(), labels.end());
  std::printf("grid search: %zu samples, %zu classes, %zu (C, gamma) pairs, %d-fold, %s kernel: %.2f s\n", labels.size(),
              classes.size(), r.points.size(), r.folds, r.precomputed_kernel ? "precomputed" : "plain RBF", r.seconds);
  std::printf("best: log2c=%g log2g=%g C=%g gamma=%g rate=%g%%\n", r.log2c, r.log2g, std::exp2(r.log2c),
              std::exp2(r.log2g), r.accuracy);
  return 0;
}

int cmd_predict(const Args& a) {
  check_options(a, {"--model", "--out", "--preset", "--set", "--backend", "--preload", "--quiet", "--dump-stages", "--frames",
                    "--decoder", "--decoder-set"});
  if (a.positional.size() != 1) throw UsageError("sasl predict needs exactly one VIDEO");
  if (!a.has("--model")) throw UsageError("sasl predict needs --model MODEL");
  if (!a.has("--out")) throw UsageError("sasl predict needs --out PRED.csv");
  const WristModel model = WristModel::load(a.get("--model"));
  const ExtractionParams p = extraction_params(a, model.extraction);
  if (p.feature_width != model.extraction.feature_width || p.feature_height != model.extraction.feature_height)
    throw Error("model '" + a.get("--model") + "' was trained on " + std::to_string(model.extraction.feature_width) + "x" +
                std::to_string(model.extraction.feature_height) + " features, these settings make " +
                std::to_string(p.feature_width) + "x" + std::to_string(p.feature_height));
  const std::string diff = describe_differences(model.extraction, p);
  if (!diff.empty() && !a.has("--quiet"))
    std::fprintf(stderr, "note: predicting with settings other than the model was trained with: %s\n", diff.c_str());
  AnalysisOptions o = analysis_options(a, "predict");
  o.decoder = decoder_params(a);
  o.keep_probabilities = false;  // PRED.csv has the chosen cells' only: memory stays flat over long videos
  const AnalysisResult r = analyse_video(a.positional[0], p, &model, o);
  write_predictions_csv(a.get("--out"), r);
  if (!a.has("--quiet")) {
    if (r.faces_found() == 0)
      std::fprintf(stderr, "note: no face found in any of the %zu frames of '%s': no frame could be processed\n",
                   r.frames.size(), a.positional[0].c_str());
    print_summary(a.positional[0], r, preset_name(p.preset));
    std::printf("  wrote %s\n", a.get("--out").c_str());
  }
  print_warnings(a.positional[0], r);
  return 0;
}

volatile std::sig_atomic_t live_interrupted = 0;

void write_live_csv(const std::string& path, const std::vector<LiveResult>& rows) {
  write_atomically(path, [&](const std::string& tmp) {
    FILE* f = std::fopen(tmp.c_str(), "w");
    if (!f) throw Error("cannot write '" + tmp + "'");
    std::fprintf(f, "frame,processed,face,right_cell,left_cell,right_conf,left_conf,latency_ms\n");
    for (const LiveResult& r : rows)
      std::fprintf(f, "%lld,%d,%d,%d,%d,%.4f,%.4f,%.2f\n", static_cast<long long>(r.frame), r.processed ? 1 : 0,
                   r.face ? 1 : 0, r.right_cell, r.left_cell, r.right_conf, r.left_conf,
                   1e3 * (r.result_time - r.capture_time));
    if (std::fclose(f) != 0) throw Error("cannot write '" + tmp + "'");
  });
}

int cmd_live(const Args& a) {
  check_options(a, {"--model", "--out", "--preset", "--set", "--backend", "--quiet", "--seconds", "--no-realtime"});
  if (a.positional.size() != 1) throw UsageError("sasl live needs exactly one SOURCE (camera index, URL or video file)");
  if (!a.has("--model")) throw UsageError("sasl live needs --model MODEL");
  const double limit = a.has("--seconds") ? parse_double("--seconds", a.get("--seconds")) : 0;
  if (limit < 0) throw UsageError("--seconds needs a positive number");
  const WristModel model = WristModel::load(a.get("--model"));
  const ExtractionParams p = extraction_params(a, model.extraction);
  LiveOptions o;
  o.backend = a.get("--backend", "cpu");
  o.realtime = !a.has("--no-realtime");
  o.latency_window = 1 << 20;  // the whole take: the summary's figures are over every frame
  live_interrupted = 0;
  std::signal(SIGINT, [](int) { live_interrupted = 1; });
  LiveSession live(a.positional[0], &model, p, o);
  const bool quiet = a.has("--quiet");
  if (!quiet)
    std::printf("sasl live: %s, %dx%d at %.2f frames/s; Ctrl-C stops\n", a.positional[0].c_str(), live.width(),
                live.height(), live.fps());
  std::vector<LiveResult> rows;
  LiveStats last{};
  double next_line = 1.0;
  for (;;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const LiveStats t = live.stats();
    std::vector<LiveResult> more = live.take_results();
    rows.insert(rows.end(), more.begin(), more.end());
    const bool done = !t.running || live_interrupted || (limit > 0 && t.seconds >= limit);
    if (!quiet && (t.seconds >= next_line || done)) {
      const double dt = std::max(1e-9, t.seconds - last.seconds);
      std::printf("%6.1f s: in %5.1f frames/s, analysed %5.1f frames/s, dropped %lld, latency median %.1f ms, "
                  "99th %.1f ms\n", t.seconds, (t.captured - last.captured) / dt, (t.analysed - last.analysed) / dt,
                  static_cast<long long>(t.dropped), t.latency_median_ms, t.latency_p99_ms);
      std::fflush(stdout);
      last = t;
      next_line = std::floor(t.seconds) + 1.0;
    }
    if (done) break;
  }
  live.stop();
  std::signal(SIGINT, SIG_DFL);
  std::vector<LiveResult> more = live.take_results();
  rows.insert(rows.end(), more.begin(), more.end());
  const LiveStats t = live.stats();
  if (a.has("--out")) write_live_csv(a.get("--out"), rows);
  if (!quiet) {
    std::printf("sasl live: %lld frames captured, %lld analysed (%lld processed), %lld dropped in %.1f s: "
                "%.1f frames/s analysed; latency median %.1f ms, 99th percentile %.1f ms%s\n",
                static_cast<long long>(t.captured), static_cast<long long>(t.analysed),
                static_cast<long long>(t.processed), static_cast<long long>(t.dropped), t.seconds, t.analysed_fps,
                t.latency_median_ms, t.latency_p99_ms, t.ended ? "; the source ended" : "");
    if (a.has("--out")) std::printf("  wrote %s\n", a.get("--out").c_str());
  }
  if (!t.error.empty()) throw Error(t.error);
  return 0;
}

int cmd_batch(const Args& a) {
  check_options(a, {"--model", "--out-dir", "--preset", "--set", "--devices", "--jobs", "--quiet", "--decoder",
                    "--decoder-set"});
  if (a.positional.empty()) throw UsageError("sasl batch needs at least one VIDEO");
  if (!a.has("--model")) throw UsageError("sasl batch needs --model MODEL");
  if (!a.has("--out-dir")) throw UsageError("sasl batch needs --out-dir DIR");
  const int jobs = whole_option(a, "--jobs", 1, 64, 1);
  const std::vector<std::string> workers = batch_workers(a.get("--devices", "cpu"), jobs);
  // Two videos with the same name would write the same CSV: refuse before any work.
  const std::string dir = a.get("--out-dir");
  std::vector<std::string> outputs;           // each video's CSV, in input order
  std::map<std::string, std::string> writer;  // CSV -> the video that writes it
  for (const std::string& v : a.positional) {
    const std::string out = dir + "/" + std::filesystem::path(v).stem().string() + ".csv";
    if (const auto it = writer.find(out); it != writer.end())
      throw UsageError("videos '" + it->second + "' and '" + v + "' would both write " + out);
    writer[out] = v;
    outputs.push_back(out);
  }
  const WristModel model = WristModel::load(a.get("--model"));
  const ExtractionParams p = extraction_params(a, model.extraction);
  if (p.feature_width != model.extraction.feature_width || p.feature_height != model.extraction.feature_height)
    throw Error("model '" + a.get("--model") + "' was trained on different feature sizes than these settings make");
  ensure_dir(dir);
  const bool quiet = a.has("--quiet");
  if (!quiet)
    std::printf("sasl batch: %zu videos, %zu workers (%s)\n", a.positional.size(), workers.size(),
                a.get("--devices", "cpu").c_str());
  AnalysisOptions o;
  o.decoder = decoder_params(a);
  o.keep_probabilities = false;
  std::vector<std::string> failed;
  long long frames = 0;
  const auto start = std::chrono::steady_clock::now();
  analyse_batch(a.positional, p, &model, workers, o, [&](BatchVideoResult& r) {
    const std::string& out = outputs[static_cast<size_t>(r.index)];
    if (r.ok) {
      try {
        write_predictions_csv(out, r.result);
      } catch (const std::exception& e) {
        r.ok = false;
        r.error = e.what();
      }
    }
    if (!r.ok) {
      failed.push_back(r.video);
      std::printf("%s: FAILED: %s\n", r.video.c_str(), r.error.c_str());
      std::fflush(stdout);
      return true;
    }
    frames += static_cast<long long>(r.result.frames.size());
    print_warnings(r.video, r.result);
    if (!quiet)
      std::printf("%s: %zu frames, processed %d, faces %d, held face %d, %.1f frames/s on %s -> %s\n", r.video.c_str(),
                  r.result.frames.size(), r.result.processed(), r.result.faces_found(), r.result.frames_with_held_face(),
                  r.result.frames.size() / std::max(r.result.seconds, 1e-9), r.worker.c_str(), out.c_str());
    std::fflush(stdout);
    return true;
  });
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!quiet)
    std::printf("batch: %zu videos, %zu failed, %lld frames in %.2f s, %.1f frames/s over %zu workers\n",
                a.positional.size(), failed.size(), frames, seconds, frames / std::max(seconds, 1e-9), workers.size());
  if (!failed.empty()) {
    std::string names;
    for (const auto& f : failed) names += (names.empty() ? "" : ", ") + f;
    std::fprintf(stderr, "sasl: error: %zu of %zu videos failed: %s\n", failed.size(), a.positional.size(), names.c_str());
    return 1;
  }
  return 0;
}

int cmd_bench(const Args& a) {
  check_options(a, {"--preset", "--set", "--backend", "--preload", "--stream", "--quiet", "--model", "--json", "--repeat",
                    "--batch", "--no-baselines"});
  if (a.positional.empty()) throw UsageError("sasl bench needs at least one VIDEO");
  if (a.has("--preload") && a.has("--stream")) throw UsageError("sasl bench: --preload and --stream exclude each other");
  BenchOptions o;
  o.backend = a.get("--backend", "cpu");
  o.preload = !a.has("--stream");
  o.repeat = whole_option(a, "--repeat", 1, 1000, o.repeat);
  o.max_batch = whole_option(a, "--batch", 0, 64, o.max_batch, "0 (the backend's) to 64");
  o.baselines = !a.has("--no-baselines");
  o.plain_baseline = o.baselines;
  const bool quiet = a.has("--quiet");
  if (!quiet && isatty(STDERR_FILENO)) o.log = [](const std::string& line) { std::fprintf(stderr, "\r%-60s", line.c_str()); };

  std::unique_ptr<WristModel> model;
  if (a.has("--model")) model = std::make_unique<WristModel>(WristModel::load(a.get("--model")));
  // Presets: a comma-separated list (--preset orig,mod gives the thesis's two columns), each with
  // the --set overrides; without --preset, the model's settings (or the default preset).
  std::vector<std::pair<std::string, ExtractionParams>> presets;
  const ExtractionParams base = model ? model->extraction : ExtractionParams::for_preset(Preset::Default);
  std::vector<std::string> names;
  if (a.has("--preset")) {
    std::stringstream ss(a.get("--preset"));
    std::string name;
    while (std::getline(ss, name, ',')) names.push_back(name);
    if (names.empty()) throw UsageError("--preset needs a name (default, mod, orig) or a comma-separated list");
  }
  Args single = a;
  for (size_t i = 0; i < std::max<size_t>(names.size(), 1); ++i) {
    single.options.erase("--preset");
    if (!names.empty()) single.options.emplace("--preset", names[i]);
    const ExtractionParams p = extraction_params(single, base);
    std::string label = preset_name(p.preset);
    ExtractionParams preset = ExtractionParams::for_preset(p.preset);
    preset.cascade = p.cascade;  // where the cascade file lies changes no figure
    if (!describe_differences(preset, p).empty()) label += "*";  // preset with changes (--set, or the model's settings)
    presets.emplace_back(label, p);
  }
  const BenchReport report = run_bench(a.positional, presets, model.get(), a.get("--model"), o);
  if (o.log) std::fprintf(stderr, "\r%-60s\r", "");
  if (!quiet) std::fputs(format_bench(report).c_str(), stdout);
  if (a.has("--json")) {
    write_bench_json(a.get("--json"), report);
    if (!quiet) std::printf("wrote %s\n", a.get("--json").c_str());
  }
  return 0;
}

int cmd_params(const Args& a) {
  check_options(a, {"--preset", "--set"});
  const ExtractionParams p = extraction_params(a, ExtractionParams::for_preset(Preset::Default));
  std::printf("preset %s\n", preset_name(p.preset));
  std::string group;
  for (const auto& info : param_table()) {
    if (group != info.group) std::printf("[%s]\n", (group = info.group).c_str());
    std::printf("  %-22s %-12s %-18s %s\n", info.name, get_param(p, info.name).c_str(), info.unit, info.help);
  }
  // The decoder's parameters (predict and batch: --decoder, --decoder-set), with their defaults.
  const auto decoder_values = to_map(DecoderParams{});
  std::printf("[decoder]\n");
  for (const auto& info : decoder_param_table())
    std::printf("  %-22s %-12s %-18s %s\n", info.name, decoder_values.at(info.name).c_str(), info.unit, info.help);
  return 0;
}

int cmd_info(const Args& a) {
  check_options(a, {});
  std::printf("sasl %s\n", SASL_VERSION);
  std::string backends;
  for (const auto& b : available_backends()) backends += (backends.empty() ? "" : ", ") + b;
  std::printf("backends: %s\n", backends.c_str());
  std::printf("CUDA built: %s\n", cuda_built() ? "yes" : "no");
  for (const auto& d : cuda_devices())
    std::printf("CUDA device %d: %s, %.1f GiB, compute %d.%d\n", d.index, d.name.c_str(), d.memory_bytes / 1073741824.0,
                d.compute_major, d.compute_minor);
  return 0;
}

// An error message as one line of valid UTF-8: cv::Exception texts span lines, and messages may quote
// bytes of a damaged file (control characters, bytes that are not UTF-8): those are written \xNN.
std::string one_line(const std::string& text) {
  std::string out;
  for (size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
    for (size_t k = 1; k < n; ++k)
      if (i + k >= text.size() || (static_cast<unsigned char>(text[i + k]) & 0xC0) != 0x80) n = 0;
    if (c == '\n') {
      out += ' ';
    } else if (n == 0 || c < 0x20 || c == 0x7F) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02X", c);
      out += hex;
      n = 1;
    } else {
      out.append(text, i, n);
    }
    i += n;
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
  // Every frame allocates and frees images of a few hundred kilobytes (decoded frames, masks) on
  // several threads. glibc's defaults hand such blocks back to the kernel and fault them in again
  // on the next frame, and page faults are dear on virtual machines (a third of the time streaming
  // on 2 cores of an AMD EPYC VM): keep freed memory for reuse instead (32 MiB: glibc's largest mmap
  // threshold).
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
#ifdef SASL_HAVE_CUDA
  sasl::register_cuda_backend();
#endif
  try {
    if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0 ||
                      std::strcmp(argv[1], "help") == 0)) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const Args a = parse_args(argc, argv);
    if (a.has("--help")) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a.command == "extract") return cmd_extract(a);
    if (a.command == "train") return cmd_train(a);
    if (a.command == "grid-search") return cmd_grid_search(a);
    if (a.command == "predict") return cmd_predict(a);
    if (a.command == "bench") return cmd_bench(a);
    if (a.command == "batch") return cmd_batch(a);
    if (a.command == "live") return cmd_live(a);
    if (a.command == "params") return cmd_params(a);
    if (a.command == "info") return cmd_info(a);
    throw UsageError("unknown command '" + a.command + "' (try sasl --help)");
  } catch (const UsageError& e) {
    std::fprintf(stderr, "sasl: %s\n", one_line(e.what()).c_str());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sasl: error: %s\n", one_line(e.what()).c_str());
    return 1;
  }
}
