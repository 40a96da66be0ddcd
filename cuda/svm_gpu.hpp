// libsvm C-SVC (RBF) prediction on the GPU, giving libsvm's answers.
//
// The model is copied into dense double arrays (support vectors n_sv x dim, coefficients, rho,
// probA/probB). For a batch of feature vectors the GPU computes the RBF kernel matrix with a tiled
// kernel (a GEMM-shaped pass over the 1200 features that accumulates (x_k - sv_k)^2 in double, in
// ascending k: the sum libsvm's sparse k_function forms, term for term), exp(-gamma * d), the
// one-vs-one decision values in libsvm's class-pair order (sum of sv_coef * k in libsvm's order,
// minus rho) and the votes (ties to the first class, as libsvm). Probabilities use libsvm's
// sigmoid_predict and pairwise coupling (multiclass_probability) on the host, on the decision
// values the GPU computed: the port in sasl/detail/svm_ovo.hpp that the CPU batched SVM shares.
// All device arithmetic uses explicitly rounded operations (no fused multiply-add), so the only
// difference from libsvm left is the device exp(), within 1 ulp of glibc's.
//
// Host-only header (no CUDA headers, no libsvm header).
#pragma once
#include <memory>
#include <string>
#include <vector>

struct svm_model;  // libsvm

namespace sasl {
namespace cuda {

class GpuSvm {
 public:
  // Copies what prediction needs from a C-SVC RBF model (the model may be freed afterwards).
  // dim: the feature vector length; a support vector index above dim is refused. Throws
  // sasl::Error. Needs no GPU: the device copy is made on the first GPU call.
  GpuSvm(const svm_model* model, int dim);
  ~GpuSvm();
  GpuSvm(GpuSvm&&) noexcept;
  GpuSvm& operator=(GpuSvm&&) noexcept;

  int nr_class() const;
  int dim() const;
  int support_vectors() const;
  const std::vector<int>& labels() const;  // libsvm's class order (svm_get_labels)
  bool has_probability() const;            // probA and probB present (svm_check_probability_model)
  // What running out of device memory changed (fewer rows at once), one line each.
  std::vector<std::string> warnings() const;

  // features: n rows of dim floats (the [0,1] feature vectors libsvm would see as doubles).
  // Returns svm_predict's label per row.
  std::vector<int> predict(const float* features, int n, int dim);

  // svm_predict_probability: per row the label of the most probable class, and in `probabilities`
  // n x nr_class() values in labels() order. Without probability information it returns
  // predict()'s labels and leaves `probabilities` empty (libsvm falls back to svm_predict too).
  std::vector<int> predict_probability(const float* features, int n, int dim, std::vector<double>& probabilities);

  // svm_predict_values: n rows of nr_class*(nr_class-1)/2 decision values, pairs (0,1), (0,2), ...
  std::vector<double> decision_values(const float* features, int n, int dim);

  // The same three on the CPU with the same dense arithmetic (no GPU): the reference the GPU path
  // is tested against. Decision values equal libsvm's bit for bit.
  std::vector<int> predict_host(const float* features, int n, int dim) const;
  std::vector<int> predict_probability_host(const float* features, int n, int dim,
                                            std::vector<double>& probabilities) const;
  std::vector<double> decision_values_host(const float* features, int n, int dim) const;

  // libsvm's post-processing of decision values (one row), shared by the GPU and host paths.
  int vote(const double* decision_values) const;  // index into labels() of the winning class
  int probability(const double* decision_values, double* probabilities) const;  // argmax index

  void set_stream(void* cuda_stream);  // a cudaStream_t; nullptr = the default stream

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cuda
}  // namespace sasl
