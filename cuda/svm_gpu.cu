// libsvm C-SVC (RBF) prediction on the GPU (svm_gpu.hpp), plus the host reference with the same
// arithmetic. References: libsvm 3.24 svm.cpp (Kernel::k_function for RBF, svm_predict_values,
// svm_predict_probability, sigmoid_predict, multiclass_probability).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <string>

#if __has_include(<svm.h>)
#include <svm.h>
#else
#include <libsvm/svm.h>
#endif

#include "cuda_check.cuh"
#include "device_buffer.cuh"
#include "svm_gpu.hpp"

namespace sasl {
namespace cuda {

namespace {


// ---------------------------------------------------------------------------------------------
// Kernels. Every multiply and add is an explicitly rounded intrinsic, so nothing is fused into an
// FMA and the results follow libsvm's (x86-64, SSE2) double arithmetic step by step.

constexpr int kTileRows = 16;   // feature vectors per block
constexpr int kTileCols = 64;   // support vectors per block
constexpr int kTileK = 32;      // features per shared-memory step
constexpr int kTileThreads = 256;

// K[r][j] = exp(-gamma * sum_k (x[r][k] - sv[j][k])^2), the sum taken in ascending k as libsvm's
// sparse merge takes it (zero terms add +0 exactly, so dense and sparse sums are the same number).
__global__ void rbf_kernel(const float* x, int n, const double* sv, int l, int dim, double neg_gamma, double* K) {
  __shared__ double xs[kTileRows][kTileK];
  __shared__ double ss[kTileCols][kTileK + 1];
  const int tx = static_cast<int>(threadIdx.x) % 16;  // support vector lane: columns tx, tx+16, tx+32, tx+48
  const int ty = static_cast<int>(threadIdx.x) / 16;  // feature vector row
  const int row0 = static_cast<int>(blockIdx.y) * kTileRows;
  const int col0 = static_cast<int>(blockIdx.x) * kTileCols;
  double acc[4] = {0., 0., 0., 0.};
  for (int k0 = 0; k0 < dim; k0 += kTileK) {
    for (int e = static_cast<int>(threadIdx.x); e < kTileRows * kTileK; e += kTileThreads) {
      const int r = e / kTileK, k = e % kTileK, gr = row0 + r, gk = k0 + k;
      xs[r][k] = (gr < n && gk < dim) ? static_cast<double>(x[static_cast<size_t>(gr) * dim + gk]) : 0.;
    }
    for (int e = static_cast<int>(threadIdx.x); e < kTileCols * kTileK; e += kTileThreads) {
      const int r = e / kTileK, k = e % kTileK, gc = col0 + r, gk = k0 + k;
      ss[r][k] = (gc < l && gk < dim) ? sv[static_cast<size_t>(gc) * dim + gk] : 0.;
    }
    __syncthreads();
    const int kmax = min(kTileK, dim - k0);
    for (int kk = 0; kk < kmax; ++kk) {
      const double xv = xs[ty][kk];
#pragma unroll
      for (int c = 0; c < 4; ++c) {
        const double d = __dsub_rn(xv, ss[tx + 16 * c][kk]);
        acc[c] = __dadd_rn(acc[c], __dmul_rn(d, d));
      }
    }
    __syncthreads();
  }
  const int r = row0 + ty;
  if (r >= n) return;
#pragma unroll
  for (int c = 0; c < 4; ++c) {
    const int col = col0 + tx + 16 * c;
    if (col < l) K[static_cast<size_t>(r) * l + col] = exp(__dmul_rn(neg_gamma, acc[c]));
  }
}

// svm_predict_values, one thread per (row, class pair): libsvm's two loops and its summation order.
__global__ void decision_kernel(const double* K, int n, int l, const double* coef, const double* rho,
                                const int* pair_i, const int* pair_j, const int* start, const int* nsv, int npairs,
                                double* dec) {
  const long long t = static_cast<long long>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (t >= static_cast<long long>(n) * npairs) return;
  const int row = static_cast<int>(t / npairs), p = static_cast<int>(t % npairs);
  const int i = pair_i[p], j = pair_j[p];
  const double* kv = K + static_cast<size_t>(row) * l;
  const double* coef1 = coef + static_cast<size_t>(j - 1) * l;  // sv_coef[j-1]
  const double* coef2 = coef + static_cast<size_t>(i) * l;      // sv_coef[i]
  const int si = start[i], sj = start[j], ci = nsv[i], cj = nsv[j];
  double sum = 0;
  for (int k = 0; k < ci; ++k) sum = __dadd_rn(sum, __dmul_rn(coef1[si + k], kv[si + k]));
  for (int k = 0; k < cj; ++k) sum = __dadd_rn(sum, __dmul_rn(coef2[sj + k], kv[sj + k]));
  dec[t] = __dsub_rn(sum, rho[p]);
}

// The vote: dec > 0 votes for i, anything else (also NaN) for j; the first class with most votes wins.
__global__ void vote_kernel(const double* dec, int npairs, int nr_class, const int* pair_i, const int* pair_j,
                            int* winner) {
  extern __shared__ int votes[];
  const int row = static_cast<int>(blockIdx.x);
  for (int c = static_cast<int>(threadIdx.x); c < nr_class; c += blockDim.x) votes[c] = 0;
  __syncthreads();
  for (int p = static_cast<int>(threadIdx.x); p < npairs; p += blockDim.x)
    atomicAdd(&votes[dec[static_cast<size_t>(row) * npairs + p] > 0 ? pair_i[p] : pair_j[p]], 1);
  __syncthreads();
  if (threadIdx.x == 0) {
    int best = 0;
    for (int c = 1; c < nr_class; ++c)
      if (votes[c] > votes[best]) best = c;
    winner[row] = best;
  }
}

// ---------------------------------------------------------------------------------------------
// libsvm's probability helpers, as in svm.cpp.

double sigmoid_predict(double decision_value, double A, double B) {
  const double fApB = decision_value * A + B;
  // 1-p used later; avoid catastrophic cancellation
  if (fApB >= 0) return std::exp(-fApB) / (1.0 + std::exp(-fApB));
  return 1.0 / (1 + std::exp(fApB));
}

// Method 2 from the multiclass_prob paper by Wu, Lin, and Weng (libsvm's multiclass_probability).
// r is k x k, row-major; only off-diagonal entries are read.
void multiclass_probability(int k, const std::vector<double>& r, double* p) {
  int t, j;
  int iter = 0, max_iter = std::max(100, k);
  std::vector<double> Q(static_cast<size_t>(k) * k), Qp(static_cast<size_t>(k));
  double pQp, eps = 0.005 / k;
  auto R = [&](int a, int b) { return r[static_cast<size_t>(a) * k + b]; };
  auto q = [&](int a, int b) -> double& { return Q[static_cast<size_t>(a) * k + b]; };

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
    for (t = 0; t < k; t++) {
      Qp[t] = 0;
      for (j = 0; j < k; j++) Qp[t] += q(t, j) * p[j];
      pQp += p[t] * Qp[t];
    }
    double max_error = 0;
    for (t = 0; t < k; t++) {
      const double error = std::fabs(Qp[t] - pQp);
      if (error > max_error) max_error = error;
    }
    if (max_error < eps) break;

    for (t = 0; t < k; t++) {
      const double diff = (-Qp[t] + pQp) / q(t, t);
      p[t] += diff;
      pQp = (pQp + diff * (diff * q(t, t) + 2 * Qp[t])) / (1 + diff) / (1 + diff);
      for (j = 0; j < k; j++) {
        Qp[j] = (Qp[j] + diff * q(t, j)) / (1 + diff);
        p[j] /= (1 + diff);
      }
    }
  }
}

int blocks_for(long long n, int per_block) { return static_cast<int>((n + per_block - 1) / per_block); }

}  // namespace

// ---------------------------------------------------------------------------------------------

struct GpuSvm::Impl {
  int nr_class = 0, l = 0, dim = 0, npairs = 0;
  double gamma = 0;
  bool prob = false;
  std::vector<int> labels, nsv, start, pair_i, pair_j;
  std::vector<double> sv, coef, rho, probA, probB;  // sv: l x dim; coef: (nr_class-1) x l

  std::mutex mutex;
  cudaStream_t stream = nullptr;
  bool uploaded = false;
  DeviceBuffer<double> d_sv, d_coef, d_rho, d_K, d_dec;
  DeviceBuffer<int> d_pair_i, d_pair_j, d_start, d_nsv, d_winner;
  DeviceBuffer<float> d_x;

  void check_input(const float* features, int n, int in_dim) const {
    if (n < 0 || (n > 0 && !features)) throw Error("SVM prediction: no features");
    if (in_dim != dim)
      throw Error("SVM prediction: " + std::to_string(in_dim) + " features per vector, the model has " +
                  std::to_string(dim));
  }

  void upload() {
    if (uploaded) return;
    int devices = 0;
    if (cudaGetDeviceCount(&devices) != cudaSuccess || devices == 0) {
      cudaGetLastError();
      throw Error("GPU SVM: no CUDA device");
    }
    d_sv.upload(sv.data(), sv.size(), stream);
    d_coef.upload(coef.data(), coef.size(), stream);
    d_rho.upload(rho.data(), rho.size(), stream);
    d_pair_i.upload(pair_i.data(), pair_i.size(), stream);
    d_pair_j.upload(pair_j.data(), pair_j.size(), stream);
    d_start.upload(start.data(), start.size(), stream);
    d_nsv.upload(nsv.data(), nsv.size(), stream);
    SASL_CUDA_CHECK(cudaStreamSynchronize(stream));
    uploaded = true;
  }

  // The GPU pass over rows [0, n): decision values into `dec` (n x npairs) when asked for, winning
  // class indices into `winners` when asked for.
  void run(const float* features, int n, std::vector<double>* dec, std::vector<int>* winners) {
    std::lock_guard<std::mutex> lock(mutex);
    upload();
    if (dec) dec->assign(static_cast<size_t>(n) * npairs, 0.);
    if (winners) winners->assign(static_cast<size_t>(n), 0);
    if (n == 0 || npairs == 0) return;  // one class: it always wins
    // Rows per chunk: at most 2^24 values in each of K (rows x l), dec (rows x npairs) and the
    // uploaded features (rows x dim), and within the rbf kernel's grid (65535 blocks of rows).
    const long long budget = 1LL << 24;
    const long long widest = std::max<long long>({1LL, l, npairs, dim});
    int chunk = static_cast<int>(
        std::max<long long>(1, std::min<long long>({static_cast<long long>(n), budget / widest, 65535LL * kTileRows})));
    if (const char* rows = std::getenv("SASL_GPU_SVM_CHUNK_ROWS"))  // tests: force several chunks
      chunk = std::max(1, std::min(chunk, std::atoi(rows) > 0 ? std::atoi(rows) : chunk));
    d_x.ensure(static_cast<size_t>(chunk) * dim);
    d_K.ensure(static_cast<size_t>(chunk) * std::max(l, 1));
    d_dec.ensure(static_cast<size_t>(chunk) * npairs);
    d_winner.ensure(static_cast<size_t>(chunk));
    const cudaStream_t s = stream;
    for (int r0 = 0; r0 < n; r0 += chunk) {
      const int m = std::min(chunk, n - r0);
      SASL_CUDA_CHECK(cudaMemcpyAsync(d_x.get(), features + static_cast<size_t>(r0) * dim,
                                      static_cast<size_t>(m) * dim * sizeof(float), cudaMemcpyHostToDevice, s));
      if (l > 0) {
        const dim3 grid(static_cast<unsigned>(blocks_for(l, kTileCols)), static_cast<unsigned>(blocks_for(m, kTileRows)));
        rbf_kernel<<<grid, kTileThreads, 0, s>>>(d_x.get(), m, d_sv.get(), l, dim, -gamma, d_K.get());
        SASL_CUDA_CHECK(cudaGetLastError());
      }
      constexpr int kDecThreads = 128;
      decision_kernel<<<blocks_for(static_cast<long long>(m) * npairs, kDecThreads), kDecThreads, 0, s>>>(
          d_K.get(), m, l, d_coef.get(), d_rho.get(), d_pair_i.get(), d_pair_j.get(), d_start.get(), d_nsv.get(),
          npairs, d_dec.get());
      SASL_CUDA_CHECK(cudaGetLastError());
      if (winners) {
        vote_kernel<<<m, 128, static_cast<size_t>(nr_class) * sizeof(int), s>>>(d_dec.get(), npairs, nr_class,
                                                                                d_pair_i.get(), d_pair_j.get(),
                                                                                d_winner.get());
        SASL_CUDA_CHECK(cudaGetLastError());
        SASL_CUDA_CHECK(cudaMemcpyAsync(winners->data() + r0, d_winner.get(), static_cast<size_t>(m) * sizeof(int),
                                        cudaMemcpyDeviceToHost, s));
      }
      if (dec)
        SASL_CUDA_CHECK(cudaMemcpyAsync(dec->data() + static_cast<size_t>(r0) * npairs, d_dec.get(),
                                        static_cast<size_t>(m) * npairs * sizeof(double), cudaMemcpyDeviceToHost, s));
      SASL_CUDA_CHECK(cudaStreamSynchronize(s));  // d_x and the outputs are reused by the next chunk
    }
  }

  // The host reference: svm_predict_values with dense vectors.
  void decisions_host(const float* x, double* dec, std::vector<double>& kvalue) const {
    kvalue.resize(static_cast<size_t>(l));
    for (int j = 0; j < l; ++j) {
      const double* s = sv.data() + static_cast<size_t>(j) * dim;
      double sum = 0;
      for (int k = 0; k < dim; ++k) {
        const double d = static_cast<double>(x[k]) - s[k];
        sum += d * d;
      }
      kvalue[static_cast<size_t>(j)] = std::exp(-gamma * sum);
    }
    int p = 0;
    for (int i = 0; i < nr_class; ++i)
      for (int j = i + 1; j < nr_class; ++j) {
        double sum = 0;
        const int si = start[i], sj = start[j], ci = nsv[i], cj = nsv[j];
        const double* coef1 = coef.data() + static_cast<size_t>(j - 1) * l;
        const double* coef2 = coef.data() + static_cast<size_t>(i) * l;
        for (int k = 0; k < ci; ++k) sum += coef1[si + k] * kvalue[static_cast<size_t>(si + k)];
        for (int k = 0; k < cj; ++k) sum += coef2[sj + k] * kvalue[static_cast<size_t>(sj + k)];
        sum -= rho[static_cast<size_t>(p)];
        dec[p] = sum;
        ++p;
      }
  }
};

GpuSvm::GpuSvm(const svm_model* model, int dim) : impl_(std::make_unique<Impl>()) {
  if (!model) throw Error("GPU SVM: no model");
  if (model->param.svm_type != C_SVC) throw Error("GPU SVM: only C-SVC models are supported");
  if (model->param.kernel_type != RBF) throw Error("GPU SVM: only RBF kernels are supported");
  if (dim < 1) throw Error("GPU SVM: the feature length must be positive");
  Impl& m = *impl_;
  m.nr_class = model->nr_class;
  m.l = model->l;
  m.dim = dim;
  m.gamma = model->param.gamma;
  if (m.nr_class < 1 || m.l < 0 || !model->label || !model->nSV || (m.l > 0 && (!model->SV || !model->sv_coef)))
    throw Error("GPU SVM: incomplete model");
  m.npairs = m.nr_class * (m.nr_class - 1) / 2;
  if (m.npairs > 0 && !model->rho) throw Error("GPU SVM: incomplete model (no rho)");
  m.labels.assign(model->label, model->label + m.nr_class);
  m.nsv.assign(model->nSV, model->nSV + m.nr_class);
  m.start.assign(static_cast<size_t>(m.nr_class), 0);
  long long total = 0;
  for (int i = 0; i < m.nr_class; ++i) {
    if (m.nsv[i] < 0) throw Error("GPU SVM: negative support vector count");
    m.start[i] = static_cast<int>(total);
    total += m.nsv[i];
  }
  if (total != m.l) throw Error("GPU SVM: support vector counts do not add up to the total");
  for (int i = 0; i < m.nr_class; ++i)
    for (int j = i + 1; j < m.nr_class; ++j) {
      m.pair_i.push_back(i);
      m.pair_j.push_back(j);
    }
  if (static_cast<double>(m.l) * dim > 1e10) throw Error("GPU SVM: the model is too large");
  m.sv.assign(static_cast<size_t>(m.l) * dim, 0.);
  for (int j = 0; j < m.l; ++j) {
    int previous = 0;
    for (const svm_node* p = model->SV[j]; p->index != -1; ++p) {
      if (p->index < 1 || p->index > dim)
        throw Error("GPU SVM: support vector feature index " + std::to_string(p->index) + " outside 1.." +
                    std::to_string(dim));
      if (p->index <= previous) throw Error("GPU SVM: support vector feature indices are not increasing");
      previous = p->index;
      m.sv[static_cast<size_t>(j) * dim + (p->index - 1)] = p->value;
    }
  }
  m.coef.assign(static_cast<size_t>(std::max(m.nr_class - 1, 0)) * m.l, 0.);
  for (int c = 0; c + 1 < m.nr_class; ++c)
    for (int j = 0; j < m.l; ++j) m.coef[static_cast<size_t>(c) * m.l + j] = model->sv_coef[c][j];
  m.rho.assign(model->rho, model->rho + m.npairs);
  m.prob = model->probA != nullptr && model->probB != nullptr;
  if (m.prob) {
    m.probA.assign(model->probA, model->probA + m.npairs);
    m.probB.assign(model->probB, model->probB + m.npairs);
  }
}

GpuSvm::~GpuSvm() = default;
GpuSvm::GpuSvm(GpuSvm&&) noexcept = default;
GpuSvm& GpuSvm::operator=(GpuSvm&&) noexcept = default;

int GpuSvm::nr_class() const { return impl_->nr_class; }
int GpuSvm::dim() const { return impl_->dim; }
int GpuSvm::support_vectors() const { return impl_->l; }
const std::vector<int>& GpuSvm::labels() const { return impl_->labels; }
bool GpuSvm::has_probability() const { return impl_->prob; }

void GpuSvm::set_stream(void* cuda_stream) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->stream = static_cast<cudaStream_t>(cuda_stream);
}

int GpuSvm::vote(const double* dec) const {
  const Impl& m = *impl_;
  std::vector<int> votes(static_cast<size_t>(m.nr_class), 0);
  for (int p = 0; p < m.npairs; ++p) ++votes[static_cast<size_t>(dec[p] > 0 ? m.pair_i[p] : m.pair_j[p])];
  int best = 0;
  for (int i = 1; i < m.nr_class; ++i)
    if (votes[static_cast<size_t>(i)] > votes[static_cast<size_t>(best)]) best = i;
  return best;
}

int GpuSvm::probability(const double* dec, double* prob_estimates) const {
  const Impl& m = *impl_;
  if (!m.prob) throw Error("SVM prediction: the model has no probability information");
  const int k = m.nr_class;
  const double min_prob = 1e-7;
  std::vector<double> r(static_cast<size_t>(k) * k, 0.);
  int p = 0;
  for (int i = 0; i < k; ++i)
    for (int j = i + 1; j < k; ++j) {
      double v = sigmoid_predict(dec[p], m.probA[static_cast<size_t>(p)], m.probB[static_cast<size_t>(p)]);
      v = v > min_prob ? v : min_prob;              // libsvm's max(x, y): (x > y) ? x : y
      v = v < 1 - min_prob ? v : 1 - min_prob;      // libsvm's min(x, y): (x < y) ? x : y
      r[static_cast<size_t>(i) * k + j] = v;
      r[static_cast<size_t>(j) * k + i] = 1 - v;
      ++p;
    }
  if (k == 2) {  // libsvm 3.24 (as Debian ships it) takes the pairwise estimate for two classes
    prob_estimates[0] = r[1];
    prob_estimates[1] = r[2];
  } else {
    multiclass_probability(k, r, prob_estimates);
  }
  int best = 0;
  for (int i = 1; i < k; ++i)
    if (prob_estimates[i] > prob_estimates[best]) best = i;
  return best;
}

std::vector<double> GpuSvm::decision_values(const float* features, int n, int dim) {
  impl_->check_input(features, n, dim);
  std::vector<double> dec;
  impl_->run(features, n, &dec, nullptr);
  return dec;
}

std::vector<int> GpuSvm::predict(const float* features, int n, int dim) {
  impl_->check_input(features, n, dim);
  std::vector<int> winners;
  impl_->run(features, n, nullptr, &winners);
  for (int& w : winners) w = impl_->labels[static_cast<size_t>(w)];
  return winners;
}

std::vector<int> GpuSvm::predict_probability(const float* features, int n, int dim, std::vector<double>& probabilities) {
  const Impl& m = *impl_;
  if (!m.prob) {
    probabilities.clear();
    return predict(features, n, dim);
  }
  m.check_input(features, n, dim);
  std::vector<double> dec;
  impl_->run(features, n, &dec, nullptr);
  std::vector<int> out(static_cast<size_t>(n));
  probabilities.assign(static_cast<size_t>(n) * m.nr_class, 0.);
  for (int r = 0; r < n; ++r)
    out[static_cast<size_t>(r)] =
        m.labels[static_cast<size_t>(probability(dec.data() + static_cast<size_t>(r) * m.npairs,
                                                 probabilities.data() + static_cast<size_t>(r) * m.nr_class))];
  return out;
}

std::vector<double> GpuSvm::decision_values_host(const float* features, int n, int dim) const {
  const Impl& m = *impl_;
  m.check_input(features, n, dim);
  std::vector<double> dec(static_cast<size_t>(n) * m.npairs), kvalue;
  for (int r = 0; r < n; ++r)
    m.decisions_host(features + static_cast<size_t>(r) * dim, dec.data() + static_cast<size_t>(r) * m.npairs, kvalue);
  return dec;
}

std::vector<int> GpuSvm::predict_host(const float* features, int n, int dim) const {
  const std::vector<double> dec = decision_values_host(features, n, dim);
  std::vector<int> out(static_cast<size_t>(n));
  for (int r = 0; r < n; ++r)
    out[static_cast<size_t>(r)] =
        impl_->labels[static_cast<size_t>(vote(dec.data() + static_cast<size_t>(r) * impl_->npairs))];
  return out;
}

std::vector<int> GpuSvm::predict_probability_host(const float* features, int n, int dim,
                                                  std::vector<double>& probabilities) const {
  const Impl& m = *impl_;
  if (!m.prob) {
    probabilities.clear();
    return predict_host(features, n, dim);
  }
  const std::vector<double> dec = decision_values_host(features, n, dim);
  std::vector<int> out(static_cast<size_t>(n));
  probabilities.assign(static_cast<size_t>(n) * m.nr_class, 0.);
  for (int r = 0; r < n; ++r)
    out[static_cast<size_t>(r)] =
        m.labels[static_cast<size_t>(probability(dec.data() + static_cast<size_t>(r) * m.npairs,
                                                 probabilities.data() + static_cast<size_t>(r) * m.nr_class))];
  return out;
}

}  // namespace cuda
}  // namespace sasl
