// GPU SVM prediction (cuda/svm_gpu.hpp) against libsvm's svm_predict / svm_predict_values /
// svm_predict_probability on models trained here.
//
// CudaSvmHost.* need no GPU: the host reference (the same dense arithmetic as the kernels) must
// equal libsvm bit for bit. CudaSvmGpu.* run the kernels and skip without a CUDA device.
#ifdef SASL_HAVE_CUDA  // built with CUDA (svm_gpu.hpp comes with sasl_cuda)

#include <gtest/gtest.h>
#include <svm.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/model.hpp"
#include "svm_gpu.hpp"
#include "svm_test_data.hpp"
#include "test_paths.hpp"

namespace {

using sasl::cuda::GpuSvm;
using namespace svm_test_data;

// The host reference against libsvm: decision values, labels and probabilities bit for bit.
void expect_host_equals_libsvm(const svm_model* model, const std::vector<float>& q) {
  const int n = static_cast<int>(q.size() / kDim);
  GpuSvm svm(model, kDim);
  const int k = svm_get_nr_class(model), pairs = k * (k - 1) / 2;
  ASSERT_EQ(svm.nr_class(), k);
  std::vector<int> labels(static_cast<size_t>(k));
  svm_get_labels(model, labels.data());
  EXPECT_EQ(svm.labels(), labels);
  EXPECT_EQ(svm.has_probability(), svm_check_probability_model(model) != 0);

  const std::vector<double> dec = svm.decision_values_host(q.data(), n, kDim);
  const std::vector<int> predicted = svm.predict_host(q.data(), n, kDim);
  std::vector<double> probs;
  const std::vector<int> predicted_p = svm.predict_probability_host(q.data(), n, kDim, probs);
  ASSERT_EQ(dec.size(), static_cast<size_t>(n) * pairs);
  int dec_mismatch = 0, prob_mismatch = 0;
  for (int r = 0; r < n; ++r) {
    const std::vector<svm_node> x = sparse(q.data() + static_cast<size_t>(r) * kDim);
    std::vector<double> theirs(static_cast<size_t>(std::max(pairs, 1)));
    svm_predict_values(model, x.data(), theirs.data());
    for (int p = 0; p < pairs; ++p) dec_mismatch += !bits_equal(theirs[p], dec[static_cast<size_t>(r) * pairs + p]);
    EXPECT_EQ(predicted[r], static_cast<int>(svm_predict(model, x.data()))) << "row " << r;
    if (svm.has_probability()) {
      std::vector<double> tp(static_cast<size_t>(k));
      EXPECT_EQ(predicted_p[r], static_cast<int>(svm_predict_probability(model, x.data(), tp.data()))) << "row " << r;
      for (int c = 0; c < k; ++c) prob_mismatch += !bits_equal(tp[c], probs[static_cast<size_t>(r) * k + c]);
    } else {
      EXPECT_EQ(predicted_p[r], predicted[r]);
    }
  }
  EXPECT_EQ(dec_mismatch, 0) << "decision values that differ from libsvm's in any bit";
  EXPECT_EQ(prob_mismatch, 0) << "probabilities that differ from libsvm's in any bit";
}

bool have_gpu() { return !sasl::cuda_devices().empty(); }

// GPU against libsvm: decision values to rounding (the device exp() may differ from glibc's in
// the last bit), labels identical on at least 99.9% of rows.
void expect_gpu_matches_libsvm(const svm_model* model, const std::vector<float>& q, const char* what) {
  const int n = static_cast<int>(q.size() / kDim);
  GpuSvm svm(model, kDim);
  const int k = svm.nr_class(), pairs = k * (k - 1) / 2;
  const std::vector<double> dec = svm.decision_values(q.data(), n, kDim);
  const std::vector<double> host_dec = svm.decision_values_host(q.data(), n, kDim);
  const std::vector<int> labels = svm.predict(q.data(), n, kDim);
  std::vector<double> probs;
  const std::vector<int> labels_p = svm.predict_probability(q.data(), n, kDim, probs);
  ASSERT_EQ(dec.size(), host_dec.size());
  int exact = 0, same_label = 0, same_label_p = 0;
  double worst = 0, worst_p = 0;
  for (size_t i = 0; i < dec.size(); ++i) {
    exact += bits_equal(dec[i], host_dec[i]);
    worst = std::max(worst, std::fabs(dec[i] - host_dec[i]) / (1 + std::fabs(host_dec[i])));
  }
  for (int r = 0; r < n; ++r) {
    const std::vector<svm_node> x = sparse(q.data() + static_cast<size_t>(r) * kDim);
    same_label += labels[r] == static_cast<int>(svm_predict(model, x.data()));
    if (svm.has_probability()) {
      std::vector<double> tp(static_cast<size_t>(k));
      same_label_p += labels_p[r] == static_cast<int>(svm_predict_probability(model, x.data(), tp.data()));
      for (int c = 0; c < k; ++c) worst_p = std::max(worst_p, std::fabs(tp[c] - probs[static_cast<size_t>(r) * k + c]));
    } else {
      same_label_p += labels_p[r] == labels[r];
      EXPECT_TRUE(probs.empty());
    }
  }
  std::printf("[gpu svm] %s: %d classes, %d SVs, %d rows: labels %d/%d (probability labels %d/%d) equal libsvm's; "
              "%d of %zu decision values bit-equal, worst relative difference %.3g, worst probability difference %.3g\n",
              what, k, svm.support_vectors(), n, same_label, n, same_label_p, n, exact, dec.size(), worst, worst_p);
  EXPECT_GE(same_label, 0.999 * n);
  EXPECT_GE(same_label_p, 0.999 * n);
  EXPECT_LT(worst, 1e-9);
  EXPECT_LT(worst_p, 1e-7);
  (void)pairs;
}

class CudaSvmGpu : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!have_gpu()) GTEST_SKIP() << "no CUDA device";
  }
};

}  // namespace

// ---------------------------------------------------------------------------------------------
// Host reference (no GPU)

TEST(CudaSvmHost, MultiClassWithProbabilitiesEqualsLibsvmBitForBit) {
  const Data d = make_data(7, 12, 1);
  Trained t(d.x, d.labels, 8, 0.05, true);
  ASSERT_NE(t.model, nullptr);
  expect_host_equals_libsvm(t.model, queries(7, 120, 2));
  // The training vectors themselves (distance 0 to a support vector).
  std::vector<float> train;
  for (const auto& v : d.x) train.insert(train.end(), v.begin(), v.end());
  expect_host_equals_libsvm(t.model, train);
}

TEST(CudaSvmHost, ThesisParametersOnDenseImagesEqualLibsvm) {
  // C = 512, gamma = 0.000122 (the thesis's grid-search result) on large blobs, as in real use.
  const Data d = make_data(5, 10, 3, 15);
  Trained t(d.x, d.labels, 512, 0.000122, true);
  expect_host_equals_libsvm(t.model, queries(5, 80, 4, 15));
}

TEST(CudaSvmHost, TwoClassesAndNoProbabilitiesEqualLibsvm) {
  const Data d = make_data(2, 15, 5);
  Trained with_p(d.x, d.labels, 8, 0.05, true);
  expect_host_equals_libsvm(with_p.model, queries(2, 60, 6));
  Trained without_p(d.x, d.labels, 8, 0.05, false);
  expect_host_equals_libsvm(without_p.model, queries(2, 60, 7));
  std::vector<double> probs{1, 2, 3};
  GpuSvm svm(without_p.model, kDim);
  const std::vector<float> q = queries(2, 3, 8);
  EXPECT_EQ(svm.predict_probability_host(q.data(), 3, kDim, probs), svm.predict_host(q.data(), 3, kDim));
  EXPECT_TRUE(probs.empty());
}

TEST(CudaSvmHost, OneClassModelAlwaysPredictsIt) {
  const Data d = make_data(1, 6, 9);
  Trained t(d.x, d.labels, 8, 0.05, false);
  ASSERT_NE(t.model, nullptr);
  expect_host_equals_libsvm(t.model, queries(1, 10, 10));
}

TEST(CudaSvmHost, ModelsReadFromTextEqualLibsvm) {
  // svm_load_model's support vectors come from "%.8g" text, not from float training data.
  const Data d = make_data(6, 10, 11);
  Trained t(d.x, d.labels, 8, 0.05, true);
  const std::string path =
      (std::filesystem::temp_directory_path() / ("sasl_gpu_svm_" + std::to_string(getpid()) + ".model")).string();
  ASSERT_EQ(svm_save_model(path.c_str(), t.model), 0);
  svm_model* loaded = svm_load_model(path.c_str());
  std::filesystem::remove(path);
  ASSERT_NE(loaded, nullptr);
  expect_host_equals_libsvm(loaded, queries(6, 80, 12));
  svm_free_and_destroy_model(&loaded);
}

TEST(CudaSvmHost, AgreesWithTheWristModel) {
  // The project's model artefact: cells 1..168 as labels, probabilities per cell.
  std::mt19937 rng(13);
  std::vector<sasl::TrainingSample> samples;
  const std::vector<int> right = {3, 40, 77, 120, 160}, left = {10, 55, 99, 150};
  for (int i = 0; i < 40; ++i) {
    sasl::TrainingSample s;
    s.right_cell = right[i % right.size()];
    s.left_cell = left[(i / 2) % left.size()];
    const int a = static_cast<int>(i % right.size()), b = static_cast<int>((i / 2) % left.size());
    s.features = sample(a, 9, rng);
    const std::vector<float> other = sample(5 + b, 9, rng);
    for (int k = 0; k < kDim; ++k) s.features[k] = std::max(s.features[k], other[k]);
    samples.push_back(std::move(s));
  }
  sasl::SvmParams params;
  params.C = 8;
  params.gamma = 0.05;
  const sasl::WristModel model = sasl::train_model(samples, sasl::ExtractionParams::for_preset(sasl::Preset::Default),
                                                   sasl::GridParams(), params, {}, nullptr);
  GpuSvm svm(model.right(), model.feature_size());
  const std::vector<float> q = queries(9, 40, 14);
  std::vector<double> probs;
  const std::vector<int> cells = svm.predict_probability_host(q.data(), 40, kDim, probs);
  for (int r = 0; r < 40; ++r) {
    const std::vector<float> f(q.begin() + static_cast<long>(r) * kDim, q.begin() + static_cast<long>(r + 1) * kDim);
    const sasl::WristPrediction p = model.predict(f, true);
    EXPECT_EQ(cells[r], p.right_cell) << "row " << r;
    for (int c = 0; c < svm.nr_class(); ++c)
      EXPECT_EQ(probs[static_cast<size_t>(r) * svm.nr_class() + c], p.right_prob[svm.labels()[c] - 1]);
  }
}

TEST(CudaSvmHost, BundledDefaultModelEqualsLibsvm) {
  // models/default.saslmodel: both wrists, 54 classes, about 17,500 support vectors each.
  const std::string path = sasl_test::source_dir() + "/models/default.saslmodel";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not found";
  const sasl::WristModel model = sasl::WristModel::load(path);
  ASSERT_EQ(model.feature_size(), kDim);
  expect_host_equals_libsvm(model.right(), queries(9, 40, 41, 9));
  expect_host_equals_libsvm(model.left(), queries(9, 40, 42, 9));
}

TEST(CudaSvmHost, RefusesWhatItCannotRun) {
  const Data d = make_data(3, 6, 15);
  Trained linear(d.x, d.labels, 1, 0, false, LINEAR);
  EXPECT_THROW((GpuSvm{linear.model, kDim}), sasl::Error);
  EXPECT_THROW((GpuSvm{nullptr, kDim}), sasl::Error);
  Trained rbf(d.x, d.labels, 8, 0.05, false);
  EXPECT_THROW((GpuSvm{rbf.model, 100}), sasl::Error);  // support vectors use indices above 100
  GpuSvm svm(rbf.model, kDim);
  const std::vector<float> q(kDim, 0.f);
  EXPECT_THROW(svm.predict_host(q.data(), 1, kDim - 1), sasl::Error);
  EXPECT_THROW(svm.predict_host(nullptr, 1, kDim), sasl::Error);
  EXPECT_TRUE(svm.predict_host(q.data(), 0, kDim).empty());
}

// ---------------------------------------------------------------------------------------------
// GPU

TEST_F(CudaSvmGpu, MultiClassMatchesLibsvm) {
  const Data d = make_data(7, 12, 1);
  Trained t(d.x, d.labels, 8, 0.05, true);
  expect_gpu_matches_libsvm(t.model, queries(7, 1000, 21), "7 classes");
}

TEST_F(CudaSvmGpu, ThesisParametersMatchLibsvm) {
  const Data d = make_data(12, 10, 3, 15);
  Trained t(d.x, d.labels, 512, 0.000122, true);
  expect_gpu_matches_libsvm(t.model, queries(12, 1000, 22, 15), "thesis C and gamma");
}

TEST_F(CudaSvmGpu, SmallAndOddBatchesAndChunks) {
  const Data d = make_data(5, 10, 23);
  Trained t(d.x, d.labels, 8, 0.05, true);
  for (int n : {1, 2, 15, 17, 65}) expect_gpu_matches_libsvm(t.model, queries(5, n, 24 + n), "odd batch");
  setenv("SASL_GPU_SVM_CHUNK_ROWS", "7", 1);  // several chunks per call
  expect_gpu_matches_libsvm(t.model, queries(5, 50, 30), "chunks of 7 rows");
  unsetenv("SASL_GPU_SVM_CHUNK_ROWS");
  GpuSvm svm(t.model, kDim);
  EXPECT_TRUE(svm.predict(nullptr, 0, kDim).empty());
}

TEST_F(CudaSvmGpu, TwoClassOneClassAndNoProbabilities) {
  const Data two = make_data(2, 15, 5);
  Trained with_p(two.x, two.labels, 8, 0.05, true);
  expect_gpu_matches_libsvm(with_p.model, queries(2, 200, 31), "2 classes");
  Trained without_p(two.x, two.labels, 8, 0.05, false);
  expect_gpu_matches_libsvm(without_p.model, queries(2, 200, 32), "2 classes, no probabilities");
  const Data one = make_data(1, 6, 9);
  Trained single(one.x, one.labels, 8, 0.05, false);
  expect_gpu_matches_libsvm(single.model, queries(1, 20, 33), "1 class");
}

TEST_F(CudaSvmGpu, LoadedModelMatchesLibsvm) {
  const Data d = make_data(6, 10, 11);
  Trained t(d.x, d.labels, 8, 0.05, true);
  const std::string path =
      (std::filesystem::temp_directory_path() / ("sasl_gpu_svm_" + std::to_string(getpid()) + ".model")).string();
  ASSERT_EQ(svm_save_model(path.c_str(), t.model), 0);
  svm_model* loaded = svm_load_model(path.c_str());
  std::filesystem::remove(path);
  ASSERT_NE(loaded, nullptr);
  expect_gpu_matches_libsvm(loaded, queries(6, 500, 34), "loaded from text");
  svm_free_and_destroy_model(&loaded);
}

TEST_F(CudaSvmGpu, BundledDefaultModelMatchesLibsvm) {
  const std::string path = sasl_test::source_dir() + "/models/default.saslmodel";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not found";
  const sasl::WristModel model = sasl::WristModel::load(path);
  // 250 rows a wrist: libsvm's own prediction over the bundled model's 37,000 support vectors is
  // the slow side (1,000 rows took five minutes on a GPU host)
  expect_gpu_matches_libsvm(model.right(), queries(9, 250, 43, 9), "default model, right wrist");
  expect_gpu_matches_libsvm(model.left(), queries(9, 250, 44, 9), "default model, left wrist");
}

#endif  // SASL_HAVE_CUDA
