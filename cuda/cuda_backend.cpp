// The CUDA backend: the CPU backend's stages on the GPU, behind the same per-frame logic
// (sasl/detail/pipeline.hpp), so both take the same decisions from the same intermediate images.
//
// Per frame there are two phases, each one CUDA graph (or the same launches one by one when graphs
// are off):
//
//   A (motion)  upload the BGR frame; one kernel computes grey and the motion mask (frame
//               differencing against a ring of diff_span grey frames kept on the device, or the
//               Gaussian-mixture update) and counts the moving pixels; grey and the count come
//               back to pinned host memory.
//   host        face detection on the grey frame and the shared decisions (face reuse, gate,
//               nose patch, alignment, sides); the nose patch's hue histogram becomes a 256-entry
//               table (OpenCV's own calcHist / normalize / calcBackProject on the patch).
//   B (masks)   upload the table and the shift; six separable morphology passes: motion dilation
//               (its last pass ANDs with skin, computed on the fly from BGR -> HSV, the table and
//               the saturation/value gate), erode (erode_side + open_side - 1), dilate
//               (open_side + dilate_side - 1; its last pass writes the aligned image and counts
//               it); the area resize; the 40x30 features and the count come back.
//
// Throughput mode (process_batch): up to `slots` frames in flight, each with its own device
// buffers, pinned host buffers and stream for phase B. Phase A runs on one stream in frame order
// (the background model and the grey ring carry from frame to frame); while the host detects
// faces in frame i, the GPU is already on frame i+1's phase A and frame i-1's phase B.
// Latency mode (process): one slot, two graph launches and two waits per frame.
#include "sasl/cuda_backend.hpp"

#include <algorithm>
#include <thread>
#include <array>
#include <cstddef>
#include <cstring>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "cuda_check.cuh"
#include "kernels.cuh"
#include "sasl/detail/pipeline.hpp"
#ifdef SASL_CUDA_GPU_FACES
#include "gpu_face_detector.hpp"
#endif
#ifdef SASL_CUDA_GPU_SVM
#include "cuda_classifier.hpp"
#endif
#include "sasl/detail/backend_registry.hpp"
#include "sasl/error.hpp"
#include "sasl/stages.hpp"

namespace sasl {

// The devices, straight from the runtime (devices.cu); cuda_devices() answers with these once the
// backend is registered.
std::vector<DeviceInfo> cuda_devices_impl();

namespace {

using namespace sasl::cuda;

// Cleanup must not throw: the check still runs (the one macro), its error is dropped.
template <typename Fn>
void quietly(Fn&& fn) noexcept {
  try {
    fn();
  } catch (...) {
  }
}

template <typename T>
class DeviceArray {
 public:
  DeviceArray() = default;
  DeviceArray(const DeviceArray&) = delete;
  DeviceArray& operator=(const DeviceArray&) = delete;
  ~DeviceArray() { reset(); }
  void allocate(size_t count) {
    reset();
    SASL_CUDA_CHECK(cudaMalloc(reinterpret_cast<void**>(&p_), std::max<size_t>(count, 1) * sizeof(T)));
    n_ = count;
  }
  void zero(cudaStream_t s) { SASL_CUDA_CHECK(cudaMemsetAsync(p_, 0, n_ * sizeof(T), s)); }
  void reset() {
    if (p_) quietly([&] { SASL_CUDA_CHECK(cudaFree(p_)); });
    p_ = nullptr;
    n_ = 0;
  }
  T* get() const { return p_; }
  size_t size() const { return n_; }

 private:
  T* p_ = nullptr;
  size_t n_ = 0;
};

template <typename T>
class PinnedArray {
 public:
  PinnedArray() = default;
  PinnedArray(const PinnedArray&) = delete;
  PinnedArray& operator=(const PinnedArray&) = delete;
  ~PinnedArray() { reset(); }
  void allocate(size_t count) {
    reset();
    SASL_CUDA_CHECK(cudaHostAlloc(reinterpret_cast<void**>(&p_), std::max<size_t>(count, 1) * sizeof(T),
                                  cudaHostAllocDefault));
    std::memset(static_cast<void*>(p_), 0, std::max<size_t>(count, 1) * sizeof(T));
    n_ = count;
  }
  void reset() {
    if (p_) quietly([&] { SASL_CUDA_CHECK(cudaFreeHost(p_)); });
    p_ = nullptr;
    n_ = 0;
  }
  T* get() const { return p_; }

 private:
  T* p_ = nullptr;
  size_t n_ = 0;
};

class Stream {
 public:
  Stream() = default;
  Stream(const Stream&) = delete;
  Stream& operator=(const Stream&) = delete;
  ~Stream() {
    if (s_) quietly([&] { SASL_CUDA_CHECK(cudaStreamDestroy(s_)); });
  }
  void create() {
    if (s_) return;
    cudaStream_t s = nullptr;  // kept only once made: a failed call leaves no handle to destroy later
    SASL_CUDA_CHECK(cudaStreamCreateWithFlags(&s, cudaStreamNonBlocking));
    s_ = s;
  }
  cudaStream_t get() const { return s_; }
  void sync() const {
    if (s_) SASL_CUDA_CHECK(cudaStreamSynchronize(s_));
  }

 private:
  cudaStream_t s_ = nullptr;
};

class Event {
 public:
  Event() = default;
  Event(const Event&) = delete;
  Event& operator=(const Event&) = delete;
  ~Event() {
    if (e_) quietly([&] { SASL_CUDA_CHECK(cudaEventDestroy(e_)); });
  }
  void create() {
    if (e_) return;
    cudaEvent_t e = nullptr;
    SASL_CUDA_CHECK(cudaEventCreateWithFlags(&e, cudaEventDisableTiming));
    e_ = e;
  }
  cudaEvent_t get() const { return e_; }

 private:
  cudaEvent_t e_ = nullptr;
};

class GraphExec {
 public:
  GraphExec() = default;
  GraphExec(const GraphExec&) = delete;
  GraphExec& operator=(const GraphExec&) = delete;
  ~GraphExec() { reset(); }
  void reset() {
    if (g_) quietly([&] { SASL_CUDA_CHECK(cudaGraphExecDestroy(g_)); });
    g_ = nullptr;
  }
  // Records what enqueue() puts on `capture` (an idle stream used for nothing else) as a graph.
  template <typename Fn>
  void capture(cudaStream_t capture, Fn&& enqueue) {
    reset();
    SASL_CUDA_CHECK(cudaStreamBeginCapture(capture, cudaStreamCaptureModeThreadLocal));
    cudaGraph_t graph = nullptr;
    try {
      enqueue(capture);
    } catch (...) {
      quietly([&] { SASL_CUDA_CHECK(cudaStreamEndCapture(capture, &graph)); });
      if (graph) quietly([&] { SASL_CUDA_CHECK(cudaGraphDestroy(graph)); });
      throw;
    }
    SASL_CUDA_CHECK(cudaStreamEndCapture(capture, &graph));
    cudaGraphExec_t exec = nullptr;
    try {
      SASL_CUDA_CHECK(cudaGraphInstantiate(&exec, graph, 0));
    } catch (...) {
      quietly([&] { SASL_CUDA_CHECK(cudaGraphDestroy(graph)); });
      throw;
    }
    quietly([&] { SASL_CUDA_CHECK(cudaGraphDestroy(graph)); });
    g_ = exec;
  }
  bool ready() const { return g_ != nullptr; }
  void launch(cudaStream_t s) const { SASL_CUDA_CHECK(cudaGraphLaunch(g_, s)); }

 private:
  cudaGraphExec_t g_ = nullptr;
};

void use_device(int device) { SASL_CUDA_CHECK(cudaSetDevice(device)); }

void check_device(int device) {
  // cuda_devices_impl() treats "no driver" and "no device" as an empty answer.
  const std::vector<DeviceInfo> devices = cuda_devices_impl();
  if (devices.empty()) throw Error("backend 'cuda' is not available: no CUDA device found (use --backend cpu)");
  if (device < 0 || device >= static_cast<int>(devices.size()))
    throw Error("backend 'cuda': device " + std::to_string(device) + " does not exist (" +
                std::to_string(devices.size()) + " found)");
  const DeviceInfo& d = devices[device];
  if (d.compute_major < 8)
    throw Error("backend 'cuda' is not available: " + d.name + " has compute capability " +
                std::to_string(d.compute_major) + "." + std::to_string(d.compute_minor) +
                "; this build needs 8.0 or newer (use --backend cpu)");
  use_device(device);
  SASL_CUDA_CHECK(cudaFree(nullptr));  // creates the context now: a broken driver fails here, clearly
}

void copy_to_pinned(const cv::Mat& bgr, uint8_t* dst) {
  const size_t row = static_cast<size_t>(bgr.cols) * 3;
  if (bgr.isContinuous()) {
    std::memcpy(dst, bgr.data, row * bgr.rows);
  } else {
    for (int y = 0; y < bgr.rows; ++y) std::memcpy(dst + row * y, bgr.ptr(y), row);
  }
}

px::HsvTables hsv_tables() {
  px::HsvTables t{};
  px::fill_hsv_tables(t);
  return t;
}

// ---------------------------------------------------------------------------------------------

class CudaStages final : public pipeline::FrameStages {
 public:
  CudaStages(const ExtractionParams& p, const CudaOptions& o) : p_(p), o_(o), capacity_(o.slots) {
    if (o_.slots < 1 || o_.slots > 64) throw Error("backend 'cuda': slots must be 1..64");
    use_device(o_.device);
  }

  ~CudaStages() override {
    // Nothing may be in flight when the buffers go.
    quietly([&] { sync_all(); });
  }

  int batch_capacity() const override { return capacity_; }
  std::vector<std::string> warnings() const override { return warnings_; }

  size_t prefetch(const std::vector<cv::Mat>& frames) override {
    if (frames.empty()) return 0;
    use_device(o_.device);
    init(frames.front().size());
    sync_all();
    reset_queue();
    const size_t n = std::min(frames.size(), ensure_slots(frames.size()));
    for (size_t i = 0; i < n; ++i) {
      start_phase_a(*slots_[i], frames[i]);
      queue_.push_back(static_cast<int>(i));
    }
    return n;
  }

  void begin_frame(const cv::Mat& bgr) override {
    use_device(o_.device);
    if (next_ < queue_.size()) {
      current_ = queue_[next_++];
      if (slots_[current_]->frame_data != bgr.data)
        throw Error("backend 'cuda': frames reached begin_frame in another order than prefetched");
      return;
    }
    // Latency mode: one frame, slot 0.
    init(bgr.size());
    sync_all();
    reset_queue();
    current_ = 0;
    ensure_slots(1);
    start_phase_a(*slots_[0], bgr);
  }

  pipeline::GreyFrame grey() override {
    Slot& s = *slots_[current_];
    SASL_CUDA_CHECK(cudaEventSynchronize(s.phase_a_done.get()));
    pipeline::GreyFrame g;
    g.host = cv::Mat(size_, CV_8U, s.h_grey.get());
    g.device = s.grey.get();
    g.device_step = static_cast<size_t>(size_.width);
    g.size = size_;
    g.ready_event = s.phase_a_done.get();
    return g;
  }

  bool motion(int& pixels) override {
    Slot& s = *slots_[current_];
    SASL_CUDA_CHECK(cudaEventSynchronize(s.phase_a_done.get()));
    pixels = s.has_motion ? static_cast<int>(*s.h_count_a.get()) : 0;
    return s.has_motion;
  }

  cv::Mat motion_image() override {
    Slot& s = *slots_[current_];
    cv::Mat m = cv::Mat::zeros(size_, CV_8U);
    if (!s.has_motion) return m;
    download(m, s.motion.get(), s.stream_b.get());
    return m;
  }

  void masks(const cv::Mat& bgr, const pipeline::MaskPlan& plan, FrameFeatures& out, StageImages* st) override {
    Slot& s = *slots_[current_];
    // The nose patch's hue table, from the host frame (the same pixels the device converts).
    cv::Mat patch_hsv(plan.nose.size(), CV_8UC3);
    if (plan.nose.area() > 0) cv::cvtColor(bgr(plan.nose), patch_hsv, cv::COLOR_BGR2HSV);
    const std::array<uint8_t, 256> table = stages::skin_hue_table(patch_hsv, p_);
    std::memcpy(s.h_params_b.get()->hue_table, table.data(), table.size());
    s.h_params_b.get()->shift_x = p_.grid_features ? 0 : plan.shift.x;  // grid features: no alignment shift
    s.h_params_b.get()->shift_y = p_.grid_features ? 0 : plan.shift.y;
    // The features' source: the grid's region around the face used, or the (shifted) whole frame.
    const cv::Rect region = p_.grid_features ? stages::grid_region(out.face_used) : cv::Rect({0, 0}, size_);
    AreaRegion& r = s.h_params_b.get()->region;
    r.x = region.x;
    r.y = region.y;
    r.width = region.width;
    r.height = region.height;
    r.scale_x = px::area_scale(region.width, p_.feature_width);
    r.scale_y = px::area_scale(region.height, p_.feature_height);
    r.on_device = !block_mean_ && stages::area_resize_is_general(region.size(), p_.feature_width, p_.feature_height);

    set_sides(std::max(plan.fill_side, 1), px::composed_erode_side(plan.erode_side, plan.open_side),
              px::composed_dilate_side(plan.open_side, plan.dilate_side));
    SASL_CUDA_CHECK(cudaStreamWaitEvent(s.stream_b.get(), s.phase_a_done.get(), 0));
    if (o_.use_graphs) {
      if (!s.graph_b.ready()) s.graph_b.capture(capture_.get(), [&](cudaStream_t c) { enqueue_b(s, c); });
      s.graph_b.launch(s.stream_b.get());
    } else {
      enqueue_b(s, s.stream_b.get());
    }
    s.pending = &out;
    s.processed = out.processed;
    if (!st) return;

    // Stage images (debugging, the preview): synchronous.
    s.stream_b.sync();
    const cv::Mat features = complete(s);
    if (!s.skin.get()) s.skin.allocate(n_);
    launch_skin_mask(s.bgr.get(), s.params_b.get(), skin_test(), s.skin.get(), static_cast<int>(n_), s.stream_b.get());
    st->skin.create(size_, CV_8U);
    download(st->skin, s.skin.get(), s.stream_b.get());
    st->moving_skin.create(size_, CV_8U);
    download(st->moving_skin, s.moving_skin.get(), s.stream_b.get());
    st->cleaned.create(size_, CV_8U);
    download(st->cleaned, s.cleaned.get(), s.stream_b.get());
    st->features = features;
  }

  void finish() override {
    for (auto& sp : slots_) {
      Slot& s = *sp;
      if (!s.pending) continue;
      s.stream_b.sync();
      complete(s);
    }
    reset_queue();
  }

 private:
  struct Slot {
    // device
    DeviceArray<uint8_t> bgr, grey, motion, moving_skin, t1, t2, cleaned, features, skin;
    DeviceArray<unsigned> count_a, count_b;
    DeviceArray<FrameParamsA> params_a;
    DeviceArray<FrameParamsB> params_b;
    // pinned host
    PinnedArray<uint8_t> h_bgr, h_grey, h_features, h_cleaned;
    PinnedArray<unsigned> h_count_a, h_count_b;
    PinnedArray<FrameParamsA> h_params_a;
    PinnedArray<FrameParamsB> h_params_b;
    Stream stream_b;
    Event phase_a_done;
    GraphExec graph_a, graph_b;
    // this frame
    const void* frame_data = nullptr;
    bool has_motion = false;
    bool processed = false;
    FrameFeatures* pending = nullptr;  // phase B started, results not read yet
  };

  void init(cv::Size size) {
    if (n_ > 0) {
      if (size != size_) throw Error("frame size changed within the video");
      return;
    }
    size_ = size;
    n_ = static_cast<size_t>(size.area());
    try {
      allocate_video_state();
    } catch (const OutOfMemory& e) {
      n_ = 0;
      throw Error("backend 'cuda': out of device memory for the video's state at " + std::to_string(size.width) + "x" +
                  std::to_string(size.height) + " (" + e.what() + "); use --backend cpu");
    } catch (...) {
      n_ = 0;  // try again on the next frame rather than run with half the state
      throw;
    }
  }

  void allocate_video_state() {
    if (!stream_a_.get()) stream_a_.create();
    if (!capture_.get()) capture_.create();
    const px::HsvTables t = hsv_tables();
    tables_.allocate(512);
    // On stream_a_, which is synchronised below. (A plain cudaMemcpy from pageable memory may return
    // before its DMA has finished, and the non-blocking streams do not wait for the legacy stream.)
    SASL_CUDA_CHECK(cudaMemcpyAsync(tables_.get(), &t, sizeof(t), cudaMemcpyHostToDevice, stream_a_.get()));
    static_assert(sizeof(px::HsvTables) == 512 * sizeof(int), "HSV tables layout");
    if (p_.motion == MotionMethod::Mog2) {
      const size_t m = px::kMog2Mixtures;
      weight_.allocate(m * n_);
      var_.allocate(m * n_);
      mean_.allocate(3 * m * n_);
      modes_.allocate(n_);
      weight_.zero(stream_a_.get());
      var_.zero(stream_a_.get());
      mean_.zero(stream_a_.get());
      modes_.zero(stream_a_.get());
    } else {
      ring_.allocate(static_cast<size_t>(p_.diff_span) * n_);
      ring_.zero(stream_a_.get());
    }
    // Otherwise (grid features, other sizes) the general area path runs on the device where OpenCV takes it.
    block_mean_ = !p_.grid_features &&
                  stages::area_resize_is_block_mean(size_, p_.feature_width, p_.feature_height, block_x_, block_y_);
    if (block_mean_) inv_area_ = 1.f / static_cast<float>(block_x_ * block_y_);
    stream_a_.sync();
  }

  // Slots for `wanted` frames in flight (at most the capacity). Out of device (or pinned host)
  // memory on the way: the slots made so far become the capacity, said once in warnings(), and
  // the work carries on with them; with not even one slot it is an error. Returns the slots there are.
  size_t ensure_slots(size_t wanted) {
    wanted = std::min(wanted, static_cast<size_t>(capacity_));
    try {
      while (slots_.size() < wanted) add_slot();
    } catch (const OutOfMemory& e) {
      if (slots_.empty())
        throw Error("backend 'cuda': out of device memory for one " + std::to_string(size_.width) + "x" +
                    std::to_string(size_.height) + " frame (" + e.what() + "); use --backend cpu");
      const size_t failed_at = slots_.size() + 1;
      // One slot less than fitted leaves headroom for what the new slots still need (their graphs).
      if (slots_.size() > 1) slots_.pop_back();  // (nothing is in flight: callers reset the queue first)
      warnings_.push_back("CUDA device " + std::to_string(o_.device) + " ran out of memory with " +
                          std::to_string(failed_at) + " frames in flight: carried on with " +
                          std::to_string(slots_.size()) + " (the results do not depend on it)");
      capacity_ = static_cast<int>(slots_.size());
    }
    return slots_.size();
  }

  void add_slot() {
    auto s = std::make_unique<Slot>();  // freed again if an allocation below fails
    const size_t features = static_cast<size_t>(p_.feature_width) * p_.feature_height;
    s->bgr.allocate(3 * n_);
    s->grey.allocate(n_);
    s->motion.allocate(n_);
    s->moving_skin.allocate(n_);
    s->t1.allocate(n_);
    s->t2.allocate(n_);
    s->cleaned.allocate(n_);
    s->features.allocate(features);
    s->count_a.allocate(1);
    s->count_b.allocate(1);
    s->params_a.allocate(1);
    s->params_b.allocate(1);
    s->h_bgr.allocate(3 * n_);
    s->h_grey.allocate(n_);
    s->h_features.allocate(features);
    s->h_count_a.allocate(1);
    s->h_count_b.allocate(1);
    s->h_params_a.allocate(1);
    s->h_params_b.allocate(1);
    s->stream_b.create();
    s->phase_a_done.create();
    slots_.push_back(std::move(s));
  }

  void sync_all() {
    stream_a_.sync();
    for (auto& s : slots_) s->stream_b.sync();
  }

  void reset_queue() {
    queue_.clear();
    next_ = 0;
    for (auto& s : slots_) s->pending = nullptr;
  }

  // Fills the slot's pinned frame and per-frame values, then starts phase A on the ordered stream.
  void start_phase_a(Slot& s, const cv::Mat& bgr) {
    if (bgr.size() != size_ || bgr.type() != CV_8UC3) throw Error("frame size changed within the video");
    copy_to_pinned(bgr, s.h_bgr.get());
    s.frame_data = bgr.data;
    FrameParamsA& fp = *s.h_params_a.get();
    fp = FrameParamsA{};
    const long long n = frames_++;  // frames before this one
    if (p_.motion == MotionMethod::Mog2) {
      const long long nframes = n + 1;
      fp.mog2 = px::mog2_params(nframes, p_.mog2_history, p_.mog2_var_threshold);
      fp.mog2_discard = nframes == 1;
      s.has_motion = nframes > 1;
    } else {
      fp.has_reference = n >= p_.diff_span;
      fp.ring_index = static_cast<int>(n % p_.diff_span);
      s.has_motion = fp.has_reference != 0;
    }
    if (o_.use_graphs) {
      if (!s.graph_a.ready()) s.graph_a.capture(capture_.get(), [&](cudaStream_t c) { enqueue_a(s, c); });
      s.graph_a.launch(stream_a_.get());
    } else {
      enqueue_a(s, stream_a_.get());
    }
    SASL_CUDA_CHECK(cudaEventRecord(s.phase_a_done.get(), stream_a_.get()));
  }

  void enqueue_a(Slot& s, cudaStream_t c) {
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.params_a.get(), s.h_params_a.get(), sizeof(FrameParamsA), cudaMemcpyHostToDevice, c));
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.bgr.get(), s.h_bgr.get(), 3 * n_, cudaMemcpyHostToDevice, c));
    SASL_CUDA_CHECK(cudaMemsetAsync(s.count_a.get(), 0, sizeof(unsigned), c));
    const int n = static_cast<int>(n_);
    if (p_.motion == MotionMethod::Mog2) {
      launch_grey_mog2(s.bgr.get(), s.grey.get(), Mog2State{weight_.get(), var_.get(), mean_.get(), modes_.get()},
                       s.params_a.get(), s.motion.get(), s.count_a.get(), n, c);
    } else {
      launch_grey_diff(s.bgr.get(), s.grey.get(), ring_.get(), n_, s.params_a.get(), s.motion.get(), s.count_a.get(), n,
                       p_.diff_threshold, c);
    }
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.h_grey.get(), s.grey.get(), n_, cudaMemcpyDeviceToHost, c));
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.h_count_a.get(), s.count_a.get(), sizeof(unsigned), cudaMemcpyDeviceToHost, c));
  }

  void enqueue_b(Slot& s, cudaStream_t c) {
    const int w = size_.width, h = size_.height;
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.params_b.get(), s.h_params_b.get(), sizeof(FrameParamsB), cudaMemcpyHostToDevice, c));
    SASL_CUDA_CHECK(cudaMemsetAsync(s.count_b.get(), 0, sizeof(unsigned), c));
    SASL_CUDA_CHECK(cudaMemsetAsync(s.cleaned.get(), 0, n_, c));

    ColumnEpilogue and_skin;
    and_skin.mode = ColumnOutput::AndSkin;
    and_skin.bgr = s.bgr.get();
    and_skin.fp = s.params_b.get();
    and_skin.skin = skin_test();
    ColumnEpilogue plain;
    ColumnEpilogue shift_count;
    shift_count.mode = ColumnOutput::ShiftCount;
    shift_count.fp = s.params_b.get();
    shift_count.count = s.count_b.get();

    // moving skin = skin AND dilate(motion, fill)
    launch_morph_rows(s.motion.get(), s.t1.get(), w, h, fill_, true, c);
    launch_morph_cols(s.t1.get(), s.moving_skin.get(), w, h, fill_, true, and_skin, tile_width_, c);
    // erode, open, dilate = erode (e + o - 1), dilate (o + d - 1); the last pass aligns and counts
    launch_morph_rows(s.moving_skin.get(), s.t1.get(), w, h, erode_, false, c);
    launch_morph_cols(s.t1.get(), s.t2.get(), w, h, erode_, false, plain, tile_width_, c);
    launch_morph_rows(s.t2.get(), s.t1.get(), w, h, dilate_, true, c);
    launch_morph_cols(s.t1.get(), s.cleaned.get(), w, h, dilate_, true, shift_count, tile_width_, c);

    const size_t features = static_cast<size_t>(p_.feature_width) * p_.feature_height;
    if (block_mean_) {
      launch_area_resize(s.cleaned.get(), w, s.features.get(), p_.feature_width, p_.feature_height, block_x_, block_y_,
                         inv_area_, c);
    } else {
      // The region is read on the device (params_b), so this one graph serves every face position;
      // a frame whose region takes another OpenCV path is resized on the host in complete().
      const auto* region = reinterpret_cast<const AreaRegion*>(reinterpret_cast<const char*>(s.params_b.get()) +
                                                               offsetof(FrameParamsB, region));
      launch_general_area_resize(s.cleaned.get(), w, h, region, s.features.get(), p_.feature_width,
                                 p_.feature_height, c);
    }
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.h_features.get(), s.features.get(), features, cudaMemcpyDeviceToHost, c));
    SASL_CUDA_CHECK(cudaMemcpyAsync(s.h_count_b.get(), s.count_b.get(), sizeof(unsigned), cudaMemcpyDeviceToHost, c));
  }

  // Phase B's sides are fixed for a video once it has a face (they depend on the frame size or on
  // the first face); when they change, the kernels are prepared again and the graphs recaptured.
  void set_sides(int fill, int erode, int dilate) {
    if (fill == fill_ && erode == erode_ && dilate == dilate_) return;
    sync_all();
    for (auto& s : slots_) s->graph_b.reset();
    const int max_k = std::max({fill, erode, dilate});
    check_morph_rows(size_.width, max_k, o_.device);
    tile_width_ = prepare_morph_cols(size_.height, max_k, o_.device);
    fill_ = fill;
    erode_ = erode;
    dilate_ = dilate;
  }

  SkinTest skin_test() const {
    SkinTest t;
    t.hsv_tables = tables_.get();
    t.gate = p_.skin_sv_gate ? 1 : 0;
    t.s_min = p_.skin_s_min;
    t.v_min = p_.skin_v_min;
    t.v_max = p_.skin_v_max;
    return t;
  }

  // Phase B is done: fill in its results. Returns the features image. A frame that is not
  // processed ran phase B for its stage images only: its results stay as they are (cleaned_pixels
  // 0), as on the CPU, so that they never depend on whether stage images were asked for.
  cv::Mat complete(Slot& s) {
    FrameFeatures& out = *s.pending;
    s.pending = nullptr;
    if (s.processed) out.cleaned_pixels = static_cast<int>(*s.h_count_b.get());
    cv::Mat features;
    if (block_mean_ || s.h_params_b.get()->region.on_device) {  // the features came back resized
      features = cv::Mat(p_.feature_height, p_.feature_width, CV_8U, s.h_features.get()).clone();
    } else {
      // A region OpenCV resizes on another path (an upscale, a 2x2 or integer ratio of the grid's
      // region): the cleaned mask comes back and is resized on the host, as the CPU does (the mask
      // already carries the alignment shift: the shift given here is none).
      if (!s.h_cleaned.get()) s.h_cleaned.allocate(n_);
      SASL_CUDA_CHECK(cudaMemcpyAsync(s.h_cleaned.get(), s.cleaned.get(), n_, cudaMemcpyDeviceToHost, s.stream_b.get()));
      s.stream_b.sync();
      cv::Mat cleaned(size_, CV_8U, s.h_cleaned.get());
      ExtractionParams shifted = p_;
      shifted.align_faces = false;
      features = stages::feature_image(cleaned, out.face_used, {0, 0}, shifted);
    }
    if (s.processed) out.features = features;
    return features;
  }

  void download(cv::Mat& dst, const uint8_t* src, cudaStream_t stream) {
    CV_Assert(dst.isContinuous() && dst.total() * dst.elemSize() == n_);
    SASL_CUDA_CHECK(cudaMemcpyAsync(dst.data, src, n_, cudaMemcpyDeviceToHost, stream));
    SASL_CUDA_CHECK(cudaStreamSynchronize(stream));
  }

  ExtractionParams p_;
  CudaOptions o_;
  cv::Size size_;
  size_t n_ = 0;
  Stream stream_a_, capture_;
  DeviceArray<int> tables_;
  DeviceArray<uint8_t> ring_;
  DeviceArray<float> weight_, var_, mean_;
  DeviceArray<uint8_t> modes_;
  int capacity_;  // frames in flight at most: o_.slots, or fewer after running out of memory
  std::vector<std::string> warnings_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::vector<int> queue_;
  size_t next_ = 0;
  int current_ = 0;
  long long frames_ = 0;
  bool block_mean_ = false;
  int block_x_ = 0, block_y_ = 0;
  float inv_area_ = 0;
  int fill_ = 0, erode_ = 0, dilate_ = 0, tile_width_ = 32;
};

class CudaBackend final : public Backend {
 public:
  explicit CudaBackend(const CudaOptions& o) : o_(o) {}
  std::string name() const override { return "cuda"; }
  std::unique_ptr<Extractor> make_extractor(const ExtractionParams& params) const override {
    return std::make_unique<pipeline::PipelineExtractor>(params, face_detector(params),
                                                         std::make_unique<CudaStages>(params, o_));
  }
  // The classifier works on a thread of its own while the next batch is extracted: the GPU SVM on
  // its own stream (the frames' streams do not wait for it), or the host's batched SVM.
  bool classify_beside_extraction() const override { return true; }
  // Both wrist SVMs on the GPU (svm_gpu.hpp), where this build has them.
  std::unique_ptr<Classifier> make_classifier(const WristModel& model) const override {
#ifdef SASL_CUDA_GPU_SVM
    return cuda::make_gpu_classifier(model, o_.device);
#else
    return make_cpu_classifier(model);
#endif
  }

 private:
  // The one place the detector is chosen (CudaOptions::gpu_faces, or the gpu_faces parameter).
  std::unique_ptr<pipeline::FaceDetector> face_detector(const ExtractionParams& params) const {
    if (!o_.gpu_faces && !params.gpu_faces) {
      // The host search is what every frame waits for: give it the host's cores (the threads
      // parameter, or one per core up to 8; the faces are the same with any number).
      const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
      const int threads = params.plain ? 1 : params.threads > 0 ? params.threads : std::min(cores, 8);
      return pipeline::make_host_face_detector(params, threads);
    }
#ifdef SASL_CUDA_GPU_FACES
    return cuda::make_gpu_face_detector(params);
#else
    throw Error("backend 'cuda': this build has no GPU face detector (cuda/face_detect.cu)");
#endif
  }

  CudaOptions o_;
};

// ---------------------------------------------------------------------------------------------
// Single kernels for the tests
//
// Every copy and kernel goes on the one test stream, in order. (A plain cudaMemcpy from pageable
// host memory may return before its DMA to the device has finished, and a kernel on a
// cudaStreamNonBlocking stream does not wait for it: a kernel could read a half-uploaded image.)

struct TestStream {
  explicit TestStream(int device) {
    check_device(device);
    s.create();
  }
  Stream s;
};

template <typename T>
void upload(DeviceArray<T>& d, const void* src, size_t bytes, cudaStream_t stream) {
  SASL_CUDA_CHECK(cudaMemcpyAsync(d.get(), src, bytes, cudaMemcpyHostToDevice, stream));
}

// Waits for everything before it on the stream, then copies (and waits for the copy).
void download_to(void* dst, const void* src, size_t bytes, cudaStream_t stream) {
  SASL_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyDeviceToHost, stream));
  SASL_CUDA_CHECK(cudaStreamSynchronize(stream));
}

}  // namespace

std::unique_ptr<Backend> make_cuda_backend(const CudaOptions& options) {
  check_device(options.device);
  return std::make_unique<CudaBackend>(options);
}

void register_cuda_backend() {
  detail::BackendEntry entry;
  entry.name = "cuda";
  entry.devices = &cuda_devices_impl;
  entry.make = [](int device) {
    CudaOptions o;
    o.device = device;
    return make_cuda_backend(o);
  };
  detail::register_backend(entry);
}

namespace cuda_kernels {

void colour(const cv::Mat& bgr_in, cv::Mat& grey, cv::Mat& hsv, int device) {
  CV_Assert(bgr_in.type() == CV_8UC3);
  TestStream ts(device);
  const cv::Mat bgr = bgr_in.isContinuous() ? bgr_in : bgr_in.clone();
  const size_t n = bgr.total();
  DeviceArray<uint8_t> d_bgr, d_grey, d_hsv;
  DeviceArray<int> d_tables;
  d_bgr.allocate(3 * n);
  d_grey.allocate(n);
  d_hsv.allocate(3 * n);
  d_tables.allocate(512);
  const px::HsvTables t = hsv_tables();
  upload(d_tables, &t, sizeof(t), ts.s.get());
  upload(d_bgr, bgr.data, 3 * n, ts.s.get());
  launch_colour_check(d_bgr.get(), d_grey.get(), d_hsv.get(), d_tables.get(), static_cast<int>(n), ts.s.get());
  grey.create(bgr.size(), CV_8U);
  hsv.create(bgr.size(), CV_8UC3);
  download_to(grey.data, d_grey.get(), n, ts.s.get());
  download_to(hsv.data, d_hsv.get(), 3 * n, ts.s.get());
}

cv::Mat erode_dilate(const cv::Mat& mask_in, int erode_side, int dilate_side, int device) {
  CV_Assert(mask_in.type() == CV_8U && erode_side >= 1 && dilate_side >= 1 && (erode_side & 1) && (dilate_side & 1));
  TestStream ts(device);
  const cv::Mat mask = mask_in.isContinuous() ? mask_in : mask_in.clone();
  const int w = mask.cols, h = mask.rows;
  const size_t n = mask.total();
  DeviceArray<uint8_t> a, b, c;
  a.allocate(n);
  b.allocate(n);
  c.allocate(n);
  upload(a, mask.data, n, ts.s.get());
  const int max_k = std::max(erode_side, dilate_side);
  check_morph_rows(w, max_k, device);
  const int tw = prepare_morph_cols(h, max_k, device);
  launch_morph_rows(a.get(), b.get(), w, h, erode_side, false, ts.s.get());
  launch_morph_cols(b.get(), c.get(), w, h, erode_side, false, ColumnEpilogue{}, tw, ts.s.get());
  launch_morph_rows(c.get(), b.get(), w, h, dilate_side, true, ts.s.get());
  launch_morph_cols(b.get(), a.get(), w, h, dilate_side, true, ColumnEpilogue{}, tw, ts.s.get());
  cv::Mat out(mask.size(), CV_8U);
  download_to(out.data, a.get(), n, ts.s.get());
  return out;
}

cv::Mat area_resize(const cv::Mat& img_in, int width, int height, int device) {
  CV_Assert(img_in.type() == CV_8U);
  int bx = 0, by = 0;
  if (!stages::area_resize_is_block_mean(img_in.size(), width, height, bx, by))
    throw Error("cuda_kernels::area_resize: not an integer block-mean ratio");
  TestStream ts(device);
  const cv::Mat img = img_in.isContinuous() ? img_in : img_in.clone();
  DeviceArray<uint8_t> d_in, d_out;
  d_in.allocate(img.total());
  d_out.allocate(static_cast<size_t>(width) * height);
  upload(d_in, img.data, img.total(), ts.s.get());
  launch_area_resize(d_in.get(), img.cols, d_out.get(), width, height, bx, by, 1.f / static_cast<float>(bx * by),
                     ts.s.get());
  cv::Mat out(height, width, CV_8U);
  download_to(out.data, d_out.get(), out.total(), ts.s.get());
  return out;
}

cv::Mat general_area_resize(const cv::Mat& img_in, const cv::Rect& region, int width, int height, int device) {
  CV_Assert(img_in.type() == CV_8U);
  if (!stages::area_resize_is_general(region.size(), width, height))
    throw Error("cuda_kernels::general_area_resize: not OpenCV's general area path");
  TestStream ts(device);
  const cv::Mat img = img_in.isContinuous() ? img_in : img_in.clone();
  AreaRegion r{region.x, region.y, region.width, region.height, px::area_scale(region.width, width),
               px::area_scale(region.height, height), 1};
  DeviceArray<uint8_t> d_in, d_out;
  DeviceArray<AreaRegion> d_region;
  d_in.allocate(img.total());
  d_out.allocate(static_cast<size_t>(width) * height);
  d_region.allocate(1);
  upload(d_in, img.data, img.total(), ts.s.get());
  upload(d_region, &r, sizeof(r), ts.s.get());
  launch_general_area_resize(d_in.get(), img.cols, img.rows, d_region.get(), d_out.get(), width, height, ts.s.get());
  cv::Mat out(height, width, CV_8U);
  download_to(out.data, d_out.get(), out.total(), ts.s.get());
  return out;
}

size_t DeviceMemoryBallast::free_bytes(int device) {
  use_device(device);
  size_t free = 0, total = 0;
  SASL_CUDA_CHECK(cudaMemGetInfo(&free, &total));
  return free;
}

DeviceMemoryBallast::DeviceMemoryBallast(size_t keep_free_bytes, int device) : device_(device) {
  check_device(device);
  // Large blocks first, then smaller ones, so that what is left is close to keep_free_bytes.
  for (size_t block = size_t(1) << 30; block >= (size_t(1) << 20); block /= 2) {
    while (free_bytes(device) > keep_free_bytes + block) {
      void* p = nullptr;
      if (cudaMalloc(&p, block) != cudaSuccess) {
        cudaGetLastError();
        break;
      }
      blocks_.push_back(p);
      held_ += block;
    }
  }
}

DeviceMemoryBallast::~DeviceMemoryBallast() {
  quietly([&] { use_device(device_); });
  for (void* p : blocks_) cudaFree(p);
}

}  // namespace cuda_kernels

}  // namespace sasl
