// sasl._core: the compiled module Blender's Python talks to (through addon/bridge.py only).
// Native work runs with the GIL released; the progress callback takes it back briefly. This file
// makes the module, its errors and what it reports of itself; model_bindings.cpp,
// live_bindings.cpp and analysis_bindings.cpp bind the rest (bindings.hpp).
#include <opencv2/core/utils/logger.hpp>

#include "bindings.hpp"
#include "sasl/decoder.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/version.hpp"
#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"  // linked in builds with CUDA (SASL_HAVE_CUDA comes with sasl_cuda)
#endif

using namespace sasl;
using sasl::python::table_to_python;
namespace py = pybind11;

namespace {

// Messages may quote bytes of a damaged file that are not UTF-8: decode with replacement, so that
// Python gets the message rather than an empty one.
void set_error(PyObject* type, const std::string& what) {
  PyObject* message = PyUnicode_DecodeUTF8(what.data(), static_cast<Py_ssize_t>(what.size()), "replace");
  if (!message) {
    PyErr_Clear();
    message = PyUnicode_FromString("(unreadable error message)");
  }
  PyErr_SetObject(type, message);
  Py_DECREF(message);
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "sasl-avatar native core: video -> moving-skin features -> wrist grid cells";
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
#ifdef SASL_HAVE_CUDA
  sasl::register_cuda_backend();
#endif
  // pybind11 looks numpy's C API up on the first array it makes, in a function-local static that
  // imports numpy: made first by two threads at once (analyse from a thread pool), one holds the
  // static's guard waiting for the GIL while the other holds the GIL waiting for the guard. Make
  // the first array here, at import, where one thread runs.
  (void)py::array_t<float>(0);
  static py::exception<Error> error(m, "Error");
  py::register_exception<Cancelled>(m, "Cancelled", error.ptr());
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const Cancelled& e) {
      throw;
    } catch (const Error& e) {
      set_error(error.ptr(), e.what());
    } catch (const cv::Exception& e) {
      set_error(error.ptr(), std::string("OpenCV: ") + e.what());
    }
  });

  m.attr("__version__") = SASL_VERSION;
  m.def("has_cuda", [] {
          const auto backends = available_backends();
          return std::find(backends.begin(), backends.end(), "cuda") != backends.end();
        },
        "True when the CUDA backend can be used");
  m.def("available_backends", &available_backends);
  m.def("cuda_built", &cuda_built);
  m.def("cuda_devices", [] {
    py::list out;
    for (const auto& d : cuda_devices()) {
      py::dict e;
      e["index"] = d.index, e["name"] = d.name, e["memory_bytes"] = d.memory_bytes;
      e["compute_capability"] = py::make_tuple(d.compute_major, d.compute_minor);
      out.append(e);
    }
    return out;
  });
  m.def("presets", [] { return std::vector<std::string>{"default", "mod", "orig"}; });
  m.def("param_table", [] { return table_to_python(param_table()); },
        "Every extraction parameter: name, kind, unit, group, help, range, enum choices");
  m.def("decoder_param_table", [] { return table_to_python(decoder_param_table()); },
        "The temporal decoder's parameters (analyse's decoder dict), in the same form as param_table");
  m.def("decoder_defaults", [] { return to_map(DecoderParams{}); }, "The decoder parameters' defaults (as text)");
  m.def("decoder_params", [](const std::map<std::string, std::string>& values) { return to_map(decoder_from_map(values)); },
        py::arg("values"), "Checks decoder parameter values (raises Error); returns all of them, defaults filled in");
  m.def("preset_params", [](const std::string& preset) { return to_map(ExtractionParams::for_preset(parse_preset(preset))); },
        py::arg("preset") = "default", "Parameter values (as text) of a preset");
  sasl::python::bind_model(m);
  sasl::python::bind_live(m);
  sasl::python::bind_analysis(m);
}
