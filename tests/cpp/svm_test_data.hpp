// Test data for the SVM prediction tests (test_batched_svm.cpp, test_cuda_svm.cpp): feature images
// like the extractor's, libsvm models trained on them, and query rows.
#pragma once
#include <gtest/gtest.h>
#include <svm.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <vector>

namespace svm_test_data {

constexpr int kDim = 1200;  // 40 x 30

// Feature images like the extractor's: k/255 values, a class-specific bright region over noise.
inline std::vector<float> sample(int cls, int classes, std::mt19937& rng, int blob = 5) {
  std::vector<float> f(kDim, 0.f);
  std::uniform_int_distribution<int> pixel(0, kDim - 1), level(0, 255), jitter(-1, 1);
  for (int i = 0; i < 40; ++i) f[pixel(rng)] = level(rng) / 255.0f;
  const int cx = 3 + (cls * 7) % 34 + jitter(rng), cy = 3 + (cls * 11 / std::max(classes, 1) + cls * 3) % 24 + jitter(rng);
  for (int y = cy - blob / 2; y <= cy + blob / 2; ++y)
    for (int x = cx - blob / 2; x <= cx + blob / 2; ++x)
      if (x >= 0 && x < 40 && y >= 0 && y < 30) f[y * 40 + x] = std::uniform_int_distribution<int>(180, 255)(rng) / 255.0f;
  return f;
}

inline std::vector<svm_node> sparse(const float* f) {
  std::vector<svm_node> x;
  for (int i = 0; i < kDim; ++i)
    if (f[i] != 0) x.push_back({i + 1, f[i]});
  x.push_back({-1, 0});
  return x;
}

// A libsvm model trained here; keeps the training nodes its support vectors point into.
struct Trained {
  std::vector<std::vector<svm_node>> nodes;
  std::vector<svm_node*> rows;
  std::vector<double> y;
  svm_problem prob{};
  svm_parameter param{};
  svm_model* model = nullptr;

  Trained(const std::vector<std::vector<float>>& x, const std::vector<int>& labels, double C, double gamma,
          bool probability, int kernel = RBF) {
    for (size_t i = 0; i < x.size(); ++i) {
      nodes.push_back(sparse(x[i].data()));
      y.push_back(labels[i]);
    }
    for (auto& n : nodes) rows.push_back(n.data());
    prob.l = static_cast<int>(rows.size());
    prob.y = y.data();
    prob.x = rows.data();
    param.svm_type = C_SVC;
    param.kernel_type = kernel;
    param.gamma = gamma;
    param.C = C;
    param.cache_size = 100;
    param.eps = 1e-3;
    param.shrinking = 1;
    param.probability = probability ? 1 : 0;
    EXPECT_EQ(svm_check_parameter(&prob, &param), nullptr);
    model = svm_train(&prob, &param);
  }
  ~Trained() { svm_free_and_destroy_model(&model); }
  Trained(const Trained&) = delete;
  Trained& operator=(const Trained&) = delete;
};

struct Data {
  std::vector<std::vector<float>> x;
  std::vector<int> labels;
};

inline Data make_data(int classes, int per_class, unsigned seed, int blob = 5, int first_label = 1) {
  std::mt19937 rng(seed);
  Data d;
  for (int i = 0; i < per_class; ++i)
    for (int c = 0; c < classes; ++c) {
      d.x.push_back(sample(c, classes, rng, blob));
      d.labels.push_back(first_label + c * 3);  // labels need not be 1..k
    }
  return d;
}

// Row-major n x kDim test vectors: fresh samples, a zero vector, uniform noise.
inline std::vector<float> queries(int classes, int n, unsigned seed, int blob = 5) {
  std::mt19937 rng(seed);
  std::vector<float> out;
  for (int i = 0; i < n; ++i) {
    std::vector<float> f;
    if (i == 0) {
      f.assign(kDim, 0.f);
    } else if (i % 10 == 1) {
      f.resize(kDim);
      std::uniform_int_distribution<int> level(0, 255);
      for (float& v : f) v = level(rng) / 255.0f;
    } else {
      f = sample(i % classes, classes, rng, blob);
    }
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}

inline bool bits_equal(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace svm_test_data
