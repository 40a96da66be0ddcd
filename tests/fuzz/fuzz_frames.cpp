// libFuzzer target: frame processing of arbitrary small images by the CPU extractor
// (sasl/extract.hpp), the optimised path and the plain one, every preset.
//
// Input: 4 header bytes, then BGR pixels (row-major, 3 bytes a pixel, frame after frame):
//   byte 0: width - 1 (mod 64), byte 1: height - 1 (mod 64)   -> 1x1 .. 64x64
//   byte 2: bits 0-1 preset (orig, mod, default, default), bit 2 plain path, bit 3 stage images,
//           bit 4 process_batch instead of process, bit 5 two threads, bit 6 no face reuse,
//           bit 7 scale_to_face off
//   byte 3: bits 0-1 frames - 1 (1 .. 4 frames); bits 2-3 both set: OpenCV's frontal-face cascade
//           (slow to load), else tests/fuzz/tiny_cascade.xml, which finds "faces" in random pixels
//           so that the stages after the face search run; bit 4 toggles the motion method (GMM,
//           differencing), bit 5 grid_features, bit 6 face tracking off, bit 7 diff_span 2
// Pixels missing at the end repeat the input's pixels from the start (a short input still gives
// whole frames). Anything but sasl::Error is a finding; so are features of the wrong size.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/params.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 5) return 0;
  const int width = 1 + data[0] % 64, height = 1 + data[1] % 64;
  const uint8_t flags = data[2];
  const uint8_t more = data[3];
  const int nframes = 1 + (more & 3);
  const uint8_t* pixels = data + 4;
  const size_t npixels = size - 4;

  static const sasl::Preset presets[] = {sasl::Preset::Orig, sasl::Preset::Mod, sasl::Preset::Default,
                                         sasl::Preset::Default};
  sasl::ExtractionParams p = sasl::ExtractionParams::for_preset(presets[flags & 3]);
  p.plain = flags & 4;
  const bool with_stages = flags & 8, batch = flags & 16;
  p.threads = flags & 32 ? 2 : 1;
  if (flags & 64) p.face_reuse_last = false;
  if (flags & 128) p.scale_to_face = false;
  if ((more & 12) != 12) p.cascade = SASL_FUZZ_TINY_CASCADE;
  if (more & 16)
    p.motion = p.motion == sasl::MotionMethod::Mog2 ? sasl::MotionMethod::FrameDiff : sasl::MotionMethod::Mog2;
  if (more & 32) p.grid_features = !p.grid_features;
  if (more & 64) p.face_track = false;
  if (more & 128) p.diff_span = 2;

  std::vector<cv::Mat> frames;
  size_t at = 0;
  for (int f = 0; f < nframes; ++f) {
    cv::Mat bgr(height, width, CV_8UC3);
    for (int y = 0; y < height; ++y) {
      uint8_t* row = bgr.ptr<uint8_t>(y);
      for (int x = 0; x < width * 3; ++x) row[x] = pixels[at++ % npixels];
    }
    frames.push_back(bgr);
  }

  try {
    static const auto backend = sasl::make_backend("cpu");
    const std::unique_ptr<sasl::Extractor> extractor = backend->make_extractor(p);
    std::vector<sasl::StageImages> stage_images(frames.size());
    std::vector<sasl::FrameFeatures> out;
    if (batch) {
      std::vector<sasl::StageImages*> st;
      if (with_stages)
        for (auto& s : stage_images) st.push_back(&s);
      out = extractor->process_batch(frames, st);
    } else {
      for (size_t i = 0; i < frames.size(); ++i)
        out.push_back(extractor->process(frames[i], with_stages ? &stage_images[i] : nullptr));
    }
    if (out.size() != frames.size()) std::abort();
    for (const auto& f : out) {
      if (f.processed && (f.features.rows != p.feature_height || f.features.cols != p.feature_width ||
                          f.features.type() != CV_8U))
        std::abort();
      if (f.processed) (void)sasl::feature_vector(f.features);
    }
  } catch (const sasl::Error&) {
  }
  return 0;
}
