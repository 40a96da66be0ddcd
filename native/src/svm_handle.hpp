// Private to model.cpp, train.cpp and grid_search.cpp: ownership of libsvm models, the training
// parameters, and where libsvm's printing goes.
#pragma once
#include <svm.h>

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "sasl/model.hpp"

namespace sasl {

// Owns one svm_model. A model from svm_load_model owns its support vectors; a model from svm_train
// points into the training problem's nodes instead, so the handle keeps those nodes alive (shared,
// because both wrists are trained on the same feature vectors).
class SvmHandle {
 public:
  explicit SvmHandle(svm_model* loaded) : model_(loaded) {}
  SvmHandle(svm_model* trained, std::shared_ptr<const std::vector<svm_node>> training_nodes)
      : model_(trained), training_nodes_(std::move(training_nodes)) {}
  ~SvmHandle() { svm_free_and_destroy_model(&model_); }
  SvmHandle(const SvmHandle&) = delete;
  SvmHandle& operator=(const SvmHandle&) = delete;

  const svm_model* get() const { return model_; }

 private:
  svm_model* model_;
  std::shared_ptr<const std::vector<svm_node>> training_nodes_;
};

// libsvm's text form of a model and back (svm_save_model / svm_load_model through an in-memory
// file, one at a time: both switch the process locale). From text, the model owns its vectors;
// nullptr when libsvm cannot read the text (it is not checked: for text sasl itself wrote).
std::string svm_model_to_text(const svm_model* model);
svm_model* svm_model_from_text(std::string_view text);
// The model files' reader: the text checked as a model section (sasl::Error if it is not one), then
// the svm_model svm_load_model would give, built without libsvm's reader (no lock; faster).
svm_model* svm_model_from_checked_text(std::string_view text, int feature_size, int cell_count);

// The C-SVC RBF parameters sasl trains with (libsvm's svm-train defaults for everything else).
inline svm_parameter make_svm_parameter(const SvmParams& p, double C, double gamma, bool probability) {
  svm_parameter par{};
  par.svm_type = C_SVC;
  par.kernel_type = RBF;
  par.degree = 3;
  par.gamma = gamma;
  par.coef0 = 0;
  par.cache_size = p.cache_mb;
  par.eps = p.eps;
  par.C = C;
  par.nr_weight = 0;
  par.weight_label = nullptr;
  par.weight = nullptr;
  par.nu = 0.5;
  par.p = 0.1;
  par.shrinking = p.shrinking ? 1 : 0;
  par.probability = probability ? 1 : 0;
  return par;
}

// libsvm prints through one process-wide function pointer. While an instance lives, whatever
// libsvm prints on *this thread* goes to `log` as whole lines (each ending in '\n'); with an empty
// `log` it is dropped. Once install() has run, threads without a scope print nothing (libsvm's
// default is stdout, which the CLI may be writing results to). Per thread, so that parallel
// training jobs neither interleave nor clobber each other's destination.
class LibsvmOutputScope {
 public:
  static void install();  // idempotent; call before the first libsvm call that may print
  explicit LibsvmOutputScope(LogFn log);
  ~LibsvmOutputScope();  // flushes a last unterminated line
  LibsvmOutputScope(const LibsvmOutputScope&) = delete;
  LibsvmOutputScope& operator=(const LibsvmOutputScope&) = delete;

  void add(const char* text);

 private:
  LogFn log_;
  std::string pending_;  // text after the last newline
  LibsvmOutputScope* outer_;
};

}  // namespace sasl
