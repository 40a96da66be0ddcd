// The model artefact: both wrist SVMs (libsvm C-SVC, RBF) plus the extraction and grid parameters
// they were trained with and a format version (docs/design.md, "Classification"). One file,
// `.saslmodel`.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "sasl/grid.hpp"
#include "sasl/signer.hpp"
#include "sasl/params.hpp"

struct svm_model;  // libsvm

namespace sasl {

constexpr int kModelFormatVersion = 1;

struct SvmParams {
  double C = 512;            // thesis grid-search result
  double gamma = 0.000122;   // thesis grid-search result
  bool probability = true;   // libsvm -b 1: per-frame confidence
  double cache_mb = 200;
  double eps = 1e-3;
  bool shrinking = true;
};

struct GridSearch {
  bool enabled = false;
  double log2c_begin = -5, log2c_end = 15, log2c_step = 2;   // libsvm grid.py's defaults
  double log2g_begin = 3, log2g_end = -15, log2g_step = -2;
  int folds = 5;
  int threads = 0;  // 0 = all cores
  // Search on every Nth training sample only (1 = all); the final fit uses every sample. Training
  // time grows about with the square of the sample count, and consecutive frames are nearly alike.
  int subsample = 1;
  // The kernel is computed once per gamma and shared by every C and fold while its tables take at
  // most this much memory (32 bytes x samples^2: 2,000 samples take 122 MB, the default allows
  // 8,191); larger problems, or 0, take the plain RBF path. Same results either way (grid_search.hpp).
  double kernel_memory_mb = 2048;
};

struct WristPrediction {
  int right_cell = 0, left_cell = 0;    // 1..cell_count
  float right_conf = 0, left_conf = 0;  // probability of the chosen cell (0 without probability models)
  std::vector<double> right_prob, left_prob;  // per cell 1..cell_count (index cell-1); empty without
};

// One wrist's answer from an SVM, as every classifier reports it: cell = label (checked against
// 1..cell_count: sasl::Error otherwise, since a model's grid is a public field a caller may have
// changed); with class_probabilities (nr_class values in `labels` order) the per-cell
// probabilities and the chosen cell's as conf, else conf 0 and prob empty.
void set_wrist_result(long label, const double* class_probabilities, const int* labels, int nr_class, int cell_count,
                      int& cell, float& conf, std::vector<double>& prob);

class SvmHandle;  // owns one svm_model and the training data it points into

class WristModel {
 public:
  WristModel();
  ~WristModel();
  WristModel(WristModel&&) noexcept;
  WristModel& operator=(WristModel&&) noexcept;

  static WristModel load(const std::string& path);  // throws sasl::Error (missing, corrupt, version)
  // The same checks on a file's bytes already in memory; `name` stands for the file in messages.
  static WristModel load_from_memory(std::string_view data, const std::string& name);
  // Temp file, then rename; compressed: gzip (load reads either).
  void save(const std::string& path, bool compressed = false) const;

  WristPrediction predict(const std::vector<float>& features, bool with_probabilities = true) const;

  ExtractionParams extraction;
  GridParams grid;
  SvmParams svm_right, svm_left;  // what each SVM was trained with (grid search may differ per wrist)
  std::string info;               // free text: training data, date, accuracy
  SignerExemplars signer;         // empty unless calibrated to one signer (sasl/signer.hpp)

  int feature_size() const { return extraction.feature_width * extraction.feature_height; }
  int support_vectors_right() const;
  int support_vectors_left() const;
  bool has_probabilities() const;  // both SVMs carry libsvm's probability model (-b 1)
  const svm_model* right() const;
  const svm_model* left() const;

  // For training (train.cpp) only.
  void set_svms(std::unique_ptr<SvmHandle> right, std::unique_ptr<SvmHandle> left);

 private:
  std::unique_ptr<SvmHandle> right_, left_;
};

// Both wrists' cells for a batch of feature vectors: what a backend predicts with
// (Backend::make_classifier). Cells equal WristModel::predict's on each row, probabilities to
// rounding.
class Classifier {
 public:
  virtual ~Classifier() = default;
  virtual std::string name() const = 0;  // for reports: "batched SVM (CPU)", "libsvm (CPU)", "GPU SVM (...)"
  // features: n rows of feature_size() floats each (feature_vector(): [0,1], row-major). Returns n
  // predictions. Throws sasl::Error (a cell outside the grid, a model without SVMs, a device error).
  virtual std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) = 0;
  // What it had to change to carry on (GPU: fewer rows at once after running out of device
  // memory), one line each; empty when nothing was.
  virtual std::vector<std::string> warnings() const { return {}; }
};

// The host classifier (the CPU backend's): both SVMs evaluated for a batch of rows at once with a
// sparse kernel product, libsvm's cells on every row (rows too close to call go to libsvm itself)
// and libsvm's probabilities to rounding (native/src/batched_svm.hpp). The model must outlive it.
std::unique_ptr<Classifier> make_cpu_classifier(const WristModel& model);

// libsvm itself, through WristModel::predict row by row: the reference the host classifier is
// tested and benchmarked against. The model must outlive it.
std::unique_ptr<Classifier> make_libsvm_classifier(const WristModel& model);

// One labelled frame for training: features (0..255, feature_height x feature_width) and cells.
struct TrainingSample {
  std::vector<float> features;  // [0,1], size feature_size
  int right_cell = 0, left_cell = 0;
};

struct TrainReport {
  double right_cv_accuracy = -1, left_cv_accuracy = -1;  // percent, when grid search ran
  double seconds = 0;
};

using LogFn = std::function<void(const std::string&)>;

// Trains both SVMs. Checks parameters with svm_check_parameter first; libsvm's printing goes to log.
WristModel train_model(const std::vector<TrainingSample>& samples, const ExtractionParams& extraction,
                       const GridParams& grid, const SvmParams& svm, const GridSearch& search,
                       const LogFn& log, TrainReport* report = nullptr);

}  // namespace sasl
