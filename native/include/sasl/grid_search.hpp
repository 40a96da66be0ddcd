// Cross-validated grid search over (log2 C, log2 gamma) for one C-SVC RBF SVM, the way libsvm's
// grid.py runs it: the same (C, gamma) jobs in the same order, the folds `svm-train -v` makes
// (libsvm's stratified assignment, shuffled with glibc's rand() from its initial seed, as in every
// fresh svm-train process), the same training sets in the same row order, and grid.py's rule for
// the best. So it reports svm-train's cross-validation accuracies and chooses grid.py's (C, gamma).
// `sasl train --grid-search` runs it per wrist; `sasl grid-search` runs it on one data set.
//
// Faster than grid.py: while the kernel matrices fit in GridSearch::kernel_memory_mb, the kernel
// is computed once per gamma (the pairwise products once for all gammas) and shared by every C and
// fold through libsvm's precomputed-kernel mode; the values are libsvm's own, bit for bit (its
// training form x_i^2 + x_j^2 - 2 x_i.x_j, and its prediction form sum (x_ik - x_jk)^2 for the
// held-out rows), so every fold trains and predicts exactly as svm-train would. Larger problems
// take the plain RBF path (libsvm computing its kernel itself), with the same results.
#pragma once
#include <string>
#include <vector>

#include "sasl/model.hpp"

namespace sasl {

// Rows as libsvm sees them: per row the non-zero features, 1-based indices in increasing order.
struct SparseRows {
  std::vector<size_t> start{0};  // row r is [start[r], start[r + 1])
  std::vector<int> index;
  std::vector<double> value;

  size_t size() const { return start.size() - 1; }
  void add_row(const float* features, int n);  // zeros left out
};

// libsvm's text format ("label index:value ..."), read as svm-train reads it (strtod, so the
// values are the same doubles). Throws sasl::Error naming the line for anything svm-train refuses.
void read_libsvm_data(const std::string& path, SparseRows& rows, std::vector<double>& labels);
// Written with 17 significant digits, so that svm-train and grid.py read back exactly these
// doubles (a temporary file, then renamed).
void write_libsvm_data(const std::string& path, const SparseRows& rows, const std::vector<double>& labels);

struct GridPointResult {
  double log2c = 0, log2g = 0;
  double accuracy = 0;  // percent, as svm-train -v prints it
};

struct GridSearchResult {
  double log2c = 0, log2g = 0, accuracy = -1;  // the best, by grid.py's rule
  std::vector<GridPointResult> points;          // every job, in grid.py's order
  int folds = 0;                                // as run (more folds than samples: leave-one-out)
  bool precomputed_kernel = false;              // the shared-kernel path ran (else plain RBF)
  double seconds = 0;
};

// Runs the search over `search`'s ranges (search.enabled and search.subsample are not looked at;
// svm.eps, cache_mb and shrinking are used as svm-train's -e, -m and -h). Logs one line per job, in
// job order, prefixed with "grid search, " + what. Throws sasl::Error for bad ranges or folds.
GridSearchResult grid_search(const SparseRows& rows, const std::vector<double>& labels, const SvmParams& svm,
                             const GridSearch& search, const std::string& what, const LogFn& log);

// One (C, gamma) of the search on its own: the label predicted for every row by the model trained
// without its fold, as svm_cross_validation's `target` (single-threaded; for tests and checks).
std::vector<double> cross_validation_predictions(const SparseRows& rows, const std::vector<double>& labels,
                                                 const SvmParams& svm, double C, double gamma, int folds,
                                                 bool precomputed_kernel);

// The bytes the precomputed-kernel path holds for n samples (compared with kernel_memory_mb).
double precomputed_kernel_bytes(size_t n);

}  // namespace sasl
