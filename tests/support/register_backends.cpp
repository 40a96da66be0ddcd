// The unit tests' program registers the backends it links before any test runs, as the CLI's main()
// and the Python module's initialisation do: in builds with CUDA, the CUDA backend. sasl_test_support
// is an object library, so this file is linked into the test program even though nothing refers to
// it.
#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"

namespace {

const bool cuda_registered = (sasl::register_cuda_backend(), true);

}  // namespace
#endif
