// Arithmetic rounded to nearest one operation at a time, for code compiled both by g++ (host
// references, plain operators: x86-64 SSE, no contraction) and by nvcc (explicit _rn intrinsics,
// which nvcc never fuses into an FMA). The face cascade and the per-pixel stages use it so the GPU
// computes bit for bit what OpenCV's CPU build computes. No CUDA or OpenCV headers.
#pragma once
#include <cmath>

#if defined(__CUDACC__)
#define SASL_RN_HD __host__ __device__ __forceinline__
#else
#define SASL_RN_HD inline
#endif

namespace sasl::rn {

#if defined(__CUDA_ARCH__)
SASL_RN_HD float fadd(float a, float b) { return __fadd_rn(a, b); }
SASL_RN_HD float fsub(float a, float b) { return __fsub_rn(a, b); }
SASL_RN_HD float fmul(float a, float b) { return __fmul_rn(a, b); }
SASL_RN_HD float fdiv(float a, float b) { return __fdiv_rn(a, b); }
SASL_RN_HD double dadd(double a, double b) { return __dadd_rn(a, b); }
SASL_RN_HD double dsub(double a, double b) { return __dsub_rn(a, b); }
SASL_RN_HD double dmul(double a, double b) { return __dmul_rn(a, b); }
SASL_RN_HD double ddiv(double a, double b) { return __ddiv_rn(a, b); }
SASL_RN_HD double dsqrt(double v) { return __dsqrt_rn(v); }
#else
SASL_RN_HD float fadd(float a, float b) { return a + b; }
SASL_RN_HD float fsub(float a, float b) { return a - b; }
SASL_RN_HD float fmul(float a, float b) { return a * b; }
SASL_RN_HD float fdiv(float a, float b) { return a / b; }
SASL_RN_HD double dadd(double a, double b) { return a + b; }
SASL_RN_HD double dsub(double a, double b) { return a - b; }
SASL_RN_HD double dmul(double a, double b) { return a * b; }
SASL_RN_HD double ddiv(double a, double b) { return a / b; }
SASL_RN_HD double dsqrt(double v) { return std::sqrt(v); }
#endif

}  // namespace sasl::rn
