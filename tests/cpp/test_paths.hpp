// Where the tests find their files, in one place:
//
// - source_dir(): the source tree (models/, examples/), the folder the build was configured from
//   (the SASL_SOURCE_DIR definition tests/CMakeLists.txt gives the test binary). The environment
//   variable SASL_SOURCE_DIR, when set and not empty, overrides it for a test binary run from
//   another folder than the one it was built in (tools/gpu-host/README.md).
// - real_dir(): the real signer clips, $SASL_SHARED_DIR/real when that variable is set and not
//   empty, else the folder the build found (-DSASL_SHARED_DIR, by default shared/ inside or beside
//   the checkout); empty when there is none. real_clip(name) is a clip's path there (empty when
//   missing) and real_missing(name) the reason a test that needs it skips with.
// - carried_dir(): $SASL_CUDA_CLIPS, a folder of files for a machine without OpenCV's videoio and
//   opencv-data (tools/gpu-host/make_data.sh: clips as .y4m[.gz], the face cascade, the astronaut
//   photograph); empty when unset.
// - default_cascade(): "" (the library's default cascade) where that is installed, else the copy in
//   carried_dir(); set it as ExtractionParams::cascade.
#pragma once
#include <cstdlib>
#include <filesystem>
#include <string>

namespace sasl_test {

inline std::string env_or_empty(const char* name) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : std::string();
}

inline std::string source_dir() {
  const std::string env = env_or_empty("SASL_SOURCE_DIR");
  return env.empty() ? std::string(SASL_SOURCE_DIR) : env;
}

inline std::string real_dir() {
  const std::string env = env_or_empty("SASL_SHARED_DIR");
  const std::string shared = env.empty() ? std::string(SASL_SHARED_DIR) : env;
  return shared.empty() ? std::string() : shared + "/real";
}

inline std::string real_clip(const std::string& name) {
  const std::string dir = real_dir();
  std::error_code ec;
  return !dir.empty() && std::filesystem::exists(dir + "/" + name, ec) ? dir + "/" + name : std::string();
}

inline std::string real_missing(const std::string& name) {
  const std::string dir = real_dir();
  const std::string how = "set SASL_SHARED_DIR, or configure with -DSASL_SHARED_DIR, to the folder holding real/";
  if (dir.empty()) return "no real-clip folder (" + how + "): " + name + " not found";
  return name + " not found in " + dir + " (SASL_SHARED_DIR/real)";
}

inline std::string carried_dir() { return env_or_empty("SASL_CUDA_CLIPS"); }

inline std::string default_cascade() {
  std::error_code ec;
  if (std::filesystem::exists(SASL_TEST_CASCADE, ec)) return "";
  const std::string dir = carried_dir();
  return dir.empty() ? std::string() : dir + "/haarcascade_frontalface_alt2.xml";
}

}  // namespace sasl_test
