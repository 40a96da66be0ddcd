// Many videos at once: workers, each with a backend of its own (a CUDA device, with its
// own streams, or the CPU), take the next video from one queue, so that every device stays busy;
// results come back to the caller in input order, identical to analysing the videos one by one.
#pragma once
#include <functional>
#include <string>
#include <vector>

#include "sasl/analysis.hpp"

namespace sasl {

// The workers for a device list: "all" (every CUDA device), "0,1,..." (CUDA device indices) or
// "cpu"; each device gets `per_device` workers (two workers on one GPU keep it busier while the
// other decodes). Names are backend names for make_backend ("cuda:0", "cuda:1", "cpu"). Throws
// sasl::Error for a device that does not exist, with the devices there are.
std::vector<std::string> batch_workers(const std::string& devices, int per_device);

struct BatchVideoResult {
  int index = 0;               // position in the input list
  std::string video;
  std::string worker;          // the worker's backend ("cuda:1")
  bool ok = false;
  std::string error;           // one line, when not ok
  AnalysisResult result;       // when ok
};

// Analyses every video with `params` and `model` (may be null) on the workers, and calls `done`
// once per video, in input order, on the calling thread (so `done` may write files or touch
// Blender). A video that fails (unreadable, no frames, ...) is reported in its turn and the others
// go on. options.backend is ignored (each worker's backend is used); options.progress, if set, is
// called on the calling thread with (videos finished, videos). `done` returning false stops the
// batch: the workers finish the video they are on and the rest are not started.
void analyse_batch(const std::vector<std::string>& videos, const ExtractionParams& params, const WristModel* model,
                   const std::vector<std::string>& workers, const AnalysisOptions& options,
                   const std::function<bool(BatchVideoResult&)>& done);

}  // namespace sasl
