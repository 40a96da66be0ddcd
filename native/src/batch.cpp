#include "sasl/batch.hpp"

#include <algorithm>
#include <condition_variable>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "sasl/error.hpp"

namespace sasl {

std::vector<std::string> batch_workers(const std::string& devices, int per_device) {
  if (per_device < 1 || per_device > 64) throw Error("workers per device must be from 1 to 64");
  std::vector<std::string> names;
  if (devices == "cpu") {
    names.assign(static_cast<size_t>(per_device), "cpu");
    return names;
  }
  // The list's form first, then whether the devices are there.
  std::vector<int> chosen;
  if (devices != "all") {
    std::stringstream ss(devices);
    std::string item;
    while (std::getline(ss, item, ',')) {
      size_t used = 0;
      int index = -1;
      try {
        index = std::stoi(item, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (item.empty() || used != item.size() || index < 0)
        throw Error("--devices: '" + item + "' is not a device index (use all, cpu or indices such as 0,1)");
      if (std::find(chosen.begin(), chosen.end(), index) != chosen.end())
        throw Error("--devices: device " + item + " is listed twice (for more workers on a device use --jobs)");
      chosen.push_back(index);
    }
    if (chosen.empty()) throw Error("--devices needs all, cpu or a list of device indices such as 0,1");
  }
  const std::vector<DeviceInfo> found = cuda_devices();
  if (found.empty())
    throw Error("--devices " + devices + ": no CUDA device " +
                std::string(cuda_built() ? "found" : "in this build (no CUDA support)") + " (use --devices cpu)");
  std::string there;
  for (const DeviceInfo& d : found) there += (there.empty() ? "" : ", ") + std::to_string(d.index) + " (" + d.name + ")";
  if (devices == "all")
    for (const DeviceInfo& d : found) chosen.push_back(d.index);
  for (int index : chosen)
    if (std::none_of(found.begin(), found.end(), [&](const DeviceInfo& d) { return d.index == index; }))
      throw Error("--devices: there is no CUDA device " + std::to_string(index) + " (devices: " + there + ")");
  // Round robin, so that the first videos go to different devices.
  for (int k = 0; k < per_device; ++k)
    for (int index : chosen) names.push_back("cuda:" + std::to_string(index));
  return names;
}

void analyse_batch(const std::vector<std::string>& videos, const ExtractionParams& batch_params,
                   const WristModel* model, const std::vector<std::string>& workers, const AnalysisOptions& options,
                   const std::function<bool(BatchVideoResult&)>& done) {
  if (workers.empty()) throw Error("a batch needs at least one worker");
  if (videos.empty()) return;
  // Each worker's own threads (the CPU backend's frames in parallel, the CUDA backend's host face
  // search) share the host's cores rather than each taking all of them; results do not depend on it.
  ExtractionParams params = batch_params;
  if (params.threads == 0 && workers.size() > 1) {
    const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    params.threads = std::max(1, cores / static_cast<int>(workers.size()));
  }
  std::mutex mutex;
  std::condition_variable finished;  // a video finished (or a worker stopped)
  std::map<int, BatchVideoResult> ready;
  size_t next = 0;
  bool stop = false;

  auto work = [&](const std::string& worker) {
    for (;;) {
      int index;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (stop || next >= videos.size()) return;
        index = static_cast<int>(next++);
      }
      BatchVideoResult r;
      r.index = index;
      r.video = videos[static_cast<size_t>(index)];
      r.worker = worker;
      try {
        AnalysisOptions o = options;
        o.backend = worker;
        o.progress = nullptr;  // per-video progress would come from several threads at once
        r.result = analyse_video(r.video, params, model, o);
        r.ok = true;
      } catch (const std::exception& e) {
        r.error = e.what();
        std::replace(r.error.begin(), r.error.end(), '\n', ' ');
      }
      {
        std::lock_guard<std::mutex> lock(mutex);
        ready.emplace(index, std::move(r));
      }
      finished.notify_all();
    }
  };

  std::vector<std::thread> threads;
  const size_t count = std::min(workers.size(), videos.size());
  for (size_t w = 0; w < count; ++w) threads.emplace_back(work, workers[w]);
  auto stop_workers = [&] {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    for (auto& t : threads) t.join();
  };
  try {
    for (int index = 0; index < static_cast<int>(videos.size()); ++index) {
      BatchVideoResult r;
      {
        std::unique_lock<std::mutex> lock(mutex);
        finished.wait(lock, [&] { return ready.count(index) > 0; });
        r = std::move(ready.at(index));
        ready.erase(index);
      }
      const bool go_on = done(r);
      if (options.progress) options.progress(index + 1, static_cast<int>(videos.size()));
      if (!go_on) {
        stop_workers();
        return;
      }
    }
  } catch (...) {
    stop_workers();
    throw;
  }
  stop_workers();
}

}  // namespace sasl
