#pragma once
#include "sasl/extract.hpp"

namespace sasl {

class CpuBackend final : public Backend {
 public:
  std::string name() const override;
  std::unique_ptr<Extractor> make_extractor(const ExtractionParams& params) const override;
};

}  // namespace sasl
