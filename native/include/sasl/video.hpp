// Frame sources: a video streamed frame by frame through OpenCV's videoio (memory does not grow
// with video length), a raw YUV4MPEG2 (.y4m) file read without videoio, or either preloaded into
// memory first (the thesis's "preload all frames" mode for fair timing).
#pragma once
#include <memory>
#include <string>

#include <opencv2/core.hpp>

namespace sasl {

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual bool next(cv::Mat& bgr) = 0;  // false at the end; throws sasl::Error on a broken stream
  virtual double fps() const = 0;
  virtual int frame_count() const = 0;  // best estimate; -1 if unknown
  virtual cv::Size size() const = 0;
};

// Throws sasl::Error with one clear line for a missing, unreadable, empty or non-video file.
std::unique_ptr<FrameSource> open_video(const std::string& path, bool preload = false);

// Decodes ahead on a thread of its own, up to `frames` frames, so that decoding overlaps the work
// on the frames already read. Frames come out in order, each in memory of its own (a frame stays
// valid after the next is read); an error of the stream is thrown by the next() that reaches it.
std::unique_ptr<FrameSource> read_ahead(std::unique_ptr<FrameSource> source, int frames);

// Writes frames as .y4m in 4:4:4 (no chroma subsampling, so a BGR -> y4m -> BGR round trip is
// off by rounding only). Used by tools and tests.
class Y4mWriter {
 public:
  Y4mWriter(const std::string& path, cv::Size size, double fps);
  ~Y4mWriter();
  void write(const cv::Mat& bgr);
  void close();  // renames the temporary file into place
 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sasl
