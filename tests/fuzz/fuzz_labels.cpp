// libFuzzer target: the labels CSV parser (docs/formats.md, "Labels") on arbitrary text, then the
// labels paired with a few processed frames as training does (cells from pixels or cells directly).
// Each input is parsed twice: without a cell limit (read_labels_csv's default) and against the
// 168 cells of the default grid. Anything but sasl::Error is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"
#include "sasl/grid.hpp"

namespace {

// Four processed frames (0..3) with all-zero features and a face box each.
const sasl::FeatureFile& frames() {
  static const sasl::FeatureFile ff = [] {
    sasl::FeatureFile f;
    for (int i = 0; i < 4; ++i) {
      sasl::FrameFeatures fr;
      fr.frame = i;
      fr.processed = true;
      fr.face_found = i != 2;
      fr.face = fr.face_used = cv::Rect(200 + i, 100, 120, 120);
      fr.features = cv::Mat::zeros(f.params.feature_height, f.params.feature_width, CV_8U);
      f.frames.push_back(fr);
    }
    return f;
  }();
  return ff;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  for (const int cell_count : {0, sasl::GridParams().cell_count()}) {
    try {
      const auto labels = sasl::parse_labels_csv(text, "fuzz.csv", cell_count);
      (void)sasl::make_samples(frames(), labels, sasl::GridParams());
    } catch (const sasl::Error&) {
    }
  }
  return 0;
}
