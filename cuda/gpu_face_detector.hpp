// Internal to cuda/: the GPU face detector as a pipeline::FaceDetector (gpu_face_detector.cpp),
// present when the build defines SASL_CUDA_GPU_FACES (face_detect.cu is in sasl_cuda).
#pragma once
#include <memory>

#include "sasl/detail/pipeline.hpp"
#include "sasl/params.hpp"

namespace sasl::cuda {

std::unique_ptr<pipeline::FaceDetector> make_gpu_face_detector(const ExtractionParams& p);

}  // namespace sasl::cuda
