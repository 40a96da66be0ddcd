// The grid search (sasl/grid_search.hpp): its cross-validation is libsvm's svm_cross_validation (the
// same folds from glibc's rand(), the same predictions) on both paths, the precomputed-kernel path
// chooses what the plain RBF path chooses, and svm-train -v (when installed) reports the same
// accuracies for the libsvm text it writes.
#include <gtest/gtest.h>
#include <svm.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "sasl/error.hpp"
#include "sasl/grid_search.hpp"
#include "svm_handle.hpp"
#include "svm_test_data.hpp"

namespace {

using namespace svm_test_data;
namespace fs = std::filesystem;

struct Labelled {
  sasl::SparseRows rows;
  std::vector<double> labels;
};

// Labels first appear in decreasing order (libsvm orders classes by first appearance, not value).
Labelled labelled(int classes, int per_class, unsigned seed, int blob = 5) {
  const Data d = make_data(classes, per_class, seed, blob);
  Labelled out;
  for (size_t i = 0; i < d.x.size(); ++i) {
    out.rows.add_row(d.x[i].data(), kDim);
    out.labels.push_back(1000 - d.labels[i]);
  }
  return out;
}

// svm_cross_validation itself, from rand()'s initial state, as a fresh svm-train process has it.
std::vector<double> libsvm_cross_validation(const Labelled& d, double C, double gamma, int folds) {
  std::vector<std::vector<svm_node>> nodes;
  std::vector<svm_node*> x;
  for (size_t r = 0; r < d.rows.size(); ++r) {
    std::vector<svm_node> row;
    for (size_t e = d.rows.start[r]; e < d.rows.start[r + 1]; ++e) row.push_back({d.rows.index[e], d.rows.value[e]});
    row.push_back({-1, 0});
    nodes.push_back(std::move(row));
  }
  for (auto& n : nodes) x.push_back(n.data());
  std::vector<double> y = d.labels;
  svm_problem prob{static_cast<int>(y.size()), y.data(), x.data()};
  svm_parameter par{};
  par.svm_type = C_SVC;
  par.kernel_type = RBF;
  par.gamma = gamma;
  par.C = C;
  par.cache_size = 200;
  par.eps = 1e-3;
  par.shrinking = 1;
  std::vector<double> target(y.size());
  sasl::LibsvmOutputScope::install();  // libsvm's printing off on this thread (no scope)
  std::srand(1);
  svm_cross_validation(&prob, &par, folds, target.data());
  return target;
}

int count_equal(const std::vector<double>& a, const std::vector<double>& b) {
  int same = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) same += a[i] == b[i];
  return same;
}

std::string temp_path(const std::string& name) {
  return (fs::temp_directory_path() / ("sasl_grid_" + std::to_string(getpid()) + "_" + name)).string();
}

}  // namespace

TEST(GridSearch, CrossValidationIsLibsvmsOnBothPaths) {
  const Labelled d = labelled(5, 9, 1);
  const sasl::SvmParams svm;
  for (const auto& [C, gamma, folds] : {std::tuple{8.0, 0.05, 3}, std::tuple{0.5, 0.5, 5}, std::tuple{2048.0, 0.001, 4},
                                        std::tuple{1.0, 0.05, 100}}) {  // 100 folds > 45 rows: leave-one-out
    const std::vector<double> theirs = libsvm_cross_validation(d, C, gamma, folds);
    const std::vector<double> rbf = sasl::cross_validation_predictions(d.rows, d.labels, svm, C, gamma, folds, false);
    const std::vector<double> pre = sasl::cross_validation_predictions(d.rows, d.labels, svm, C, gamma, folds, true);
    const int n = static_cast<int>(d.labels.size());
    EXPECT_EQ(count_equal(rbf, theirs), n) << "C=" << C << " gamma=" << gamma << " folds=" << folds;
    EXPECT_EQ(count_equal(pre, theirs), n) << "C=" << C << " gamma=" << gamma << " folds=" << folds;
    // Not trivially equal: the predictions are not all right.
    if (gamma == 0.5) EXPECT_LT(count_equal(theirs, d.labels), n);
  }
}

TEST(GridSearch, PrecomputedKernelChoosesWhatThePlainPathChooses) {
  const Labelled d = labelled(6, 10, 2, 9);
  sasl::GridSearch search;
  search.log2c_begin = -3, search.log2c_end = 9, search.log2c_step = 4;
  search.log2g_begin = 1, search.log2g_end = -11, search.log2g_step = -3;
  search.folds = 4;
  search.threads = 2;
  std::vector<std::string> log;
  const sasl::GridSearchResult pre =
      sasl::grid_search(d.rows, d.labels, {}, search, "test", [&](const std::string& l) { log.push_back(l); });
  search.kernel_memory_mb = 0;
  search.threads = 3;
  const sasl::GridSearchResult rbf = sasl::grid_search(d.rows, d.labels, {}, search, "test", nullptr);
  EXPECT_TRUE(pre.precomputed_kernel);
  EXPECT_FALSE(rbf.precomputed_kernel);
  ASSERT_EQ(pre.points.size(), 20u);
  ASSERT_EQ(rbf.points.size(), pre.points.size());
  bool differ = false;
  for (size_t i = 0; i < pre.points.size(); ++i) {
    EXPECT_EQ(pre.points[i].log2c, rbf.points[i].log2c);
    EXPECT_EQ(pre.points[i].log2g, rbf.points[i].log2g);
    EXPECT_EQ(pre.points[i].accuracy, rbf.points[i].accuracy) << i;
    differ |= pre.points[i].accuracy != pre.points[0].accuracy;
  }
  EXPECT_TRUE(differ) << "every pair cross-validates alike: the test shows nothing";
  EXPECT_EQ(pre.log2c, rbf.log2c);
  EXPECT_EQ(pre.log2g, rbf.log2g);
  EXPECT_EQ(pre.accuracy, rbf.accuracy);
  for (const auto& p : pre.points) EXPECT_LE(p.accuracy, pre.accuracy);
  // grid.py's first job: the middles of both ranges; one log line per job, in job order.
  EXPECT_EQ(pre.points[0].log2c, 5);
  EXPECT_EQ(pre.points[0].log2g, -5);
  int lines = 0;
  for (const auto& l : log) lines += l.find("] log2c=") != std::string::npos;
  EXPECT_EQ(lines, 20);
  EXPECT_NE(log.front().find("kernel precomputed"), std::string::npos) << log.front();
}

TEST(GridSearch, SvmTrainReportsTheSameAccuracyOnTheWrittenData) {
  // svm-train -v on the libsvm text written here: the folds of a fresh svm-train process.
  if (!fs::exists("/usr/bin/svm-train")) GTEST_SKIP() << "svm-train not installed (Debian libsvm-tools)";
  const Labelled d = labelled(4, 10, 3);
  const std::string path = temp_path("data.txt");
  sasl::write_libsvm_data(path, d.rows, d.labels);
  sasl::SparseRows back;
  std::vector<double> back_labels;
  sasl::read_libsvm_data(path, back, back_labels);
  EXPECT_EQ(back.start, d.rows.start);
  EXPECT_EQ(back.index, d.rows.index);
  EXPECT_EQ(back.value, d.rows.value);  // the same doubles
  EXPECT_EQ(back_labels, d.labels);
  for (const auto& [C, gamma] : {std::pair{8.0, 0.05}, std::pair{0.25, 0.4}}) {
    const std::vector<double> ours = sasl::cross_validation_predictions(d.rows, d.labels, {}, C, gamma, 3, true);
    char ours_rate[32];
    std::snprintf(ours_rate, sizeof ours_rate, "%g%%", 100.0 * count_equal(ours, d.labels) / d.labels.size());
    char cmd[512];
    std::snprintf(cmd, sizeof cmd, "/usr/bin/svm-train -q -v 3 -c %.17g -g %.17g -m 200 '%s' 2>&1", C, gamma,
                  path.c_str());
    std::FILE* f = popen(cmd, "r");
    ASSERT_NE(f, nullptr);
    std::string out;
    char buf[256];
    while (std::fgets(buf, sizeof buf, f)) out += buf;
    pclose(f);
    EXPECT_NE(out.find(std::string("Cross Validation Accuracy = ") + ours_rate), std::string::npos)
        << "ours " << ours_rate << ", svm-train: " << out;
  }
  fs::remove(path);
}

TEST(GridSearch, LibsvmTextErrorsNameTheLine) {
  const std::string path = temp_path("bad.txt");
  const std::pair<std::string, const char*> bad[] = {
      {"1 1:0.5\n2 3:0.1 2:0.2\n", "line 2"}, {"1 1:0.5\n\n", "line 2"}, {"x 1:1\n", "line 1"},
      {"1 1:0,5\n", "line 1"},                {"1 0:1\n", "line 1"},    {"", "no rows"}};
  for (const auto& [text, where] : bad) {
    std::ofstream(path) << text;
    sasl::SparseRows rows;
    std::vector<double> labels;
    try {
      sasl::read_libsvm_data(path, rows, labels);
      ADD_FAILURE() << "accepted '" << text << "'";
    } catch (const sasl::Error& e) {
      EXPECT_NE(std::string(e.what()).find(where), std::string::npos) << e.what();
    }
  }
  std::ofstream(path) << "3 1:0.25 7:1e-3\t9:0 \n-1\n";
  sasl::SparseRows rows;
  std::vector<double> labels;
  sasl::read_libsvm_data(path, rows, labels);
  EXPECT_EQ(labels, (std::vector<double>{3, -1}));
  EXPECT_EQ(rows.index, (std::vector<int>{1, 7, 9}));
  EXPECT_EQ(rows.value, (std::vector<double>{0.25, 1e-3, 0}));  // svm-train keeps an explicit zero
  EXPECT_EQ(rows.start, (std::vector<size_t>{0, 3, 3}));
  fs::remove(path);
}

TEST(GridSearch, RefusesBadInput) {
  const Labelled d = labelled(2, 3, 4);
  sasl::GridSearch search;
  search.folds = 1;
  EXPECT_THROW(sasl::grid_search(d.rows, d.labels, {}, search, "t", nullptr), sasl::Error);
  search.folds = 3;
  search.log2c_step = -1;
  EXPECT_THROW(sasl::grid_search(d.rows, d.labels, {}, search, "t", nullptr), sasl::Error);
  search.log2c_step = 2;
  std::vector<double> short_labels(d.labels.begin(), d.labels.end() - 1);
  EXPECT_THROW(sasl::grid_search(d.rows, short_labels, {}, search, "t", nullptr), sasl::Error);
}
