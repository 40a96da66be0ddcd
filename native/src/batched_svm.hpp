// libsvm C-SVC (RBF) prediction for a batch of feature vectors on the CPU, with libsvm's decisions.
//
// Kernel values come from a sparse matrix product: |x - sv|^2 = |x|^2 + |sv|^2 - 2 x.sv, where the
// dot products of a row with every support vector are the row's non-zero features times the
// support vectors stored feature by feature (compressed columns), so only pixels that are non-zero
// in both cost anything (the 40x30 images are mostly zero). Then exp, the one-vs-one decision
// values as one small matrix-vector product per class, and libsvm's vote or probabilities (the
// shared port in svm_ovo.hpp).
//
// That is not libsvm's arithmetic (libsvm sums (x_k - sv_k)^2 over the union of both vectors'
// non-zero features), so decision values differ from libsvm's in the last bits. Every decision
// value comes with a bound on that difference from a rounding-error analysis; a row with a decision
// value within its bound of zero (the vote could go the other way), or, with probabilities, with
// its two most probable classes or the coupling iteration's stopping test too close to call, is
// handed to libsvm itself. So cells equal libsvm's on every row, and probabilities are libsvm's to
// rounding (bit for bit on the rows libsvm computed).
//
// Private to native/ (no libsvm header).
#pragma once
#include <memory>
#include <vector>

#include "sasl/model.hpp"
#include "sasl/detail/svm_ovo.hpp"

struct svm_model;  // libsvm

namespace sasl {

struct SupportVectorColumns;  // support vectors of one or more models, by feature
struct RowBlock;              // a few rows' dot products with such a set

class BatchedSvm {
 public:
  // Copies what prediction needs; keeps `model` for the rows it hands to libsvm, so the model must
  // outlive this object. dim: the feature vector length. `safety` scales every margin: 1 is the
  // proven one, 0 never asks libsvm (tests of the fast path alone), infinity always does. Throws
  // sasl::Error for a model OneVsOne refuses.
  BatchedSvm(const svm_model* model, int dim, double safety = 1);
  // With support vectors stored once for several models that predict the same rows (the two
  // wrists' SVMs share most of theirs): index[s] is this model's vector s in `columns`.
  BatchedSvm(const svm_model* model, int dim, double safety, std::shared_ptr<const SupportVectorColumns> columns,
             std::vector<int> index);
  ~BatchedSvm();
  BatchedSvm(BatchedSvm&&) noexcept;
  BatchedSvm& operator=(BatchedSvm&&) noexcept;

  const OneVsOne& ovo() const;

  struct Result {
    std::vector<int> winner;            // per row: index into ovo().labels of libsvm's answer
    std::vector<double> probabilities;  // n x nr_class (labels order) when probabilities were computed
    int libsvm_rows = 0;                // rows handed to libsvm (too close to call)
  };
  // features: n rows of dim floats. Cells as svm_predict, or with `with_probabilities` (and a model
  // with probability information) as svm_predict_probability. Safe to call from several threads.
  Result predict(const float* features, int n, bool with_probabilities) const;
  // The same with the rows' dot products already computed, one block per 8 rows (a null entry:
  // computed here), for classifiers that share `columns` between models.
  Result predict(const float* features, int n, bool with_probabilities, const std::vector<const RowBlock*>* blocks) const;

  // The fast path's decision values and their bounds (|ours - libsvm's| <= bound), n x npairs each.
  void decision_values(const float* features, int n, std::vector<double>& dec, std::vector<double>& bound) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Both wrists of a WristModel through BatchedSvm: what make_cpu_classifier returns.
std::unique_ptr<Classifier> make_batched_classifier(const WristModel& model, double safety = 1);

}  // namespace sasl
