// Files from anyone: sizes and counts read from model, labels and feature files are
// checked before they are used, and the in-memory entry points the fuzz targets (tests/fuzz) call
// read exactly what the file readers read. The tests named for a fix say what the crafted file did
// before it (undefined behaviour the sanitizer build aborts on, or an exception other than
// sasl::Error); the others pin checks that were already right.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <climits>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/detail/pipeline.hpp"
#include "sasl/model.hpp"

namespace {

namespace fs = std::filesystem;

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const sasl::Error& e) {
    return e.what();
  }
  return "(no error)";
}

fs::path temp_file(const std::string& name, const std::string& data) {
  const fs::path p = fs::temp_directory_path() / ("sasl_untrusted_" + std::to_string(getpid()) + "_" + name);
  std::ofstream(p, std::ios::binary) << data;
  return p;
}

// A libsvm C-SVC RBF section with two classes (cells 1 and 2) and one support vector each, over
// 2x2 features.
std::string two_class_svm(const std::string& nr_class_line = "nr_class 2\n") {
  return "svm_type c_svc\nkernel_type rbf\ngamma 0.5\n" + nr_class_line +
         "total_sv 2\nrho 0.25\nlabel 1 2\nnr_sv 1 1\nSV\n1 1:0.5 3:1\n-1 2:0.75\n";
}

// A whole .saslmodel (docs/formats.md) around two sections, with a grid of cols x rows cells.
std::string model_file(const std::string& right, const std::string& left, int cols = 14, int rows = 12) {
  std::string out = "SASLMODEL 1\nextraction.feature_width=2\nextraction.feature_height=2\n";
  out += "grid.cols=" + std::to_string(cols) + "\ngrid.rows=" + std::to_string(rows) +
         "\ngrid.cell_per_face=0.5\ngrid.origin_left=7\ngrid.origin_up=3\n";
  for (const char* wrist : {"svm_right", "svm_left"})
    out += std::string(wrist) + ".C=1\n" + wrist + ".gamma=0.5\n" + wrist + ".probability=false\n" + wrist +
           ".cache_mb=100\n" + wrist + ".eps=0.001\n" + wrist + ".shrinking=true\n";
  out += "preset=default\n";
  out += "right_svm " + std::to_string(right.size()) + "\n" + right;
  out += "left_svm " + std::to_string(left.size()) + "\n" + left;
  return out;
}

TEST(UntrustedFiles, HandMadeModelLoadsFromMemoryAndFromAFile) {
  const std::string data = model_file(two_class_svm(), two_class_svm());
  const sasl::WristModel m = sasl::WristModel::load_from_memory(data, "hand-made");
  EXPECT_EQ(m.feature_size(), 4);
  EXPECT_EQ(m.support_vectors_right(), 2);
  const sasl::WristPrediction p = m.predict({0.5f, 0.f, 1.f, 0.f}, false);
  EXPECT_EQ(p.right_cell, 1);
  EXPECT_EQ(p.left_cell, 1);

  const fs::path file = temp_file("hand.saslmodel", data);
  const sasl::WristModel from_file = sasl::WristModel::load(file.string());
  fs::remove(file);
  for (const std::vector<float>& x : {std::vector<float>{0.5f, 0.f, 1.f, 0.f}, std::vector<float>{0.f, 0.75f, 0.f, 0.f}}) {
    EXPECT_EQ(from_file.predict(x, false).right_cell, m.predict(x, false).right_cell);
    EXPECT_EQ(from_file.predict(x, false).left_cell, m.predict(x, false).left_cell);
  }
  // Errors name the file as the caller called it.
  EXPECT_NE(error_of([] { sasl::WristModel::load_from_memory("", "named.saslmodel"); }).find("'named.saslmodel'"),
            std::string::npos);
}

// Before: the number of class pairs, nr_class * (nr_class - 1) / 2, was an int; the grid allows a
// million cells, and a section announcing 100,000 classes overflowed it (undefined behaviour; the
// sanitizer build aborted, the release build checked rho against a wrapped count).
TEST(UntrustedFiles, HugeClassCountIsRefusedWithoutOverflow) {
  const std::string section = two_class_svm("nr_class 100000\n");
  const std::string e = error_of(
      [&] { sasl::WristModel::load_from_memory(model_file(section, two_class_svm(), 1000, 1000), "huge.saslmodel"); });
  EXPECT_NE(e.find("rho needs 4999950000 values for 100000 classes, has 1"), std::string::npos) << e;
  // The largest count the grid allows.
  const std::string e2 = error_of([&] {
    sasl::WristModel::load_from_memory(model_file(two_class_svm("nr_class 1000000\n"), two_class_svm(), 1000, 1000),
                                       "huge.saslmodel");
  });
  EXPECT_NE(e2.find("rho needs 499999500000 values"), std::string::npos) << e2;
}

// Section sizes are checked against what the file holds before anything is cut out of it.
TEST(UntrustedFiles, SectionSizesBeyondTheFileAreRefused) {
  const std::string good = model_file(two_class_svm(), two_class_svm());
  for (const std::string size : {"18446744073709551615", "18446744073709551616", "4294967296", "999"}) {
    std::string bad = good;
    const size_t at = bad.find("right_svm ") + 10;
    bad.replace(at, bad.find('\n', at) - at, size);
    const std::string e = error_of([&] { sasl::WristModel::load_from_memory(bad, "m"); });
    EXPECT_TRUE(e.find("truncated") != std::string::npos || e.find("bad section line") != std::string::npos)
        << size << ": " << e;
  }
}

// Found by tests/fuzz's model target: a file whose last line is a section's size line, without its
// newline, left the reader's position past the end, and cutting the section out threw
// std::out_of_range ("basic_string_view::substr: __pos ... > __size"): no file name, and no
// sasl::Error for the CLI, the module or the add-on to report.
TEST(UntrustedFiles, FileEndingInASectionSizeLineIsRefused) {
  const std::string good = model_file(two_class_svm(), two_class_svm());
  const std::string right_only = good.substr(0, good.find("right_svm ")) + "right_svm 0";
  const std::string left_cut = good.substr(0, good.find("left_svm ")) + "left_svm 0";
  for (const auto& cut : {std::pair<std::string, std::string>{right_only, "right_svm"},
                          std::pair<std::string, std::string>{left_cut, "left_svm"}}) {
    const std::string e = error_of([&] { sasl::WristModel::load_from_memory(cut.first, "cut.saslmodel"); });
    EXPECT_NE(e.find("model file 'cut.saslmodel': " + cut.second + " section is truncated"), std::string::npos) << e;
  }
}

std::vector<sasl::FrameLabel> labels_from(const std::string& text, int cell_count = 0) {
  return sasl::parse_labels_csv(text, "labels.csv", cell_count);
}

// Before: a frame number or cell beyond an int's range went through static_cast<int>, which is
// undefined for such a double (the GCC sanitizer build's float-cast-overflow aborted); "nan"
// and "inf", which strtod reads, likewise.
TEST(UntrustedFiles, LabelNumbersBeyondAnIntAreRefused) {
  for (const std::string frame : {"3e9", "2147483648", "1e300", "-1", "0.5", "nan", "inf", "-inf"}) {
    const std::string e = error_of([&] { labels_from("frame,right_cell,left_cell\n" + frame + ",1,2\n"); });
    EXPECT_NE(e.find("labels 'labels.csv' line 2"), std::string::npos) << frame << ": " << e;
    EXPECT_TRUE(e.find("frame must be a whole number") != std::string::npos || e.find("is not a number") != std::string::npos)
        << frame << ": " << e;
  }
  EXPECT_EQ(labels_from("frame,right_cell,left_cell\n2147483647,1,2\n").at(0).frame, INT_MAX);

  for (const std::string cell : {"3e9", "2147483648", "1e300", "nan", "inf"}) {
    const std::string e = error_of([&] { labels_from("frame,right_cell,left_cell\n0," + cell + ",2\n"); });
    EXPECT_NE(e.find("line 2: right_cell"), std::string::npos) << cell << ": " << e;
  }
  for (const std::string x : {"nan", "inf", "-inf", "1e999"}) {
    const std::string e = error_of([&] { labels_from("frame,right_x,right_y,left_x,left_y\n0," + x + ",1,2,3\n"); });
    EXPECT_NE(e.find("line 2: right_x '" + x + "' is not a number"), std::string::npos) << x << ": " << e;
  }
}

TEST(UntrustedFiles, LabelsFromMemoryEqualLabelsFromAFile) {
  const std::string text =
      "frame,right_x,right_y,left_x,left_y,right_cell,left_cell\n0,10,20,30,40,,\n1,,,,,5,6\n\n3, 3.5 , 4 ,5,6,,\n";
  const fs::path file = temp_file("labels.csv", text);
  const auto from_file = sasl::read_labels_csv(file.string());
  fs::remove(file);
  const auto from_memory = labels_from(text);
  ASSERT_EQ(from_file.size(), 3u);
  ASSERT_EQ(from_memory.size(), from_file.size());
  for (size_t i = 0; i < from_file.size(); ++i) {
    EXPECT_EQ(from_memory[i].frame, from_file[i].frame);
    EXPECT_EQ(from_memory[i].has_pixels, from_file[i].has_pixels);
    EXPECT_EQ(from_memory[i].right_x, from_file[i].right_x);
    EXPECT_EQ(from_memory[i].right_cell, from_file[i].right_cell);
  }
  EXPECT_EQ(from_memory[2].right_x, 3.5);
}

// A feature file's counts (parameter lines, frames) are never allocated up front: a file that
// announces far more than it holds is refused at the first missing record.
TEST(UntrustedFiles, FeatureFileCountsBeyondTheFileAreRefused) {
  const std::string e1 = error_of([] { sasl::parse_features_file("SASLFEAT 1\nparams 18446744073709551615\n", "f"); });
  EXPECT_NE(e1.find("features 'f' is corrupt: parameter block cut short"), std::string::npos) << e1;
  const std::string e2 = error_of([] {
    sasl::parse_features_file("SASLFEAT 1\nparams 0\nvideo 64 48 15\nframes 18446744073709551615\n0 0 0 0 0 0 0 0 0 0 0 0 0 0\n",
                              "f");
  });
  EXPECT_NE(e2.find("frame record 1 cut short"), std::string::npos) << e2;
  // A frame whose features are announced but missing.
  const std::string e3 = error_of([] {
    sasl::parse_features_file("SASLFEAT 1\nparams 2\nfeature_height=480\nfeature_width=640\nvideo 64 48 15\nframes 1\n"
                              "0 1 0 0 9 9 0 0 9 9 100 1 50 1\n",
                              "f");
  });
  EXPECT_NE(e3.find("frame 0 features cut short"), std::string::npos) << e3;
  // And a good one reads as from a file.
  const std::string good =
      "SASLFEAT 1\nparams 2\nfeature_height=1\nfeature_width=2\nvideo 64 48 15\nframes 2\n"
      "0 0 0 0 0 0 0 0 0 0 0 0 0 0\n1 1 1 2 3 4 1 2 3 4 500 1 2 1\n\x07\xff\n";
  const sasl::FeatureFile ff = sasl::parse_features_file(good, "f");
  ASSERT_EQ(ff.frames.size(), 2u);
  EXPECT_EQ(ff.frames[1].features.cols, 2);
  EXPECT_EQ(ff.frames[1].features.at<unsigned char>(0, 1), 255);
  const fs::path file = temp_file("f.saslfeat", good);
  const sasl::FeatureFile from_file = sasl::read_features_file(file.string());
  fs::remove(file);
  ASSERT_EQ(from_file.frames.size(), 2u);
  EXPECT_EQ(from_file.frames[1].face_used, ff.frames[1].face_used);
}

}  // namespace

// A model file names its cascade (extraction.cascade): a device, a folder or a missing path is
// refused with one line before anything is opened, so such a model cannot hang or exhaust sasl.
TEST(UntrustedFiles, CascadePathsThatAreNotRegularFilesAreRefused) {
  for (const char* path : {"/dev/zero", "/tmp", "/nonexistent/cascade.xml"}) {
    sasl::ExtractionParams p = sasl::ExtractionParams::for_preset(sasl::Preset::Default);
    p.cascade = path;
    for (bool plain : {false, true}) {
      p.plain = plain;
      try {
        (void)sasl::pipeline::make_host_face_detector(p);
        ADD_FAILURE() << path << " was accepted as a cascade";
      } catch (const sasl::Error& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(path), std::string::npos) << what;
        EXPECT_TRUE(what.find("not a regular file") != std::string::npos || what.find("not found") != std::string::npos)
            << what;
      }
    }
  }
}

// A model, labels or features path that is a pipe (nothing ever written to it), a device or a
// folder is refused at once instead of blocking the read or reading forever.
TEST(UntrustedFiles, InputPathsThatAreNotRegularFilesAreRefused) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("sasl_fifo_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::string fifo = (dir / "pipe").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const std::vector<std::pair<std::string, std::function<void(const std::string&)>>> readers = {
      {"model", [](const std::string& p) { (void)sasl::WristModel::load(p); }},
      {"labels", [](const std::string& p) { (void)sasl::read_labels_csv(p); }},
      {"features", [](const std::string& p) { (void)sasl::read_features_file(p); }},
  };
  for (const auto& [what, read] : readers) {
    for (const std::string& path : {fifo, std::string("/dev/zero"), dir.string()}) {
      try {
        read(path);
        ADD_FAILURE() << what << ": " << path << " was accepted";
      } catch (const sasl::Error& e) {
        const std::string message = e.what();
        EXPECT_NE(message.find(path), std::string::npos) << message;
        EXPECT_TRUE(message.find("not a regular file") != std::string::npos || message.find("folder") != std::string::npos)
            << what << ": " << message;
      }
    }
  }
  std::filesystem::remove_all(dir);
}

// A frame labelled twice is refused with both lines named (it would otherwise be "the last one wins",
// silently); a frame listed once without a label and once with one is fine.
TEST(UntrustedFiles, AFrameLabelledTwiceIsRefused) {
  try {
    labels_from("frame,right_cell,left_cell\n0,5,6\n1,7,8\n0,9,10\n");
    ADD_FAILURE() << "a frame labelled twice was accepted";
  } catch (const sasl::Error& e) {
    EXPECT_NE(std::string(e.what()).find("line 4: frame 0 is labelled again (first on line 2)"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(labels_from("frame,right_cell,left_cell\n0,,\n0,5,6\n").size(), 1u);
}
