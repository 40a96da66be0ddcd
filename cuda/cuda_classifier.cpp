// The GPU wrist classifier (cuda_classifier.hpp): two GpuSvm, the cells and probabilities mapped
// onto the grid as WristModel::predict does (model.cpp, predict_wrist).
#include "cuda_classifier.hpp"

#include <cmath>
#include <string>
#include <vector>

#include "cuda_check.cuh"
#include "sasl/error.hpp"
#include "svm_gpu.hpp"

namespace sasl {
namespace cuda {

namespace {

const svm_model* checked_svm(const svm_model* m) {
  if (!m) throw Error("predict: the model has no trained SVMs");
  return m;
}

class GpuClassifier final : public Classifier {
 public:
  GpuClassifier(const WristModel& model, int device)
      : device_(device),
        dim_(model.feature_size()),
        cell_count_(model.grid.cell_count()),
        right_(checked_svm(model.right()), model.feature_size()),
        left_(checked_svm(model.left()), model.feature_size()) {}

  std::string name() const override { return "GPU SVM (CUDA device " + std::to_string(device_) + ")"; }

  std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) override {
    if (n < 0 || (n > 0 && !features)) throw Error("predict: no features");
    std::vector<WristPrediction> out(static_cast<size_t>(n));
    if (n == 0) return out;
    SASL_CUDA_CHECK(cudaSetDevice(device_));
    wrist(right_, features, n, with_probabilities, out, true);
    wrist(left_, features, n, with_probabilities, out, false);
    return out;
  }

 private:
  int checked(int label) const {
    if (label < 1 || label > cell_count_)
      throw Error("the model predicts cell " + std::to_string(label) + ", outside its grid's 1.." +
                  std::to_string(cell_count_));
    return label;
  }

  void wrist(GpuSvm& svm, const float* features, int n, bool with_probabilities, std::vector<WristPrediction>& out,
             bool right) {
    if (with_probabilities && svm.has_probability()) {
      std::vector<double> p;
      const std::vector<int> cells = svm.predict_probability(features, n, dim_, p);
      const int k = svm.nr_class();
      const std::vector<int>& labels = svm.labels();
      for (int r = 0; r < n; ++r) {
        WristPrediction& w = out[static_cast<size_t>(r)];
        int& cell = right ? w.right_cell : w.left_cell;
        float& conf = right ? w.right_conf : w.left_conf;
        std::vector<double>& prob = right ? w.right_prob : w.left_prob;
        cell = checked(cells[static_cast<size_t>(r)]);
        prob.assign(static_cast<size_t>(cell_count_), 0.0);
        for (int j = 0; j < k; ++j)
          prob[static_cast<size_t>(checked(labels[static_cast<size_t>(j)]) - 1)] = p[static_cast<size_t>(r) * k + j];
        conf = static_cast<float>(prob[static_cast<size_t>(cell - 1)]);
      }
    } else {
      const std::vector<int> cells = svm.predict(features, n, dim_);
      for (int r = 0; r < n; ++r) {
        WristPrediction& w = out[static_cast<size_t>(r)];
        (right ? w.right_cell : w.left_cell) = checked(cells[static_cast<size_t>(r)]);
        (right ? w.right_conf : w.left_conf) = 0;
        (right ? w.right_prob : w.left_prob).clear();
      }
    }
  }

  int device_, dim_, cell_count_;
  GpuSvm right_, left_;
};

}  // namespace

std::unique_ptr<Classifier> make_gpu_classifier(const WristModel& model, int device) {
  return std::make_unique<GpuClassifier>(model, device);
}

}  // namespace cuda
}  // namespace sasl
