// The tests' clips, found and read in one place.
//
// Clips come as .mp4 (read through OpenCV's videoio) or as .y4m / .y4m.gz (read without it;
// tools/gpu-host/make_data.sh writes them for a GPU host without videoio, the real clips as
// real_<name>.y4m[.gz]). Where they are found: test_paths.hpp (carried_dir(), real_dir()).
#pragma once
#include <climits>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace sasl_test {

bool ends_with(const std::string& s, const std::string& suffix);

// A clip's file name without ".gz", ".y4m" and ".mp4": "real_x.y4m.gz" gives "real_x".
std::string clip_name(const std::filesystem::path& clip);
// The same clip under any of its names: "real_x.y4m.gz", "x.y4m" and "x.mp4" all give "x".
std::string clip_key(const std::filesystem::path& clip);

// carried_dir() when it names a folder (none, or one).
std::vector<std::filesystem::path> carried_dirs();
// The .y4m and .y4m.gz files in carried_dirs() whose names start with prefix ("real_",
// "procedural_"), sorted, one file for each clip_name.
std::vector<std::filesystem::path> carried_clips(const std::string& prefix);
// The real clips: the carried real_*.y4m[.gz] first, then the .mp4 files in real_dir() whose clip
// was not carried, sorted. Whether each can be read here shows when it is read.
std::vector<std::filesystem::path> real_clips();

// A clip as a plain file the video readers take: the clip itself, or for a .y4m.gz a temporary
// .y4m inflated from it (in the temporary folder, named with tag and the process id), removed
// with this object. Throws sasl::Error when the .gz cannot be read or the build has no zlib.
class PlainClip {
 public:
  explicit PlainClip(const std::filesystem::path& clip, const std::string& tag = "clip");
  ~PlainClip();
  PlainClip(const PlainClip&) = delete;
  PlainClip& operator=(const PlainClip&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::filesystem::path temporary_;
};

// The frames of the video file at path (sasl::open_video), every `every`-th from the first, at
// most limit of them, each its own copy. Throws sasl::Error when the file cannot be read here.
std::vector<cv::Mat> read_frames(const std::string& path, int limit = INT_MAX, int every = 1);
// The same for any clip, a .y4m.gz included (through PlainClip).
std::vector<cv::Mat> read_clip(const std::filesystem::path& clip, int limit = INT_MAX, int every = 1);

}  // namespace sasl_test
