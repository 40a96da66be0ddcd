// The cross-validated grid search (sasl/grid_search.hpp). References: libsvm 3.24 svm.cpp
// (svm_cross_validation, svm_group_classes, Kernel::dot, Kernel::kernel_rbf, Kernel::k_function,
// kernel_precomputed) and tools/grid.py (calculate_jobs, permute_sequence, update_param); glibc's
// random_r.c for rand(). Built without fused multiply-adds: the kernel values must be libsvm's.
#include "sasl/grid_search.hpp"

#include <svm.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <fstream>
#include <mutex>
#include <string_view>
#include <thread>

#include "sasl/analysis.hpp"  // write_atomically
#include "sasl/error.hpp"
#include "svm_handle.hpp"
#include "sasl/detail/svm_ovo.hpp"

namespace sasl {

void SparseRows::add_row(const float* features, int n) {
  for (int i = 0; i < n; ++i)
    if (features[i] != 0) {
      index.push_back(i + 1);
      value.push_back(features[i]);
    }
  start.push_back(index.size());
}

void read_libsvm_data(const std::string& path, SparseRows& rows, std::vector<double>& labels) {
  std::ifstream in(path);
  if (!in) throw Error("cannot open libsvm data '" + path + "'");
  rows = SparseRows();
  labels.clear();
  // from_chars: correctly rounded like svm-train's strtod, and independent of the process locale.
  auto number = [](std::string_view s, double& v) {
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    return r.ec == std::errc() && r.ptr == s.data() + s.size();
  };
  std::string line;
  for (int line_number = 1; std::getline(in, line); ++line_number) {
    auto fail = [&](const std::string& what) {
      throw Error("libsvm data '" + path + "' line " + std::to_string(line_number) + ": " + what);
    };
    std::vector<std::string_view> tokens;
    for (size_t i = 0; i < line.size();) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
      size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
      if (j > i) tokens.emplace_back(line.data() + i, j - i);
      i = j;
    }
    if (tokens.empty()) fail("empty line");
    double label;
    if (!number(tokens[0], label)) fail("bad label '" + std::string(tokens[0]) + "'");
    int previous = 0;
    for (size_t t = 1; t < tokens.size(); ++t) {
      const std::string_view tok = tokens[t];
      const size_t colon = tok.find(':');
      int index = 0;
      double value;
      const auto r = std::from_chars(tok.data(), tok.data() + (colon == std::string_view::npos ? 0 : colon), index);
      if (colon == std::string_view::npos || r.ec != std::errc() || r.ptr != tok.data() + colon ||
          !number(tok.substr(colon + 1), value))
        fail("bad feature '" + std::string(tok) + "'");
      if (index <= previous) fail("feature indices must be 1 or more and increasing");
      previous = index;
      rows.index.push_back(index);
      rows.value.push_back(value);  // an explicit 0 stays, as svm-train keeps it
    }
    rows.start.push_back(rows.index.size());
    labels.push_back(label);
  }
  if (labels.empty()) throw Error("libsvm data '" + path + "' has no rows");
}

void write_libsvm_data(const std::string& path, const SparseRows& rows, const std::vector<double>& labels) {
  if (rows.size() != labels.size()) throw Error("write_libsvm_data: as many labels as rows needed");
  // to_chars: the shortest text that reads back as the same double (and no locale's decimal comma).
  auto put = [](std::string& out, double v) {
    char buf[32];
    out.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
  };
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp);
    if (!out) throw Error("cannot write '" + path + "'");
    std::string line;
    for (size_t r = 0; r < rows.size(); ++r) {
      line.clear();
      put(line, labels[r]);
      for (size_t e = rows.start[r]; e < rows.start[r + 1]; ++e) {
        line += ' ' + std::to_string(rows.index[e]) + ':';
        put(line, rows.value[e]);
      }
      line += '\n';
      out << line;
    }
    out.close();
    if (!out) throw Error("cannot write '" + path + "' (disk full?)");
  });
}

double precomputed_kernel_bytes(size_t n) {
  // Two n x n tables of doubles (the training and the prediction form of the squared distance)
  // and libsvm's precomputed rows: n rows of n + 2 nodes (serial number, n values, terminator).
  const double nn = static_cast<double>(n);
  return 2 * nn * nn * sizeof(double) + nn * (nn + 2) * sizeof(svm_node);
}

namespace {

// ---------------------------------------------------------------------------------------------
// glibc's rand() from its initial state (srand(1)): the additive feedback generator of random_r.c
// (TYPE_3, r[i] = r[i-3] + r[i-31], the first 310 outputs dropped, each output r >> 1). svm-train
// never seeds rand(), so every svm-train -v process shuffles its folds with this sequence; a copy
// per cross-validation lets parallel jobs draw it without sharing the process-wide one.
class GlibcRand {
 public:
  GlibcRand() {
    r_[0] = 1;
    for (int i = 1; i < 31; ++i) {
      const int64_t v = (16807 * static_cast<int64_t>(static_cast<int32_t>(r_[i - 1]))) % 2147483647;
      r_[i] = static_cast<uint32_t>(v < 0 ? v + 2147483647 : v);
    }
    for (int i = 31; i < 34; ++i) r_[i] = r_[i - 31];
    for (int i = 0; i < 310; ++i) next();
  }
  int next() {  // r[i] for i = 34, 35, ...: the ring holds r[i-34 .. i-1]
    const uint32_t v = r_[(i_ + 3) % 34] + r_[(i_ + 31) % 34];  // r[i-31] + r[i-3]
    r_[i_ % 34] = v;
    ++i_;
    return static_cast<int>(v >> 1);
  }

 private:
  uint32_t r_[34];
  uint64_t i_ = 34;
};

// svm_cross_validation's folds for C-SVC: fold f holds perm[start[f] .. start[f+1]), and its
// training set is the rest of perm in order (that order matters: libsvm's solver breaks ties by
// position).
struct Folds {
  std::vector<int> perm, start;
};

Folds svm_train_folds(const std::vector<double>& y, int nr_fold) {
  const int l = static_cast<int>(y.size());
  GlibcRand rng;
  Folds out;
  out.perm.assign(static_cast<size_t>(l), 0);
  out.start.assign(static_cast<size_t>(nr_fold) + 1, 0);
  std::vector<int>& perm = out.perm;
  std::vector<int>& fold_start = out.start;
  if (nr_fold < l) {
    // svm_group_classes: classes in order of first appearance; perm lists class 0's rows, then class 1's...
    std::vector<int> label, count, data_label(static_cast<size_t>(l));
    for (int i = 0; i < l; ++i) {
      const int this_label = static_cast<int>(y[i]);
      int j = 0;
      while (j < static_cast<int>(label.size()) && label[j] != this_label) ++j;
      if (j == static_cast<int>(label.size())) {
        label.push_back(this_label);
        count.push_back(0);
      }
      ++count[j];
      data_label[i] = j;
    }
    const int nr_class = static_cast<int>(label.size());
    if (nr_class == 2 && label[0] == -1 && label[1] == 1) {  // libsvm keeps +1 as the first class
      std::swap(label[0], label[1]);
      std::swap(count[0], count[1]);
      for (int& d : data_label) d = d == 0 ? 1 : 0;
    }
    std::vector<int> start(static_cast<size_t>(nr_class), 0);
    for (int c = 1; c < nr_class; ++c) start[c] = start[c - 1] + count[c - 1];
    for (int i = 0; i < l; ++i) perm[start[data_label[i]]++] = i;
    for (int c = 0; c < nr_class; ++c) start[c] -= count[c];
    // Shuffle within each class, then deal each class's rows evenly over the folds.
    std::vector<int> index = perm;
    for (int c = 0; c < nr_class; ++c)
      for (int i = 0; i < count[c]; ++i) {
        const int j = i + rng.next() % (count[c] - i);
        std::swap(index[start[c] + j], index[start[c] + i]);
      }
    std::vector<int> fold_count(static_cast<size_t>(nr_fold), 0);
    for (int i = 0; i < nr_fold; ++i)
      for (int c = 0; c < nr_class; ++c) fold_count[i] += (i + 1) * count[c] / nr_fold - i * count[c] / nr_fold;
    for (int i = 1; i <= nr_fold; ++i) fold_start[i] = fold_start[i - 1] + fold_count[i - 1];
    for (int c = 0; c < nr_class; ++c)
      for (int i = 0; i < nr_fold; ++i) {
        const int begin = start[c] + i * count[c] / nr_fold, end = start[c] + (i + 1) * count[c] / nr_fold;
        for (int j = begin; j < end; ++j) perm[fold_start[i]++] = index[j];
      }
    fold_start[0] = 0;
    for (int i = 1; i <= nr_fold; ++i) fold_start[i] = fold_start[i - 1] + fold_count[i - 1];
  } else {  // leave-one-out
    for (int i = 0; i < l; ++i) perm[i] = i;
    for (int i = 0; i < l; ++i) std::swap(perm[i], perm[i + rng.next() % (l - i)]);
    for (int i = 0; i <= nr_fold; ++i) fold_start[i] = i * l / nr_fold;
  }
  return out;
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

std::vector<GridPointResult> grid_jobs(const GridSearch& s) {
  const auto c = permute_sequence(grid_range(s.log2c_begin, s.log2c_end, s.log2c_step, "log2 C"));
  const auto g = permute_sequence(grid_range(s.log2g_begin, s.log2g_end, s.log2g_step, "log2 gamma"));
  std::vector<GridPointResult> jobs;
  size_t i = 0, j = 0;
  while (i < c.size() || j < g.size()) {
    if (static_cast<double>(i) / c.size() < static_cast<double>(j) / g.size()) {
      for (size_t k = 0; k < j; ++k) jobs.push_back({c[i], g[k], 0});  // raise C resolution
      ++i;
    } else {
      for (size_t k = 0; k < i; ++k) jobs.push_back({c[k], g[j], 0});  // raise gamma resolution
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

// Runs fn(0 .. count-1) on `threads` threads; the first exception is rethrown after all stopped.
template <typename Fn>
void parallel_for(unsigned threads, size_t count, const Fn& fn) {
  std::atomic<size_t> next{0};
  std::exception_ptr failure;
  std::mutex mutex;
  auto work = [&] {
    for (size_t i; (i = next++) < count;) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!failure) failure = std::current_exception();
        next = count;
      }
    }
  };
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < std::min<size_t>(threads, count); ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (failure) std::rethrow_exception(failure);
}

// ---------------------------------------------------------------------------------------------
// The data in libsvm's form, and the kernel tables of the precomputed path.

struct Problem {
  std::vector<svm_node> nodes;  // every row, each ended by index -1
  std::vector<svm_node*> rows;
  std::vector<double> y;
  int dim = 0;  // the largest feature index
};

Problem make_problem(const SparseRows& x, const std::vector<double>& y) {
  Problem p;
  p.y = y;
  std::vector<size_t> starts;
  for (size_t r = 0; r < x.size(); ++r) {
    starts.push_back(p.nodes.size());
    for (size_t e = x.start[r]; e < x.start[r + 1]; ++e) {
      p.nodes.push_back({x.index[e], x.value[e]});
      p.dim = std::max(p.dim, x.index[e]);
    }
    p.nodes.push_back({-1, 0});
  }
  for (size_t s : starts) p.rows.push_back(p.nodes.data() + s);
  return p;
}

// Squared distances of every pair of rows, in both of libsvm's forms: `train` as Kernel::kernel_rbf
// forms it during training, x_square[i] + x_square[j] - 2 * dot(x[i], x[j]) with libsvm's dot, and
// `predict` as Kernel::k_function forms it for prediction, the sum of (x_ik - x_jk)^2 over the union
// of both rows' features in index order. Both are symmetric (each operation is).
struct DistanceTables {
  size_t n = 0;
  std::vector<double> train, predict;  // n x n
};

DistanceTables distance_tables(const Problem& p, unsigned threads) {
  DistanceTables t;
  t.n = p.rows.size();
  const size_t n = t.n;
  t.train.assign(n * n, 0.);
  t.predict.assign(n * n, 0.);
  std::vector<double> x_square(n);
  for (size_t i = 0; i < n; ++i) {
    double sum = 0;
    for (const svm_node* a = p.rows[i]; a->index != -1; ++a) sum += a->value * a->value;  // dot(x, x)
    x_square[i] = sum;
  }
  parallel_for(threads, n, [&](size_t i) {
    for (size_t j = 0; j <= i; ++j) {
      // One walk over both rows: dot() adds the products of common features, k_function the squared
      // differences of all; each sum in libsvm's order.
      double dot = 0, sum = 0;
      const svm_node *x = p.rows[i], *y = p.rows[j];
      while (x->index != -1 && y->index != -1) {
        if (x->index == y->index) {
          dot += x->value * y->value;
          const double d = x->value - y->value;
          sum += d * d;
          ++x;
          ++y;
        } else if (x->index > y->index) {
          sum += y->value * y->value;
          ++y;
        } else {
          sum += x->value * x->value;
          ++x;
        }
      }
      for (; x->index != -1; ++x) sum += x->value * x->value;
      for (; y->index != -1; ++y) sum += y->value * y->value;
      const double train = x_square[i] + x_square[j] - 2 * dot;
      t.train[i * n + j] = t.train[j * n + i] = train;
      t.predict[i * n + j] = t.predict[j * n + i] = sum;
    }
  });
  return t;
}

// libsvm's precomputed-kernel rows for one gamma: row i is (0: i + 1), (1: K(i, 0)), ...,
// (n: K(i, n-1)), (-1); libsvm reads K(i, j) as row i's node at row j's serial number.
void fill_precomputed(const DistanceTables& t, double gamma, unsigned threads, std::vector<svm_node>& nodes,
                      std::vector<svm_node*>& rows) {
  const size_t n = t.n, width = n + 2;
  nodes.resize(n * width);
  rows.resize(n);
  parallel_for(threads, n, [&](size_t i) {
    svm_node* row = nodes.data() + i * width;
    rows[i] = row;
    row[0] = {0, static_cast<double>(i + 1)};
    for (size_t j = 0; j < n; ++j) row[j + 1] = {static_cast<int>(j + 1), std::exp(-gamma * t.train[i * n + j])};
    row[n + 1] = {-1, 0};
  });
}

svm_parameter cv_parameter(const SvmParams& svm, int kernel, double C, double gamma) {
  svm_parameter par = make_svm_parameter(svm, C, gamma, /*probability=*/false);  // svm-train -v runs without -b
  par.kernel_type = kernel;
  return par;
}

// One fold of one job: trains on the other folds (in perm order, as svm_cross_validation does) and
// writes the labels predicted for the held-out rows into target[row]. With `kernel` rows (the
// precomputed path) the model is trained on them and predicted with libsvm's prediction-form kernel
// values from the tables: what svm_predict computes for the same model as an RBF model.
void fold_predict(const Problem& p, const Folds& folds, int f, const svm_parameter& par, double gamma,
                  const std::vector<svm_node*>* kernel, const DistanceTables* tables, double* target) {
  const int begin = folds.start[f], end = folds.start[f + 1], l = static_cast<int>(p.y.size());
  std::vector<svm_node*> x;
  std::vector<double> y;
  for (int j = 0; j < l; ++j) {
    if (j == begin) j = end;
    if (j >= l) break;
    const int row = folds.perm[j];
    x.push_back(kernel ? (*kernel)[row] : p.rows[row]);
    y.push_back(p.y[row]);
  }
  if (begin == end) return;
  if (x.empty()) {  // nothing to train on: no prediction (NaN is never a label)
    for (int j = begin; j < end; ++j) target[folds.perm[j]] = std::nan("");
    return;
  }
  svm_problem sub{static_cast<int>(x.size()), y.data(), x.data()};
  svm_model* m = svm_train(&sub, &par);
  try {
    if (!kernel) {
      for (int j = begin; j < end; ++j) target[folds.perm[j]] = svm_predict(m, p.rows[folds.perm[j]]);
    } else {
      // The same model as an RBF model over the original rows: the support vectors by serial number.
      std::vector<int> serial(static_cast<size_t>(m->l));
      std::vector<svm_node*> sv(static_cast<size_t>(m->l));
      for (int s = 0; s < m->l; ++s) {
        serial[s] = static_cast<int>(m->SV[s][0].value) - 1;
        sv[s] = p.rows[serial[s]];
      }
      svm_model rbf = *m;
      rbf.param.kernel_type = RBF;
      rbf.param.gamma = gamma;
      rbf.SV = sv.data();
      const OneVsOne ovo(&rbf, std::max(p.dim, 1), "grid search");
      std::vector<double> kvalue(static_cast<size_t>(m->l)), dec(static_cast<size_t>(std::max(ovo.npairs, 1)));
      for (int j = begin; j < end; ++j) {
        const size_t row = static_cast<size_t>(folds.perm[j]);
        for (int s = 0; s < m->l; ++s) kvalue[s] = std::exp(-gamma * tables->predict[row * tables->n + serial[s]]);
        ovo.decision_values(kvalue.data(), dec.data());
        target[row] = ovo.labels[static_cast<size_t>(ovo.vote(dec.data()))];
      }
    }
  } catch (...) {
    svm_free_and_destroy_model(&m);
    throw;
  }
  svm_free_and_destroy_model(&m);
}

int correct_in_fold(const Problem& p, const Folds& folds, int f, const double* target) {
  int correct = 0;
  for (int j = folds.start[f]; j < folds.start[f + 1]; ++j) correct += target[folds.perm[j]] == p.y[folds.perm[j]];
  return correct;
}

}  // namespace

GridSearchResult grid_search(const SparseRows& rows, const std::vector<double>& labels, const SvmParams& svm,
                             const GridSearch& search, const std::string& what, const LogFn& log) {
  const auto started = std::chrono::steady_clock::now();
  if (search.folds < 2) throw Error("grid search: folds must be at least 2");
  if (rows.size() != labels.size()) throw Error("grid search: as many labels as rows needed");
  if (rows.size() < 2) throw Error("grid search needs at least 2 samples");
  LibsvmOutputScope::install();  // the trainings below print nothing (no scope on their threads)
  GridSearchResult result;
  result.points = grid_jobs(search);
  std::vector<GridPointResult>& jobs = result.points;
  const Problem p = make_problem(rows, labels);
  const size_t n = p.rows.size();
  // As svm_cross_validation does: more folds than samples means leave-one-out.
  const int folds = std::min<int>(search.folds, static_cast<int>(n));
  result.folds = folds;
  const Folds fold = svm_train_folds(p.y, folds);
  unsigned threads = search.threads > 0 ? static_cast<unsigned>(search.threads) : std::thread::hardware_concurrency();
  threads = std::max(1u, threads);
  const double kernel_mb = precomputed_kernel_bytes(n) / (1024.0 * 1024.0);
  result.precomputed_kernel = search.kernel_memory_mb > 0 && kernel_mb <= search.kernel_memory_mb;
  if (log)
    log("grid search, " + what + ": " + std::to_string(jobs.size()) + " (log2 C, log2 gamma) pairs, " +
        std::to_string(folds) + "-fold cross-validation, " + std::to_string(threads) + " threads, " +
        (result.precomputed_kernel ? "kernel precomputed per gamma (" + format_g(kernel_mb) + " MB)"
                                   : "plain RBF kernel (precomputing would need " + format_g(kernel_mb) + " MB)") +
        "\n");

  DistanceTables tables;
  if (result.precomputed_kernel) tables = distance_tables(p, threads);
  std::vector<svm_node> kernel_nodes;
  std::vector<svm_node*> kernel_rows;

  // One gamma at a time (its kernel shared by all its C values and folds), the gammas in the order
  // the jobs first need them; within one, the largest C first (the slowest trainings). Results are
  // logged and compared in grid.py's job order as soon as the jobs before them are done.
  std::vector<int> correct(jobs.size(), 0), folds_done(jobs.size(), 0);
  std::vector<double> gammas;
  for (const auto& j : jobs)
    if (std::find(gammas.begin(), gammas.end(), j.log2g) == gammas.end()) gammas.push_back(j.log2g);
  size_t logged = 0;
  for (const double log2g : gammas) {
    const double gamma = std::exp2(log2g);
    std::vector<std::pair<size_t, int>> tasks;  // (job, fold)
    for (size_t j = 0; j < jobs.size(); ++j)
      if (jobs[j].log2g == log2g)
        for (int f = 0; f < folds; ++f) tasks.emplace_back(j, f);
    std::stable_sort(tasks.begin(), tasks.end(),
                     [&](const auto& a, const auto& b) { return jobs[a.first].log2c > jobs[b.first].log2c; });
    if (result.precomputed_kernel) fill_precomputed(tables, gamma, threads, kernel_nodes, kernel_rows);
    std::mutex mutex;
    parallel_for(threads, tasks.size(), [&](size_t t) {
      const auto [j, f] = tasks[t];
      const svm_parameter par =
          cv_parameter(svm, result.precomputed_kernel ? PRECOMPUTED : RBF, std::exp2(jobs[j].log2c), gamma);
      std::vector<double> target(n);
      fold_predict(p, fold, f, par, gamma, result.precomputed_kernel ? &kernel_rows : nullptr,
                   result.precomputed_kernel ? &tables : nullptr, target.data());
      const int c = correct_in_fold(p, fold, f, target.data());
      std::lock_guard<std::mutex> lock(mutex);
      correct[j] += c;
      ++folds_done[j];
    });
    // grid.py's rule for the best: higher accuracy, or equal accuracy at the same gamma with a smaller C.
    for (; logged < jobs.size() && folds_done[logged] == folds; ++logged) {
      GridPointResult& g = jobs[logged];
      g.accuracy = 100.0 * correct[logged] / static_cast<double>(n);  // svm-train's expression
      if (g.accuracy > result.accuracy || (g.accuracy == result.accuracy && g.log2g == result.log2g && g.log2c < result.log2c)) {
        result.log2c = g.log2c;
        result.log2g = g.log2g;
        result.accuracy = g.accuracy;
      }
      if (log)
        log("grid search, " + what + " [" + std::to_string(logged + 1) + "/" + std::to_string(jobs.size()) +
            "] log2c=" + format_g(g.log2c) + " log2g=" + format_g(g.log2g) + " rate=" + format_g(g.accuracy) +
            " (best log2c=" + format_g(result.log2c) + " log2g=" + format_g(result.log2g) +
            " rate=" + format_g(result.accuracy) + ")\n");
    }
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return result;
}

}  // namespace sasl

namespace sasl {

std::vector<double> cross_validation_predictions(const SparseRows& rows, const std::vector<double>& labels,
                                                 const SvmParams& svm, double C, double gamma, int folds,
                                                 bool precomputed_kernel) {
  if (folds < 2) throw Error("cross-validation: folds must be at least 2");
  if (rows.size() != labels.size() || rows.size() < 2) throw Error("cross-validation: needs 2 or more labelled rows");
  LibsvmOutputScope::install();
  const Problem p = make_problem(rows, labels);
  const size_t n = p.rows.size();
  folds = std::min<int>(folds, static_cast<int>(n));
  const Folds fold = svm_train_folds(p.y, folds);
  DistanceTables tables;
  std::vector<svm_node> kernel_nodes;
  std::vector<svm_node*> kernel_rows;
  if (precomputed_kernel) {
    tables = distance_tables(p, 1);
    fill_precomputed(tables, gamma, 1, kernel_nodes, kernel_rows);
  }
  const svm_parameter par = cv_parameter(svm, precomputed_kernel ? PRECOMPUTED : RBF, C, gamma);
  std::vector<double> target(n);
  for (int f = 0; f < folds; ++f)
    fold_predict(p, fold, f, par, gamma, precomputed_kernel ? &kernel_rows : nullptr,
                 precomputed_kernel ? &tables : nullptr, target.data());
  return target;
}

}  // namespace sasl
