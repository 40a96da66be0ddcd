// libFuzzer target: the feature file reader (docs/formats.md, ".saslfeat") on arbitrary bytes,
// then its frames paired with pixel labels as training does. Anything but sasl::Error is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/grid.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const sasl::FeatureFile ff =
        sasl::parse_features_file(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.saslfeat");
    std::vector<sasl::FrameLabel> labels;
    for (const auto& f : ff.frames) {
      if (labels.size() >= 8) break;
      sasl::FrameLabel l;
      l.frame = f.frame;
      l.has_pixels = true;
      l.right_x = f.face_used.x - 50.0;
      l.right_y = f.face_used.y + 200.0;
      l.left_x = f.face_used.x + f.face_used.width + 50.0;
      l.left_y = f.face_used.y + 200.0;
      labels.push_back(l);
    }
    (void)sasl::make_samples(ff, labels, sasl::GridParams());
  } catch (const sasl::Error&) {
  }
  return 0;
}
