// The batched CPU SVM (native/src/batched_svm.hpp) against libsvm's svm_predict / svm_predict_values
// / svm_predict_probability: cells identical on every row, decision values within the bound the
// batched SVM proves for them, probabilities to rounding, and the shared port of libsvm's vote and
// probabilities (svm_ovo.hpp) bit for bit on libsvm's decision values; and the bundled default
// model on the features of a real clip (its speed against libsvm: the Bench test and `sasl bench
// --model M`). Prints one line per model:
//
//   [batched svm] WHAT: K classes, L SVs, N rows: cells a/N (with probabilities b/N) equal libsvm's,
//   handed to libsvm c (d), fast path alone e/N, max |dec diff| f (max diff/bound g), max |p diff| h
#include <gtest/gtest.h>
#include <svm.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "batched_svm.hpp"
#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "svm_test_data.hpp"
#include "test_paths.hpp"
#include "test_paths.hpp"

namespace {

using namespace svm_test_data;
using sasl::BatchedSvm;
namespace fs = std::filesystem;

constexpr double kInf = std::numeric_limits<double>::infinity();

// What the comparison with libsvm found; the expectations are checked inside.
struct Agreement {
  int rows = 0, cells = 0, cells_p = 0, fast_cells = 0, libsvm_rows = 0, libsvm_rows_p = 0;
  double dec_diff = 0, dec_ratio = 0, p_diff = 0;
};

Agreement compare_with_libsvm(const svm_model* model, const std::vector<float>& q, const std::string& what) {
  const int n = static_cast<int>(q.size() / kDim);
  const BatchedSvm svm(model, kDim), fast_only(model, kDim, 0), libsvm_only(model, kDim, kInf);
  const sasl::OneVsOne& o = svm.ovo();
  const int k = o.nr_class, pairs = o.npairs;
  Agreement a;
  a.rows = n;

  std::vector<double> dec, bound;
  svm.decision_values(q.data(), n, dec, bound);
  const BatchedSvm::Result cells = svm.predict(q.data(), n, false), with_p = svm.predict(q.data(), n, true);
  const BatchedSvm::Result fast = fast_only.predict(q.data(), n, false), fast_p = fast_only.predict(q.data(), n, true);
  const BatchedSvm::Result exact = libsvm_only.predict(q.data(), n, false),
                           exact_p = libsvm_only.predict(q.data(), n, true);
  a.libsvm_rows = cells.libsvm_rows;
  a.libsvm_rows_p = with_p.libsvm_rows;
  EXPECT_EQ(fast.libsvm_rows, 0);
  EXPECT_EQ(fast_p.libsvm_rows, 0);
  EXPECT_EQ(exact.libsvm_rows, k > 1 ? n : 0);
  EXPECT_EQ(with_p.probabilities.empty(), !o.probability || k == 1 ? !o.probability : false);

  for (int r = 0; r < n; ++r) {
    const std::vector<svm_node> x = sparse(q.data() + static_cast<size_t>(r) * kDim);
    std::vector<double> theirs(static_cast<size_t>(std::max(pairs, 1)));
    svm_predict_values(model, x.data(), theirs.data());
    for (int p = 0; p < pairs; ++p) {
      const size_t i = static_cast<size_t>(r) * pairs + p;
      const double diff = std::fabs(dec[i] - theirs[p]);
      a.dec_diff = std::max(a.dec_diff, diff);
      a.dec_ratio = std::max(a.dec_ratio, diff / bound[i]);
      EXPECT_LE(diff, bound[i]) << what << ": row " << r << " pair " << p << ": the bound does not hold";
    }
    const int label = static_cast<int>(svm_predict(model, x.data()));
    // The shared port of libsvm's post-processing, on libsvm's own decision values: libsvm's bits.
    EXPECT_EQ(o.labels[o.vote(theirs.data())], label) << what << ": row " << r;
    if (o.probability) {
      std::vector<double> ported(static_cast<size_t>(k)), tp(static_cast<size_t>(k));
      const int best = o.probability_estimates(theirs.data(), ported.data());
      EXPECT_EQ(o.labels[best], static_cast<int>(svm_predict_probability(model, x.data(), tp.data()))) << what;
      for (int c = 0; c < k; ++c) EXPECT_TRUE(bits_equal(ported[c], tp[c])) << what << ": row " << r << " class " << c;
    }
    a.cells += o.labels[cells.winner[r]] == label;
    a.fast_cells += o.labels[fast.winner[r]] == label;
    EXPECT_EQ(o.labels[exact.winner[r]], label) << what << ": row " << r;
    std::vector<double> tp(static_cast<size_t>(k));
    const int label_p = static_cast<int>(svm_predict_probability(model, x.data(), tp.data()));
    a.cells_p += o.labels[with_p.winner[r]] == label_p;
    EXPECT_EQ(o.labels[exact_p.winner[r]], label_p) << what << ": row " << r;
    if (!with_p.probabilities.empty()) {
      for (int c = 0; c < k; ++c) {
        const size_t i = static_cast<size_t>(r) * k + c;
        a.p_diff = std::max(a.p_diff, std::fabs(with_p.probabilities[i] - tp[c]));
        EXPECT_TRUE(bits_equal(exact_p.probabilities[i], tp[c])) << what << ": row " << r << " class " << c;
      }
    }
  }
  std::printf("[batched svm] %s: %d classes, %d SVs, %d rows: cells %d/%d (with probabilities %d/%d) equal libsvm's, "
              "handed to libsvm %d (%d), fast path alone %d/%d, max |dec diff| %.3g (max diff/bound %.3g), "
              "max |p diff| %.3g\n",
              what.c_str(), k, o.l, n, a.cells, n, a.cells_p, n, a.libsvm_rows, a.libsvm_rows_p, a.fast_cells, n,
              a.dec_diff, a.dec_ratio, a.p_diff);
  EXPECT_EQ(a.cells, n) << what;
  EXPECT_EQ(a.cells_p, n) << what;
  EXPECT_GE(a.fast_cells, 0.999 * n) << what;  // the bound is seldom needed
  EXPECT_LT(a.p_diff, 1e-9) << what;
  return a;
}

// The processed frames' feature rows of a clip, extracted with the model's settings on the CPU.
std::vector<float> clip_features(const std::string& path, const sasl::WristModel& model) {
  sasl::AnalysisOptions o;
  o.keep_features = true;
  const sasl::AnalysisResult r = sasl::analyse_video(path, model.extraction, nullptr, o);
  std::vector<float> rows;
  for (const auto& f : r.frames)
    if (f.features.processed && !f.features.features.empty()) {
      const std::vector<float> v = sasl::feature_vector(f.features.features);
      rows.insert(rows.end(), v.begin(), v.end());
    }
  return rows;
}

}  // namespace

TEST(BatchedSvm, MultiClassWithProbabilitiesMatchesLibsvm) {
  const Data d = make_data(7, 12, 1);
  Trained t(d.x, d.labels, 8, 0.05, true);
  ASSERT_NE(t.model, nullptr);
  compare_with_libsvm(t.model, queries(7, 300, 2), "7 classes");
  // The training vectors themselves (distance 0 to a support vector).
  std::vector<float> train;
  for (const auto& v : d.x) train.insert(train.end(), v.begin(), v.end());
  compare_with_libsvm(t.model, train, "7 classes, training rows");
}

TEST(BatchedSvm, ThesisParametersOnLargeBlobsMatchLibsvm) {
  // C = 512, gamma = 0.000122 (the thesis's grid-search result) on large blobs, as in real use.
  const Data d = make_data(5, 10, 3, 15);
  Trained t(d.x, d.labels, 512, 0.000122, true);
  compare_with_libsvm(t.model, queries(5, 200, 4, 15), "thesis parameters");
}

TEST(BatchedSvm, TwoClassesOneClassAndNoProbabilitiesMatchLibsvm) {
  const Data two = make_data(2, 15, 5);
  Trained with_p(two.x, two.labels, 8, 0.05, true);
  compare_with_libsvm(with_p.model, queries(2, 100, 6), "2 classes");
  Trained without_p(two.x, two.labels, 8, 0.05, false);
  compare_with_libsvm(without_p.model, queries(2, 100, 7), "2 classes, no probabilities");
  const BatchedSvm svm(without_p.model, kDim);
  const std::vector<float> q = queries(2, 3, 8);
  EXPECT_TRUE(svm.predict(q.data(), 3, true).probabilities.empty());
  const Data one = make_data(1, 6, 9);
  Trained single(one.x, one.labels, 8, 0.05, true);
  compare_with_libsvm(single.model, queries(1, 10, 10), "1 class");
}

TEST(BatchedSvm, ModelsReadFromTextMatchLibsvm) {
  // svm_load_model's support vectors come from "%.8g" text, not from float training data.
  const Data d = make_data(6, 10, 11);
  Trained t(d.x, d.labels, 8, 0.05, true);
  const std::string path =
      (fs::temp_directory_path() / ("sasl_batched_svm_" + std::to_string(getpid()) + ".model")).string();
  ASSERT_EQ(svm_save_model(path.c_str(), t.model), 0);
  svm_model* loaded = svm_load_model(path.c_str());
  fs::remove(path);
  ASSERT_NE(loaded, nullptr);
  compare_with_libsvm(loaded, queries(6, 200, 12), "read from text");
  svm_free_and_destroy_model(&loaded);
}

TEST(BatchedSvm, BundledDefaultModelOnARealClipMatchesLibsvm) {
  // models/default.saslmodel: both wrists, 54 classes and about 17,500 support vectors each; the
  // processed frames of a real clip (the SGB-FSS one: 119 frames) and synthetic rows.
  const std::string path = sasl_test::source_dir() + "/models/default.saslmodel";
  if (!fs::exists(path)) GTEST_SKIP() << path << " not found";
  const sasl::WristModel model = sasl::WristModel::load(path);
  ASSERT_EQ(model.feature_size(), kDim);
  std::vector<float> rows = queries(9, 60, 41, 9);
  const std::string clip = sasl_test::real_clip("sgbfss_signer_640x480.mp4");
  if (!clip.empty()) {  // without it, the synthetic rows alone
    const std::vector<float> f = clip_features(clip, model);
    rows.insert(rows.begin(), f.begin(), f.end());
  }
  compare_with_libsvm(model.right(), rows, "default model, right wrist");
  compare_with_libsvm(model.left(), rows, "default model, left wrist");

  auto ours = sasl::make_cpu_classifier(model), theirs = sasl::make_libsvm_classifier(model);

  // The classifier (both wrists' support vectors stored once, rows in blocks): rows one at a time,
  // five at a time and all at once give the same cells and probabilities, bit for bit, and libsvm's cells.
  const int total = static_cast<int>(rows.size() / kDim);
  const std::vector<sasl::WristPrediction> all = ours->predict(rows.data(), total, true);
  const std::vector<sasl::WristPrediction> exact = theirs->predict(rows.data(), total, true);
  ASSERT_EQ(static_cast<int>(all.size()), total);
  for (int r = 0; r < total; ++r) {
    EXPECT_EQ(all[r].right_cell, exact[r].right_cell) << "row " << r;
    EXPECT_EQ(all[r].left_cell, exact[r].left_cell) << "row " << r;
  }
  for (const int chunk : {1, 5}) {
    for (int r = 0; r < total; r += chunk) {
      const int m = std::min(chunk, total - r);
      const std::vector<sasl::WristPrediction> got = ours->predict(rows.data() + static_cast<size_t>(r) * kDim, m, true);
      for (int i = 0; i < m; ++i) {
        const sasl::WristPrediction& a = got[i];
        const sasl::WristPrediction& b = all[static_cast<size_t>(r + i)];
        EXPECT_TRUE(a.right_cell == b.right_cell && a.left_cell == b.left_cell && a.right_conf == b.right_conf &&
                    a.left_conf == b.left_conf && a.right_prob == b.right_prob && a.left_prob == b.left_prob)
            << "row " << r + i << " predicted in blocks of " << chunk << " differs from all rows at once";
      }
    }
  }
}

TEST(BatchedSvm, SameAnswersFromSeveralThreads) {
  const Data d = make_data(5, 10, 13);
  Trained t(d.x, d.labels, 8, 0.05, true);
  const BatchedSvm svm(t.model, kDim);
  const std::vector<float> q = queries(5, 80, 14);
  const BatchedSvm::Result want = svm.predict(q.data(), 80, true);
  std::vector<BatchedSvm::Result> got(4);
  std::vector<std::thread> threads;
  for (auto& g : got) threads.emplace_back([&] { g = svm.predict(q.data(), 80, true); });
  for (auto& th : threads) th.join();
  for (const auto& g : got) {
    EXPECT_EQ(g.winner, want.winner);
    EXPECT_EQ(g.probabilities, want.probabilities);
  }
}

TEST(BatchedSvm, RefusesWhatItCannotRun) {
  const Data d = make_data(3, 6, 15);
  Trained linear(d.x, d.labels, 1, 0, false, LINEAR);
  EXPECT_THROW((BatchedSvm{linear.model, kDim}), sasl::Error);
  EXPECT_THROW((BatchedSvm{nullptr, kDim}), sasl::Error);
  Trained rbf(d.x, d.labels, 8, 0.05, false);
  EXPECT_THROW((BatchedSvm{rbf.model, 100}), sasl::Error);  // support vectors use indices above 100
  const BatchedSvm svm(rbf.model, kDim);
  EXPECT_THROW(svm.predict(nullptr, 1, false), sasl::Error);
  EXPECT_TRUE(svm.predict(nullptr, 0, true).winner.empty());
}
