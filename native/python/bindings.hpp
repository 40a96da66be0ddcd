// The Python module's pieces (native/python/*.cpp): conversions between the core's types and Python
// objects, shared by the files that bind one part of the API each.
#pragma once
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sasl/analysis.hpp"
#include "sasl/model.hpp"
#include "sasl/params.hpp"

namespace sasl::python {

namespace py = pybind11;

// The extraction parameters of a call: the preset's (or the model's, or the default preset's),
// then the overrides.
ExtractionParams params_from(const std::string& preset, const std::map<std::string, std::string>& overrides,
                             const WristModel* model);
py::dict to_python(const AnalysisResult& r, const WristModel* model, bool with_features);
py::array_t<uint8_t> to_numpy(const cv::Mat& m);
py::list table_to_python(const std::vector<ParamInfo>& table);
// Wraps a Python progress callable so native code can call it from a thread without the GIL.
ProgressFn progress_from(py::object callback);

void bind_model(py::module_& m);     // Model (model_bindings.cpp)
void bind_live(py::module_& m);      // LiveSession, steady_seconds (live_bindings.cpp)
void bind_analysis(py::module_& m);  // analyse, analyse_batch, stage_images, decode, the grid (analysis_bindings.cpp)

}  // namespace sasl::python
