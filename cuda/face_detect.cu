// The GPU half of CascadeDetector (face_detect.hpp): integral images, window evaluation and the
// CPU scan's skip rule on the device. The host half (cascade_xml.cpp) plans the scales, resizes
// each scale with OpenCV's cv::resize and groups the hits.
//
// Layout: every layer (one per scale) lives in the same buffers with one row stride, stacked
// vertically: layer i's integral images take rows row_offset[i] .. row_offset[i] + h_i (h_i + 1
// rows, w_i + 1 columns), and its resized 8-bit image rows row_offset[i] .. row_offset[i] + h_i - 1
// of the image buffer. Feature offsets are then the same for every layer, as in OpenCV's sbuf.
//
// Exactness: integral images are integer sums (associative, so the order of the parallel scan does
// not matter; the squared sums wrap modulo 2^32 exactly as OpenCV's int32 ones do), and windows are
// evaluated by cascade::evaluate_window, the function the host port runs, with rounded intrinsics.
// The CPU scan skips the position after a window rejected by the first stage; here every window is
// evaluated and a second pass per row replays the skip rule, so the hits are the ones the CPU finds.
#include <algorithm>
#include <cstring>
#include <string>

#include "cuda_check.cuh"
#include "device_buffer.cuh"
#include "gpu_cascade_runner.hpp"
#include "sasl/detail/face_cascade.hpp"

namespace sasl {
namespace cuda {
namespace cascade {

using namespace detail::cascade;

namespace {

struct DevLayer {
  int w, h;         // resized image size
  int row_offset;   // first integral row in the stacked buffers
  int ystep;
  int nx, ny;       // window grid: x = ix * ystep (ix < nx), y = iy * ystep (iy < ny)
  int win_offset;   // first window index of this layer
  int scan_offset;  // first scan-row index of this layer
};


// Grow-only pinned host buffer.
class PinnedBuffer {
 public:
  PinnedBuffer() = default;
  ~PinnedBuffer() {
    if (ptr_) cudaFreeHost(ptr_);
  }
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;

  void ensure(size_t bytes) {
    if (bytes <= capacity_) return;
    if (ptr_) {
      SASL_CUDA_CHECK(cudaFreeHost(ptr_));
      ptr_ = nullptr;
      capacity_ = 0;
    }
    SASL_CUDA_CHECK(cudaMallocHost(reinterpret_cast<void**>(&ptr_), std::max<size_t>(bytes, 1)));
    capacity_ = bytes;
  }
  uint8_t* get() const { return ptr_; }

 private:
  uint8_t* ptr_ = nullptr;
  size_t capacity_ = 0;
};

__device__ __forceinline__ int find_layer_by_row(const DevLayer* layers, int nlayers, int row) {
  int li = 0;
  while (li + 1 < nlayers && layers[li + 1].row_offset <= row) ++li;
  return li;
}

// One warp per integral row: row 0 of a layer is zeros; row q holds the prefix sums of image row
// q - 1 along x (column 0 = 0). The column pass then makes them 2-D integrals.
__global__ void integral_rows_kernel(const uint8_t* img, int* sum, uint32_t* sq, size_t stride,
                                     const DevLayer* layers, int nlayers, int total_rows) {
  const int row = static_cast<int>((blockIdx.x * static_cast<unsigned>(blockDim.x) + threadIdx.x) >> 5);
  const int lane = static_cast<int>(threadIdx.x & 31u);
  if (row >= total_rows) return;  // uniform across the warp
  const DevLayer L = layers[find_layer_by_row(layers, nlayers, row)];
  const int q = row - L.row_offset;
  int* srow = sum + static_cast<size_t>(row) * stride;
  uint32_t* qrow = sq + static_cast<size_t>(row) * stride;
  if (q == 0) {
    for (int c = lane; c <= L.w; c += 32) {
      srow[c] = 0;
      qrow[c] = 0u;
    }
    return;
  }
  const uint8_t* irow = img + static_cast<size_t>(row - 1) * stride;  // image row q - 1 of this layer
  if (lane == 0) {
    srow[0] = 0;
    qrow[0] = 0u;
  }
  uint32_t carry = 0u, carry2 = 0u;
  for (int base = 0; base < L.w; base += 32) {
    const int c = base + lane;
    const uint32_t p = c < L.w ? static_cast<uint32_t>(irow[c]) : 0u;
    uint32_t v = p, v2 = p * p;
    for (int d = 1; d < 32; d <<= 1) {
      const uint32_t t = __shfl_up_sync(0xffffffffu, v, d);
      const uint32_t t2 = __shfl_up_sync(0xffffffffu, v2, d);
      if (lane >= d) {
        v += t;
        v2 += t2;
      }
    }
    v += carry;
    v2 += carry2;
    if (c < L.w) {
      srow[c + 1] = static_cast<int>(v);
      qrow[c + 1] = v2;
    }
    carry = __shfl_sync(0xffffffffu, v, 31);
    carry2 = __shfl_sync(0xffffffffu, v2, 31);
  }
}

// One thread per column (1..w) of one layer (blockIdx.y): running sums down the rows.
__global__ void integral_cols_kernel(int* sum, uint32_t* sq, size_t stride, const DevLayer* layers) {
  const DevLayer L = layers[blockIdx.y];
  const int c = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x) + 1;
  if (c > L.w) return;
  uint32_t acc = 0u, acc2 = 0u;
  for (int q = 1; q <= L.h; ++q) {
    const size_t i = static_cast<size_t>(L.row_offset + q) * stride + static_cast<size_t>(c);
    acc += static_cast<uint32_t>(sum[i]);
    acc2 += sq[i];
    sum[i] = static_cast<int>(acc);
    sq[i] = acc2;
  }
}

// One thread per window. codes: 0 = rejected by the first stage (result 0: the CPU scan skips the
// next position), 1 = accepted by every stage, 2 = anything else.
__global__ void evaluate_kernel(View view, const int* sum, const uint32_t* sq, size_t stride, const DevLayer* layers,
                                int nlayers, int total_windows, uint8_t* codes) {
  const int t = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
  if (t >= total_windows) return;
  int li = 0;
  while (li + 1 < nlayers && layers[li + 1].win_offset <= t) ++li;
  const DevLayer L = layers[li];
  const int local = t - L.win_offset;
  const int iy = local / L.nx, ix = local - iy * L.nx;
  const size_t base = static_cast<size_t>(L.row_offset + iy * L.ystep) * stride + static_cast<size_t>(ix * L.ystep);
  const int r = evaluate_window(view, sum + base, sq + base);
  codes[t] = r == 0 ? 0 : (r > 0 ? 1 : 2);
}

// One thread per scanned row: CascadeClassifierInvoker's inner loop, `if (result == 0) x += yStep`.
__global__ void scan_kernel(const uint8_t* codes, const DevLayer* layers, int nlayers, int total_scan_rows, Hit* hits,
                            unsigned* count) {
  const int t = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
  if (t >= total_scan_rows) return;
  int li = 0;
  while (li + 1 < nlayers && layers[li + 1].scan_offset <= t) ++li;
  const DevLayer L = layers[li];
  const int iy = t - L.scan_offset;
  const uint8_t* row = codes + L.win_offset + static_cast<size_t>(iy) * L.nx;
  bool visited = true;
  for (int ix = 0; ix < L.nx; ++ix) {
    const uint8_t c = row[ix];
    if (visited && c == 1) {
      const unsigned k = atomicAdd(count, 1u);
      hits[k] = Hit{li, ix * L.ystep, iy * L.ystep};
    }
    visited = !(visited && c == 0);
  }
}

int blocks_for(long long n, int per_block) { return static_cast<int>((n + per_block - 1) / per_block); }

}  // namespace

struct GpuRunner::Impl {
  Cascade cascade;
  cudaStream_t stream = nullptr;

  DeviceBuffer<Stage> stages;
  DeviceBuffer<Tree> trees;
  DeviceBuffer<Node> nodes;
  DeviceBuffer<float> leaves;
  DeviceBuffer<OptFeature> features;
  size_t features_stride = 0;  // stride the device features were computed for

  std::vector<Layer> layers;
  std::vector<DevLayer> dev_layers;
  std::vector<size_t> row_offsets;
  size_t stride = 0, total_rows = 0;
  long long total_windows = 0, total_scan_rows = 0;
  bool prepared = false;

  PinnedBuffer host_img;
  DeviceBuffer<uint8_t> img;
  DeviceBuffer<int> sum;
  DeviceBuffer<uint32_t> sq;
  DeviceBuffer<uint8_t> codes;
  DeviceBuffer<Hit> hits;
  DeviceBuffer<unsigned> count;
  DeviceBuffer<DevLayer> d_layers;
};

GpuRunner::GpuRunner(const Cascade& c) : impl_(std::make_unique<Impl>()) {
  int devices = 0;
  if (cudaGetDeviceCount(&devices) != cudaSuccess || devices == 0) {
    cudaGetLastError();
    throw Error("GPU face detection: no CUDA device");
  }
  impl_->cascade = c;
  impl_->stages.upload(c.stages.data(), c.stages.size(), nullptr);
  impl_->trees.upload(c.trees.data(), c.trees.size(), nullptr);
  impl_->nodes.upload(c.nodes.data(), c.nodes.size(), nullptr);
  impl_->leaves.upload(c.leaves.data(), c.leaves.size(), nullptr);
  impl_->count.ensure(1);
  SASL_CUDA_CHECK(cudaStreamSynchronize(nullptr));
}

GpuRunner::~GpuRunner() = default;

void GpuRunner::set_stream(void* cuda_stream) { impl_->stream = static_cast<cudaStream_t>(cuda_stream); }

uint8_t* GpuRunner::prepare(const std::vector<Layer>& layers) {
  Impl& m = *impl_;
  m.prepared = false;
  m.layers = layers;
  m.dev_layers.clear();
  m.row_offsets.clear();
  int max_w = 0;
  for (const Layer& l : layers) max_w = std::max(max_w, l.w);
  m.stride = (static_cast<size_t>(max_w) + 1 + 31) / 32 * 32;
  size_t rows = 0;
  long long windows = 0, scan_rows = 0;
  for (const Layer& l : layers) {
    DevLayer d{};
    d.w = l.w;
    d.h = l.h;
    d.row_offset = static_cast<int>(rows);
    d.ystep = l.ystep;
    d.nx = (l.work_w + l.ystep - 1) / l.ystep;
    d.ny = (l.y_limit + l.ystep - 1) / l.ystep;
    d.win_offset = static_cast<int>(windows);
    d.scan_offset = static_cast<int>(scan_rows);
    m.row_offsets.push_back(rows);
    rows += static_cast<size_t>(l.h) + 1;
    windows += static_cast<long long>(d.nx) * d.ny;
    scan_rows += d.ny;
    m.dev_layers.push_back(d);
  }
  if (windows > 0x7fffffffLL || rows * m.stride > (static_cast<size_t>(1) << 34))
    throw Error("GPU face detection: the image is too large");
  m.total_rows = rows;
  m.total_windows = windows;
  m.total_scan_rows = scan_rows;

  m.host_img.ensure(rows * m.stride);
  m.img.ensure(rows * m.stride);
  m.sum.ensure(rows * m.stride);
  m.sq.ensure(rows * m.stride);
  m.codes.ensure(static_cast<size_t>(windows));
  m.hits.ensure(static_cast<size_t>(windows));
  if (m.features_stride != m.stride) {
    const std::vector<OptFeature> f = m.cascade.offsets(static_cast<int>(m.stride));
    m.features.upload(f.data(), f.size(), m.stream);
    SASL_CUDA_CHECK(cudaStreamSynchronize(m.stream));  // f is about to go out of scope
    m.features_stride = m.stride;
  }
  m.prepared = true;
  return m.host_img.get();
}

size_t GpuRunner::stride() const { return impl_->stride; }
size_t GpuRunner::row_offset(int layer) const { return impl_->row_offsets.at(static_cast<size_t>(layer)); }

std::vector<Hit> GpuRunner::run() {
  Impl& m = *impl_;
  if (!m.prepared) throw Error("GPU face detection: run() without prepare()");
  m.prepared = false;  // the next run needs fresh layers
  std::vector<Hit> out;
  if (m.layers.empty() || m.total_windows == 0) return out;
  const cudaStream_t s = m.stream;
  const int nlayers = static_cast<int>(m.layers.size());

  SASL_CUDA_CHECK(cudaMemcpyAsync(m.img.get(), m.host_img.get(), m.total_rows * m.stride, cudaMemcpyHostToDevice, s));
  m.d_layers.upload(m.dev_layers.data(), m.dev_layers.size(), s);
  SASL_CUDA_CHECK(cudaMemsetAsync(m.count.get(), 0, sizeof(unsigned), s));

  constexpr int kRowThreads = 256;  // 8 rows (warps) per block
  integral_rows_kernel<<<blocks_for(static_cast<long long>(m.total_rows) * 32, kRowThreads), kRowThreads, 0, s>>>(
      m.img.get(), m.sum.get(), m.sq.get(), m.stride, m.d_layers.get(), nlayers, static_cast<int>(m.total_rows));
  SASL_CUDA_CHECK(cudaGetLastError());

  int max_w = 0;
  for (const Layer& l : m.layers) max_w = std::max(max_w, l.w);
  constexpr int kColThreads = 128;
  integral_cols_kernel<<<dim3(static_cast<unsigned>(blocks_for(max_w, kColThreads)), static_cast<unsigned>(nlayers)),
                         kColThreads, 0, s>>>(m.sum.get(), m.sq.get(), m.stride, m.d_layers.get());
  SASL_CUDA_CHECK(cudaGetLastError());

  View view{};
  view.stages = m.stages.get();
  view.nstages = static_cast<int>(m.cascade.stages.size());
  view.trees = m.trees.get();
  view.nodes = m.nodes.get();
  view.leaves = m.leaves.get();
  view.features = m.features.get();
  m.cascade.normrect_offsets(static_cast<int>(m.stride), view.nofs);
  view.area = m.cascade.normrect_area();

  constexpr int kEvalThreads = 128;
  evaluate_kernel<<<blocks_for(m.total_windows, kEvalThreads), kEvalThreads, 0, s>>>(
      view, m.sum.get(), m.sq.get(), m.stride, m.d_layers.get(), nlayers, static_cast<int>(m.total_windows),
      m.codes.get());
  SASL_CUDA_CHECK(cudaGetLastError());

  constexpr int kScanThreads = 128;
  scan_kernel<<<blocks_for(m.total_scan_rows, kScanThreads), kScanThreads, 0, s>>>(
      m.codes.get(), m.d_layers.get(), nlayers, static_cast<int>(m.total_scan_rows), m.hits.get(), m.count.get());
  SASL_CUDA_CHECK(cudaGetLastError());

  unsigned n = 0;
  SASL_CUDA_CHECK(cudaMemcpyAsync(&n, m.count.get(), sizeof n, cudaMemcpyDeviceToHost, s));
  SASL_CUDA_CHECK(cudaStreamSynchronize(s));
  if (n > static_cast<unsigned long long>(m.total_windows)) throw Error("GPU face detection: hit count out of range");
  out.resize(n);
  if (n) {
    SASL_CUDA_CHECK(cudaMemcpyAsync(out.data(), m.hits.get(), n * sizeof(Hit), cudaMemcpyDeviceToHost, s));
    SASL_CUDA_CHECK(cudaStreamSynchronize(s));
  }
  std::sort(out.begin(), out.end(), [](const Hit& a, const Hit& b) {
    if (a.layer != b.layer) return a.layer < b.layer;
    if (a.y != b.y) return a.y < b.y;
    return a.x < b.x;
  });
  return out;
}

void GpuRunner::download(const uint8_t* device, int width, int height, size_t pitch, uint8_t* host, size_t host_step) {
  SASL_CUDA_CHECK(cudaMemcpy2DAsync(host, host_step, device, pitch, static_cast<size_t>(width),
                                    static_cast<size_t>(height), cudaMemcpyDeviceToHost, impl_->stream));
  SASL_CUDA_CHECK(cudaStreamSynchronize(impl_->stream));
}

}  // namespace cascade
}  // namespace cuda
}  // namespace sasl
