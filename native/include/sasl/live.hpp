// Live analysis: frames from a camera, a stream or a file played at its own rate, analysed as they
// come on a thread of their own, the latest result handed out without blocking.
//
// Two threads: capture reads frames and leaves the newest in a one-frame slot (a frame that was not
// taken before the next one arrived is dropped, never queued), analysis takes the slot's frame and
// runs extraction, both SVMs and a signer model's exemplars on it. The decoder is the per-frame one
// (no look-ahead): an analysed frame under the motion gate holds the last cells, as the avatar holds
// its pose. Extraction sees the analysed frames in order, so with nothing dropped its answers are
// analyse_video's with the lead-in off (the lead-in looks back from later frames).
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sasl/model.hpp"
#include "sasl/params.hpp"
#include "sasl/video.hpp"

namespace sasl {

struct LiveOptions {
  std::string backend = "cpu";
  // A file is played at its own frame rate (frames dropped when the analysis falls behind); off:
  // as fast as it decodes, each frame waiting for the analysis to take it (nothing dropped).
  bool realtime = true;
  double fps = 0;          // a file's or stream's rate when its own is unknown (0: 25)
  int latency_window = 1000;  // latencies kept for the statistics (the most recent)
};

// One analysed frame's answer.
struct LiveResult {
  int64_t sequence = 0;        // 1, 2, ... per analysed frame; 0: nothing analysed yet
  int64_t frame = -1;          // the source's frame number (0 = first captured)
  double capture_time = 0;     // steady clock (CLOCK_MONOTONIC) seconds when the frame was captured
  double result_time = 0;      // ... when its answer was ready
  bool processed = false;      // false: under the motion gate or no face; cells are the last ones
  bool face = false;           // a face was found or held
  int right_cell = 0, left_cell = 0;  // 0: no cells yet
  float right_conf = 0, left_conf = 0;
};

struct LiveStats {
  int64_t captured = 0, analysed = 0, dropped = 0, processed = 0;
  double seconds = 0;                  // since it started
  double capture_fps = 0, analysed_fps = 0;  // since it started
  double latency_median_ms = 0, latency_p99_ms = 0;  // capture to answer, analysed frames
  bool running = false;  // the threads are working
  bool ended = false;    // the source has no more frames (a file's end, a closed stream)
  std::string error;     // what stopped it, when something did
};

class LiveSession {
 public:
  // source: a camera index ("0"), a stream URL or a video file. Throws sasl::Error when it cannot be
  // opened or the model and parameters do not fit. model may be null (no cells: extraction only);
  // it must outlive this object.
  LiveSession(const std::string& source, const WristModel* model, const ExtractionParams& params,
              const LiveOptions& options = {});
  // Any frame source (a file's is paced by options.realtime like a file's path).
  LiveSession(std::unique_ptr<FrameSource> source, bool is_file, const WristModel* model,
              const ExtractionParams& params, const LiveOptions& options = {});
  ~LiveSession();  // stops and joins
  LiveSession(const LiveSession&) = delete;
  LiveSession& operator=(const LiveSession&) = delete;

  LiveResult latest() const;  // never blocks on the analysis
  // The newest analysed frame (BGR) and its result's sequence number; empty before the first.
  cv::Mat latest_frame(int64_t* sequence = nullptr) const;
  // Every analysed frame's result in order since the last call (for recording a take).
  std::vector<LiveResult> take_results();
  LiveStats stats() const;
  void stop();  // ends both threads and releases the source; idempotent
  bool running() const;
  double fps() const;  // the source's frame rate
  int width() const;
  int height() const;

  // Test hook: extra time each analysed frame takes (a slow machine), seconds.
  void set_extra_analysis_seconds(double s);

 private:
  struct State;
  std::shared_ptr<State> state_;
};

double steady_seconds();  // the clock of capture_time and result_time

}  // namespace sasl
