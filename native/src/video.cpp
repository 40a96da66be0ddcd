#include "sasl/video.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>
#include <utility>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "sasl/atomic_file.hpp"
#include "sasl/error.hpp"

namespace sasl {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// MP4 / MOV (ISO base media): "ftyp" at byte 4. Their headers count the frames exactly.
bool is_iso_media(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char head[8] = {};
  in.read(head, 8);
  return in.gcount() == 8 && std::string(head + 4, 4) == "ftyp";
}

class CaptureSource final : public FrameSource {
 public:
  explicit CaptureSource(const std::string& path) : path_(path), exact_count_(is_iso_media(path)) {
    cap_.open(path, cv::CAP_FFMPEG);
    if (!cap_.isOpened()) cap_.open(path, cv::CAP_ANY);
    if (!cap_.isOpened())
      throw Error("cannot read video '" + path + "': " +
                  (exact_count_ ? "an MP4/MOV file without a video stream OpenCV can read (no frames, truncated or damaged)"
                                : "not a video file OpenCV can open"));
    if (!cap_.read(first_) || first_.empty())
      throw Error("cannot read video '" + path + "': no frames could be decoded");
    size_ = first_.size();
    fps_ = cap_.get(cv::CAP_PROP_FPS);
    if (!(fps_ > 0 && fps_ < 1000)) fps_ = 25;
    count_ = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_COUNT));
    if (count_ <= 0) count_ = -1;
  }
  bool next(cv::Mat& bgr) override {
    if (!first_.empty()) {
      bgr = first_;
      first_ = cv::Mat();
      ++delivered_;
      return true;
    }
    if (cap_.read(bgr) && !bgr.empty()) {
      ++delivered_;
      return true;
    }
    // FFmpeg ends a cut-off MP4 quietly, as if it were the end. The header's count is exact there,
    // give or take the frames an edit list drops (2 of 64 in a real clip): a stream that stops well
    // short of it is a truncated or damaged file, not a shorter video.
    if (exact_count_ && count_ > 0 && delivered_ < count_ - std::max(3, count_ / 20))
      throw Error("video '" + path_ + "' is truncated or damaged: only " + std::to_string(delivered_) + " of the " +
                  std::to_string(count_) + " frames its header announces could be decoded");
    return false;
  }
  double fps() const override { return fps_; }
  int frame_count() const override { return count_; }
  cv::Size size() const override { return size_; }  // of the decoded frames (after any rotation)

 private:
  std::string path_;
  bool exact_count_;
  cv::VideoCapture cap_;
  cv::Mat first_;
  cv::Size size_;
  double fps_ = 25;
  int count_ = -1;
  int delivered_ = 0;
};

// YUV4MPEG2: a text header, then "FRAME" + planar 8-bit Y, U, V. Read without videoio so that
// machines without OpenCV's video stack (a GPU host without Debian's OpenCV) can still be
// fed real frames.
class Y4mSource final : public FrameSource {
 public:
  explicit Y4mSource(const std::string& path) : path_(path), in_(path, std::ios::binary) {
    if (!in_) throw Error("cannot read video '" + path + "': cannot open the file");
    std::string header;
    std::getline(in_, header);
    std::istringstream tokens(header);
    std::string tok;
    tokens >> tok;
    if (tok != "YUV4MPEG2") throw Error("cannot read video '" + path + "': not a YUV4MPEG2 file");
    while (tokens >> tok) {
      if (tok[0] == 'W') size_.width = std::atoi(tok.c_str() + 1);
      else if (tok[0] == 'H') size_.height = std::atoi(tok.c_str() + 1);
      else if (tok[0] == 'F') {
        int num = 0, den = 1;
        if (std::sscanf(tok.c_str() + 1, "%d:%d", &num, &den) == 2 && den > 0) fps_ = double(num) / den;
      } else if (tok[0] == 'C') chroma_ = tok.substr(1);
    }
    if (size_.width <= 0 || size_.height <= 0 || size_.width > 16384 || size_.height > 16384)
      throw Error("cannot read video '" + path + "': bad YUV4MPEG2 size (1 to 16384 pixels a side)");
    if (!(fps_ > 0 && fps_ < 1000)) fps_ = 25;
    if (chroma_.rfind("420", 0) == 0) chroma_ = "420";
    else if (chroma_.rfind("444", 0) == 0) chroma_ = "444";
    else if (chroma_.rfind("mono", 0) == 0) chroma_ = "mono";
    else throw Error("cannot read video '" + path + "': YUV4MPEG2 colour space C" + chroma_ + " is not supported (420, 444, mono)");
    if (chroma_ == "420" && (size_.width % 2 || size_.height % 2))
      throw Error("cannot read video '" + path + "': 4:2:0 needs an even width and height");
    const size_t y = size_t(size_.area());
    frame_bytes_ = chroma_ == "444" ? 3 * y : chroma_ == "420" ? y + y / 2 : y;
    data_start_ = in_.tellg();
    in_.seekg(0, std::ios::end);
    const auto end = static_cast<long long>(in_.tellg());
    in_.seekg(data_start_);
    count_ = static_cast<int>((end - data_start_) / static_cast<long long>(frame_bytes_ + 6));
    if (count_ == 0 && end > data_start_)  // before a frame's worth of memory is asked for
      throw Error("cannot read video '" + path + "': the file is truncated: YUV4MPEG2 frame 0 is cut short");
    cv::Mat probe;
    if (!next(probe)) throw Error("cannot read video '" + path + "': no frames");
    in_.clear();
    in_.seekg(data_start_);
    read_ = 0;
  }
  bool next(cv::Mat& bgr) override {
    std::string line;
    if (!std::getline(in_, line)) return false;
    const std::string frame = "YUV4MPEG2 frame " + std::to_string(read_);
    if (line.rfind("FRAME", 0) != 0) throw Error("video '" + path_ + "' is damaged: " + frame + " has no FRAME header");
    buffer_.resize(frame_bytes_);
    if (!in_.read(reinterpret_cast<char*>(buffer_.data()), static_cast<std::streamsize>(frame_bytes_)))
      throw Error("video '" + path_ + "' is truncated: " + frame + " is cut short");
    ++read_;
    const int w = size_.width, h = size_.height;
    if (chroma_ == "420") {
      cv::Mat i420(h + h / 2, w, CV_8U, buffer_.data());
      cv::cvtColor(i420, bgr, cv::COLOR_YUV2BGR_I420);
    } else if (chroma_ == "444") {
      cv::Mat planes[3] = {cv::Mat(h, w, CV_8U, buffer_.data()), cv::Mat(h, w, CV_8U, buffer_.data() + w * h),
                           cv::Mat(h, w, CV_8U, buffer_.data() + 2 * w * h)};
      cv::Mat ycrcb, yuv;
      std::vector<cv::Mat> ycrcb_planes = {planes[0], planes[2], planes[1]};  // Y, V(Cr), U(Cb)
      cv::merge(ycrcb_planes, ycrcb);
      cv::cvtColor(ycrcb, bgr, cv::COLOR_YCrCb2BGR);
    } else {
      cv::Mat y(h, w, CV_8U, buffer_.data());
      cv::cvtColor(y, bgr, cv::COLOR_GRAY2BGR);
    }
    return true;
  }
  double fps() const override { return fps_; }
  int frame_count() const override { return count_; }
  cv::Size size() const override { return size_; }

 private:
  std::string path_;
  std::ifstream in_;
  cv::Size size_;
  double fps_ = 25;
  std::string chroma_ = "420";
  size_t frame_bytes_ = 0;
  std::streampos data_start_;
  int count_ = -1;
  int read_ = 0;  // frames read so far
  std::vector<unsigned char> buffer_;
};

class PreloadedSource final : public FrameSource {
 public:
  explicit PreloadedSource(std::unique_ptr<FrameSource> src) : fps_(src->fps()), size_(src->size()) {
    cv::Mat f;
    while (src->next(f)) frames_.push_back(f.clone());
  }
  bool next(cv::Mat& bgr) override {
    if (pos_ >= frames_.size()) return false;
    bgr = frames_[pos_++];
    return true;
  }
  double fps() const override { return fps_; }
  int frame_count() const override { return static_cast<int>(frames_.size()); }
  cv::Size size() const override { return size_; }

 private:
  std::vector<cv::Mat> frames_;
  size_t pos_ = 0;
  double fps_;
  cv::Size size_;
};

class ReadAheadSource final : public FrameSource {
 public:
  ReadAheadSource(std::unique_ptr<FrameSource> src, int depth)
      : src_(std::move(src)), depth_(std::max(1, depth)), fps_(src_->fps()), count_(src_->frame_count()),
        size_(src_->size()), reader_([this] { read_all(); }) {}

  ~ReadAheadSource() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    changed_.notify_all();
    reader_.join();
  }

  bool next(cv::Mat& bgr) override {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [this] { return !queue_.empty() || done_; });
    if (queue_.empty()) {
      if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
      return false;
    }
    bgr = std::move(queue_.front());
    queue_.pop_front();
    changed_.notify_all();
    return true;
  }
  double fps() const override { return fps_; }
  int frame_count() const override { return count_; }
  cv::Size size() const override { return size_; }

 private:
  void read_all() {
    try {
      for (;;) {
        cv::Mat frame;  // a new one each time: the source may reuse the memory of the Mat it is given
        if (!src_->next(frame)) break;
        std::unique_lock<std::mutex> lock(mutex_);
        changed_.wait(lock, [this] { return stop_ || static_cast<int>(queue_.size()) < depth_; });
        if (stop_) break;
        queue_.push_back(std::move(frame));
        changed_.notify_all();
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      error_ = std::current_exception();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    done_ = true;
    changed_.notify_all();
  }

  std::unique_ptr<FrameSource> src_;
  const int depth_;
  const double fps_;
  const int count_;
  const cv::Size size_;
  std::mutex mutex_;
  std::condition_variable changed_;  // a frame was queued or taken, the reader ended, or stop_
  std::deque<cv::Mat> queue_;
  bool done_ = false, stop_ = false;
  std::exception_ptr error_;
  std::thread reader_;  // last: starts once everything above is set up
};

bool looks_like_y4m(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[9] = {};
  in.read(magic, 9);
  return in.gcount() == 9 && std::string(magic, 9) == "YUV4MPEG2";
}

}  // namespace

std::unique_ptr<FrameSource> open_video(const std::string& path, bool preload) {
  // FFmpeg prints its own complaints ("moov atom not found") on stderr before sasl can say its own;
  // OpenCV reads this once, at its first use of FFmpeg. -8 is AV_LOG_QUIET. A user's value wins.
  static const bool quiet_ffmpeg = setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0) == 0;
  (void)quiet_ffmpeg;
  struct stat st {};
  if (path.empty()) throw Error("no video given");
  if (stat(path.c_str(), &st) != 0) throw Error("cannot read video '" + path + "': file not found");
  if (S_ISDIR(st.st_mode)) throw Error("cannot read video '" + path + "': is a folder, not a video file");
  // A pipe or a device would block or never end: only files (seeking is needed anyway).
  if (!S_ISREG(st.st_mode)) throw Error("cannot read video '" + path + "': not a regular file (a pipe, socket or device)");
  if (st.st_size == 0) throw Error("cannot read video '" + path + "': the file is empty (0 bytes)");
  if (FILE* f = std::fopen(path.c_str(), "rb")) std::fclose(f);
  else throw Error("cannot read video '" + path + "': " + (errno == EACCES ? "permission denied" : std::strerror(errno)));

  std::unique_ptr<FrameSource> src;
  if (ends_with(path, ".y4m") || looks_like_y4m(path)) src = std::make_unique<Y4mSource>(path);
  else src = std::make_unique<CaptureSource>(path);
  if (preload) src = std::make_unique<PreloadedSource>(std::move(src));
  return src;
}

std::unique_ptr<FrameSource> read_ahead(std::unique_ptr<FrameSource> source, int frames) {
  return std::make_unique<ReadAheadSource>(std::move(source), frames);
}

struct Y4mWriter::Impl {
  std::string path, tmp;
  FILE* file = nullptr;
  cv::Size size;
};

Y4mWriter::Y4mWriter(const std::string& path, cv::Size size, double fps) : impl_(new Impl) {
  impl_->path = path;
  impl_->tmp = temporary_path_beside(path);
  impl_->size = size;
  impl_->file = std::fopen(impl_->tmp.c_str(), "wb");
  if (!impl_->file) throw Error("cannot write '" + path + "'");
  const int num = static_cast<int>(std::lround(fps * 1000)), den = 1000;
  std::fprintf(impl_->file, "YUV4MPEG2 W%d H%d F%d:%d Ip A1:1 C444\n", size.width, size.height, num, den);
}

Y4mWriter::~Y4mWriter() {
  if (impl_->file) {
    std::fclose(impl_->file);
    std::remove(impl_->tmp.c_str());
  }
}

void Y4mWriter::write(const cv::Mat& bgr) {
  if (bgr.size() != impl_->size || bgr.type() != CV_8UC3) throw Error("Y4mWriter: frame size or type mismatch");
  cv::Mat ycrcb;
  cv::cvtColor(bgr, ycrcb, cv::COLOR_BGR2YCrCb);
  std::vector<cv::Mat> p;
  cv::split(ycrcb, p);
  std::fputs("FRAME\n", impl_->file);
  for (const cv::Mat& plane : {p[0], p[2], p[1]}) {  // Y, U(Cb), V(Cr)
    cv::Mat c = plane.isContinuous() ? plane : plane.clone();
    std::fwrite(c.data, 1, c.total(), impl_->file);
  }
}

void Y4mWriter::close() {
  if (!impl_->file) return;
  const bool ok = std::fclose(impl_->file) == 0;
  impl_->file = nullptr;
  if (!ok) {
    std::remove(impl_->tmp.c_str());
    throw Error("cannot write '" + impl_->path + "'");
  }
  replace_with_temporary(impl_->tmp, impl_->path);
}

}  // namespace sasl
