// Backend selection at run time. The CPU backend is always there; CUDA appears only when a program
// linked the CUDA backend and registered it (sasl/detail/backend_registry.hpp) and a device answers.
#include <algorithm>
#include <mutex>
#include <opencv2/core.hpp>

#include "cpu_backend.hpp"
#include "sasl/detail/backend_registry.hpp"
#include "sasl/error.hpp"

namespace sasl {

namespace detail {
namespace {

std::mutex registry_mutex;
std::vector<BackendEntry>& registry() {
  static std::vector<BackendEntry> entries;
  return entries;
}

}  // namespace

void register_backend(const BackendEntry& entry) {
  std::lock_guard<std::mutex> lock(registry_mutex);
  auto& entries = registry();
  for (auto& e : entries)
    if (e.name == entry.name) {
      e = entry;
      return;
    }
  entries.push_back(entry);
}

const BackendEntry* find_backend(const std::string& name) {
  std::lock_guard<std::mutex> lock(registry_mutex);
  // Entries are only ever added or replaced in place, so the pointer stays valid while no further
  // backend is registered (registration happens once, at start-up).
  for (const auto& e : registry())
    if (e.name == name) return &e;
  return nullptr;
}

}  // namespace detail

bool cuda_built() { return detail::find_backend("cuda") != nullptr; }

std::vector<DeviceInfo> cuda_devices() {
  const detail::BackendEntry* cuda = detail::find_backend("cuda");
  return cuda ? cuda->devices() : std::vector<DeviceInfo>{};
}

std::vector<std::string> available_backends() {
  std::vector<std::string> names = {"cpu"};
  if (cuda_built() && !cuda_devices().empty()) names.push_back("cuda");
  return names;
}

std::unique_ptr<Backend> make_backend(const std::string& name) {
  if (name == "cpu") return std::make_unique<CpuBackend>();
  // "cuda" is device 0; "cuda:N" device N (a batch worker's own device).
  if (name == "cuda" || name.rfind("cuda:", 0) == 0) {
    if (!cuda_built()) throw Error("backend 'cuda' is not available: this build has no CUDA support (use --backend cpu)");
    const std::vector<DeviceInfo> devices = cuda_devices();
    if (devices.empty()) throw Error("backend 'cuda' is not available: no CUDA device found (use --backend cpu)");
    int device = 0;
    if (name != "cuda") {
      const std::string index = name.substr(5);
      if (index.empty() || index.find_first_not_of("0123456789") != std::string::npos || index.size() > 4)
        throw Error("unknown backend '" + name + "' (cuda:N needs a device index)");
      device = std::stoi(index);
      if (std::none_of(devices.begin(), devices.end(), [&](const DeviceInfo& d) { return d.index == device; }))
        throw Error("backend '" + name + "': there is no CUDA device " + index + " (" + std::to_string(devices.size()) +
                    " found)");
    }
    return detail::find_backend("cuda")->make(device);
  }
  std::string available;
  for (const auto& b : available_backends()) available += (available.empty() ? "" : ", ") + b;
  throw Error("unknown backend '" + name + "' (available: " + available + ")");
}

std::unique_ptr<Classifier> Backend::make_classifier(const WristModel& model) const { return make_cpu_classifier(model); }

std::vector<float> feature_vector(const cv::Mat& features8u) {
  std::vector<float> v;
  v.reserve(features8u.total());
  for (int r = 0; r < features8u.rows; ++r) {
    const uchar* row = features8u.ptr<uchar>(r);
    for (int c = 0; c < features8u.cols; ++c) v.push_back(row[c] / 255.0f);
  }
  return v;
}

}  // namespace sasl
