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

  ~GpuClassifier() override {
    if (stream_) {
      cudaSetDevice(device_);
      cudaStreamSynchronize(stream_);
      cudaStreamDestroy(stream_);  // no throwing from a destructor
    }
  }
  GpuClassifier(const GpuClassifier&) = delete;
  GpuClassifier& operator=(const GpuClassifier&) = delete;

  std::string name() const override { return "GPU SVM (CUDA device " + std::to_string(device_) + ")"; }
  std::vector<std::string> warnings() const override {
    std::vector<std::string> all;
    for (const GpuSvm* svm : {&right_, &left_})
      for (const std::string& w : svm->warnings()) all.push_back((svm == &right_ ? "right wrist " : "left wrist ") + w);
    return all;
  }

  std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) override {
    if (n < 0 || (n > 0 && !features)) throw Error("predict: no features");
    std::vector<WristPrediction> out(static_cast<size_t>(n));
    if (n == 0) return out;
    SASL_CUDA_CHECK(cudaSetDevice(device_));
    if (!stream_) {
      // A stream of its own: the classifier runs on a thread beside the extraction
      // (classify_beside_extraction), and its work must neither wait for nor hold up the frames'.
      cudaStream_t s = nullptr;  // kept only once made
      SASL_CUDA_CHECK(cudaStreamCreateWithFlags(&s, cudaStreamNonBlocking));
      stream_ = s;
      right_.set_stream(stream_);
      left_.set_stream(stream_);
    }
    wrist(right_, features, n, with_probabilities, out, true);
    wrist(left_, features, n, with_probabilities, out, false);
    return out;
  }

 private:
  void wrist(GpuSvm& svm, const float* features, int n, bool with_probabilities, std::vector<WristPrediction>& out,
             bool right) {
    std::vector<double> p;
    const bool probabilities = with_probabilities && svm.has_probability();
    const std::vector<int> cells =
        probabilities ? svm.predict_probability(features, n, dim_, p) : svm.predict(features, n, dim_);
    const int k = svm.nr_class();
    for (int r = 0; r < n; ++r) {
      WristPrediction& w = out[static_cast<size_t>(r)];
      set_wrist_result(cells[static_cast<size_t>(r)], probabilities ? &p[static_cast<size_t>(r) * k] : nullptr,
                       svm.labels().data(), k, cell_count_, right ? w.right_cell : w.left_cell,
                       right ? w.right_conf : w.left_conf, right ? w.right_prob : w.left_prob);
    }
  }

  int device_, dim_, cell_count_;
  GpuSvm right_, left_;
  cudaStream_t stream_ = nullptr;
};

}  // namespace

std::unique_ptr<Classifier> make_gpu_classifier(const WristModel& model, int device) {
  return std::make_unique<GpuClassifier>(model, device);
}

}  // namespace cuda
}  // namespace sasl
