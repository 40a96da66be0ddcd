// libsvm's one-vs-one post-processing (svm_ovo.hpp). References: libsvm 3.24 svm.cpp,
// svm_predict_values, svm_predict, svm_predict_probability, sigmoid_predict, multiclass_probability.
// The arithmetic follows libsvm's operation by operation (this file is built without contraction
// into fused multiply-adds), so equal inputs give libsvm's results bit for bit.
#include "sasl/detail/svm_ovo.hpp"

#include <svm.h>

#include <algorithm>
#include <cmath>
#include <limits>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define SASL_OVO_AVX 1
#endif

#include "sasl/error.hpp"

namespace sasl {

namespace {

double sigmoid_predict(double decision_value, double A, double B) {
  const double fApB = decision_value * A + B;
  // 1-p used later; avoid catastrophic cancellation
  if (fApB >= 0) return std::exp(-fApB) / (1.0 + std::exp(-fApB));
  return 1.0 / (1 + std::exp(fApB));
}

// multiclass_probability's two k x k loops. With AVX, four elements an instruction but each one the
// scalar loop's operations in its order (Q is exactly symmetric, so row t of Q read down column t
// is the same numbers): bit for bit the same results.
void q_times_p(int k, const double* Q, const double* p, double* Qp);
void scale_update(int k, const double* q_row, double diff, double* Qp, double* p);

void q_times_p_scalar(int k, const double* Q, const double* p, double* Qp) {
  for (int t = 0; t < k; t++) {
    Qp[t] = 0;
    for (int j = 0; j < k; j++) Qp[t] += Q[static_cast<size_t>(t) * k + j] * p[j];
  }
}

void scale_update_scalar(int k, const double* q_row, double diff, double* Qp, double* p, int from = 0) {
  for (int j = from; j < k; j++) {
    Qp[j] = (Qp[j] + diff * q_row[j]) / (1 + diff);
    p[j] /= (1 + diff);
  }
}

#ifdef SASL_OVO_AVX
__attribute__((target("avx2"))) void q_times_p_avx2(int k, const double* Q, const double* p, double* Qp) {
  int t = 0;
  for (; t + 4 <= k; t += 4) {
    __m256d sum = _mm256_setzero_pd();
    for (int j = 0; j < k; j++)
      sum = _mm256_add_pd(sum, _mm256_mul_pd(_mm256_loadu_pd(Q + static_cast<size_t>(j) * k + t), _mm256_set1_pd(p[j])));
    _mm256_storeu_pd(Qp + t, sum);
  }
  for (; t < k; t++) {
    Qp[t] = 0;
    for (int j = 0; j < k; j++) Qp[t] += Q[static_cast<size_t>(t) * k + j] * p[j];
  }
}

__attribute__((target("avx2"))) void scale_update_avx2(int k, const double* q_row, double diff, double* Qp, double* p) {
  const __m256d d = _mm256_set1_pd(diff), one_plus = _mm256_set1_pd(1 + diff);
  int j = 0;
  for (; j + 4 <= k; j += 4) {
    const __m256d qp = _mm256_add_pd(_mm256_loadu_pd(Qp + j), _mm256_mul_pd(d, _mm256_loadu_pd(q_row + j)));
    _mm256_storeu_pd(Qp + j, _mm256_div_pd(qp, one_plus));
    _mm256_storeu_pd(p + j, _mm256_div_pd(_mm256_loadu_pd(p + j), one_plus));
  }
  scale_update_scalar(k, q_row, diff, Qp, p, j);
}

bool have_avx2() {
  static const bool yes = __builtin_cpu_supports("avx2");
  return yes;
}
#endif

void q_times_p(int k, const double* Q, const double* p, double* Qp) {
#ifdef SASL_OVO_AVX
  if (have_avx2()) return q_times_p_avx2(k, Q, p, Qp);
#endif
  q_times_p_scalar(k, Q, p, Qp);
}

void scale_update(int k, const double* q_row, double diff, double* Qp, double* p) {
#ifdef SASL_OVO_AVX
  if (have_avx2()) return scale_update_avx2(k, q_row, diff, Qp, p);
#endif
  scale_update_scalar(k, q_row, diff, Qp, p);
}

// Method 2 from the multiclass_prob paper by Wu, Lin, and Weng (libsvm's multiclass_probability).
// r is k x k, row-major; only off-diagonal entries are read. stop_margin: see probability_estimates.
void multiclass_probability(int k, const std::vector<double>& r, double* p, double* stop_margin) {
  int t, j;
  int iter = 0, max_iter = std::max(100, k);
  std::vector<double> Q(static_cast<size_t>(k) * k), Qp(static_cast<size_t>(k));
  double pQp, eps = 0.005 / k;
  auto R = [&](int a, int b) { return r[static_cast<size_t>(a) * k + b]; };
  auto q = [&](int a, int b) -> double& { return Q[static_cast<size_t>(a) * k + b]; };
  double margin = std::numeric_limits<double>::infinity();

  for (t = 0; t < k; t++) {
    p[t] = 1.0 / k;  // Valid if k = 1
    q(t, t) = 0;
    for (j = 0; j < t; j++) {
      q(t, t) += R(j, t) * R(j, t);
      q(t, j) = q(j, t);
    }
    for (j = t + 1; j < k; j++) {
      q(t, t) += R(j, t) * R(j, t);
      q(t, j) = -R(j, t) * R(t, j);
    }
  }
  for (iter = 0; iter < max_iter; iter++) {
    // stopping condition, recalculate QP,pQP for numerical accuracy
    pQp = 0;
    q_times_p(k, Q.data(), p, Qp.data());
    for (t = 0; t < k; t++) pQp += p[t] * Qp[t];
    double max_error = 0;
    for (t = 0; t < k; t++) {
      const double error = std::fabs(Qp[t] - pQp);
      if (error > max_error) max_error = error;
    }
    margin = std::min(margin, std::fabs(max_error - eps) / eps);
    if (max_error < eps) break;

    for (t = 0; t < k; t++) {
      const double diff = (-Qp[t] + pQp) / q(t, t);
      p[t] += diff;
      pQp = (pQp + diff * (diff * q(t, t) + 2 * Qp[t])) / (1 + diff) / (1 + diff);
      scale_update(k, Q.data() + static_cast<size_t>(t) * k, diff, Qp.data(), p);
    }
  }
  if (stop_margin) *stop_margin = margin;
}

}  // namespace

OneVsOne::OneVsOne(const svm_model* model, int dim_, const std::string& who) {
  auto fail = [&](const std::string& what) { throw Error(who + ": " + what); };
  if (!model) fail("no model");
  if (model->param.svm_type != C_SVC) fail("only C-SVC models are supported");
  if (model->param.kernel_type != RBF) fail("only RBF kernels are supported");
  if (dim_ < 1) fail("the feature length must be positive");
  nr_class = model->nr_class;
  l = model->l;
  dim = dim_;
  gamma = model->param.gamma;
  if (nr_class < 1 || l < 0 || !model->label || !model->nSV || (l > 0 && (!model->SV || !model->sv_coef)))
    fail("incomplete model");
  npairs = nr_class * (nr_class - 1) / 2;
  if (npairs > 0 && !model->rho) fail("incomplete model (no rho)");
  labels.assign(model->label, model->label + nr_class);
  nsv.assign(model->nSV, model->nSV + nr_class);
  start.assign(static_cast<size_t>(nr_class), 0);
  long long total = 0;
  for (int i = 0; i < nr_class; ++i) {
    if (nsv[i] < 0) fail("negative support vector count");
    start[i] = static_cast<int>(total);
    total += nsv[i];
  }
  if (total != l) fail("support vector counts do not add up to the total");
  for (int i = 0; i < nr_class; ++i)
    for (int j = i + 1; j < nr_class; ++j) {
      pair_i.push_back(i);
      pair_j.push_back(j);
    }
  for (int s = 0; s < l; ++s) {
    int previous = 0;
    for (const svm_node* p = model->SV[s]; p->index != -1; ++p) {
      if (p->index < 1 || p->index > dim)
        fail("support vector feature index " + std::to_string(p->index) + " outside 1.." + std::to_string(dim));
      if (p->index <= previous) fail("support vector feature indices are not increasing");
      previous = p->index;
    }
  }
  coef.assign(static_cast<size_t>(std::max(nr_class - 1, 0)) * l, 0.);
  for (int c = 0; c + 1 < nr_class; ++c)
    for (int s = 0; s < l; ++s) coef[static_cast<size_t>(c) * l + s] = model->sv_coef[c][s];
  rho.assign(model->rho, model->rho + npairs);
  probability = model->probA != nullptr && model->probB != nullptr;
  if (probability) {
    probA.assign(model->probA, model->probA + npairs);
    probB.assign(model->probB, model->probB + npairs);
  }
}

void OneVsOne::decision_values(const double* kvalue, double* dec) const {
  for (int p = 0; p < npairs; ++p) {
    const int i = pair_i[p], j = pair_j[p];
    const int si = start[i], sj = start[j], ci = nsv[i], cj = nsv[j];
    const double* coef1 = coef.data() + static_cast<size_t>(j - 1) * l;  // sv_coef[j-1]
    const double* coef2 = coef.data() + static_cast<size_t>(i) * l;      // sv_coef[i]
    double sum = 0;
    for (int k = 0; k < ci; ++k) sum += coef1[si + k] * kvalue[si + k];
    for (int k = 0; k < cj; ++k) sum += coef2[sj + k] * kvalue[sj + k];
    sum -= rho[static_cast<size_t>(p)];
    dec[p] = sum;
  }
}

int OneVsOne::vote(const double* dec) const {
  std::vector<int> votes(static_cast<size_t>(nr_class), 0);
  for (int p = 0; p < npairs; ++p) ++votes[static_cast<size_t>(dec[p] > 0 ? pair_i[p] : pair_j[p])];
  int best = 0;
  for (int i = 1; i < nr_class; ++i)
    if (votes[static_cast<size_t>(i)] > votes[static_cast<size_t>(best)]) best = i;
  return best;
}

int OneVsOne::probability_estimates(const double* dec, double* prob_estimates, double* stop_margin) const {
  if (!probability) throw Error("SVM prediction: the model has no probability information");
  const int k = nr_class;
  const double min_prob = 1e-7;
  std::vector<double> r(static_cast<size_t>(k) * k, 0.);
  for (int p = 0; p < npairs; ++p) {
    const int i = pair_i[p], j = pair_j[p];
    double v = sigmoid_predict(dec[p], probA[static_cast<size_t>(p)], probB[static_cast<size_t>(p)]);
    v = v > min_prob ? v : min_prob;          // libsvm's max(x, y): (x > y) ? x : y
    v = v < 1 - min_prob ? v : 1 - min_prob;  // libsvm's min(x, y): (x < y) ? x : y
    r[static_cast<size_t>(i) * k + j] = v;
    r[static_cast<size_t>(j) * k + i] = 1 - v;
  }
  if (k == 2) {  // libsvm 3.24 (as Debian ships it) takes the pairwise estimate for two classes
    prob_estimates[0] = r[1];
    prob_estimates[1] = r[2];
    if (stop_margin) *stop_margin = std::numeric_limits<double>::infinity();
  } else {
    multiclass_probability(k, r, prob_estimates, stop_margin);
  }
  int best = 0;
  for (int i = 1; i < k; ++i)
    if (prob_estimates[i] > prob_estimates[best]) best = i;
  return best;
}

}  // namespace sasl
