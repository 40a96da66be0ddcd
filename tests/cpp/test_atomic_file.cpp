// sasl/atomic_file.hpp: files written whole through a temporary file beside them.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/atomic_file.hpp"
#include "sasl/error.hpp"

namespace {

namespace fs = std::filesystem;

class AtomicFile : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) /
           ("sasl_atomic_" + std::to_string(getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  static std::string contents(const std::string& p) {
    std::ifstream in(p, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
  }
  // The names in the folder, sorted.
  std::vector<std::string> names() const {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(dir_)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  }
  fs::path dir_;
};

TEST_F(AtomicFile, WritesData) {
  sasl::write_file_atomically(path("a.txt"), std::string_view("hello\n"));
  EXPECT_EQ(contents(path("a.txt")), "hello\n");
  EXPECT_EQ(names(), std::vector<std::string>{"a.txt"});
}

TEST_F(AtomicFile, WritesThroughCallbackAndReplaces) {
  sasl::write_file_atomically(path("a.txt"), std::string_view("old"));
  std::string seen_tmp;
  sasl::write_file_atomically(path("a.txt"), [&](const std::string& tmp) {
    seen_tmp = tmp;
    std::ofstream(tmp) << "new content";
  });
  EXPECT_EQ(contents(path("a.txt")), "new content");
  EXPECT_EQ(fs::path(seen_tmp).parent_path(), dir_) << "temporary file not beside the target";
  EXPECT_EQ(names(), std::vector<std::string>{"a.txt"});
}

TEST_F(AtomicFile, ThrowingWriterLeavesOldFileAndNoTemporary) {
  sasl::write_file_atomically(path("a.txt"), std::string_view("old"));
  EXPECT_THROW(sasl::write_file_atomically(path("a.txt"),
                                           [&](const std::string& tmp) {
                                             std::ofstream(tmp) << "half";
                                             throw std::runtime_error("writer failed");
                                           }),
               std::runtime_error);
  EXPECT_EQ(contents(path("a.txt")), "old");
  EXPECT_EQ(names(), std::vector<std::string>{"a.txt"});
  // The same through write_atomically, which forwards to it.
  EXPECT_THROW(sasl::write_atomically(path("a.txt"),
                                      [&](const std::string& tmp) {
                                        std::ofstream(tmp) << "half";
                                        throw sasl::Error("writer failed");
                                      }),
               sasl::Error);
  EXPECT_EQ(contents(path("a.txt")), "old");
  EXPECT_EQ(names(), std::vector<std::string>{"a.txt"});
}

TEST_F(AtomicFile, RefusesMissingFolder) {
  const std::string target = path("nowhere/a.txt");
  bool called = false;
  try {
    sasl::write_file_atomically(target, [&](const std::string&) { called = true; });
    FAIL() << "no error";
  } catch (const sasl::Error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot write '" + target + "'"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(called);
  try {
    sasl::write_file_atomically(target, std::string_view("x"), "model file");
    FAIL() << "no error";
  } catch (const sasl::Error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot write model file '" + target + "'"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir_ / "nowhere"));
  EXPECT_TRUE(names().empty());
}

TEST_F(AtomicFile, RefusesFolderAsTargetAndRemovesTemporary) {
  fs::create_directory(dir_ / "sub");
  fs::create_directory(dir_ / "sub" / "inner");  // not empty: rename cannot replace it
  EXPECT_THROW(sasl::write_file_atomically(path("sub"), std::string_view("x")), sasl::Error);
  EXPECT_TRUE(fs::is_directory(dir_ / "sub"));
  EXPECT_EQ(names(), std::vector<std::string>{"sub"});
}

}  // namespace
