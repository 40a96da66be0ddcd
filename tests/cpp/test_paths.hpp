// Where the tests find the source tree's files (models/, tests/data/generated): $SASL_SOURCE_DIR
// when it is set and not empty (a GPU host runs binaries built elsewhere from another folder;
// tools/run_cuda_tests.sh exports it), else the source folder of the build (the SASL_SOURCE_DIR
// definition tests/CMakeLists.txt gives the test binary).
#pragma once
#include <cstdlib>
#include <string>

namespace sasl_test {

inline std::string source_dir() {
  const char* env = std::getenv("SASL_SOURCE_DIR");
  if (env && *env) return env;
  return SASL_SOURCE_DIR;
}

}  // namespace sasl_test
