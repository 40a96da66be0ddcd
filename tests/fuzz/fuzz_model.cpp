// libFuzzer target: the model loader (docs/formats.md, "Model file") on arbitrary bytes. A file
// that loads must also predict, through libsvm and through the batched CPU classifier. Anything
// but sasl::Error (a crash, a sanitizer report, another exception, a leak) is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "sasl/error.hpp"
#include "sasl/model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const sasl::WristModel m =
        sasl::WristModel::load_from_memory(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.saslmodel");
    std::vector<float> x(static_cast<size_t>(m.feature_size()), 0.f);
    (void)m.predict(x, true);
    for (size_t i = 0; i < x.size() && size > 0; ++i) x[i] = data[i % size] / 255.f;  // a row from the input
    (void)m.predict(x, true);
    (void)m.predict(x, false);
    const auto classifier = sasl::make_cpu_classifier(m);
    (void)classifier->predict(x.data(), 1, true);
    (void)classifier->predict(x.data(), 1, false);
  } catch (const sasl::Error&) {
    // refused with a message: what a bad file must get
  }
  return 0;
}
