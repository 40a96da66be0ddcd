// The CUDA backend's kernels and their launchers (kernels.cu). Internal to cuda/: included by
// cuda_backend.cpp, never by the native host code.
//
// Images are 8-bit, row-major and tightly packed (row step = width bytes; BGR: 3 * width). Every
// launcher only enqueues work on the given stream (no synchronisation, no allocation), so the
// backend can capture the sequence into a CUDA graph.
#pragma once
#include <cstddef>
#include <cstdint>

#include <cuda_runtime.h>

#include "sasl/detail/pixel_ops.hpp"

namespace sasl::cuda {

// Per-frame values of the motion phase (phase A), copied to the device at the start of the phase.
struct FrameParamsA {
  int has_reference;   // frame differencing: a grey frame diff_span frames back exists
  int ring_index;      // frame differencing: ring slot holding it, overwritten with this frame
  int mog2_discard;    // MOG2: first frame, the model is updated but the mask is not used (zeros)
  px::Mog2Params mog2;
};

// Per-frame values of the mask phase (phase B).
// The part of the cleaned mask the features are resized from, on OpenCV's general area path
// (stages::area_resize_is_general): the grid's region around the face, or the whole frame. Pixels of
// the region outside the frame count as 0.
struct AreaRegion {
  int x, y, width, height;
  double scale_x, scale_y;  // px::area_scale(width, out_w), px::area_scale(height, out_h)
  int on_device;            // 0: this frame's features are resized on the host (another path)
};

struct FrameParamsB {
  uint8_t hue_table[256];  // stages::skin_hue_table of this frame's nose patch
  int shift_x, shift_y;    // alignment translation
  AreaRegion region;       // the general area resize (when the backend does not use the block mean)
};

// The saturation/value gate and the HSV division tables the skin test needs.
struct SkinTest {
  const int* hsv_tables;  // device: px::HsvTables (sdiv then hdiv)
  int gate;               // skin_sv_gate
  int s_min, v_min, v_max;
};

// Gaussian mixture state, structure of arrays over n pixels: weight[m * n + i], var[m * n + i],
// mean[(3 * m + c) * n + i], modes[i].
struct Mog2State {
  float* weight;
  float* var;
  float* mean;
  uint8_t* modes;
};

// Phase A, frame differencing: grey = BGR2GRAY(bgr); motion = |grey - ring[ring_index]| > threshold
// (zeros without a reference); ring[ring_index] = grey; counts[0] += nonzero motion pixels.
void launch_grey_diff(const uint8_t* bgr, uint8_t* grey, uint8_t* ring, size_t ring_plane, const FrameParamsA* fp,
                      uint8_t* motion, unsigned* count, int n, int threshold, cudaStream_t stream);

// Phase A, Gaussian mixture: grey as above; motion = MOG2 foreground (zeros when discarded).
void launch_grey_mog2(const uint8_t* bgr, uint8_t* grey, Mog2State state, const FrameParamsA* fp, uint8_t* motion,
                      unsigned* count, int n, cudaStream_t stream);

// Rectangular morphology as separable passes: a running min (erode) or max (dilate) over k pixels
// along rows, then along columns (van Herk / Gil-Werman, 3 comparisons a pixel whatever k is).
// Pixels outside the image are ignored (OpenCV's default border for erode and dilate). k odd >= 1.
void launch_morph_rows(const uint8_t* in, uint8_t* out, int width, int height, int k, bool max, cudaStream_t stream);

// What the column pass does with its result v at (x, y).
enum class ColumnOutput {
  Plain,       // out(x, y) = v
  AndSkin,     // out(x, y) = v & skin(x, y): moving skin = skin AND dilated motion
  ShiftCount,  // out(x + dx, y + dy) = v where inside (out cleared beforehand); count += v != 0
};

struct ColumnEpilogue {
  ColumnOutput mode = ColumnOutput::Plain;
  const uint8_t* bgr = nullptr;       // AndSkin
  const FrameParamsB* fp = nullptr;   // AndSkin (hue table), ShiftCount (shift)
  SkinTest skin{};                    // AndSkin
  unsigned* count = nullptr;          // ShiftCount
};

void launch_morph_cols(const uint8_t* in, uint8_t* out, int width, int height, int k, bool max,
                       const ColumnEpilogue& epilogue, int tile_width, cudaStream_t stream);

// Chooses the column pass's tile width (columns per block) for images of this height and windows
// up to max_k, and allows the kernels the shared memory it needs. Call before capturing a graph.
// Throws sasl::Error when even one column does not fit in the device's shared memory.
int prepare_morph_cols(int height, int max_k, int device);
// Throws sasl::Error when a row does not fit in shared memory.
void check_morph_rows(int width, int max_k, int device);

// Area resize for an integer ratio (stages::area_resize_is_block_mean): out is out_w x out_h.
void launch_area_resize(const uint8_t* in, int width, uint8_t* out, int out_w, int out_h, int block_x, int block_y,
                        float inv_area, cudaStream_t stream);

// General area resize of region->(x, y, width, height) of an 8-bit width x height image to
// out_w x out_h (px::general_area_pixel); does nothing when region->on_device is 0. The region
// is read on the device, so one captured graph serves every frame.
void launch_general_area_resize(const uint8_t* in, int width, int height, const AreaRegion* region, uint8_t* out,
                                int out_w, int out_h, cudaStream_t stream);

// The binary skin mask (stage images only): skin(x, y) for every pixel.
void launch_skin_mask(const uint8_t* bgr, const FrameParamsB* fp, SkinTest skin, uint8_t* out, int n,
                      cudaStream_t stream);

// Kernel self-checks for the tests: BGR -> grey and HSV of n pixels (hsv: 3 bytes a pixel).
void launch_colour_check(const uint8_t* bgr, uint8_t* grey, uint8_t* hsv, const int* hsv_tables, int n,
                         cudaStream_t stream);

}  // namespace sasl::cuda
