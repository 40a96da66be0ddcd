// Batched libsvm prediction on the CPU (batched_svm.hpp).
#include "batched_svm.hpp"

#include <svm.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <unordered_map>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

#include "sasl/error.hpp"

namespace sasl {

namespace {

constexpr double kUnit = 0x1p-53;  // unit roundoff of double

// With probabilities, a row is trusted when its two most probable classes differ by more than
// this, and the coupling iteration's stopping test was never closer than this (relative) to going
// the other way. The fast decision values are within about 1e-12 of libsvm's, so this leaves six
// orders of magnitude.
constexpr double kProbabilityMargin = 1e-6;

}  // namespace

// ---------------------------------------------------------------------------------------------
// Support vectors by feature, shared by the models that use them

// Rows are worked on kLanes at a time, lane l of every block being row l: each support vector's
// dot products with the rows sit side by side, so one pass over a feature's column updates them all
// with vector operations. Each lane's arithmetic is the one-row computation's, term for term (a
// multiply, then an add, never fused: this file is built with -ffp-contract=off), so the results do
// not depend on how many rows come at once. A lane whose row is zero at a feature adds 0.
constexpr int kLanes = 8;

struct SupportVectorColumns {
  int dim = 0;
  int count = 0;                   // distinct support vectors
  std::vector<int> col_start, col_sv;
  std::vector<double> col_value;
  std::vector<double> square;      // |sv|^2, summed in feature order
  std::vector<int> nonzeros;

  // The distinct support vectors of these models (the two wrists' SVMs are trained on the same
  // frames and share most of theirs); index[m][s]: model m's vector s in this set.
  SupportVectorColumns(const std::vector<const svm_model*>& models, int dim_, std::vector<std::vector<int>>& index)
      : dim(dim_) {
    std::unordered_map<std::string, int> seen;
    std::vector<const svm_node*> rows;
    std::string key;
    index.assign(models.size(), {});
    for (size_t m = 0; m < models.size(); ++m) {
      const svm_model* model = models[m];
      if (!model || model->l < 0 || (model->l > 0 && !model->SV)) throw Error("batched SVM: incomplete model");
      for (int s = 0; s < model->l; ++s) {
        key.clear();
        for (const svm_node* p = model->SV[s]; p->index != -1; ++p) {
          if (p->index < 1 || p->index > dim)
            throw Error("batched SVM: a support vector has feature index " + std::to_string(p->index) +
                        ", outside 1.." + std::to_string(dim));
          key.append(reinterpret_cast<const char*>(p), sizeof(svm_node));
        }
        const auto [it, added] = seen.emplace(key, static_cast<int>(rows.size()));
        if (added) rows.push_back(model->SV[s]);
        index[m].push_back(it->second);
      }
    }
    count = static_cast<int>(rows.size());
    std::vector<int> per_feature(static_cast<size_t>(dim) + 1, 0);
    square.assign(static_cast<size_t>(count), 0.);
    nonzeros.assign(static_cast<size_t>(count), 0);
    for (int u = 0; u < count; ++u)
      for (const svm_node* p = rows[u]; p->index != -1; ++p) {  // indices checked above
        ++per_feature[static_cast<size_t>(p->index)];
        square[u] += p->value * p->value;
        ++nonzeros[u];
      }
    col_start.assign(static_cast<size_t>(dim) + 1, 0);
    for (int f = 0; f < dim; ++f) col_start[f + 1] = col_start[f] + per_feature[static_cast<size_t>(f) + 1];
    col_sv.resize(static_cast<size_t>(col_start[dim]));
    col_value.resize(col_sv.size());
    std::vector<int> fill(col_start.begin(), col_start.end() - 1);
    for (int u = 0; u < count; ++u)
      for (const svm_node* p = rows[u]; p->index != -1; ++p) {
        const int e = fill[static_cast<size_t>(p->index - 1)]++;
        col_sv[e] = u;
        col_value[e] = p->value;
      }
  }
};

// A block of up to kLanes rows: their non-zero counts, |x|^2 and dot products with every support
// vector of the set (dot[u * lanes + lane]). A single row (latency mode) is a block of one lane.
struct RowBlock {
  int n = 0;
  int lanes = kLanes;
  double xx[kLanes] = {};
  int nonzeros[kLanes] = {};
  std::vector<double> dot;
  std::vector<double> column;  // one feature's values across the lanes
};

namespace {

// dot += x * value for each lane (a multiply, then an add).
template <int Lanes>
inline void add_scaled(double* dot, const double* x, double value) {
  for (int l = 0; l < Lanes; ++l) dot[l] += x[l] * value;
}

#if defined(__x86_64__) && defined(__GNUC__)
// add_scaled<kLanes> with AVX: the same multiply and add per lane, four lanes an instruction.
__attribute__((target("avx2"))) void column_pass_avx2(const int* sv, const double* value, int count, const double* x,
                                                     double* dot) {
  static_assert(kLanes == 8, "two AVX vectors per block row");
  const __m256d x0 = _mm256_loadu_pd(x), x1 = _mm256_loadu_pd(x + 4);
  for (int e = 0; e < count; ++e) {
    double* d = dot + static_cast<size_t>(sv[e]) * kLanes;
    const __m256d v = _mm256_set1_pd(value[e]);
    _mm256_storeu_pd(d, _mm256_add_pd(_mm256_loadu_pd(d), _mm256_mul_pd(x0, v)));
    _mm256_storeu_pd(d + 4, _mm256_add_pd(_mm256_loadu_pd(d + 4), _mm256_mul_pd(x1, v)));
  }
}
bool have_avx2() {
  static const bool yes = __builtin_cpu_supports("avx2");
  return yes;
}
#endif

// dot[sv[e] * lanes + l] += x[l] * value[e] for the block's lanes.
void column_pass(const int* sv, const double* value, int count, const double* x, double* dot, int lanes) {
  if (lanes == 1) {
    const double x0 = x[0];
    for (int e = 0; e < count; ++e) dot[sv[e]] += x0 * value[e];
    return;
  }
#if defined(__x86_64__) && defined(__GNUC__)
  if (have_avx2()) return column_pass_avx2(sv, value, count, x, dot);
#endif
  for (int e = 0; e < count; ++e) add_scaled<kLanes>(dot + static_cast<size_t>(sv[e]) * kLanes, x, value[e]);
}

void compute_block(const SupportVectorColumns& c, const float* rows, int n, RowBlock& b) {
  b.n = n;
  b.lanes = n == 1 ? 1 : kLanes;
  b.dot.assign(static_cast<size_t>(c.count) * b.lanes, 0.);
  b.column.assign(kLanes, 0.);
  for (int l = 0; l < kLanes; ++l) {
    b.xx[l] = 0;
    b.nonzeros[l] = 0;
  }
  for (int f = 0; f < c.dim; ++f) {
    bool any = false;
    for (int l = 0; l < n; ++l) {
      const double v = rows[static_cast<size_t>(l) * c.dim + f];
      b.column[l] = v;
      if (v != 0) {
        any = true;
        b.xx[l] += v * v;
        ++b.nonzeros[l];
      }
    }
    if (!any) continue;
    const int e0 = c.col_start[f];
    column_pass(c.col_sv.data() + e0, c.col_value.data() + e0, c.col_start[f + 1] - e0, b.column.data(), b.dot.data(),
                b.lanes);
  }
}

}  // namespace

struct BatchedSvm::Impl {
  Impl(const svm_model* m, int dim, double s) : model(m), ovo(m, dim, "batched SVM"), safety(s) {}

  const svm_model* model;
  const OneVsOne ovo;
  const double safety;
  int k1 = 0;                      // nr_class - 1: coefficients per support vector
  std::shared_ptr<const SupportVectorColumns> columns;
  std::vector<int> sv_index;       // this model's support vector s is columns' sv_index[s]
  double max_sv_square = 0;
  int max_sv_nonzeros = 0;
  // The non-zero sv_coef of each support vector s, as (row r, value) in [coef_start[s],
  // coef_start[s+1]): a vector is usually a support vector of only some of its class's pairs (a
  // third of them in the default model), and skipping zero terms changes no sum.
  std::vector<int> coef_start, coef_row;
  std::vector<double> coef_value;
  std::vector<double> pair_abs;    // per pair: sum of |coefficient| over its two classes' vectors

  void set_columns(std::shared_ptr<const SupportVectorColumns> c, std::vector<int> index) {
    columns = std::move(c);
    sv_index = std::move(index);
    for (int s = 0; s < ovo.l; ++s) {
      max_sv_square = std::max(max_sv_square, columns->square[static_cast<size_t>(sv_index[s])]);
      max_sv_nonzeros = std::max(max_sv_nonzeros, columns->nonzeros[static_cast<size_t>(sv_index[s])]);
    }
  }

  // Scratch for one block of rows.
  struct Rows {
    RowBlock block;
    std::vector<double> k, partial;
    std::vector<double> dec, bound;   // [row][pair]
    std::vector<svm_node> nodes;
  };

  // The fast path for a block of n <= kLanes rows whose dot products are in b: decision values
  // (w.dec, row after row) and their bounds (w.bound).
  void fast_rows(const RowBlock& b, Rows& w) const {
    const int l = ovo.l, n = b.n;
    const size_t lanes = static_cast<size_t>(b.lanes);
    // Kernel values, k[s * lanes + lane].
    w.k.assign(static_cast<size_t>(l) * lanes, 0.);
    const double neg_gamma = -ovo.gamma;
    for (int s = 0; s < l; ++s) {
      const size_t u = static_cast<size_t>(sv_index[s]);
      const double* dot = b.dot.data() + u * lanes;
      double* k = w.k.data() + static_cast<size_t>(s) * lanes;
      for (int lane = 0; lane < n; ++lane) {
        const double d = (b.xx[lane] + columns->square[u]) - 2 * dot[lane];
        k[lane] = std::exp(neg_gamma * (d > 0 ? d : 0));  // rounding can take d a hair below 0
      }
    }
    // Per class c and coefficient row r: partial[(c * k1 + r) * lanes + lane] = sum over c's
    // vectors of coef[r][s] k[s].
    w.partial.assign(static_cast<size_t>(ovo.nr_class) * k1 * lanes, 0.);
    for (int c = 0; c < ovo.nr_class; ++c) {
      double* out = w.partial.data() + static_cast<size_t>(c) * k1 * lanes;
      for (int s = ovo.start[c]; s < ovo.start[c] + ovo.nsv[c]; ++s) {
        const double* kv = w.k.data() + static_cast<size_t>(s) * lanes;
        column_pass(coef_row.data() + coef_start[s], coef_value.data() + coef_start[s], coef_start[s + 1] - coef_start[s],
                    kv, out, b.lanes);
      }
    }
    // Pair (i, j) sums class i's vectors with sv_coef[j-1] and class j's with sv_coef[i].
    const size_t np = static_cast<size_t>(ovo.npairs);
    w.dec.resize(np * n);
    w.bound.resize(np * n);
    // Error bounds (first order in the unit roundoff u, then doubled for the rest):
    // - squared distance: ours (|x|^2, |sv|^2, the dot product, the sum) and libsvm's (the sum of
    //   m <= nnz(x) + nnz(sv) rounded squares) are each within (2m + 5) u (|x|^2 + |sv|^2) of the
    //   exact value, since (a - b)^2 <= 2a^2 + 2b^2;
    // - kernel value: exp is 1-Lipschitz for arguments <= 0 and glibc's exp is within one ulp, so
    //   |k - k_libsvm| <= gamma * that + 6u (k <= 1);
    // - decision value: sum |coef| * that, plus both sums' rounding, (n + 3) u (sum |coef| + |rho|)
    //   each for n = the pair's support vectors.
    for (int lane = 0; lane < n; ++lane) {
      const double m = static_cast<double>(b.nonzeros[lane] + max_sv_nonzeros);
      const double distance_error = 2 * (4 * m + 10) * kUnit * (b.xx[lane] + max_sv_square);
      const double kernel_error = ovo.gamma * distance_error + 6 * kUnit;
      double* dec = w.dec.data() + lane * np;
      double* bound = w.bound.data() + lane * np;
      for (int p = 0; p < ovo.npairs; ++p) {
        const int i = ovo.pair_i[p], j = ovo.pair_j[p];
        const double sum = w.partial[(static_cast<size_t>(i) * k1 + (j - 1)) * lanes + lane] +
                           w.partial[(static_cast<size_t>(j) * k1 + i) * lanes + lane];
        dec[p] = sum - ovo.rho[p];
        const double pair_n = ovo.nsv[i] + ovo.nsv[j];
        bound[p] = 2 * (pair_abs[p] * kernel_error + 2 * (pair_n + 3) * kUnit * (pair_abs[p] + std::fabs(ovo.rho[p])));
      }
    }
  }

  // The row as libsvm's sparse vector, for the rows handed to libsvm.
  const svm_node* nodes(const float* x, Rows& w) const {
    w.nodes.clear();
    for (int f = 0; f < ovo.dim; ++f)
      if (x[f] != 0) w.nodes.push_back({f + 1, x[f]});
    w.nodes.push_back({-1, 0});
    return w.nodes.data();
  }

  int argmax(const double* p) const {
    int best = 0;
    for (int c = 1; c < ovo.nr_class; ++c)
      if (p[c] > p[best]) best = c;
    return best;
  }

  // Cells (and probabilities) of the block's rows (features of its first row at x) into out, from
  // row `first` on.
  void predict_block(const float* x, const RowBlock& b, bool probabilities, Rows& w, Result& out, int first) const;
};

void BatchedSvm::Impl::predict_block(const float* x0, const RowBlock& b, bool probabilities, Rows& w, Result& out,
                                     int first) const {
  const OneVsOne& o = ovo;
  fast_rows(b, w);
  const size_t np = static_cast<size_t>(o.npairs);
  for (int lane = 0; lane < b.n; ++lane) {
    const int r = first + lane;
    const float* x = x0 + static_cast<size_t>(lane) * o.dim;
    double* dec = w.dec.data() + lane * np;
    const double* bound = w.bound.data() + lane * np;
    if (!probabilities) {
      bool sure = true;
      for (int p = 0; p < o.npairs && sure; ++p) sure = std::fabs(dec[p]) > safety * bound[p];
      if (!sure) {  // a vote too close to call: libsvm's own decision values
        svm_predict_values(model, nodes(x, w), dec);
        ++out.libsvm_rows;
      }
      out.winner[r] = o.vote(dec);
      continue;
    }
    double* p = out.probabilities.data() + static_cast<size_t>(r) * o.nr_class;
    double stop_margin = 0;
    const int best = o.probability_estimates(dec, p, &stop_margin);
    double second = -1;
    for (int c = 0; c < o.nr_class; ++c)
      if (c != best) second = std::max(second, p[c]);
    if (p[best] - second > safety * kProbabilityMargin && stop_margin > safety * kProbabilityMargin) {
      out.winner[r] = best;
    } else {
      svm_predict_probability(model, nodes(x, w), p);
      out.winner[r] = argmax(p);
      ++out.libsvm_rows;
    }
  }
}

BatchedSvm::BatchedSvm(const svm_model* model, int dim, double safety)
    : BatchedSvm(model, dim, safety, nullptr, {}) {}

BatchedSvm::BatchedSvm(const svm_model* model, int dim, double safety,
                       std::shared_ptr<const SupportVectorColumns> columns, std::vector<int> index)
    : impl_(std::make_unique<Impl>(model, dim, safety)) {
  Impl& m = *impl_;
  const OneVsOne& o = m.ovo;
  m.k1 = std::max(o.nr_class - 1, 0);
  if (columns) {
    if (static_cast<int>(index.size()) != o.l) throw Error("batched SVM: support vector index of the wrong length");
    m.set_columns(std::move(columns), std::move(index));
  } else {
    std::vector<std::vector<int>> own;
    auto c = std::make_shared<const SupportVectorColumns>(std::vector<const svm_model*>{model}, dim, own);
    m.set_columns(std::move(c), std::move(own[0]));
  }
  m.coef_start.push_back(0);
  for (int s = 0; s < o.l; ++s) {
    for (int r = 0; r < m.k1; ++r)
      if (const double v = o.coef[static_cast<size_t>(r) * o.l + s]; v != 0) {
        m.coef_row.push_back(r);
        m.coef_value.push_back(v);
      }
    m.coef_start.push_back(static_cast<int>(m.coef_row.size()));
  }
  m.pair_abs.assign(static_cast<size_t>(o.npairs), 0.);
  for (int p = 0; p < o.npairs; ++p) {
    const int i = o.pair_i[p], j = o.pair_j[p];
    for (int s = o.start[i]; s < o.start[i] + o.nsv[i]; ++s) m.pair_abs[p] += std::fabs(o.coef[static_cast<size_t>(j - 1) * o.l + s]);
    for (int s = o.start[j]; s < o.start[j] + o.nsv[j]; ++s) m.pair_abs[p] += std::fabs(o.coef[static_cast<size_t>(i) * o.l + s]);
  }
}

BatchedSvm::~BatchedSvm() = default;
BatchedSvm::BatchedSvm(BatchedSvm&&) noexcept = default;
BatchedSvm& BatchedSvm::operator=(BatchedSvm&&) noexcept = default;

const OneVsOne& BatchedSvm::ovo() const { return impl_->ovo; }

void BatchedSvm::decision_values(const float* features, int n, std::vector<double>& dec, std::vector<double>& bound) const {
  const Impl& m = *impl_;
  if (n < 0 || (n > 0 && !features)) throw Error("SVM prediction: no features");
  const size_t np = static_cast<size_t>(m.ovo.npairs);
  dec.assign(static_cast<size_t>(n) * np, 0.);
  bound.assign(dec.size(), 0.);
  Impl::Rows w;
  for (int r = 0; r < n; r += kLanes) {
    const float* x = features + static_cast<size_t>(r) * m.ovo.dim;
    compute_block(*m.columns, x, std::min(kLanes, n - r), w.block);
    m.fast_rows(w.block, w);
    std::copy(w.dec.begin(), w.dec.end(), dec.begin() + static_cast<long>(r * np));
    std::copy(w.bound.begin(), w.bound.end(), bound.begin() + static_cast<long>(r * np));
  }
}

BatchedSvm::Result BatchedSvm::predict(const float* features, int n, bool with_probabilities) const {
  return predict(features, n, with_probabilities, nullptr);
}

BatchedSvm::Result BatchedSvm::predict(const float* features, int n, bool with_probabilities,
                                       const std::vector<const RowBlock*>* blocks) const {
  const Impl& m = *impl_;
  const OneVsOne& o = m.ovo;
  if (n < 0 || (n > 0 && !features)) throw Error("SVM prediction: no features");
  const bool probabilities = with_probabilities && o.probability;
  Result out;
  out.winner.assign(static_cast<size_t>(n), 0);
  if (probabilities) out.probabilities.assign(static_cast<size_t>(n) * o.nr_class, 0.);
  if (o.nr_class == 1) {  // one class: it always wins, with probability 1 (libsvm's coupling gives 1/k)
    if (probabilities) std::fill(out.probabilities.begin(), out.probabilities.end(), 1.0);
    return out;
  }
  Impl::Rows w;
  for (int r = 0, b = 0; r < n; r += kLanes, ++b) {
    const float* x = features + static_cast<size_t>(r) * o.dim;
    const RowBlock* block = blocks ? (*blocks)[static_cast<size_t>(b)] : nullptr;
    if (!block) {
      compute_block(*m.columns, x, std::min(kLanes, n - r), w.block);
      block = &w.block;
    }
    m.predict_block(x, *block, probabilities, w, out, r);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// The wrist classifier: cells and probabilities on the grid as WristModel::predict gives them.

namespace {

const svm_model* checked_svm(const svm_model* m) {
  if (!m) throw Error("predict: the model has no trained SVMs");
  return m;
}

// The two wrists' support vectors stored once: most of them are the same training frames.
struct SharedColumns {
  std::shared_ptr<const SupportVectorColumns> columns;
  std::vector<std::vector<int>> index;  // [0]: the right wrist's, [1]: the left wrist's
  SharedColumns(const svm_model* right, const svm_model* left, int dim) {
    columns = std::make_shared<const SupportVectorColumns>(std::vector<const svm_model*>{right, left}, dim, index);
  }
};

class BatchedClassifier final : public Classifier {
 public:
  BatchedClassifier(const WristModel& model, double safety)
      : BatchedClassifier(model, safety,
                          SharedColumns(checked_svm(model.right()), checked_svm(model.left()), model.feature_size())) {}

  std::string name() const override { return "batched SVM (CPU)"; }

  std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) override {
    if (n < 0 || (n > 0 && !features)) throw Error("predict: no features");
    std::vector<WristPrediction> out(static_cast<size_t>(n));
    // Each block's dot products once, for both wrists.
    std::vector<RowBlock> blocks(static_cast<size_t>((n + kLanes - 1) / kLanes));
    std::vector<const RowBlock*> block_list;
    for (size_t b = 0; b < blocks.size(); ++b) {
      const int first = static_cast<int>(b) * kLanes;
      compute_block(*columns_, features + static_cast<size_t>(first) * dim_, std::min(kLanes, n - first), blocks[b]);
      block_list.push_back(&blocks[b]);
    }
    wrist(right_, features, n, with_probabilities, block_list, out, true);
    wrist(left_, features, n, with_probabilities, block_list, out, false);
    return out;
  }

 private:
  BatchedClassifier(const WristModel& model, double safety, SharedColumns shared)
      : cell_count_(model.grid.cell_count()),
        dim_(model.feature_size()),
        columns_(shared.columns),
        right_(model.right(), model.feature_size(), safety, shared.columns, std::move(shared.index[0])),
        left_(model.left(), model.feature_size(), safety, shared.columns, std::move(shared.index[1])) {}

  void wrist(const BatchedSvm& svm, const float* features, int n, bool with_probabilities,
             const std::vector<const RowBlock*>& blocks, std::vector<WristPrediction>& out, bool right) const {
    const BatchedSvm::Result res = svm.predict(features, n, with_probabilities, &blocks);
    const OneVsOne& o = svm.ovo();
    for (int r = 0; r < n; ++r) {
      WristPrediction& w = out[static_cast<size_t>(r)];
      const double* p = res.probabilities.empty() ? nullptr : &res.probabilities[static_cast<size_t>(r) * o.nr_class];
      set_wrist_result(o.labels[static_cast<size_t>(res.winner[r])], p, o.labels.data(), o.nr_class, cell_count_,
                       right ? w.right_cell : w.left_cell, right ? w.right_conf : w.left_conf,
                       right ? w.right_prob : w.left_prob);
    }
  }

  int cell_count_;
  int dim_;
  std::shared_ptr<const SupportVectorColumns> columns_;
  BatchedSvm right_, left_;
};

}  // namespace

std::unique_ptr<Classifier> make_batched_classifier(const WristModel& model, double safety) {
  return std::make_unique<BatchedClassifier>(model, safety);
}

}  // namespace sasl
