#include "sasl/live.hpp"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include <opencv2/videoio.hpp>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"

namespace sasl {

double steady_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

namespace {

bool all_digits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

// A camera or a stream through OpenCV's videoio: its reads block until the device delivers.
class CaptureSource final : public FrameSource {
 public:
  explicit CaptureSource(const std::string& source) {
    if (all_digits(source)) {
      camera_ = true;
      what_ = "camera " + source;
      cap_.open(std::stoi(source), cv::CAP_ANY);
    } else {
      what_ = "stream '" + source + "'";
      cap_.open(source, cv::CAP_FFMPEG);
    }
    if (!cap_.isOpened())
      throw Error(what_ + " could not be opened" +
                  (all_digits(source) ? " (no such camera, or another program is using it)" : ""));
    fps_ = cap_.get(cv::CAP_PROP_FPS);
    size_ = {static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH)), static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT))};
  }
  bool next(cv::Mat& bgr) override {
    if (!cap_.read(bgr) || bgr.empty()) {
      // A camera has no end: it was unplugged, or another program took it.
      if (camera_) throw Error(what_ + " stopped delivering frames (unplugged, or taken by another program)");
      return false;  // a stream that ends
    }
    if (bgr.type() != CV_8UC3) throw Error(what_ + " gives frames that are not 8-bit colour");
    return true;
  }
  double fps() const override { return fps_; }
  int frame_count() const override { return -1; }
  cv::Size size() const override { return size_; }

 private:
  cv::VideoCapture cap_;
  bool camera_ = false;
  std::string what_;
  double fps_ = 0;
  cv::Size size_;
};

double median_of(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

double quantile_of(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

// Shared by the LiveSession and its two threads: a capture thread blocked in a device's read cannot
// be interrupted, so stop() lets it go (detached) and it ends at its next frame, keeping the state
// alive until then.
struct LiveSession::State {
  std::unique_ptr<FrameSource> source;
  bool is_file = false;
  LiveOptions options;
  double fps = 25;
  cv::Size size;
  const WristModel* model = nullptr;
  std::unique_ptr<Extractor> extractor;
  std::unique_ptr<Classifier> classifier;

  mutable std::mutex mutex;
  std::condition_variable changed;
  bool stopping = false, capture_done = false, analysis_done = false, ended = false;
  std::string error;
  // The one-frame slot between the threads.
  cv::Mat slot;
  bool slot_full = false;
  int64_t slot_frame = 0;
  double slot_time = 0;
  // Counters and results.
  int64_t captured = 0, analysed = 0, dropped = 0, processed = 0;
  double started = 0, extra_seconds = 0;
  LiveResult latest;
  cv::Mat latest_frame;  // the frame latest answers, for showing it
  std::vector<LiveResult> results;  // since the last take_results()
  std::deque<double> latencies;

  std::thread capture_thread, analysis_thread;

  void fail(const std::string& what) {
    std::lock_guard<std::mutex> lock(mutex);
    if (error.empty()) error = what;
    stopping = true;
    changed.notify_all();
  }

  void capture() {
    try {
      const double start = steady_seconds();
      for (int64_t i = 0;; ++i) {
        {
          std::unique_lock<std::mutex> lock(mutex);
          if (stopping) break;
          if (is_file && !options.realtime) changed.wait(lock, [&] { return stopping || !slot_full; });
          if (stopping) break;
        }
        cv::Mat frame;
        if (!source->next(frame)) break;
        if (is_file && options.realtime) {
          // A file plays at its own rate: frame i is due i / fps after the first.
          const double due = start + static_cast<double>(i) / fps;
          std::unique_lock<std::mutex> lock(mutex);
          const auto until = std::chrono::steady_clock::time_point(
              std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(due)));
          if (changed.wait_until(lock, until, [&] { return stopping; })) break;
        }
        std::lock_guard<std::mutex> lock(mutex);
        if (slot_full) ++dropped;  // the analysis did not take the last one in time
        slot = std::move(frame);
        slot_full = true;
        slot_frame = i;
        slot_time = steady_seconds();
        ++captured;
        changed.notify_all();
      }
    } catch (const std::exception& e) {
      fail(e.what());
    }
    std::lock_guard<std::mutex> lock(mutex);
    capture_done = true;
    ended = !stopping;
    source.reset();  // the camera is released here, by the thread that read it
    changed.notify_all();
  }

  void analyse() {
    try {
      LiveResult last;
      for (;;) {
        cv::Mat frame;
        int64_t index;
        double captured_at;
        {
          std::unique_lock<std::mutex> lock(mutex);
          changed.wait(lock, [&] { return stopping || slot_full || capture_done; });
          if (stopping || !slot_full) break;  // stopped, or the source ended with nothing left
          frame = std::move(slot);
          slot_full = false;
          index = slot_frame;
          captured_at = slot_time;
          changed.notify_all();
        }
        FrameFeatures f = extractor->process(frame);
        LiveResult r = last;
        r.frame = index;
        r.capture_time = captured_at;
        r.processed = f.processed;
        r.face = f.face_used.area() > 0;
        if (f.processed && classifier) {
          const std::vector<float> row = feature_vector(f.features);
          std::vector<WristPrediction> p = classifier->predict(row.data(), 1, model->has_probabilities());
          if (p.size() != 1) throw Error("the classifier returned a wrong number of predictions");
          if (!model->signer.empty()) model->signer.apply(row.data(), model->grid, p[0]);
          r.right_cell = p[0].right_cell, r.left_cell = p[0].left_cell;
          r.right_conf = p[0].right_conf, r.left_conf = p[0].left_conf;
        }
        double extra;
        {
          std::lock_guard<std::mutex> lock(mutex);
          extra = extra_seconds;
        }
        if (extra > 0) std::this_thread::sleep_for(std::chrono::duration<double>(extra));
        r.result_time = steady_seconds();
        std::lock_guard<std::mutex> lock(mutex);
        r.sequence = ++analysed;
        processed += r.processed;
        latest = r;
        latest_frame = std::move(frame);
        last = r;
        results.push_back(r);
        latencies.push_back(r.result_time - r.capture_time);
        while (static_cast<int>(latencies.size()) > std::max(1, options.latency_window)) latencies.pop_front();
      }
    } catch (const std::exception& e) {
      fail(e.what());
    }
    std::lock_guard<std::mutex> lock(mutex);
    analysis_done = true;
    changed.notify_all();
  }
};

namespace {

void check_fit(const WristModel* model, const ExtractionParams& p) {
  if (model && model->feature_size() != p.feature_width * p.feature_height)
    throw Error("model expects " + std::to_string(model->feature_size()) + " features but the extraction makes " +
                std::to_string(p.feature_width * p.feature_height));
}

bool looks_like_file(const std::string& source) {
  return !all_digits(source) && source.find("://") == std::string::npos;
}

std::unique_ptr<FrameSource> open_source(const std::string& source) {
  if (source.empty()) throw Error("no live source given (a camera index, a stream URL or a video file)");
  if (looks_like_file(source)) return open_video(source);
  return std::make_unique<CaptureSource>(source);
}

}  // namespace

LiveSession::LiveSession(const std::string& source, const WristModel* model, const ExtractionParams& params,
                         const LiveOptions& options)
    : LiveSession((check_fit(model, params), open_source(source)), looks_like_file(source), model, params, options) {}

LiveSession::LiveSession(std::unique_ptr<FrameSource> source, bool is_file, const WristModel* model,
                         const ExtractionParams& params, const LiveOptions& options)
    : state_(std::make_shared<State>()) {
  check_fit(model, params);
  if (!source) throw Error("no live source");
  State& s = *state_;
  s.source = std::move(source);
  s.is_file = is_file;
  s.options = options;
  const double own = s.source->fps();
  s.fps = own > 0 && own < 1000 ? own : (options.fps > 0 ? options.fps : 25.0);
  s.size = s.source->size();
  s.model = model;
  ExtractionParams p = params;
  p.lead_in = false;  // it looks back from later frames: not for a live source
  auto backend = make_backend(options.backend);
  s.extractor = backend->make_extractor(p);
  if (model) s.classifier = backend->make_classifier(*model);
  s.started = steady_seconds();
  State* raw = state_.get();
  std::shared_ptr<State> keep = state_;
  s.analysis_thread = std::thread([raw] { raw->analyse(); });
  s.capture_thread = std::thread([keep] { keep->capture(); });
}

LiveSession::~LiveSession() { stop(); }

void LiveSession::stop() {
  State& s = *state_;
  {
    std::lock_guard<std::mutex> lock(s.mutex);
    s.stopping = true;
    s.changed.notify_all();
  }
  if (s.analysis_thread.joinable()) s.analysis_thread.join();
  // The analysis is over: its extractor's and classifier's worker threads go now, not with the object.
  s.extractor.reset();
  s.classifier.reset();
  if (s.capture_thread.joinable()) {
    std::unique_lock<std::mutex> lock(s.mutex);
    // A file or a live device normally ends its read within a frame; one that stalls is let go.
    const bool done = s.changed.wait_for(lock, std::chrono::seconds(2), [&] { return s.capture_done; });
    lock.unlock();
    if (done) s.capture_thread.join();
    else s.capture_thread.detach();
  }
}

LiveResult LiveSession::latest() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->latest;
}

cv::Mat LiveSession::latest_frame(int64_t* sequence) const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  if (sequence) *sequence = state_->latest.sequence;
  return state_->latest_frame;  // shared, not copied: the analysis gives each frame memory of its own
}

std::vector<LiveResult> LiveSession::take_results() {
  std::lock_guard<std::mutex> lock(state_->mutex);
  std::vector<LiveResult> out;
  out.swap(state_->results);
  return out;
}

LiveStats LiveSession::stats() const {
  const State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  LiveStats t;
  t.captured = s.captured, t.analysed = s.analysed, t.dropped = s.dropped, t.processed = s.processed;
  t.seconds = steady_seconds() - s.started;
  if (t.seconds > 0) t.capture_fps = s.captured / t.seconds, t.analysed_fps = s.analysed / t.seconds;
  const std::vector<double> lat(s.latencies.begin(), s.latencies.end());
  t.latency_median_ms = 1e3 * median_of(lat);
  t.latency_p99_ms = 1e3 * quantile_of(lat, 0.99);
  t.running = !s.analysis_done;
  t.ended = s.ended && s.analysis_done;
  t.error = s.error;
  return t;
}

bool LiveSession::running() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return !state_->analysis_done;
}

double LiveSession::fps() const { return state_->fps; }
int LiveSession::width() const { return state_->size.width; }
int LiveSession::height() const { return state_->size.height; }

void LiveSession::set_extra_analysis_seconds(double s) {
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->extra_seconds = std::max(0.0, s);
}

}  // namespace sasl
