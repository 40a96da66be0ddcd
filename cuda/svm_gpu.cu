// libsvm C-SVC (RBF) prediction on the GPU (svm_gpu.hpp), plus the host reference with the same
// arithmetic. References: libsvm 3.24 svm.cpp (Kernel::k_function for RBF, svm_predict_values).
// The model's layout, the vote and the probabilities are the host code shared with the CPU
// batched SVM (sasl/detail/svm_ovo.hpp).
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
#include "sasl/detail/svm_ovo.hpp"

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

int blocks_for(long long n, int per_block) { return static_cast<int>((n + per_block - 1) / per_block); }

}  // namespace

// ---------------------------------------------------------------------------------------------

struct GpuSvm::Impl {
  Impl(const svm_model* model, int dim) : ovo(model, dim, "GPU SVM") {}

  const OneVsOne ovo;      // the model's layout and libsvm's post-processing (sasl/detail/svm_ovo.hpp)
  std::vector<double> sv;  // l x dim, dense

  std::mutex mutex;
  cudaStream_t stream = nullptr;
  bool uploaded = false;
  DeviceBuffer<double> d_sv, d_coef, d_rho, d_K, d_dec;
  DeviceBuffer<int> d_pair_i, d_pair_j, d_start, d_nsv, d_winner;
  DeviceBuffer<float> d_x;
  int max_chunk = 1 << 30;            // rows per chunk at most (lowered after running out of device memory)
  std::vector<std::string> warnings;  // what running out of memory changed

  void check_input(const float* features, int n, int in_dim) const {
    if (n < 0 || (n > 0 && !features)) throw Error("SVM prediction: no features");
    if (in_dim != ovo.dim)
      throw Error("SVM prediction: " + std::to_string(in_dim) + " features per vector, the model has " +
                  std::to_string(ovo.dim));
  }

  void upload() {
    if (uploaded) return;
    int devices = 0;
    if (cudaGetDeviceCount(&devices) != cudaSuccess || devices == 0) {
      cudaGetLastError();
      throw Error("GPU SVM: no CUDA device");
    }
    d_sv.upload(sv.data(), sv.size(), stream);
    d_coef.upload(ovo.coef.data(), ovo.coef.size(), stream);
    d_rho.upload(ovo.rho.data(), ovo.rho.size(), stream);
    d_pair_i.upload(ovo.pair_i.data(), ovo.pair_i.size(), stream);
    d_pair_j.upload(ovo.pair_j.data(), ovo.pair_j.size(), stream);
    d_start.upload(ovo.start.data(), ovo.start.size(), stream);
    d_nsv.upload(ovo.nsv.data(), ovo.nsv.size(), stream);
    SASL_CUDA_CHECK(cudaStreamSynchronize(stream));
    uploaded = true;
  }

  // The GPU pass over rows [0, n): decision values into `dec` (n x npairs) when asked for, winning
  // class indices into `winners` when asked for.
  void run(const float* features, int n, std::vector<double>* dec, std::vector<int>* winners) {
    std::lock_guard<std::mutex> lock(mutex);
    upload();
    const int l = ovo.l, dim = ovo.dim, npairs = ovo.npairs;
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
    chunk = std::min(chunk, max_chunk);
    const int asked = chunk;
    // Out of device memory: halve the rows per chunk and carry on (the answers do not depend on it).
    for (;;) {
      try {
        d_x.ensure(static_cast<size_t>(chunk) * dim);
        d_K.ensure(static_cast<size_t>(chunk) * std::max(l, 1));
        d_dec.ensure(static_cast<size_t>(chunk) * npairs);
        d_winner.ensure(static_cast<size_t>(chunk));
        break;
      } catch (const OutOfMemory& e) {
        d_x.release();
        d_K.release();
        d_dec.release();
        d_winner.release();
        if (chunk == 1) throw Error(std::string("GPU SVM: out of device memory for one row (") + e.what() + ")");
        chunk = max_chunk = chunk / 2;
      }
    }
    if (chunk < asked)
      warnings.push_back("GPU SVM: out of device memory with " + std::to_string(asked) +
                         " rows at once: carried on with " + std::to_string(chunk) + " (the results do not depend on it)");
    const cudaStream_t s = stream;
    for (int r0 = 0; r0 < n; r0 += chunk) {
      const int m = std::min(chunk, n - r0);
      SASL_CUDA_CHECK(cudaMemcpyAsync(d_x.get(), features + static_cast<size_t>(r0) * dim,
                                      static_cast<size_t>(m) * dim * sizeof(float), cudaMemcpyHostToDevice, s));
      if (l > 0) {
        const dim3 grid(static_cast<unsigned>(blocks_for(l, kTileCols)), static_cast<unsigned>(blocks_for(m, kTileRows)));
        rbf_kernel<<<grid, kTileThreads, 0, s>>>(d_x.get(), m, d_sv.get(), l, dim, -ovo.gamma, d_K.get());
        SASL_CUDA_CHECK(cudaGetLastError());
      }
      constexpr int kDecThreads = 128;
      decision_kernel<<<blocks_for(static_cast<long long>(m) * npairs, kDecThreads), kDecThreads, 0, s>>>(
          d_K.get(), m, l, d_coef.get(), d_rho.get(), d_pair_i.get(), d_pair_j.get(), d_start.get(), d_nsv.get(),
          npairs, d_dec.get());
      SASL_CUDA_CHECK(cudaGetLastError());
      if (winners) {
        vote_kernel<<<m, 128, static_cast<size_t>(ovo.nr_class) * sizeof(int), s>>>(
            d_dec.get(), npairs, ovo.nr_class, d_pair_i.get(), d_pair_j.get(), d_winner.get());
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

  // The host reference: libsvm's kernel values with dense vectors (the sum in ascending feature
  // order, as the GPU kernel forms it), then svm_predict_values' sums.
  void decisions_host(const float* x, double* dec, std::vector<double>& kvalue) const {
    const int l = ovo.l, dim = ovo.dim;
    kvalue.resize(static_cast<size_t>(l));
    for (int j = 0; j < l; ++j) {
      const double* s = sv.data() + static_cast<size_t>(j) * dim;
      double sum = 0;
      for (int k = 0; k < dim; ++k) {
        const double d = static_cast<double>(x[k]) - s[k];
        sum += d * d;
      }
      kvalue[static_cast<size_t>(j)] = std::exp(-ovo.gamma * sum);
    }
    ovo.decision_values(kvalue.data(), dec);
  }

  // Labels (svm_predict_probability's) and probabilities from n rows of decision values.
  std::vector<int> probabilities_from(const std::vector<double>& dec, int n, std::vector<double>& probabilities) const {
    std::vector<int> out(static_cast<size_t>(n));
    probabilities.assign(static_cast<size_t>(n) * ovo.nr_class, 0.);
    for (int r = 0; r < n; ++r)
      out[static_cast<size_t>(r)] = ovo.labels[static_cast<size_t>(ovo.probability_estimates(
          dec.data() + static_cast<size_t>(r) * ovo.npairs, probabilities.data() + static_cast<size_t>(r) * ovo.nr_class))];
    return out;
  }
};

GpuSvm::GpuSvm(const svm_model* model, int dim) {
  if (model && dim > 0 && static_cast<double>(model->l) * dim > 1e10) throw Error("GPU SVM: the model is too large");
  impl_ = std::make_unique<Impl>(model, dim);  // checks the model
  Impl& m = *impl_;
  m.sv.assign(static_cast<size_t>(m.ovo.l) * dim, 0.);
  for (int j = 0; j < m.ovo.l; ++j)
    for (const svm_node* p = model->SV[j]; p->index != -1; ++p)
      m.sv[static_cast<size_t>(j) * dim + (p->index - 1)] = p->value;
}

GpuSvm::~GpuSvm() = default;
GpuSvm::GpuSvm(GpuSvm&&) noexcept = default;
GpuSvm& GpuSvm::operator=(GpuSvm&&) noexcept = default;

int GpuSvm::nr_class() const { return impl_->ovo.nr_class; }
int GpuSvm::dim() const { return impl_->ovo.dim; }
int GpuSvm::support_vectors() const { return impl_->ovo.l; }
const std::vector<int>& GpuSvm::labels() const { return impl_->ovo.labels; }
std::vector<std::string> GpuSvm::warnings() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->warnings;
}
bool GpuSvm::has_probability() const { return impl_->ovo.probability; }

void GpuSvm::set_stream(void* cuda_stream) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->stream = static_cast<cudaStream_t>(cuda_stream);
}

int GpuSvm::vote(const double* dec) const { return impl_->ovo.vote(dec); }

int GpuSvm::probability(const double* dec, double* prob_estimates) const {
  return impl_->ovo.probability_estimates(dec, prob_estimates);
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
  for (int& w : winners) w = impl_->ovo.labels[static_cast<size_t>(w)];
  return winners;
}

std::vector<int> GpuSvm::predict_probability(const float* features, int n, int dim, std::vector<double>& probabilities) {
  if (!impl_->ovo.probability) {
    probabilities.clear();
    return predict(features, n, dim);
  }
  impl_->check_input(features, n, dim);
  std::vector<double> dec;
  impl_->run(features, n, &dec, nullptr);
  return impl_->probabilities_from(dec, n, probabilities);
}

std::vector<double> GpuSvm::decision_values_host(const float* features, int n, int dim) const {
  const Impl& m = *impl_;
  m.check_input(features, n, dim);
  std::vector<double> dec(static_cast<size_t>(n) * m.ovo.npairs), kvalue;
  for (int r = 0; r < n; ++r)
    m.decisions_host(features + static_cast<size_t>(r) * dim, dec.data() + static_cast<size_t>(r) * m.ovo.npairs,
                     kvalue);
  return dec;
}

std::vector<int> GpuSvm::predict_host(const float* features, int n, int dim) const {
  const std::vector<double> dec = decision_values_host(features, n, dim);
  std::vector<int> out(static_cast<size_t>(n));
  for (int r = 0; r < n; ++r)
    out[static_cast<size_t>(r)] =
        impl_->ovo.labels[static_cast<size_t>(vote(dec.data() + static_cast<size_t>(r) * impl_->ovo.npairs))];
  return out;
}

std::vector<int> GpuSvm::predict_probability_host(const float* features, int n, int dim,
                                                  std::vector<double>& probabilities) const {
  if (!impl_->ovo.probability) {
    probabilities.clear();
    return predict_host(features, n, dim);
  }
  return impl_->probabilities_from(decision_values_host(features, n, dim), n, probabilities);
}

}  // namespace cuda
}  // namespace sasl
