#pragma once
#include "sasl/extract.hpp"

namespace sasl {

// The optimised CPU extractor (cpu_fast.cpp): face tracking, fused per-pixel passes, frames in
// parallel. make_extractor() gives it unless params.plain asks for the plain per-frame path.
std::unique_ptr<Extractor> make_fast_cpu_extractor(const ExtractionParams& params);

class CpuBackend final : public Backend {
 public:
  std::string name() const override;
  std::unique_ptr<Extractor> make_extractor(const ExtractionParams& params) const override;
  bool classify_beside_extraction() const override { return true; }
};

}  // namespace sasl
