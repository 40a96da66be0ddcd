// Private to model.cpp and train.cpp: ownership of libsvm models, and where libsvm's printing goes.
#pragma once
#include <svm.h>

#include <memory>
#include <string>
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
