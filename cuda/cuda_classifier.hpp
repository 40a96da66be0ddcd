// The CUDA backend's wrist classifier: both SVMs of a WristModel evaluated on the GPU (svm_gpu.hpp),
// a batch of frames per call, with libsvm's answers. Host-only header (no CUDA headers).
#pragma once
#include <memory>

#include "sasl/model.hpp"

namespace sasl {
namespace cuda {

// Copies the model's support vectors to device `device` on the first prediction. Throws sasl::Error
// for a model without SVMs or one the GPU SVM cannot run (not C-SVC RBF).
std::unique_ptr<Classifier> make_gpu_classifier(const WristModel& model, int device = 0);

}  // namespace cuda
}  // namespace sasl
