// Kernels of the CUDA backend. The per-pixel arithmetic is pixel_ops.hpp (shared with the host
// reference the unit tests check against OpenCV); this file adds the parallel structure.
#include "kernels.cuh"

#include <string>

#include "cuda_check.cuh"
#include "sasl/error.hpp"

namespace sasl::cuda {

namespace {

constexpr int kThreads = 256;

int blocks_for(long long n, int threads) { return static_cast<int>((n + threads - 1) / threads); }

// Adds each thread's count to *total: a warp sum, then one atomic per warp. Every thread of the
// block must call it (no thread may have returned early).
__device__ __forceinline__ void add_count(unsigned* total, unsigned mine) {
  unsigned sum = mine;
#pragma unroll
  for (int offset = 16; offset > 0; offset /= 2) sum += __shfl_xor_sync(0xffffffffu, sum, offset);
  if ((threadIdx.x + threadIdx.y * blockDim.x) % 32 == 0 && sum) atomicAdd(total, sum);
}

__device__ __forceinline__ uint8_t skin_at(const uint8_t* bgr, long long i, const uint8_t* hue_table,
                                           const SkinTest& t) {
  const int b = bgr[3 * i], g = bgr[3 * i + 1], r = bgr[3 * i + 2];
  const px::Hsv hsv = px::hsv_of(b, g, r, t.hsv_tables, t.hsv_tables + 256);
  if (t.gate && !(hsv.s >= t.s_min && hsv.v >= t.v_min && hsv.v <= t.v_max)) return 0;
  return hue_table[hsv.h];
}

// ---------------------------------------------------------------------------------------------
// Phase A

__global__ void grey_diff_kernel(const uint8_t* __restrict__ bgr, uint8_t* __restrict__ grey,
                                 uint8_t* __restrict__ ring, size_t ring_plane, const FrameParamsA* __restrict__ fp,
                                 uint8_t* __restrict__ motion, unsigned* count, int n, int threshold) {
  const long long i = static_cast<long long>(blockIdx.x) * blockDim.x + threadIdx.x;
  unsigned moving = 0;
  if (i < n) {
    const uint8_t g = px::grey_of(bgr[3 * i], bgr[3 * i + 1], bgr[3 * i + 2]);
    grey[i] = g;
    uint8_t* slot = ring + static_cast<size_t>(fp->ring_index) * ring_plane;
    uint8_t m = 0;
    if (fp->has_reference) {
      const int d = static_cast<int>(g) - static_cast<int>(slot[i]);
      m = (d < 0 ? -d : d) > threshold ? 255 : 0;  // cv::absdiff, cv::threshold(THRESH_BINARY)
    }
    slot[i] = g;  // this frame is the reference diff_span frames from now
    motion[i] = m;
    moving = m != 0;
  }
  add_count(count, moving);
}

__global__ void grey_mog2_kernel(const uint8_t* __restrict__ bgr, uint8_t* __restrict__ grey, Mog2State st,
                                 const FrameParamsA* __restrict__ fp, uint8_t* __restrict__ motion, unsigned* count,
                                 int n) {
  const long long i = static_cast<long long>(blockIdx.x) * blockDim.x + threadIdx.x;
  unsigned moving = 0;
  if (i < n) {
    const int b = bgr[3 * i], g = bgr[3 * i + 1], r = bgr[3 * i + 2];
    grey[i] = px::grey_of(b, g, r);

    constexpr int M = px::kMog2Mixtures;
    float weight[M], var[M], mean[3 * M];
#pragma unroll
    for (int m = 0; m < M; ++m) {
      weight[m] = st.weight[m * static_cast<long long>(n) + i];
      var[m] = st.var[m * static_cast<long long>(n) + i];
#pragma unroll
      for (int c = 0; c < 3; ++c) mean[3 * m + c] = st.mean[(3 * m + c) * static_cast<long long>(n) + i];
    }
    int nmodes = st.modes[i];
    const float data[3] = {static_cast<float>(b), static_cast<float>(g), static_cast<float>(r)};
    const uint8_t fg = px::mog2_apply(data, weight, var, mean, nmodes, fp->mog2);
#pragma unroll
    for (int m = 0; m < M; ++m) {
      st.weight[m * static_cast<long long>(n) + i] = weight[m];
      st.var[m * static_cast<long long>(n) + i] = var[m];
#pragma unroll
      for (int c = 0; c < 3; ++c) st.mean[(3 * m + c) * static_cast<long long>(n) + i] = mean[3 * m + c];
    }
    st.modes[i] = static_cast<uint8_t>(nmodes);
    const uint8_t m = fp->mog2_discard ? 0 : (fg ? 255 : 0);  // cv::threshold(mask, 0, 255, BINARY)
    motion[i] = m;
    moving = m != 0;
  }
  add_count(count, moving);
}

// ---------------------------------------------------------------------------------------------
// Morphology

// One block per row; shared memory: the padded row P and its suffix extrema H (2 L bytes).
template <bool kMax>
__global__ void morph_rows_kernel(const uint8_t* __restrict__ in, uint8_t* __restrict__ out, int width, int k) {
  extern __shared__ uint8_t smem[];
  const int L = width + k - 1, r = k / 2;
  uint8_t* P = smem;
  uint8_t* H = smem + L;
  const uint8_t neutral = kMax ? 0 : 255;
  const uint8_t* row = in + static_cast<size_t>(blockIdx.x) * width;
  for (int q = threadIdx.x; q < L; q += blockDim.x) {
    const int x = q - r;
    P[q] = x >= 0 && x < width ? row[x] : neutral;
  }
  __syncthreads();
  const int segments = (L + k - 1) / k;
  for (int s = threadIdx.x; s < segments; s += blockDim.x) px::vhgw_segment<kMax>(P, H, 1, L, k, s);
  __syncthreads();
  uint8_t* dst = out + static_cast<size_t>(blockIdx.x) * width;
  for (int x = threadIdx.x; x < width; x += blockDim.x) dst[x] = px::vhgw_output<kMax>(P, H, 1, k, x);
}

// One block per tile of TW columns (blockDim.x = TW, blockDim.y = kThreads / TW); shared memory:
// the padded columns interleaved, P[q * TW + c] and H[q * TW + c] (2 L TW bytes).
template <bool kMax, ColumnOutput kOut>
__global__ void morph_cols_kernel(const uint8_t* __restrict__ in, uint8_t* __restrict__ out, int width, int height,
                                  int k, ColumnEpilogue epi) {
  extern __shared__ uint8_t smem[];
  const int TW = blockDim.x, c = threadIdx.x;
  const int L = height + k - 1, r = k / 2;
  uint8_t* P = smem;
  uint8_t* H = smem + static_cast<size_t>(L) * TW;
  const uint8_t neutral = kMax ? 0 : 255;
  const int x = blockIdx.x * TW + c;
  const bool inside = x < width;
  for (int q = threadIdx.y; q < L; q += blockDim.y) {
    const int y = q - r;
    P[q * TW + c] = inside && y >= 0 && y < height ? in[static_cast<size_t>(y) * width + x] : neutral;
  }
  __syncthreads();
  const int segments = (L + k - 1) / k;
  for (int s = threadIdx.y; s < segments; s += blockDim.y) px::vhgw_segment<kMax>(P + c, H + c, TW, L, k, s);
  __syncthreads();

  unsigned nonzero = 0;
  int dx = 0, dy = 0;
  if (kOut == ColumnOutput::ShiftCount) {
    dx = epi.fp->shift_x;
    dy = epi.fp->shift_y;
  }
  for (int y = threadIdx.y; y < height; y += blockDim.y) {
    if (!inside) continue;
    const uint8_t v = px::vhgw_output<kMax>(P + c, H + c, TW, k, y);
    const size_t i = static_cast<size_t>(y) * width + x;
    if (kOut == ColumnOutput::Plain) {
      out[i] = v;
    } else if (kOut == ColumnOutput::AndSkin) {
      out[i] = v ? static_cast<uint8_t>(v & skin_at(epi.bgr, static_cast<long long>(i), epi.fp->hue_table, epi.skin)) : 0;
    } else {
      const int tx = x + dx, ty = y + dy;
      if (tx >= 0 && tx < width && ty >= 0 && ty < height) {
        out[static_cast<size_t>(ty) * width + tx] = v;
        nonzero += v != 0;
      }
    }
  }
  if (kOut == ColumnOutput::ShiftCount) add_count(epi.count, nonzero);
}

// ---------------------------------------------------------------------------------------------
// Area resize, skin mask, colour self-check

__global__ void area_resize_kernel(const uint8_t* __restrict__ in, int width, uint8_t* __restrict__ out, int out_w,
                                   int out_h, int bx, int by, float inv_area) {
  const int ox = blockIdx.x * blockDim.x + threadIdx.x, oy = blockIdx.y * blockDim.y + threadIdx.y;
  if (ox >= out_w || oy >= out_h) return;
  out[oy * out_w + ox] = px::block_mean(in, static_cast<size_t>(width), ox, oy, bx, by, inv_area);
}

__global__ void general_area_resize_kernel(const uint8_t* __restrict__ in, int width, int height,
                                           const AreaRegion* __restrict__ region, uint8_t* __restrict__ out,
                                           int out_w, int out_h) {
  const int dx = blockIdx.x * blockDim.x + threadIdx.x, dy = blockIdx.y * blockDim.y + threadIdx.y;
  const AreaRegion r = *region;
  if (!r.on_device || dx >= out_w || dy >= out_h) return;
  out[dy * out_w + dx] = px::general_area_pixel(in, static_cast<size_t>(width), width, height, r.x, r.y, r.width,
                                                r.height, r.scale_x, r.scale_y, dx, dy);
}

__global__ void skin_mask_kernel(const uint8_t* __restrict__ bgr, const FrameParamsB* __restrict__ fp, SkinTest t,
                                 uint8_t* __restrict__ out, int n) {
  const long long i = static_cast<long long>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i < n) out[i] = skin_at(bgr, i, fp->hue_table, t);
}

__global__ void colour_check_kernel(const uint8_t* __restrict__ bgr, uint8_t* __restrict__ grey,
                                    uint8_t* __restrict__ hsv, const int* __restrict__ tables, int n) {
  const long long i = static_cast<long long>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const int b = bgr[3 * i], g = bgr[3 * i + 1], r = bgr[3 * i + 2];
  grey[i] = px::grey_of(b, g, r);
  const px::Hsv v = px::hsv_of(b, g, r, tables, tables + 256);
  hsv[3 * i] = static_cast<uint8_t>(v.h);
  hsv[3 * i + 1] = static_cast<uint8_t>(v.s);
  hsv[3 * i + 2] = static_cast<uint8_t>(v.v);
}

size_t cols_shared_bytes(int height, int k, int tile_width) {
  return 2 * static_cast<size_t>(height + k - 1) * static_cast<size_t>(tile_width);
}

int max_shared_optin(int device) {
  int bytes = 0;
  SASL_CUDA_CHECK(cudaDeviceGetAttribute(&bytes, cudaDevAttrMaxSharedMemoryPerBlockOptin, device));
  return bytes;
}

template <bool kMax, ColumnOutput kOut>
void allow_cols_shared(size_t bytes) {
  SASL_CUDA_CHECK(cudaFuncSetAttribute(morph_cols_kernel<kMax, kOut>, cudaFuncAttributeMaxDynamicSharedMemorySize,
                                       static_cast<int>(bytes)));
}

template <bool kMax>
void launch_cols(const uint8_t* in, uint8_t* out, int width, int height, int k, const ColumnEpilogue& epi,
                 int tile_width, cudaStream_t stream) {
  const dim3 block(tile_width, kThreads / tile_width);
  const dim3 grid((width + tile_width - 1) / tile_width);
  const size_t bytes = cols_shared_bytes(height, k, tile_width);
  switch (epi.mode) {
    case ColumnOutput::Plain:
      morph_cols_kernel<kMax, ColumnOutput::Plain><<<grid, block, bytes, stream>>>(in, out, width, height, k, epi);
      break;
    case ColumnOutput::AndSkin:
      morph_cols_kernel<kMax, ColumnOutput::AndSkin><<<grid, block, bytes, stream>>>(in, out, width, height, k, epi);
      break;
    case ColumnOutput::ShiftCount:
      morph_cols_kernel<kMax, ColumnOutput::ShiftCount><<<grid, block, bytes, stream>>>(in, out, width, height, k, epi);
      break;
  }
  SASL_CUDA_CHECK(cudaGetLastError());
}

}  // namespace

void launch_grey_diff(const uint8_t* bgr, uint8_t* grey, uint8_t* ring, size_t ring_plane, const FrameParamsA* fp,
                      uint8_t* motion, unsigned* count, int n, int threshold, cudaStream_t stream) {
  grey_diff_kernel<<<blocks_for(n, kThreads), kThreads, 0, stream>>>(bgr, grey, ring, ring_plane, fp, motion, count, n,
                                                                     threshold);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_grey_mog2(const uint8_t* bgr, uint8_t* grey, Mog2State state, const FrameParamsA* fp, uint8_t* motion,
                      unsigned* count, int n, cudaStream_t stream) {
  grey_mog2_kernel<<<blocks_for(n, kThreads), kThreads, 0, stream>>>(bgr, grey, state, fp, motion, count, n);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_morph_rows(const uint8_t* in, uint8_t* out, int width, int height, int k, bool max, cudaStream_t stream) {
  const size_t bytes = 2 * static_cast<size_t>(width + k - 1);
  if (max) morph_rows_kernel<true><<<height, 128, bytes, stream>>>(in, out, width, k);
  else morph_rows_kernel<false><<<height, 128, bytes, stream>>>(in, out, width, k);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_morph_cols(const uint8_t* in, uint8_t* out, int width, int height, int k, bool max,
                       const ColumnEpilogue& epilogue, int tile_width, cudaStream_t stream) {
  if (max) launch_cols<true>(in, out, width, height, k, epilogue, tile_width, stream);
  else launch_cols<false>(in, out, width, height, k, epilogue, tile_width, stream);
}

int prepare_morph_cols(int height, int max_k, int device) {
  const size_t limit = static_cast<size_t>(max_shared_optin(device));
  for (int tw = 32; tw >= 1; tw /= 2) {
    const size_t bytes = cols_shared_bytes(height, max_k, tw);
    if (bytes > limit) continue;
    allow_cols_shared<true, ColumnOutput::Plain>(bytes);
    allow_cols_shared<true, ColumnOutput::AndSkin>(bytes);
    allow_cols_shared<true, ColumnOutput::ShiftCount>(bytes);
    allow_cols_shared<false, ColumnOutput::Plain>(bytes);
    allow_cols_shared<false, ColumnOutput::AndSkin>(bytes);
    allow_cols_shared<false, ColumnOutput::ShiftCount>(bytes);
    return tw;
  }
  throw Error("CUDA backend: frames " + std::to_string(height) + " pixels high with a " + std::to_string(max_k) +
              "-pixel structuring element do not fit in the GPU's shared memory (use --backend cpu)");
}

void check_morph_rows(int width, int max_k, int device) {
  int limit = 0;
  SASL_CUDA_CHECK(cudaDeviceGetAttribute(&limit, cudaDevAttrMaxSharedMemoryPerBlock, device));
  if (2 * static_cast<size_t>(width + max_k - 1) > static_cast<size_t>(limit))
    throw Error("CUDA backend: frames " + std::to_string(width) + " pixels wide do not fit in the GPU's shared memory (use --backend cpu)");
}

void launch_area_resize(const uint8_t* in, int width, uint8_t* out, int out_w, int out_h, int block_x, int block_y,
                        float inv_area, cudaStream_t stream) {
  const dim3 block(32, 8);
  const dim3 grid((out_w + 31) / 32, (out_h + 7) / 8);
  area_resize_kernel<<<grid, block, 0, stream>>>(in, width, out, out_w, out_h, block_x, block_y, inv_area);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_general_area_resize(const uint8_t* in, int width, int height, const AreaRegion* region, uint8_t* out,
                                int out_w, int out_h, cudaStream_t stream) {
  const dim3 block(32, 8);
  const dim3 grid((out_w + 31) / 32, (out_h + 7) / 8);
  general_area_resize_kernel<<<grid, block, 0, stream>>>(in, width, height, region, out, out_w, out_h);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_skin_mask(const uint8_t* bgr, const FrameParamsB* fp, SkinTest skin, uint8_t* out, int n,
                      cudaStream_t stream) {
  skin_mask_kernel<<<blocks_for(n, kThreads), kThreads, 0, stream>>>(bgr, fp, skin, out, n);
  SASL_CUDA_CHECK(cudaGetLastError());
}

void launch_colour_check(const uint8_t* bgr, uint8_t* grey, uint8_t* hsv, const int* hsv_tables, int n,
                         cudaStream_t stream) {
  colour_check_kernel<<<blocks_for(n, kThreads), kThreads, 0, stream>>>(bgr, grey, hsv, hsv_tables, n);
  SASL_CUDA_CHECK(cudaGetLastError());
}

}  // namespace sasl::cuda
