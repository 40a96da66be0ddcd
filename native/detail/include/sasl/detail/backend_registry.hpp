// Where a backend library adds itself to make_backend(), available_backends(), cuda_built() and
// cuda_devices() (sasl/extract.hpp). The core (sasl_core) knows the CPU backend only; the CUDA
// backend (sasl_cuda) links against the core, not the other way round, and its
// sasl::register_cuda_backend() (sasl/cuda_backend.hpp) puts itself here.
//
// Registration is an explicit call by the program that links the backend (the CLI, the Python
// module, the unit tests), not a static initialiser in the backend library: a static library's
// object file that nothing refers to is never linked in, so a self-registering object would be
// dropped unless every program linked the library whole-archive. The call is a reference the linker
// must resolve, so it also pulls the backend's objects in, with any linker and link order.
//
// Part of sasl_detail (shared by the backends, not installed); defined in sasl_core
// (native/src/backends.cpp).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "sasl/extract.hpp"

namespace sasl::detail {

struct BackendEntry {
  std::string name;                              // "cuda": chosen as "cuda" (device 0) or "cuda:N"
  std::vector<DeviceInfo> (*devices)() = nullptr;  // the devices it can run on; empty: none usable
  std::unique_ptr<Backend> (*make)(int device) = nullptr;  // throws sasl::Error
};

// Adds a backend, or replaces the one of the same name. Call before the first make_backend().
void register_backend(const BackendEntry& entry);

// The backend registered under `name`; null when none is.
const BackendEntry* find_backend(const std::string& name);

}  // namespace sasl::detail
