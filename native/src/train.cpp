// Training both wrist SVMs (design section 4): libsvm C-SVC with an RBF kernel, optionally after a
// grid search over (log2 C, log2 gamma) in the manner of libsvm's tools/grid.py.
//
// Log contract: every call of `log` gets one complete line, ending in '\n'.
#include <svm.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>

#include "sasl/error.hpp"
#include "sasl/model.hpp"
#include "svm_handle.hpp"

namespace sasl {

// ---------------------------------------------------------------------------------------------
// libsvm's printing. The print function is process-wide, so it is installed once and forwards to
// the scope of the thread that is printing.

namespace {
thread_local LibsvmOutputScope* current_scope = nullptr;
void forward_libsvm_output(const char* text) {
  if (current_scope) current_scope->add(text);
}
}  // namespace

void LibsvmOutputScope::install() {
  static std::once_flag installed;
  std::call_once(installed, [] { svm_set_print_string_function(&forward_libsvm_output); });
}

LibsvmOutputScope::LibsvmOutputScope(LogFn log) : log_(std::move(log)), outer_(current_scope) {
  install();
  current_scope = this;
}

LibsvmOutputScope::~LibsvmOutputScope() {
  add("\n");
  current_scope = outer_;
}

void LibsvmOutputScope::add(const char* text) {
  if (!log_) return;
  pending_ += text;
  for (size_t nl; (nl = pending_.find('\n')) != std::string::npos;) {
    const std::string line = pending_.substr(0, nl);
    pending_.erase(0, nl + 1);
    // Lines of only '.' and '*' are libsvm's progress marks, not information.
    if (line.find_first_not_of(".*") == std::string::npos) continue;
    // An exception must not unwind through libsvm (it would leak the solver's memory); a log line
    // is not worth failing the training for.
    try {
      log_(line + "\n");
    } catch (...) {
    }
  }
}

namespace {

// ---------------------------------------------------------------------------------------------
// The training data in libsvm's form: one sparse row per sample (1-based indices, zeros left out,
// index -1 ends a row). Both wrists are trained on the same rows, so they share the nodes.

struct TrainingRows {
  std::shared_ptr<std::vector<svm_node>> nodes;
  std::vector<svm_node*> rows;
};

TrainingRows make_rows(const std::vector<TrainingSample>& samples) {
  TrainingRows t;
  t.nodes = std::make_shared<std::vector<svm_node>>();
  std::vector<size_t> starts;
  for (const auto& s : samples) {
    starts.push_back(t.nodes->size());
    for (size_t i = 0; i < s.features.size(); ++i)
      if (s.features[i] != 0) t.nodes->push_back({static_cast<int>(i) + 1, s.features[i]});
    t.nodes->push_back({-1, 0});
  }
  for (size_t start : starts) t.rows.push_back(t.nodes->data() + start);  // after the last reallocation
  return t;
}

svm_parameter make_parameter(const SvmParams& p, double C, double gamma, bool probability) {
  svm_parameter par{};
  par.svm_type = C_SVC;
  par.kernel_type = RBF;
  par.degree = 3;
  par.gamma = gamma;
  par.coef0 = 0;
  par.cache_size = p.cache_mb;
  par.eps = p.eps;
  par.C = C;
  par.nr_weight = 0;
  par.weight_label = nullptr;
  par.weight = nullptr;
  par.nu = 0.5;
  par.p = 0.1;
  par.shrinking = p.shrinking ? 1 : 0;
  par.probability = probability ? 1 : 0;
  return par;
}

// ---------------------------------------------------------------------------------------------
// Cross-validation. Folds are assigned as svm_cross_validation assigns them for classification
// (each class dealt evenly over the folds, at most one fold per sample), but shuffled with a fixed
// seed: libsvm shuffles with the process-wide rand(), which parallel grid-search jobs would draw
// from in a different order on every run, making accuracies and the chosen parameters
// irreproducible.
std::vector<int> assign_folds(const std::vector<double>& labels, int folds) {
  std::map<double, std::vector<int>> by_class;
  for (size_t i = 0; i < labels.size(); ++i) by_class[labels[i]].push_back(static_cast<int>(i));
  std::mt19937 rng(1);
  std::vector<int> fold(labels.size());
  for (auto& [label, members] : by_class) {
    std::shuffle(members.begin(), members.end(), rng);
    const size_t count = members.size();
    for (int f = 0; f < folds; ++f)
      for (size_t j = f * count / folds; j < (f + 1) * count / folds; ++j) fold[members[j]] = f;
  }
  return fold;
}

// Percentage of samples predicted right by models trained without their fold (libsvm's
// "Cross Validation Accuracy"). Probability estimates are off, as in grid.py's svm-train -v runs.
double cross_validation_accuracy(const TrainingRows& data, const std::vector<double>& labels,
                                 const std::vector<int>& fold, int folds, const svm_parameter& par) {
  int correct = 0;
  for (int f = 0; f < folds; ++f) {
    std::vector<svm_node*> x;
    std::vector<double> y;
    std::vector<size_t> test;
    for (size_t i = 0; i < labels.size(); ++i) {
      if (fold[i] == f) {
        test.push_back(i);
      } else {
        x.push_back(data.rows[i]);
        y.push_back(labels[i]);
      }
    }
    if (test.empty() || x.empty()) continue;  // nothing to test, or no model possible: count as wrong
    svm_problem sub{static_cast<int>(x.size()), y.data(), x.data()};
    svm_model* m = svm_train(&sub, &par);
    for (size_t i : test)
      if (svm_predict(m, data.rows[i]) == labels[i]) ++correct;
    svm_free_and_destroy_model(&m);
  }
  return 100.0 * correct / static_cast<double>(labels.size());
}

// ---------------------------------------------------------------------------------------------
// grid.py's job order: each range is permuted coarse-to-fine (middle first, then the middles of
// the halves...), and C and gamma resolutions are raised alternately, so that early results
// already cover the whole grid.

std::vector<double> grid_range(double begin, double end, double step, const char* what) {
  if (!std::isfinite(begin) || !std::isfinite(end) || !std::isfinite(step) || step == 0)
    throw Error(std::string("grid search: ") + what + " range needs finite begin, end and a non-zero step");
  std::vector<double> seq;
  for (double v = begin; step > 0 ? v <= end : v >= end; v += step) {
    seq.push_back(v);
    if (seq.size() > 1000) throw Error(std::string("grid search: ") + what + " range has over 1000 values");
  }
  if (seq.empty())
    throw Error(std::string("grid search: ") + what + " range is empty (the step goes away from the end)");
  return seq;
}

std::vector<double> permute_sequence(const std::vector<double>& seq) {
  if (seq.size() <= 1) return seq;
  const size_t mid = seq.size() / 2;
  std::vector<double> left = permute_sequence({seq.begin(), seq.begin() + mid});
  std::vector<double> right = permute_sequence({seq.begin() + mid + 1, seq.end()});
  std::vector<double> out{seq[mid]};
  for (size_t i = 0; i < std::max(left.size(), right.size()); ++i) {
    if (i < left.size()) out.push_back(left[i]);
    if (i < right.size()) out.push_back(right[i]);
  }
  return out;
}

struct GridPoint {
  double log2c, log2g;
};

std::vector<GridPoint> grid_jobs(const GridSearch& s) {
  const auto c = permute_sequence(grid_range(s.log2c_begin, s.log2c_end, s.log2c_step, "log2 C"));
  const auto g = permute_sequence(grid_range(s.log2g_begin, s.log2g_end, s.log2g_step, "log2 gamma"));
  std::vector<GridPoint> jobs;
  size_t i = 0, j = 0;
  while (i < c.size() || j < g.size()) {
    if (static_cast<double>(i) / c.size() < static_cast<double>(j) / g.size()) {
      for (size_t k = 0; k < j; ++k) jobs.push_back({c[i], g[k]});  // raise C resolution
      ++i;
    } else {
      for (size_t k = 0; k < i; ++k) jobs.push_back({c[k], g[j]});  // raise gamma resolution
      ++j;
    }
  }
  return jobs;
}

std::string format_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

struct SearchResult {
  double log2c = 0, log2g = 0, accuracy = -1;
};

// Runs every grid point's cross-validation on `threads` threads; results are taken (and logged) in
// job order, with grid.py's rule for the best: higher accuracy, or equal accuracy at the same gamma
// with a smaller C.
SearchResult grid_search(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& base,
                         const GridSearch& search, const char* wrist, const LogFn& log) {
  if (search.folds < 2) throw Error("grid search: folds must be at least 2");
  const std::vector<GridPoint> jobs = grid_jobs(search);
  // As svm_cross_validation does: more folds than samples means leave-one-out.
  const int folds = std::min<int>(search.folds, static_cast<int>(labels.size()));
  const std::vector<int> fold = assign_folds(labels, folds);

  std::vector<double> accuracy(jobs.size(), -1);
  std::vector<char> done(jobs.size(), 0);
  std::exception_ptr failure;
  std::mutex mutex;
  std::condition_variable changed;
  std::atomic<size_t> next{0};

  auto work = [&] {
    for (size_t j; (j = next++) < jobs.size();) {
      double acc = -1;
      std::exception_ptr error;
      try {
        const svm_parameter par =
            make_parameter(base, std::exp2(jobs[j].log2c), std::exp2(jobs[j].log2g), /*probability=*/false);
        acc = cross_validation_accuracy(data, labels, fold, folds, par);
      } catch (...) {
        error = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(mutex);
        accuracy[j] = acc;
        done[j] = 1;
        if (error && !failure) failure = error;
      }
      changed.notify_all();
    }
  };

  unsigned threads = search.threads > 0 ? static_cast<unsigned>(search.threads) : std::thread::hardware_concurrency();
  threads = std::max(1u, std::min<unsigned>(threads, static_cast<unsigned>(jobs.size())));
  std::vector<std::thread> pool;
  // Joins the workers however this function is left (a throwing log included); they stop early.
  struct Joiner {
    std::vector<std::thread>& pool;
    std::atomic<size_t>& next;
    size_t end;
    ~Joiner() {
      next = end;
      for (auto& t : pool) t.join();
    }
  } joiner{pool, next, jobs.size()};
  for (unsigned t = 0; t < threads; ++t) pool.emplace_back(work);

  if (log)
    log(std::string("grid search, ") + wrist + " wrist: " + std::to_string(jobs.size()) + " (log2 C, log2 gamma) pairs, " +
        std::to_string(folds) + "-fold cross-validation, " + std::to_string(threads) + " threads\n");
  SearchResult best;
  for (size_t j = 0; j < jobs.size(); ++j) {
    double acc;
    {
      std::unique_lock<std::mutex> lock(mutex);
      changed.wait(lock, [&] { return done[j] || failure; });
      if (failure) std::rethrow_exception(failure);
      acc = accuracy[j];
    }
    const GridPoint& p = jobs[j];
    if (acc > best.accuracy || (acc == best.accuracy && p.log2g == best.log2g && p.log2c < best.log2c))
      best = {p.log2c, p.log2g, acc};
    if (log)
      log(std::string("grid search, ") + wrist + " wrist [" + std::to_string(j + 1) + "/" + std::to_string(jobs.size()) +
          "] log2c=" + format_g(p.log2c) + " log2g=" + format_g(p.log2g) + " rate=" + format_g(acc) +
          " (best log2c=" + format_g(best.log2c) + " log2g=" + format_g(best.log2g) + " rate=" + format_g(best.accuracy) +
          ")\n");
  }
  return best;
}

// ---------------------------------------------------------------------------------------------

// libsvm's own check; it looks at the parameters only (the data matter for nu-SVC alone), so one
// check covers both wrists. NaN passes libsvm's comparisons, hence the extra test.
void check_svm_params(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& svm) {
  const svm_parameter par = make_parameter(svm, svm.C, svm.gamma, svm.probability);
  if (!std::isfinite(par.C) || !std::isfinite(par.gamma) || !std::isfinite(par.eps) || !std::isfinite(par.cache_size))
    throw Error("SVM parameters: C, gamma, eps and cache size must be numbers");
  std::vector<svm_node*> x = data.rows;  // svm_problem wants non-const pointers
  std::vector<double> y = labels;
  const svm_problem prob{static_cast<int>(y.size()), y.data(), x.data()};
  if (const char* problem = svm_check_parameter(&prob, &par)) throw Error(std::string("SVM parameters: ") + problem);
}

struct WristResult {
  std::unique_ptr<SvmHandle> svm;
  SvmParams params;
  double cv_accuracy = -1;
};

WristResult train_wrist(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& svm,
                        const GridSearch& search, const char* wrist, const LogFn& log) {
  WristResult r;
  r.params = svm;
  std::vector<svm_node*> x = data.rows;  // svm_problem wants non-const pointers
  std::vector<double> y = labels;
  const svm_problem prob{static_cast<int>(y.size()), y.data(), x.data()};

  if (search.enabled) {
    TrainingRows subset_rows{data.nodes, {}};
    std::vector<double> subset_labels;
    const size_t step = static_cast<size_t>(std::max(1, search.subsample));
    for (size_t i = 0; i < labels.size(); i += step) {
      subset_rows.rows.push_back(data.rows[i]);
      subset_labels.push_back(labels[i]);
    }
    if (step > 1 && log)
      log(std::string("grid search, ") + wrist + " wrist: on every " + std::to_string(step) + "th sample, " +
          std::to_string(subset_labels.size()) + " of " + std::to_string(labels.size()) + "\n");
    const SearchResult best = step > 1 ? grid_search(subset_rows, subset_labels, svm, search, wrist, log)
                                       : grid_search(data, labels, svm, search, wrist, log);
    r.params.C = std::exp2(best.log2c);
    r.params.gamma = std::exp2(best.log2g);
    r.cv_accuracy = best.accuracy;
  }

  const std::set<double> classes(labels.begin(), labels.end());
  if (log)
    log(std::string("training ") + wrist + " wrist: " + std::to_string(labels.size()) + " samples, " +
        std::to_string(classes.size()) + " cells, C=" + format_g(r.params.C) + " gamma=" + format_g(r.params.gamma) +
        (r.params.probability ? ", with probabilities" : "") + "\n");
  const svm_parameter par = make_parameter(r.params, r.params.C, r.params.gamma, r.params.probability);
  svm_model* model;
  {
    LibsvmOutputScope output(log);
    model = svm_train(&prob, &par);
  }
  r.svm = std::make_unique<SvmHandle>(model, data.nodes);
  return r;
}

}  // namespace

WristModel train_model(const std::vector<TrainingSample>& samples, const ExtractionParams& extraction,
                       const GridParams& grid, const SvmParams& svm, const GridSearch& search, const LogFn& log,
                       TrainReport* report) {
  const auto started = std::chrono::steady_clock::now();
  LibsvmOutputScope::install();  // before the grid search's threads start printing
  if (samples.size() < 2)
    throw Error("training needs at least 2 labelled frames, got " + std::to_string(samples.size()));
  if (grid.cols < 1 || grid.rows < 1) throw Error("training: invalid grid");
  const size_t feature_size = static_cast<size_t>(extraction.feature_width) * extraction.feature_height;
  std::vector<double> right_labels, left_labels;
  for (size_t i = 0; i < samples.size(); ++i) {
    const TrainingSample& s = samples[i];
    const std::string which = "training sample " + std::to_string(i);
    if (s.features.size() != feature_size)
      throw Error(which + " has " + std::to_string(s.features.size()) + " features; the extraction settings give " +
                  std::to_string(extraction.feature_width) + "x" + std::to_string(extraction.feature_height) + " = " +
                  std::to_string(feature_size));
    for (float v : s.features)
      if (!std::isfinite(v)) throw Error(which + " has a feature that is not a number");
    for (const auto& [cell, side] : {std::pair{s.right_cell, "right"}, std::pair{s.left_cell, "left"}})
      if (cell < 1 || cell > grid.cell_count())
        throw Error(which + ": " + side + " cell " + std::to_string(cell) + " is outside the grid's 1.." +
                    std::to_string(grid.cell_count()));
    right_labels.push_back(s.right_cell);
    left_labels.push_back(s.left_cell);
  }

  const TrainingRows data = make_rows(samples);
  check_svm_params(data, right_labels, svm);  // before any grid search is spent
  WristResult right = train_wrist(data, right_labels, svm, search, "right", log);
  WristResult left = train_wrist(data, left_labels, svm, search, "left", log);

  WristModel model;
  model.extraction = extraction;
  model.grid = grid;
  model.svm_right = right.params;
  model.svm_left = left.params;
  model.info = "trained on " + std::to_string(samples.size()) + " frames; right C=" + format_g(right.params.C) +
               " gamma=" + format_g(right.params.gamma) + ", left C=" + format_g(left.params.C) +
               " gamma=" + format_g(left.params.gamma);
  if (search.enabled)
    model.info += "; cross-validation accuracy right " + format_g(right.cv_accuracy) + "%, left " +
                  format_g(left.cv_accuracy) + "%";
  model.set_svms(std::move(right.svm), std::move(left.svm));

  if (report) {
    report->right_cv_accuracy = right.cv_accuracy;
    report->left_cv_accuracy = left.cv_accuracy;
    report->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  }
  return model;
}

}  // namespace sasl
