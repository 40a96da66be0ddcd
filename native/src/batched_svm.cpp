// Batched libsvm prediction on the CPU (batched_svm.hpp).
#include "batched_svm.hpp"

#include <svm.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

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

struct BatchedSvm::Impl {
  Impl(const svm_model* m, int dim, double s) : model(m), ovo(m, dim, "batched SVM"), safety(s) {}

  const svm_model* model;
  const OneVsOne ovo;
  const double safety;
  int k1 = 0;                      // nr_class - 1: coefficients per support vector
  // Support vectors by feature: column f holds (support vector, value) for every non-zero value.
  std::vector<int> col_start, col_sv;
  std::vector<double> col_value;
  std::vector<double> sv_square;   // |sv|^2, summed in feature order
  double max_sv_square = 0;
  int max_sv_nonzeros = 0;
  // The non-zero sv_coef of each support vector s, as (row r, value) in [coef_start[s],
  // coef_start[s+1]): a vector is usually a support vector of only some of its class's pairs (a
  // third of them in the default model), and skipping zero terms changes no sum.
  std::vector<int> coef_start, coef_row;
  std::vector<double> coef_value;
  std::vector<double> pair_abs;    // per pair: sum of |coefficient| over its two classes' vectors

  // Scratch for one row.
  struct Row {
    std::vector<int> index;
    std::vector<double> value;
    std::vector<double> k, partial, dec, bound;
    std::vector<svm_node> nodes;
  };

  // The fast path for one row: its kernel values (w.k), decision values (w.dec) and their bounds
  // (w.bound).
  void fast_row(const float* x, Row& w) const {
    const int l = ovo.l, dim = ovo.dim;
    w.index.clear();
    w.value.clear();
    double xx = 0;
    for (int f = 0; f < dim; ++f)
      if (x[f] != 0) {
        const double v = x[f];
        w.index.push_back(f);
        w.value.push_back(v);
        xx += v * v;
      }
    // Dot products with every support vector, over the features both have.
    w.k.assign(static_cast<size_t>(l), 0.);
    double* dot = w.k.data();
    for (size_t n = 0; n < w.index.size(); ++n) {
      const double v = w.value[n];
      const int f = w.index[n];
      for (int e = col_start[f]; e < col_start[f + 1]; ++e) dot[col_sv[e]] += v * col_value[e];
    }
    const double neg_gamma = -ovo.gamma;
    for (int s = 0; s < l; ++s) {
      const double d = (xx + sv_square[s]) - 2 * dot[s];
      w.k[s] = std::exp(neg_gamma * (d > 0 ? d : 0));  // rounding can take d a hair below 0
    }
    // Per class c and coefficient row r: partial[c][r] = sum over c's vectors of coef[r][s] k[s].
    w.partial.assign(static_cast<size_t>(ovo.nr_class) * k1, 0.);
    for (int c = 0; c < ovo.nr_class; ++c) {
      double* out = w.partial.data() + static_cast<size_t>(c) * k1;
      for (int s = ovo.start[c]; s < ovo.start[c] + ovo.nsv[c]; ++s) {
        const double kv = w.k[s];
        for (int e = coef_start[s]; e < coef_start[s + 1]; ++e) out[coef_row[e]] += coef_value[e] * kv;
      }
    }
    // Pair (i, j) sums class i's vectors with sv_coef[j-1] and class j's with sv_coef[i].
    w.dec.resize(static_cast<size_t>(ovo.npairs));
    w.bound.resize(static_cast<size_t>(ovo.npairs));
    // Error bounds (first order in the unit roundoff u, then doubled for the rest):
    // - squared distance: ours (|x|^2, |sv|^2, the dot product, the sum) and libsvm's (the sum of
    //   m <= nnz(x) + nnz(sv) rounded squares) are each within (2m + 5) u (|x|^2 + |sv|^2) of the
    //   exact value, since (a - b)^2 <= 2a^2 + 2b^2;
    // - kernel value: exp is 1-Lipschitz for arguments <= 0 and glibc's exp is within one ulp, so
    //   |k - k_libsvm| <= gamma * that + 6u (k <= 1);
    // - decision value: sum |coef| * that, plus both sums' rounding, (n + 3) u (sum |coef| + |rho|)
    //   each for n = the pair's support vectors.
    const double m = static_cast<double>(w.index.size() + static_cast<size_t>(max_sv_nonzeros));
    const double distance_error = 2 * (4 * m + 10) * kUnit * (xx + max_sv_square);
    const double kernel_error = ovo.gamma * distance_error + 6 * kUnit;
    for (int p = 0; p < ovo.npairs; ++p) {
      const int i = ovo.pair_i[p], j = ovo.pair_j[p];
      const double sum = w.partial[static_cast<size_t>(i) * k1 + (j - 1)] + w.partial[static_cast<size_t>(j) * k1 + i];
      w.dec[p] = sum - ovo.rho[p];
      const double n = ovo.nsv[i] + ovo.nsv[j];
      w.bound[p] = 2 * (pair_abs[p] * kernel_error + 2 * (n + 3) * kUnit * (pair_abs[p] + std::fabs(ovo.rho[p])));
    }
  }

  // The row as libsvm's sparse vector, for the rows handed to libsvm.
  const svm_node* nodes(const float* x, Row& w) const {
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
};

BatchedSvm::BatchedSvm(const svm_model* model, int dim, double safety)
    : impl_(std::make_unique<Impl>(model, dim, safety)) {
  Impl& m = *impl_;
  const OneVsOne& o = m.ovo;
  m.k1 = std::max(o.nr_class - 1, 0);
  std::vector<int> count(static_cast<size_t>(dim) + 1, 0);
  m.sv_square.assign(static_cast<size_t>(o.l), 0.);
  for (int s = 0; s < o.l; ++s) {
    int nonzeros = 0;
    for (const svm_node* p = model->SV[s]; p->index != -1; ++p) {  // indices checked by OneVsOne
      ++count[static_cast<size_t>(p->index)];
      m.sv_square[s] += p->value * p->value;
      ++nonzeros;
    }
    m.max_sv_square = std::max(m.max_sv_square, m.sv_square[s]);
    m.max_sv_nonzeros = std::max(m.max_sv_nonzeros, nonzeros);
  }
  m.col_start.assign(static_cast<size_t>(dim) + 1, 0);
  for (int f = 0; f < dim; ++f) m.col_start[f + 1] = m.col_start[f] + count[static_cast<size_t>(f) + 1];
  m.col_sv.resize(static_cast<size_t>(m.col_start[dim]));
  m.col_value.resize(m.col_sv.size());
  std::vector<int> fill(m.col_start.begin(), m.col_start.end() - 1);
  for (int s = 0; s < o.l; ++s)
    for (const svm_node* p = model->SV[s]; p->index != -1; ++p) {
      const int e = fill[static_cast<size_t>(p->index - 1)]++;
      m.col_sv[e] = s;
      m.col_value[e] = p->value;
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
  Impl::Row w;
  for (int r = 0; r < n; ++r) {
    m.fast_row(features + static_cast<size_t>(r) * m.ovo.dim, w);
    std::copy(w.dec.begin(), w.dec.end(), dec.begin() + static_cast<long>(r * np));
    std::copy(w.bound.begin(), w.bound.end(), bound.begin() + static_cast<long>(r * np));
  }
}

BatchedSvm::Result BatchedSvm::predict(const float* features, int n, bool with_probabilities) const {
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
  Impl::Row w;
  for (int r = 0; r < n; ++r) {
    const float* x = features + static_cast<size_t>(r) * o.dim;
    m.fast_row(x, w);
    if (!probabilities) {
      bool sure = true;
      for (int p = 0; p < o.npairs && sure; ++p) sure = std::fabs(w.dec[p]) > m.safety * w.bound[p];
      if (!sure) {  // a vote too close to call: libsvm's own decision values
        svm_predict_values(m.model, m.nodes(x, w), w.dec.data());
        ++out.libsvm_rows;
      }
      out.winner[r] = o.vote(w.dec.data());
      continue;
    }
    double* p = out.probabilities.data() + static_cast<size_t>(r) * o.nr_class;
    double stop_margin = 0;
    const int best = o.probability_estimates(w.dec.data(), p, &stop_margin);
    double second = -1;
    for (int c = 0; c < o.nr_class; ++c)
      if (c != best) second = std::max(second, p[c]);
    if (p[best] - second > m.safety * kProbabilityMargin && stop_margin > m.safety * kProbabilityMargin) {
      out.winner[r] = best;
    } else {
      svm_predict_probability(m.model, m.nodes(x, w), p);
      out.winner[r] = m.argmax(p);
      ++out.libsvm_rows;
    }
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

class BatchedClassifier final : public Classifier {
 public:
  BatchedClassifier(const WristModel& model, double safety)
      : cell_count_(model.grid.cell_count()),
        right_(checked_svm(model.right()), model.feature_size(), safety),
        left_(checked_svm(model.left()), model.feature_size(), safety) {}

  std::string name() const override { return "batched SVM (CPU)"; }

  std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) override {
    if (n < 0 || (n > 0 && !features)) throw Error("predict: no features");
    std::vector<WristPrediction> out(static_cast<size_t>(n));
    wrist(right_, features, n, with_probabilities, out, true);
    wrist(left_, features, n, with_probabilities, out, false);
    return out;
  }

 private:
  void wrist(const BatchedSvm& svm, const float* features, int n, bool with_probabilities,
             std::vector<WristPrediction>& out, bool right) const {
    const BatchedSvm::Result res = svm.predict(features, n, with_probabilities);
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
  BatchedSvm right_, left_;
};

}  // namespace

std::unique_ptr<Classifier> make_batched_classifier(const WristModel& model, double safety) {
  return std::make_unique<BatchedClassifier>(model, safety);
}

}  // namespace sasl
