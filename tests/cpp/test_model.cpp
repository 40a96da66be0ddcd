// The wrist model: training (with grid search), the .saslmodel file, prediction.
#include <gtest/gtest.h>
#include <svm.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/model.hpp"
#include "svm_handle.hpp"
#include "test_paths.hpp"

namespace {

namespace fs = std::filesystem;
using sasl::TrainingSample;
using sasl::WristModel;

// A separable synthetic problem: each feature image holds two bright 3x3 blobs, one per wrist,
// placed where the wrist's cell lies in the grid (scaled to the 40x30 image), jittered by a pixel,
// over faint noise. The right wrist's cells lie in the grid's left half, the left wrist's in the
// right half, so the blobs never overlap.
const std::vector<int> kRightCells = {1, 31, 75, 144};
const std::vector<int> kLeftCells = {12, 52, 110, 168};

std::vector<float> features_for(int right_cell, int left_cell, std::mt19937& rng) {
  const sasl::GridParams grid;
  const int w = 40, h = 30;
  std::vector<float> f(w * h, 0.0f);
  std::uniform_real_distribution<float> faint(0.0f, 0.1f);
  std::uniform_int_distribution<int> pixel(0, w * h - 1), jitter(-1, 1);
  for (int i = 0; i < 20; ++i) f[pixel(rng)] = faint(rng);
  for (int cell : {right_cell, left_cell}) {
    const cv::Point cr = sasl::cell_col_row(grid, cell);
    const int cx = 1 + cr.x * (w - 3) / (grid.cols - 1) + jitter(rng);
    const int cy = 1 + cr.y * (h - 3) / (grid.rows - 1) + jitter(rng);
    for (int y = cy - 1; y <= cy + 1; ++y)
      for (int x = cx - 1; x <= cx + 1; ++x)
        if (x >= 0 && x < w && y >= 0 && y < h) f[y * w + x] = 1.0f;
  }
  return f;
}

std::vector<TrainingSample> make_samples(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<TrainingSample> samples;
  for (int i = 0; i < n; ++i) {
    TrainingSample s;
    s.right_cell = kRightCells[i % kRightCells.size()];
    s.left_cell = kLeftCells[(i / kRightCells.size()) % kLeftCells.size()];
    s.features = features_for(s.right_cell, s.left_cell, rng);
    samples.push_back(std::move(s));
  }
  return samples;
}

sasl::SvmParams test_svm_params() {
  sasl::SvmParams p;
  p.C = 8;
  p.gamma = 0.05;  // the thesis's 0.000122 suits real 40x30 images; these blobs are small
  return p;
}

WristModel train(const std::vector<TrainingSample>& samples, const sasl::SvmParams& svm = test_svm_params(),
                 const sasl::GridSearch& search = {}, const sasl::LogFn& log = nullptr,
                 sasl::TrainReport* report = nullptr) {
  return sasl::train_model(samples, sasl::ExtractionParams::for_preset(sasl::Preset::Default), sasl::GridParams(),
                           svm, search, log, report);
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_file(const fs::path& p, const std::string& data) {
  std::ofstream out(p, std::ios::binary);
  out << data;
}

// Replaces a section of a model file through `edit`, keeping its announced size right, so that the
// damage reaches the section checks rather than the size check.
std::string edit_section(const std::string& file, const std::string& name,
                         const std::function<std::string(std::string)>& edit) {
  const size_t head = file.find("\n" + name + " ") + 1;
  const size_t size_at = head + name.size() + 1;
  const size_t body = file.find('\n', size_at) + 1;
  const size_t size = std::stoul(file.substr(size_at, body - 1 - size_at));
  const std::string section = edit(file.substr(body, size));
  return file.substr(0, head) + name + " " + std::to_string(section.size()) + "\n" + section +
         file.substr(body + size);
}

std::string replace_line(std::string text, const std::string& starting_with, const std::string& by) {
  const size_t at = text.find(starting_with);
  EXPECT_NE(at, std::string::npos) << starting_with;
  if (at == std::string::npos) return text;
  return text.replace(at, text.find('\n', at) - at, by);
}

// One model for the tests that only read it: training is the slow part.
class Model : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    training_ = new std::vector<TrainingSample>(make_samples(64, 1));
    fresh_ = new std::vector<TrainingSample>(make_samples(32, 2));
    // Likely the process's first training, which is when libsvm's printing to stdout would leak.
    sasl::GridSearch search;
    search.enabled = true;
    search.log2c_begin = search.log2c_end = 3;
    search.log2g_begin = search.log2g_end = -4;
    search.folds = 3;
    ::testing::internal::CaptureStdout();
    model_ = new WristModel(train(*training_, test_svm_params(), search));
    first_training_stdout_ = new std::string(::testing::internal::GetCapturedStdout());
  }
  static void TearDownTestSuite() {
    delete model_;
    delete training_;
    delete fresh_;
    delete first_training_stdout_;
  }
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("sasl_model_test_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // The message of the sasl::Error that loading `data` throws; also checks it is one line naming the file.
  std::string load_error(const std::string& data) {
    const fs::path p = dir_ / "bad.saslmodel";
    write_file(p, data);
    return load_error_of(p);
  }
  static std::string load_error_of(const fs::path& p) {
    try {
      WristModel::load(p.string());
    } catch (const sasl::Error& e) {
      const std::string what = e.what();
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
      EXPECT_NE(what.find(p.string()), std::string::npos) << what;
      return what;
    }
    ADD_FAILURE() << "loading " << p << " did not throw";
    return "";
  }
  std::string saved_model_text() {
    const fs::path p = dir_ / "good.saslmodel";
    model_->save(p.string());
    return read_file(p);
  }

  static std::vector<TrainingSample>* training_;
  static std::vector<TrainingSample>* fresh_;
  static WristModel* model_;
  static std::string* first_training_stdout_;
  fs::path dir_;
};

std::vector<TrainingSample>* Model::training_ = nullptr;
std::vector<TrainingSample>* Model::fresh_ = nullptr;
WristModel* Model::model_ = nullptr;
std::string* Model::first_training_stdout_ = nullptr;

#define EXPECT_CONTAINS(text, part) EXPECT_NE((text).find(part), std::string::npos) << (text)

TEST_F(Model, LearnsTheSeparableProblem) {
  for (const auto* set : {training_, fresh_}) {
    int right_ok = 0, left_ok = 0;
    for (const auto& s : *set) {
      const sasl::WristPrediction p = model_->predict(s.features);
      right_ok += p.right_cell == s.right_cell;
      left_ok += p.left_cell == s.left_cell;
    }
    EXPECT_GE(right_ok, 0.95 * set->size()) << (set == training_ ? "training" : "fresh") << " samples";
    EXPECT_GE(left_ok, 0.95 * set->size()) << (set == training_ ? "training" : "fresh") << " samples";
  }
}

TEST_F(Model, TrainingPrintsNothingToStdout) { EXPECT_EQ(*first_training_stdout_, ""); }

TEST_F(Model, ProbabilitiesCoverTheGrid) {
  const sasl::WristPrediction p = model_->predict(fresh_->front().features);
  ASSERT_EQ(p.right_prob.size(), 168u);
  ASSERT_EQ(p.left_prob.size(), 168u);
  double right_sum = 0, left_sum = 0;
  for (int cell = 1; cell <= 168; ++cell) {
    right_sum += p.right_prob[cell - 1];
    left_sum += p.left_prob[cell - 1];
    const bool trained_right = std::count(kRightCells.begin(), kRightCells.end(), cell) > 0;
    if (!trained_right) {
      EXPECT_EQ(p.right_prob[cell - 1], 0.0) << cell;
    }
  }
  EXPECT_NEAR(right_sum, 1.0, 1e-6);
  EXPECT_NEAR(left_sum, 1.0, 1e-6);
  EXPECT_FLOAT_EQ(p.right_conf, static_cast<float>(p.right_prob[p.right_cell - 1]));
  EXPECT_FLOAT_EQ(p.left_conf, static_cast<float>(p.left_prob[p.left_cell - 1]));
}

TEST_F(Model, PredictsWithoutProbabilitiesOnRequest) {
  for (const auto& s : *fresh_) {
    const sasl::WristPrediction p = model_->predict(s.features, /*with_probabilities=*/false);
    EXPECT_TRUE(p.right_prob.empty());
    EXPECT_TRUE(p.left_prob.empty());
    EXPECT_EQ(p.right_conf, 0.0f);
    EXPECT_GE(p.right_cell, 1);
    EXPECT_LE(p.left_cell, 168);
  }
}

TEST_F(Model, SaveLoadRoundTrip) {
  WristModel original = train(*training_);
  original.info = "line one\nline two with a backslash \\ and = sign";
  original.extraction.hue_bin_width = 12;  // a non-default value must survive
  const fs::path first = dir_ / "a.saslmodel", second = dir_ / "b.saslmodel";
  original.save(first.string());
  const WristModel loaded = WristModel::load(first.string());

  EXPECT_EQ(sasl::to_map(loaded.extraction), sasl::to_map(original.extraction));
  EXPECT_EQ(loaded.extraction.preset, original.extraction.preset);
  EXPECT_EQ(loaded.grid, original.grid);
  EXPECT_EQ(loaded.svm_right.C, original.svm_right.C);
  EXPECT_EQ(loaded.svm_right.gamma, original.svm_right.gamma);
  EXPECT_EQ(loaded.svm_left.probability, original.svm_left.probability);
  EXPECT_EQ(loaded.info, original.info);
  EXPECT_EQ(loaded.support_vectors_right(), original.support_vectors_right());
  EXPECT_EQ(loaded.support_vectors_left(), original.support_vectors_left());

  // libsvm writes support vector values with 8 significant digits, so probabilities of the
  // in-memory model and the loaded one agree to about that; the cells agree exactly.
  for (const auto& s : *fresh_) {
    const auto a = original.predict(s.features), b = loaded.predict(s.features);
    EXPECT_EQ(a.right_cell, b.right_cell);
    EXPECT_EQ(a.left_cell, b.left_cell);
    for (size_t i = 0; i < a.right_prob.size(); ++i) {
      EXPECT_NEAR(a.right_prob[i], b.right_prob[i], 1e-6);
      EXPECT_NEAR(a.left_prob[i], b.left_prob[i], 1e-6);
    }
  }

  // From the file on, the round trip is exact: same bytes, same probabilities to the bit.
  loaded.save(second.string());
  EXPECT_EQ(read_file(first), read_file(second));
  const WristModel reloaded = WristModel::load(second.string());
  for (const auto& s : *fresh_) {
    const auto a = loaded.predict(s.features), b = reloaded.predict(s.features);
    EXPECT_EQ(a.right_cell, b.right_cell);
    EXPECT_EQ(a.left_cell, b.left_cell);
    EXPECT_EQ(a.right_prob, b.right_prob);
    EXPECT_EQ(a.left_prob, b.left_prob);
    EXPECT_EQ(a.right_conf, b.right_conf);
  }
}

// The model reader builds libsvm's svm_model itself (native/src/model.cpp): every field must be the
// one svm_load_model gives for the same text, the numbers to the bit.
void expect_same_svm(const svm_model* ours, const svm_model* libsvm, const std::string& what) {
  SCOPED_TRACE(what);
  ASSERT_NE(ours, nullptr);
  ASSERT_NE(libsvm, nullptr);
  EXPECT_EQ(ours->param.svm_type, libsvm->param.svm_type);
  EXPECT_EQ(ours->param.kernel_type, libsvm->param.kernel_type);
  EXPECT_EQ(ours->param.gamma, libsvm->param.gamma);
  ASSERT_EQ(ours->nr_class, libsvm->nr_class);
  ASSERT_EQ(ours->l, libsvm->l);
  EXPECT_EQ(ours->free_sv, 1);
  const int k = ours->nr_class, pairs = k * (k - 1) / 2;
  EXPECT_EQ(std::vector<int>(ours->label, ours->label + k), std::vector<int>(libsvm->label, libsvm->label + k));
  EXPECT_EQ(std::vector<int>(ours->nSV, ours->nSV + k), std::vector<int>(libsvm->nSV, libsvm->nSV + k));
  EXPECT_EQ(std::vector<double>(ours->rho, ours->rho + pairs), std::vector<double>(libsvm->rho, libsvm->rho + pairs));
  ASSERT_EQ(ours->probA == nullptr, libsvm->probA == nullptr);
  if (ours->probA) {
    EXPECT_EQ(std::vector<double>(ours->probA, ours->probA + pairs), std::vector<double>(libsvm->probA, libsvm->probA + pairs));
    EXPECT_EQ(std::vector<double>(ours->probB, ours->probB + pairs), std::vector<double>(libsvm->probB, libsvm->probB + pairs));
  }
  long mismatches = 0, nodes = 0;
  for (int s = 0; s < ours->l; ++s) {
    for (int c = 0; c < k - 1; ++c) mismatches += ours->sv_coef[c][s] != libsvm->sv_coef[c][s];
    const svm_node *a = ours->SV[s], *b = libsvm->SV[s];
    for (; a->index != -1 && b->index != -1; ++a, ++b, ++nodes) mismatches += a->index != b->index || a->value != b->value;
    mismatches += a->index != b->index;  // one ended before the other
  }
  EXPECT_EQ(mismatches, 0) << "of " << nodes << " nodes and " << static_cast<long>(ours->l) * (k - 1) << " coefficients";
}

TEST_F(Model, ReaderBuildsTheSvmLibsvmReads) {
  WristModel plain = train(*training_, [] {
    sasl::SvmParams p = test_svm_params();
    p.probability = false;
    return p;
  }());
  auto one_cell_samples = make_samples(16, 4);  // the left wrist's SVM: one class, no vectors
  for (auto& s : one_cell_samples) s.left_cell = 100;
  const WristModel one_cell = train(one_cell_samples);
  std::vector<std::pair<std::string, const WristModel*>> models = {
      {"trained, probabilities", model_}, {"trained, none", &plain}, {"one cell for the left wrist", &one_cell}};
  // The bundled model too: big (tens of thousands of vectors), trained on real renders.
  const std::string bundled_path = sasl_test::source_dir() + "/models/default.saslmodel";
  std::unique_ptr<WristModel> bundled;
  if (fs::exists(bundled_path)) {
    bundled = std::make_unique<WristModel>(WristModel::load(bundled_path));
    models.emplace_back("bundled", bundled.get());
  }
  for (const auto& [what, model] : models) {
    for (const svm_model* svm : {model->right(), model->left()}) {
      const std::string text = sasl::svm_model_to_text(svm);
      svm_model* ours = sasl::svm_model_from_checked_text(text, model->feature_size(), model->grid.cell_count());
      svm_model* theirs = sasl::svm_model_from_text(text);
      expect_same_svm(ours, theirs, what);
      svm_free_and_destroy_model(&ours);
      svm_free_and_destroy_model(&theirs);
    }
  }
  // Text that is not a model section is refused before anything is built.
  EXPECT_THROW(sasl::svm_model_from_checked_text("svm_type c_svc\nSV\n", 1200, 168), sasl::Error);
}

// sasl train --compress: a gzip file, about a quarter of the text, loading to the same model.
TEST_F(Model, CompressedSaveLoadsToTheSameModel) {
  const fs::path text = dir_ / "text.saslmodel", packed = dir_ / "packed.saslmodel", again = dir_ / "again.saslmodel";
  model_->save(text.string());
  model_->save(packed.string(), true);
  const std::string bytes = read_file(packed);
  ASSERT_GE(bytes.size(), 2u);
  EXPECT_EQ(static_cast<unsigned char>(bytes[0]), 0x1f);
  EXPECT_EQ(static_cast<unsigned char>(bytes[1]), 0x8b);
  EXPECT_LT(bytes.size(), read_file(text).size() / 2);
  const WristModel a = WristModel::load(text.string()), b = WristModel::load(packed.string());
  b.save(again.string());
  EXPECT_EQ(read_file(again), read_file(text));  // the same text inside
  for (const auto& s : *fresh_) {
    const auto pa = a.predict(s.features), pb = b.predict(s.features);
    EXPECT_EQ(pa.right_cell, pb.right_cell);
    EXPECT_EQ(pa.left_cell, pb.left_cell);
    EXPECT_EQ(pa.right_prob, pb.right_prob);
  }
  // Damage in the compressed form is named as such, one line, naming the file.
  write_file(dir_ / "cut.saslmodel", bytes.substr(0, bytes.size() / 2));
  EXPECT_CONTAINS(load_error_of(dir_ / "cut.saslmodel"), "cut short");
  std::string flipped = bytes;
  flipped[flipped.size() / 2] = static_cast<char>(flipped[flipped.size() / 2] ^ 0xFF);
  write_file(dir_ / "flipped.saslmodel", flipped);
  const std::string why = load_error_of(dir_ / "flipped.saslmodel");
  EXPECT_TRUE(why.find("damaged") != std::string::npos || why.find("cut short") != std::string::npos) << why;
}

TEST_F(Model, SaveReplacesAtomicallyAndLeavesNoTemporaryFiles) {
  const fs::path p = dir_ / "m.saslmodel";
  write_file(p, "old content");
  model_->save(p.string());
  EXPECT_NO_THROW(WristModel::load(p.string()));
  for (const auto& entry : fs::directory_iterator(dir_)) EXPECT_EQ(entry.path().filename(), "m.saslmodel");

  EXPECT_THROW(model_->save((dir_ / "no_such_folder" / "m.saslmodel").string()), sasl::Error);
  EXPECT_THROW(WristModel().save((dir_ / "empty.saslmodel").string()), sasl::Error);
  EXPECT_FALSE(fs::exists(dir_ / "empty.saslmodel"));
}

TEST_F(Model, PredictIsSafeFromSeveralThreads) {
  std::vector<sasl::WristPrediction> expected;
  for (const auto& s : *fresh_) expected.push_back(model_->predict(s.features));
  std::vector<std::thread> threads;
  std::vector<int> mismatches(4, 0);
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int round = 0; round < 5; ++round)
        for (size_t i = 0; i < fresh_->size(); ++i) {
          const auto p = model_->predict((*fresh_)[i].features);
          if (p.right_cell != expected[i].right_cell || p.left_cell != expected[i].left_cell ||
              p.right_prob != expected[i].right_prob || p.left_prob != expected[i].left_prob)
            ++mismatches[t];
        }
    });
  for (auto& t : threads) t.join();
  for (int m : mismatches) EXPECT_EQ(m, 0);
}

TEST_F(Model, PredictRefusesWrongInput) {
  EXPECT_THROW(model_->predict(std::vector<float>(1199, 0.0f)), sasl::Error);
  EXPECT_THROW(WristModel().predict(std::vector<float>(1200, 0.0f)), sasl::Error);
}

TEST_F(Model, LoadRefusesMissingFileAndFolders) {
  const std::string missing = load_error_of(dir_ / "missing.saslmodel");
  EXPECT_CONTAINS(missing, "No such file");
  const std::string folder = load_error_of(dir_);
  EXPECT_CONTAINS(folder, "folder");
}

TEST_F(Model, LoadRefusesOtherFiles) {
  EXPECT_CONTAINS(load_error(""), "empty");
  EXPECT_CONTAINS(load_error("hello world\n"), "not a sasl model");
  // A plain libsvm model file gets a hint.
  const std::string text = saved_model_text();
  const size_t libsvm_text = text.find("svm_type");
  EXPECT_CONTAINS(load_error(text.substr(libsvm_text)), "plain libsvm model");
}

TEST_F(Model, LoadRefusesOtherFormatVersions) {
  const std::string text = saved_model_text();
  ASSERT_EQ(text.rfind("SASLMODEL 1\n", 0), 0u);
  const std::string future = load_error("SASLMODEL 7" + text.substr(text.find('\n')));
  EXPECT_CONTAINS(future, "version 7");
  EXPECT_CONTAINS(future, "reads version 1");
  EXPECT_CONTAINS(future, "newer");
}

TEST_F(Model, LoadRefusesTruncatedFiles) {
  const std::string text = saved_model_text();
  std::vector<size_t> cuts = {1, 10, text.find("grid.rows"), text.find("right_svm") + 5, text.find("left_svm") - 1,
                              text.find("left_svm") + 12, text.size() - 2, text.size() - 1};
  for (size_t i = 1; i < 40; ++i) cuts.push_back(text.size() * i / 40);
  for (size_t cut : cuts) {
    const std::string message = load_error(text.substr(0, cut));
    EXPECT_FALSE(message.empty()) << "cut at " << cut << " of " << text.size();
  }
  EXPECT_CONTAINS(load_error(text.substr(0, text.size() - 1)), "truncated");
}

TEST_F(Model, LoadRefusesCorruptHeaders) {
  const std::string text = saved_model_text();
  EXPECT_CONTAINS(load_error(replace_line(text, "grid.cols=", "grid.cols=abc")), "grid.cols");
  EXPECT_CONTAINS(load_error(replace_line(text, "svm_right.C=", "svm_right.X=1")), "svm_right");
  EXPECT_CONTAINS(load_error(replace_line(text, "info=", "info=a\\qb")), "escape");
  EXPECT_CONTAINS(load_error(replace_line(text, "preset=", "preset=fancy")), "fancy");
  EXPECT_CONTAINS(load_error(replace_line(text, "grid.rows=", "no equals sign here")), "key=value");
  EXPECT_FALSE(load_error(replace_line(text, "extraction.hue_bin_width=", "extraction.hue_bin_width=wide")).empty());
  EXPECT_FALSE(load_error(replace_line(text, "extraction.hue_bin_width=", "extraction.no_such_param=1")).empty());
  EXPECT_CONTAINS(load_error(text + "trailing"), "after the left_svm section");
  EXPECT_CONTAINS(load_error(replace_line(text, "right_svm ", "right_svm 99999999")), "truncated");
}

TEST_F(Model, LoadRefusesCorruptSvmSections) {
  const std::string text = saved_model_text();
  auto in_right = [&](const std::function<std::string(std::string)>& edit) {
    return load_error(edit_section(text, "right_svm", edit));
  };
  EXPECT_CONTAINS(in_right([](std::string s) { return replace_line(s, "label ", "label 1 31 75 999"); }), "999");
  EXPECT_CONTAINS(in_right([](std::string s) { return replace_line(s, "label ", "label 1 1 75 144"); }), "twice");
  EXPECT_CONTAINS(in_right([](std::string s) { return replace_line(s, "svm_type ", "svm_type nu_svc"); }), "c_svc");
  EXPECT_CONTAINS(in_right([](std::string s) { return replace_line(s, "nr_class ", "nr_class 100000"); }), "nr_class");
  EXPECT_CONTAINS(in_right([](std::string s) {
                    const size_t at = s.find("nr_sv ");
                    return s.erase(at, s.find('\n', at) + 1 - at);
                  }),
                  "no nr_sv");
  EXPECT_CONTAINS(in_right([](std::string s) { return replace_line(s, "total_sv ", "total_sv 3"); }), "total_sv");
  EXPECT_CONTAINS(in_right([](std::string s) { return s + "0.5 1:0.5\n"; }), "support vector lines");
  EXPECT_CONTAINS(in_right([](std::string s) {
                    const size_t sv = s.find("SV\n") + 3;
                    return s.substr(0, sv) + "0.5 0.5 0.5 5000:1 \n" + s.substr(s.find('\n', sv) + 1);
                  }),
                  "feature index 5000");
  EXPECT_CONTAINS(in_right([](std::string s) {
                    const size_t sv = s.find("SV\n") + 3;
                    return s.substr(0, sv) + "abc\n" + s.substr(s.find('\n', sv) + 1);
                  }),
                  "line");
}

// Random damage must give an error or a model, never a crash.
TEST_F(Model, LoadSurvivesRandomDamage) {
  const std::string text = saved_model_text();
  std::mt19937 rng(7);
  std::uniform_int_distribution<size_t> where(0, text.size() - 1);
  const std::string junk = "0123456789 :-.\nxe";
  std::uniform_int_distribution<size_t> what(0, junk.size() - 1);
  int refused = 0;
  for (int i = 0; i < 300; ++i) {
    std::string damaged = text;
    damaged[where(rng)] = junk[what(rng)];
    write_file(dir_ / "damaged.saslmodel", damaged);
    try {
      const WristModel m = WristModel::load((dir_ / "damaged.saslmodel").string());
      m.predict(fresh_->front().features);
    } catch (const sasl::Error&) {
      ++refused;
    }
  }
  EXPECT_GT(refused, 0);
}

TEST(Train, RefusesBadSvmParameters) {
  const auto samples = make_samples(8, 3);
  auto message = [&](const sasl::SvmParams& p) {
    try {
      train(samples, p);
    } catch (const sasl::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  sasl::SvmParams p = test_svm_params();
  p.C = 0;
  EXPECT_CONTAINS(message(p), "C <= 0");
  p = test_svm_params();
  p.gamma = -1;
  EXPECT_CONTAINS(message(p), "gamma < 0");
  p = test_svm_params();
  p.eps = 0;
  EXPECT_CONTAINS(message(p), "eps <= 0");
  p = test_svm_params();
  p.C = std::nan("");
  EXPECT_CONTAINS(message(p), "must be numbers");
}

TEST(Train, RefusesBadSamples) {
  auto samples = make_samples(8, 3);
  EXPECT_THROW(train({samples.front()}), sasl::Error);
  auto wrong_size = samples;
  wrong_size[3].features.pop_back();
  EXPECT_THROW(train(wrong_size), sasl::Error);
  for (int bad_cell : {0, 169}) {
    auto bad = samples;
    bad[2].left_cell = bad_cell;
    try {
      train(bad);
      ADD_FAILURE() << "cell " << bad_cell << " accepted";
    } catch (const sasl::Error& e) {
      EXPECT_CONTAINS(std::string(e.what()), std::to_string(bad_cell));
    }
  }
  sasl::GridSearch search;
  search.enabled = true;
  search.folds = 1;
  EXPECT_THROW(train(samples, test_svm_params(), search), sasl::Error);
  search.folds = 3;
  search.log2c_step = -1;  // goes away from log2c_end
  EXPECT_THROW(train(samples, test_svm_params(), search), sasl::Error);
}

TEST(Train, OneCellForAWristStillGivesAModel) {
  auto samples = make_samples(16, 4);
  for (auto& s : samples) s.left_cell = 100;
  const WristModel m = train(samples);
  const auto p = m.predict(samples.front().features);
  EXPECT_EQ(p.left_cell, 100);
  EXPECT_FLOAT_EQ(p.left_conf, 1.0f);
  const fs::path file = fs::path(::testing::TempDir()) / ("sasl_one_cell_" + std::to_string(getpid()) + ".saslmodel");
  m.save(file.string());
  EXPECT_EQ(WristModel::load(file.string()).predict(samples.front().features).left_cell, 100);
  fs::remove(file);
}

TEST(Train, LibsvmOutputGoesToTheLogAsWholeLines) {
  std::vector<std::string> lines;
  train(make_samples(16, 5), test_svm_params(), {}, [&](const std::string& line) { lines.push_back(line); });
  bool libsvm_spoke = false;
  for (const auto& line : lines) {
    ASSERT_FALSE(line.empty());
    EXPECT_EQ(line.back(), '\n');
    EXPECT_EQ(line.find('\n'), line.size() - 1) << line;
    libsvm_spoke |= line.find("optimization finished") != std::string::npos;
  }
  EXPECT_TRUE(libsvm_spoke);
}

// On two cores the left wrist trains in a child process beside the right one (train.cpp). The
// SVMs are libsvm's either way: the right one is the same model, the left one has the same support
// vectors and cells (only its probability folds come from another stretch of rand()), and every
// run in parallel gives the same file.
TEST(Train, WristsTrainedAtOnceMatchOneAfterTheOtherAndRepeat) {
  const auto samples = make_samples(40, 9);
  sasl::GridSearch sequential, parallel;
  sequential.threads = 1;
  parallel.threads = 2;
  std::vector<std::string> logged;
  const WristModel a = train(samples, test_svm_params(), sequential);
  const WristModel b = train(samples, test_svm_params(), parallel, [&](const std::string& l) { logged.push_back(l); });
  const WristModel c = train(samples, test_svm_params(), parallel);
  bool said_child = false;
  for (const auto& l : logged) said_child |= l.find("in a child process") != std::string::npos;
  EXPECT_TRUE(said_child);
  EXPECT_EQ(a.support_vectors_right(), b.support_vectors_right());
  EXPECT_EQ(a.support_vectors_left(), b.support_vectors_left());
  for (const auto& s : samples) {
    const auto pa = a.predict(s.features, false), pb = b.predict(s.features, false);
    EXPECT_EQ(pa.right_cell, pb.right_cell);
    EXPECT_EQ(pa.left_cell, pb.left_cell);
    const auto qb = b.predict(s.features, true);
    EXPECT_EQ(qb.left_prob.size(), 168u);
  }
  const fs::path dir = fs::path(::testing::TempDir());
  const std::string tag = std::to_string(getpid());
  a.save((dir / ("sasl_seq_" + tag + ".saslmodel")).string());
  b.save((dir / ("sasl_par1_" + tag + ".saslmodel")).string());
  c.save((dir / ("sasl_par2_" + tag + ".saslmodel")).string());
  const std::string ta = read_file(dir / ("sasl_seq_" + tag + ".saslmodel"));
  const std::string tb = read_file(dir / ("sasl_par1_" + tag + ".saslmodel"));
  EXPECT_EQ(tb, read_file(dir / ("sasl_par2_" + tag + ".saslmodel")));
  EXPECT_EQ(edit_section(ta, "left_svm", [](std::string) { return std::string("x\n"); }),
            edit_section(tb, "left_svm", [](std::string) { return std::string("x\n"); }));  // all but the left SVM
  for (const char* name : {"sasl_seq_", "sasl_par1_", "sasl_par2_"}) fs::remove(dir / (name + tag + ".saslmodel"));
}

TEST(Train, GridSearchPicksParametersThatCrossValidateWell) {
  const auto samples = make_samples(48, 6);
  sasl::GridSearch search;
  search.enabled = true;
  search.log2c_begin = -3, search.log2c_end = 5, search.log2c_step = 4;    // C 1/8, 2, 32
  search.log2g_begin = 1, search.log2g_end = -7, search.log2g_step = -4;  // gamma 2, 1/8, 1/128
  search.folds = 4;
  search.threads = 2;
  std::vector<std::string> log;
  sasl::TrainReport report;
  const WristModel m = train(samples, test_svm_params(), search, [&](const std::string& l) { log.push_back(l); }, &report);

  // One result line per (C, gamma) pair and wrist, each with its rate.
  std::map<std::string, double> rates;  // "right log2c=.. log2g=.." -> rate
  for (const auto& line : log) {
    if (line.find("] log2c=") == std::string::npos) continue;
    const std::string wrist = line.find("right wrist") != std::string::npos ? "right" : "left";
    const std::string pair = line.substr(line.find("log2c="), line.find(" rate=") - line.find("log2c="));
    rates[wrist + " " + pair] = std::stod(line.substr(line.find(" rate=") + 6));
  }
  ASSERT_EQ(rates.size(), 18u);

  EXPECT_GE(report.right_cv_accuracy, 90);
  EXPECT_GE(report.left_cv_accuracy, 90);
  EXPECT_GT(report.seconds, 0);
  for (const auto& [key, rate] : rates) {
    const bool right = key.rfind("right", 0) == 0;
    EXPECT_LE(rate, right ? report.right_cv_accuracy : report.left_cv_accuracy) << key;
  }
  // gamma = 2 makes every pair of distinct images nearly orthogonal: it must lose.
  EXPECT_LT(rates["right log2c=5 log2g=1"], report.right_cv_accuracy);
  EXPECT_NE(m.svm_right.gamma, 2.0);
  EXPECT_NE(m.svm_left.gamma, 2.0);
  for (double c : {m.svm_right.C, m.svm_left.C}) EXPECT_TRUE(c == 0.125 || c == 2 || c == 32) << c;

  // The folds do not depend on thread timing: a second run logs the same results.
  std::vector<std::string> again;
  search.threads = 3;
  train(samples, test_svm_params(), search, [&](const std::string& l) { again.push_back(l); });
  auto results_only = [](const std::vector<std::string>& lines) {
    std::vector<std::string> out;
    for (const auto& l : lines)
      if (l.find("] log2c=") != std::string::npos) out.push_back(l);
    return out;
  };
  EXPECT_EQ(results_only(log), results_only(again));
}

// Mirror augmentation (sasl train --mirror): the features flip left to right and the wrists swap.
TEST(Mirror, CellsAndFeaturesFlipAndTheWristsSwap) {
  const sasl::GridParams grid;
  EXPECT_EQ(sasl::mirrored_cell(grid, 1), 14);
  EXPECT_EQ(sasl::mirrored_cell(grid, 14), 1);
  EXPECT_EQ(sasl::mirrored_cell(grid, 15), 28);
  EXPECT_EQ(sasl::mirrored_cell(grid, 50), 49);  // row 3, column 7 -> column 6
  EXPECT_EQ(sasl::mirrored_cell(grid, 168), 155);  // bottom right -> bottom left
  for (int c = 1; c <= grid.cell_count(); ++c) EXPECT_EQ(sasl::mirrored_cell(grid, sasl::mirrored_cell(grid, c)), c);
  EXPECT_THROW(sasl::mirrored_cell(grid, 0), sasl::Error);

  const auto params = sasl::ExtractionParams::for_preset(sasl::Preset::Default);
  std::mt19937 rng(3);
  TrainingSample s;
  s.right_cell = 31;
  s.left_cell = 110;
  s.features = features_for(s.right_cell, s.left_cell, rng);
  s.features[0] = 0.5f;  // top-left corner: goes to the top-right corner
  const auto m = sasl::mirrored_samples({s}, grid, params);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].right_cell, sasl::mirrored_cell(grid, 110));
  EXPECT_EQ(m[0].left_cell, sasl::mirrored_cell(grid, 31));
  const int w = params.feature_width, h = params.feature_height;
  ASSERT_EQ(m[0].features.size(), s.features.size());
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) ASSERT_EQ(m[0].features[r * w + c], s.features[r * w + w - 1 - c]) << r << "," << c;
  EXPECT_EQ(m[0].features[w - 1], 0.5f);
  const auto back = sasl::mirrored_samples(m, grid, params);
  EXPECT_EQ(back[0].features, s.features);
  EXPECT_EQ(back[0].right_cell, s.right_cell);
  EXPECT_EQ(back[0].left_cell, s.left_cell);
}

TEST(Mirror, RefusedWhereTheFeaturesAreNotCentredOnTheFace) {
  std::mt19937 rng(4);
  TrainingSample s;
  s.right_cell = 1;
  s.left_cell = 12;
  s.features = features_for(1, 12, rng);
  const auto mod = sasl::ExtractionParams::for_preset(sasl::Preset::Mod);  // whole-frame features
  ASSERT_FALSE(mod.grid_features);
  try {
    sasl::mirrored_samples({s}, sasl::GridParams(), mod);
    ADD_FAILURE() << "no error";
  } catch (const sasl::Error& e) {
    EXPECT_CONTAINS(std::string(e.what()), "grid_features");
  }
  sasl::GridParams off_centre;
  off_centre.origin_left = 5;
  EXPECT_THROW(sasl::mirrored_samples({s}, off_centre, sasl::ExtractionParams::for_preset(sasl::Preset::Default)),
               sasl::Error);
  s.features.pop_back();
  EXPECT_THROW(sasl::mirrored_samples({s}, sasl::GridParams(), sasl::ExtractionParams::for_preset(sasl::Preset::Default)),
               sasl::Error);
}

// Trained on right wrists in the grid's left half only, a model knows no right-wrist cell of the
// mirrored poses; trained with their mirror images too, it places them.
TEST(Mirror, AMirroredModelPlacesTheOtherHandednessPoses) {
  const sasl::GridParams grid;
  const std::vector<TrainingSample> training = make_samples(64, 5);
  std::vector<TrainingSample> with_mirror = training;
  const auto params = sasl::ExtractionParams::for_preset(sasl::Preset::Default);
  for (auto& m : sasl::mirrored_samples(training, grid, params)) with_mirror.push_back(std::move(m));
  sasl::SvmParams svm = test_svm_params();
  svm.probability = false;
  const WristModel plain = train(training, svm), mirrored = train(with_mirror, svm);
  std::mt19937 rng(6);
  int plain_right = 0, mirrored_right = 0, mirrored_left = 0, n = 0;
  for (int r : kRightCells)
    for (int l : kLeftCells) {
      const int right = sasl::mirrored_cell(grid, l), left = sasl::mirrored_cell(grid, r);  // the mirrored pose
      const std::vector<float> f = features_for(right, left, rng);
      plain_right += plain.predict(f, false).right_cell == right;
      const auto p = mirrored.predict(f, false);
      mirrored_right += p.right_cell == right;
      mirrored_left += p.left_cell == left;
      ++n;
    }
  EXPECT_EQ(plain_right, 0);  // those cells are not among its classes
  EXPECT_GE(mirrored_right, n - 1);
  EXPECT_GE(mirrored_left, n - 1);
}

}  // namespace
