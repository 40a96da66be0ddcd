// Training both wrist SVMs (docs/design.md, "Classification"): libsvm C-SVC with an RBF kernel,
// optionally after a grid search over (log2 C, log2 gamma) as libsvm's tools/grid.py runs it
// (grid_search.cpp).
//
// Log contract: every call of `log` gets one complete line, ending in '\n'.
#include <signal.h>
#include <svm.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <set>
#include <thread>

#include "sasl/error.hpp"
#include "sasl/grid_search.hpp"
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

std::string format_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// libsvm's own check; it looks at the parameters only (the data matter for nu-SVC alone), so one
// check covers both wrists. NaN passes libsvm's comparisons, hence the extra test.
void check_svm_params(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& svm) {
  const svm_parameter par = make_svm_parameter(svm, svm.C, svm.gamma, svm.probability);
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

// One SVM on all of `data` with `params`' C and gamma; libsvm's printing goes to `log`.
svm_model* train_svm(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& params,
                     const LogFn& log) {
  std::vector<svm_node*> x = data.rows;  // svm_problem wants non-const pointers
  std::vector<double> y = labels;
  const svm_problem prob{static_cast<int>(y.size()), y.data(), x.data()};
  const svm_parameter par = make_svm_parameter(params, params.C, params.gamma, params.probability);
  LibsvmOutputScope output(log);
  return svm_train(&prob, &par);
}

// "training right wrist: 39176 samples, 91 cells, C=16 gamma=0.00195312, with probabilities<how>\n"
std::string training_line(const char* wrist, const std::vector<double>& labels, const SvmParams& p, const char* how) {
  const std::set<double> classes(labels.begin(), labels.end());
  return std::string("training ") + wrist + " wrist: " + std::to_string(labels.size()) + " samples, " +
         std::to_string(classes.size()) + " cells, C=" + format_g(p.C) + " gamma=" + format_g(p.gamma) +
         (p.probability ? ", with probabilities" : "") + how + "\n";
}

// search_rows: the rows the grid search runs on, every search.subsample-th of `data`'s.
WristResult train_wrist(const TrainingRows& data, const SparseRows& search_rows, const std::vector<double>& labels,
                        const SvmParams& svm, const GridSearch& search, const char* wrist, const LogFn& log) {
  WristResult r;
  r.params = svm;
  if (search.enabled) {
    std::vector<double> search_labels;
    const size_t step = static_cast<size_t>(std::max(1, search.subsample));
    for (size_t i = 0; i < labels.size(); i += step) search_labels.push_back(labels[i]);
    if (step > 1 && log)
      log(std::string("grid search, ") + wrist + " wrist: on every " + std::to_string(step) + "th sample, " +
          std::to_string(search_labels.size()) + " of " + std::to_string(labels.size()) + "\n");
    const GridSearchResult best = grid_search(search_rows, search_labels, svm, search, std::string(wrist) + " wrist", log);
    r.params.C = std::exp2(best.log2c);
    r.params.gamma = std::exp2(best.log2g);
    r.cv_accuracy = best.accuracy;
  }

  if (log) log(training_line(wrist, labels, r.params, ""));
  r.svm = std::make_unique<SvmHandle>(train_svm(data, labels, r.params, log), data.nodes);
  return r;
}

// ---------------------------------------------------------------------------------------------
// The second wrist in a child process, trained while the caller trains the first: libsvm draws the
// folds of its probability model from the process-wide rand(), so two threads would interleave
// their draws and the models would depend on timing; a forked child has its own copy of the
// generator, so every run gives the same models. The child sends its model back as libsvm text
// through a pipe and exits; it keeps the parent's signal dispositions and dies with the parent
// (PR_SET_PDEATHSIG), so an interrupted training leaves nothing running.

class ForkedWristTraining {
 public:
  ForkedWristTraining() = default;
  ForkedWristTraining(const ForkedWristTraining&) = delete;
  ForkedWristTraining& operator=(const ForkedWristTraining&) = delete;
  ~ForkedWristTraining() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (read_fd_ >= 0) close(read_fd_);
  }

  // False when no child could be started (then train in this process).
  bool start(const TrainingRows& data, const std::vector<double>& labels, const SvmParams& params) {
    int fds[2];
    if (pipe(fds) != 0) return false;
    const pid_t parent = getpid();
    const pid_t pid = fork();
    if (pid < 0) {
      close(fds[0]);
      close(fds[1]);
      return false;
    }
    if (pid == 0) {
      close(fds[0]);
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(3);  // the parent died before the line above
      int rc = 1;
      try {
        const std::string text = svm_model_to_text(train_svm(data, labels, params, LogFn{}));
        rc = 0;
        for (size_t done = 0; done < text.size();) {
          const ssize_t n = write(fds[1], text.data() + done, text.size() - done);
          if (n <= 0) {
            rc = 2;
            break;
          }
          done += static_cast<size_t>(n);
        }
      } catch (...) {
        rc = 1;
      }
      _exit(rc);
    }
    close(fds[1]);
    pid_ = pid;
    read_fd_ = fds[0];
    return true;
  }

  // Waits for the child; its model, or sasl::Error when it failed.
  std::unique_ptr<SvmHandle> finish(const char* wrist) {
    std::string text;
    char buf[1 << 16];
    for (;;) {
      const ssize_t n = read(read_fd_, buf, sizeof buf);
      if (n > 0) {
        text.append(buf, static_cast<size_t>(n));
      } else if (n == 0 || errno != EINTR) {
        break;
      }
    }
    close(read_fd_);
    read_fd_ = -1;
    int status = 0;
    while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
    }
    pid_ = -1;
    const std::string what = std::string("training the ") + wrist + " wrist in a child process failed";
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
      throw Error(what + (WIFSIGNALED(status) ? " (killed by signal " + std::to_string(WTERMSIG(status)) + ")"
                                              : " (exit code " + std::to_string(WEXITSTATUS(status)) + ")"));
    svm_model* model = text.empty() ? nullptr : svm_model_from_text(text);
    if (!model) throw Error(what + " (its model could not be read back)");
    return std::make_unique<SvmHandle>(model);
  }

 private:
  pid_t pid_ = -1;
  int read_fd_ = -1;
};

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
  SparseRows search_rows;
  if (search.enabled)
    for (size_t i = 0; i < samples.size(); i += static_cast<size_t>(std::max(1, search.subsample)))
      search_rows.add_row(samples[i].features.data(), static_cast<int>(feature_size));
  // Without a grid search (which keeps every core busy itself) the wrists train at once on two
  // cores; --threads 1 (search.threads) keeps them one after the other in this process.
  const unsigned cores = search.threads > 0 ? static_cast<unsigned>(search.threads) : std::thread::hardware_concurrency();
  // libsvm's probability folds come from rand(): start it where a fresh process has it, so the same
  // samples give the same model whatever ran before in this process (the CLI, a test, Blender).
  std::srand(1);
  ForkedWristTraining forked;
  const bool left_forked = !search.enabled && cores >= 2 && forked.start(data, left_labels, svm);
  if (left_forked && log) log(training_line("left", left_labels, svm, " (in a child process, beside the right wrist)"));
  WristResult right = train_wrist(data, search_rows, right_labels, svm, search, "right", log);
  WristResult left;
  if (left_forked) {
    left.params = svm;
    left.svm = forked.finish("left");
  } else {
    left = train_wrist(data, search_rows, left_labels, svm, search, "left", log);
  }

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
