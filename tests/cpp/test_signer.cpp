// Signer exemplars (sasl/signer.hpp): votes of a few corrected frames beside the SVMs, saved in
// the model file and read back with the same checks as the rest of it.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "sasl/error.hpp"
#include "sasl/model.hpp"
#include "sasl/signer.hpp"

namespace fs = std::filesystem;
using sasl::SignerExemplars;
using sasl::TrainingSample;
using sasl::WristModel;

namespace {

constexpr int kW = 40, kH = 30, kF = kW * kH;

// A bright 3x3 blob per wrist where the cell is, on a faint random background.
std::vector<float> blobs(int right_cell, int left_cell, std::mt19937& rng) {
  const sasl::GridParams grid;
  std::vector<float> f(kF, 0.0f);
  std::uniform_real_distribution<float> faint(0.0f, 0.1f);
  std::uniform_int_distribution<int> pixel(0, kF - 1);
  for (int i = 0; i < 20; ++i) f[pixel(rng)] = faint(rng);
  for (int cell : {right_cell, left_cell}) {
    const cv::Point cr = sasl::cell_col_row(grid, cell);
    const int cx = 1 + cr.x * (kW - 3) / (grid.cols - 1), cy = 1 + cr.y * (kH - 3) / (grid.rows - 1);
    for (int y = cy - 1; y <= cy + 1; ++y)
      for (int x = cx - 1; x <= cx + 1; ++x) f[y * kW + x] = 1.0f;
  }
  return f;
}

// A small model that knows right cells 30/100 and left cells 40/110 only.
WristModel small_model() {
  std::mt19937 rng(7);
  std::vector<TrainingSample> samples;
  for (int i = 0; i < 40; ++i) {
    TrainingSample s;
    s.right_cell = i % 2 ? 30 : 100;
    s.left_cell = (i / 2) % 2 ? 40 : 110;
    s.features = blobs(s.right_cell, s.left_cell, rng);
    samples.push_back(std::move(s));
  }
  sasl::SvmParams svm;
  svm.C = 8;
  svm.gamma = 0.05;
  return sasl::train_model(samples, sasl::ExtractionParams::for_preset(sasl::Preset::Default), sasl::GridParams(),
                           svm, {}, nullptr, nullptr);
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_file(const fs::path& p, const std::string& data) { std::ofstream(p, std::ios::binary) << data; }

std::string load_error(const fs::path& p) {
  try {
    WristModel::load(p.string());
  } catch (const sasl::Error& e) {
    return e.what();
  }
  return "";
}

class Signer : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { model_ = new WristModel(small_model()); }
  static void TearDownTestSuite() { delete model_; }
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("sasl_signer_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  static WristModel* model_;
  fs::path dir_;
};
WristModel* Signer::model_ = nullptr;

}  // namespace

TEST_F(Signer, AnExemplarsLookAlikeTakesItsCellsAndTheRestKeepTheSvms) {
  std::mt19937 rng(3);
  // This signer's right hand at cell 60 and left hand at 120 looks like nothing the SVMs know.
  const std::vector<float> pose = blobs(60, 120, rng), known = blobs(30, 40, rng);
  const sasl::WristPrediction before = model_->predict(pose), known_before = model_->predict(known);
  ASSERT_NE(before.right_cell, 60);
  ASSERT_EQ(known_before.right_cell, 30);
  SignerExemplars s;
  s.features = kF;
  s.add(blobs(60, 120, rng).data(), 60, 120);
  s.add(blobs(30, 40, rng).data(), 30, 0);  // the left wrist not given on this frame
  s.set_scales();
  EXPECT_GE(s.scale_right, 1.0);

  sasl::WristPrediction p = before;
  s.apply(pose.data(), model_->grid, p);
  EXPECT_EQ(p.right_cell, 60);
  EXPECT_EQ(p.left_cell, 120);
  double sum = 0;
  for (double v : p.right_prob) sum += v;
  EXPECT_NEAR(sum, 1.0, 1e-9);
  EXPECT_FLOAT_EQ(p.right_conf, static_cast<float>(p.right_prob[59]));

  // A frame the SVMs place confidently and an exemplar agrees with stays where it was.
  sasl::WristPrediction q = known_before;
  s.apply(known.data(), model_->grid, q);
  EXPECT_EQ(q.right_cell, 30);
  EXPECT_EQ(q.left_cell, known_before.left_cell);

  // Without probabilities the SVMs' cell stands in for them.
  sasl::WristPrediction bare = model_->predict(pose, false);
  s.apply(pose.data(), model_->grid, bare);
  EXPECT_EQ(bare.right_cell, 60);
  EXPECT_EQ(bare.right_prob.size(), 168u);
}

TEST_F(Signer, NoExemplarsChangeNothing) {
  std::mt19937 rng(4);
  const std::vector<float> f = blobs(30, 110, rng);
  const sasl::WristPrediction a = model_->predict(f);
  sasl::WristPrediction b = a;
  SignerExemplars().apply(f.data(), model_->grid, b);
  EXPECT_EQ(a.right_cell, b.right_cell);
  EXPECT_EQ(a.left_prob, b.left_prob);
}

TEST_F(Signer, SavedWithTheModelAndReadBack) {
  WristModel m = small_model();
  const fs::path plain = dir_ / "plain.saslmodel", calibrated = dir_ / "signer.saslmodel", packed = dir_ / "p.saslmodel";
  m.save(plain.string());
  EXPECT_EQ(read_file(plain).find("signer"), std::string::npos) << "a model without exemplars has no signer entries";
  std::mt19937 rng(5);
  m.signer.features = kF;
  m.signer.add(blobs(60, 120, rng).data(), 60, 120);
  m.signer.add(blobs(61, 121, rng).data(), 0, 121);
  m.signer.set_scales();
  m.signer.prior = 0.25;
  m.save(calibrated.string());
  m.save(packed.string(), true);
  for (const fs::path& p : {calibrated, packed}) {
    const WristModel back = WristModel::load(p.string());
    ASSERT_EQ(back.signer.count(), 2);
    EXPECT_EQ(back.signer.values, m.signer.values);
    EXPECT_EQ(back.signer.right_cells, m.signer.right_cells);
    EXPECT_EQ(back.signer.left_cells, m.signer.left_cells);
    EXPECT_DOUBLE_EQ(back.signer.scale_right, m.signer.scale_right);
    EXPECT_DOUBLE_EQ(back.signer.prior, 0.25);
    const std::vector<float> f = blobs(60, 120, rng);
    EXPECT_EQ(back.predict(f).right_cell, 60);
    EXPECT_EQ(back.predict(f).right_cell, m.predict(f).right_cell);
  }
}

TEST_F(Signer, DamagedSignerPartsAreRefusedWithOneClearMessage) {
  WristModel m = small_model();
  std::mt19937 rng(6);
  m.signer.features = kF;
  m.signer.add(blobs(60, 120, rng).data(), 60, 120);
  m.signer.set_scales();
  const fs::path good = dir_ / "good.saslmodel", bad = dir_ / "bad.saslmodel";
  m.save(good.string());
  const std::string file = read_file(good);
  const size_t section = file.rfind("\nsigner ") + 1;
  const std::string body = file.substr(file.find('\n', section) + 1);

  auto expect_refused = [&](const std::string& data, const std::string& why) {
    write_file(bad, data);
    const std::string e = load_error(bad);
    EXPECT_NE(e.find(why), std::string::npos) << "got: " << e;
  };
  expect_refused(file.substr(0, section), "no signer section");
  expect_refused(file.substr(0, file.find("signer.exemplars=")) + file.substr(file.find('\n', file.find("signer.scale_left=")) + 1),
                 "signer section without signer settings");
  auto with_body = [&](const std::string& b) {
    return file.substr(0, section) + "signer " + std::to_string(b.size()) + "\n" + b;
  };
  expect_refused(with_body("60 120 1 2 3\n"), "expected 2 cells and 1200");
  expect_refused(with_body(body + body), "2 exemplars, the header says 1");
  expect_refused(with_body("999" + body.substr(2)), "outside 0..168");
  expect_refused(with_body("60 120 x" + body.substr(body.find(' ', 4))), "not a list of whole numbers");
  std::string over = body;
  over.replace(over.rfind(' ') + 1, std::string::npos, "256\n");
  expect_refused(with_body(over), "above 255");
  std::string settings = file;
  settings.replace(settings.find("signer.k=3"), std::string("signer.k=3").size(), "signer.k=0");
  expect_refused(settings, "invalid signer settings");
  EXPECT_EQ(load_error(good), "");
}
