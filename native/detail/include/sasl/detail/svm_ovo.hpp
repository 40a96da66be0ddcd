// What libsvm's C-SVC prediction needs besides the kernel values, copied out of an svm_model, and
// libsvm's post-processing of decision values: the one-vs-one vote and the probability estimates
// (svm_predict_values' sums, sigmoid_predict and multiclass_probability, ported from libsvm 3.24's
// svm.cpp). One copy for the CPU batched SVM (native/src/batched_svm.cpp) and the GPU SVM
// (cuda/svm_gpu.cu).
//
// Part of sasl_detail (shared by the backends, not installed); defined in sasl_core
// (native/src/svm_ovo.cpp). No libsvm header: the model is only read in the constructor.
#pragma once
#include <string>
#include <vector>

struct svm_model;  // libsvm

namespace sasl {

class OneVsOne {
 public:
  // Copies what prediction needs from a C-SVC model with an RBF kernel. Checks that the model is
  // complete and that its support vectors use feature indices 1..dim in increasing order (the
  // callers then read model->SV without checks). `who` starts every error message ("GPU SVM").
  // Throws sasl::Error.
  OneVsOne(const svm_model* model, int dim, const std::string& who);

  int nr_class = 0;  // classes
  int l = 0;         // support vectors
  int npairs = 0;    // nr_class * (nr_class - 1) / 2
  int dim = 0;       // feature vector length
  double gamma = 0;
  bool probability = false;                  // probA and probB present (svm_check_probability_model)
  std::vector<int> labels, nsv, start;       // per class, in libsvm's order (svm_get_labels)
  std::vector<int> pair_i, pair_j;           // per pair: classes (0,1), (0,2), ..., (1,2), ...
  std::vector<double> coef;                  // (nr_class - 1) x l: sv_coef, row-major
  std::vector<double> rho, probA, probB;     // per pair

  // svm_predict_values from one row's l kernel values: its two sums per pair in its order, so
  // libsvm's kernel values give libsvm's decision values bit for bit. dec: npairs values.
  void decision_values(const double* kvalue, double* dec) const;

  // svm_predict's vote on one row's decision values: dec > 0 votes for the pair's first class,
  // anything else (NaN too) for the second; the first class with the most votes wins. Returns an
  // index into labels.
  int vote(const double* dec) const;

  // svm_predict_probability's estimates from one row's decision values: nr_class values in labels
  // order into `p`; returns the index of the largest (the first, on ties, as libsvm). Throws
  // sasl::Error without probability information. With `stop_margin`, also gives how close the
  // pairwise-coupling iteration came to stopping one iteration earlier or later: the smallest
  // |max_error - eps| / eps over its iterations (infinity for two classes, which do not iterate).
  // Tiny changes of the decision values cannot change the iteration count while it is large.
  int probability_estimates(const double* dec, double* p, double* stop_margin = nullptr) const;
};

}  // namespace sasl
