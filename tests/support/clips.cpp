// The tests' clips: finding them, inflating .y4m.gz, reading their frames (clips.hpp).
#include "clips.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <set>

#ifdef SASL_HAVE_ZLIB
#include <zlib.h>
#endif

#include "sasl/error.hpp"
#include "sasl/video.hpp"
#include "test_paths.hpp"

namespace fs = std::filesystem;

namespace sasl_test {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string clip_name(const fs::path& clip) {
  std::string n = clip.filename().string();
  for (const char* ext : {".gz", ".y4m", ".mp4"})
    if (ends_with(n, ext)) n.resize(n.size() - std::strlen(ext));
  return n;
}

std::string clip_key(const fs::path& clip) {
  const std::string n = clip_name(clip);
  return n.rfind("real_", 0) == 0 ? n.substr(5) : n;
}

std::vector<fs::path> carried_dirs() {
  std::vector<fs::path> out;
  const std::string dir = carried_dir();
  std::error_code ec;
  if (!dir.empty() && fs::is_directory(dir, ec)) out.emplace_back(dir);
  return out;
}

std::vector<fs::path> carried_clips(const std::string& prefix) {
  std::vector<fs::path> out;
  std::set<std::string> names;
  for (const auto& d : carried_dirs()) {
    std::vector<fs::path> here;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(d, ec)) {
      const std::string n = e.path().filename().string();
      if (n.rfind(prefix, 0) == 0 && (ends_with(n, ".y4m") || ends_with(n, ".y4m.gz"))) here.push_back(e.path());
    }
    std::sort(here.begin(), here.end());
    for (const auto& p : here)
      if (names.insert(clip_name(p)).second) out.push_back(p);
  }
  return out;
}

std::vector<fs::path> real_clips() {
  std::vector<fs::path> out = carried_clips("real_");
  std::set<std::string> have;
  for (const auto& p : out) have.insert(clip_key(p));
  const std::string shared = real_dir();
  std::error_code ec;
  if (!shared.empty() && fs::is_directory(shared, ec)) {
    std::vector<fs::path> mp4;
    for (const auto& e : fs::directory_iterator(shared, ec))
      if (e.path().extension() == ".mp4" && !have.count(e.path().stem().string())) mp4.push_back(e.path());
    std::sort(mp4.begin(), mp4.end());
    out.insert(out.end(), mp4.begin(), mp4.end());
  }
  return out;
}

PlainClip::PlainClip(const fs::path& clip, const std::string& tag) : path_(clip.string()) {
  if (!ends_with(path_, ".gz")) return;
  const std::string gz = path_;
#ifdef SASL_HAVE_ZLIB
  gzFile in = gzopen(gz.c_str(), "rb");
  if (!in) throw sasl::Error("cannot open '" + gz + "'");
  temporary_ = fs::temp_directory_path() /
               ("sasl_" + tag + "_" + std::to_string(getpid()) + "_" + clip_name(clip) + ".y4m");
  std::ofstream out(temporary_, std::ios::binary);
  std::vector<char> buf(1 << 20);
  int n;
  while ((n = gzread(in, buf.data(), static_cast<unsigned>(buf.size()))) > 0) out.write(buf.data(), n);
  gzclose(in);
  out.close();
  if (n < 0 || !out) {
    std::error_code ec;
    fs::remove(temporary_, ec);
    throw sasl::Error(n < 0 ? "corrupt '" + gz + "'" : "cannot write '" + temporary_.string() + "'");
  }
  path_ = temporary_.string();
#else
  (void)tag;
  throw sasl::Error("'" + gz + "' is gzip-compressed and this build has no zlib");
#endif
}

PlainClip::~PlainClip() {
  std::error_code ec;
  if (!temporary_.empty()) fs::remove(temporary_, ec);
}

std::vector<cv::Mat> read_frames(const std::string& path, int limit, int every) {
  std::vector<cv::Mat> frames;
  auto src = sasl::open_video(path);
  cv::Mat f;
  for (int index = 0; static_cast<int>(frames.size()) < limit && src->next(f); ++index)
    if (index % every == 0) frames.push_back(f.clone());
  return frames;
}

std::vector<cv::Mat> read_clip(const fs::path& clip, int limit, int every) {
  const PlainClip plain(clip, "read");
  return read_frames(plain.path(), limit, every);
}

}  // namespace sasl_test
