// sasl._core: the compiled module Blender's Python talks to (through addon/bridge.py only).
// Native work runs with the GIL released; the progress callback takes it back briefly.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgproc.hpp>

#include "sasl/analysis.hpp"
#include "sasl/batch.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/live.hpp"
#include "sasl/model.hpp"
#include "sasl/version.hpp"
#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"  // linked in builds with CUDA (SASL_HAVE_CUDA comes with sasl_cuda)
#endif

namespace py = pybind11;
using namespace sasl;

namespace {

ExtractionParams params_from(const std::string& preset, const std::map<std::string, std::string>& overrides,
                             const WristModel* model) {
  ExtractionParams p = !preset.empty() ? ExtractionParams::for_preset(parse_preset(preset))
                       : model       ? model->extraction
                                     : ExtractionParams::for_preset(Preset::Default);
  for (const auto& [k, v] : overrides) set_param(p, k, v);
  return p;
}

template <typename T>
py::array_t<T> column(const AnalysisResult& r, T (*get)(const FramePrediction&)) {
  py::array_t<T> a(static_cast<py::ssize_t>(r.frames.size()));
  auto m = a.template mutable_unchecked<1>();
  for (size_t i = 0; i < r.frames.size(); ++i) m(i) = get(r.frames[i]);
  return a;
}

py::dict to_python(const AnalysisResult& r, const WristModel* model, bool with_features) {
  const auto n = static_cast<py::ssize_t>(r.frames.size());
  py::array_t<int32_t> faces({n, py::ssize_t(4)});
  auto fm = faces.mutable_unchecked<2>();
  for (py::ssize_t i = 0; i < n; ++i) {
    const auto& f = r.frames[i].features;
    const cv::Rect b = f.face_found ? f.face : cv::Rect(-1, -1, 0, 0);
    fm(i, 0) = b.x, fm(i, 1) = b.y, fm(i, 2) = b.width, fm(i, 3) = b.height;
  }
  // The face box each frame was processed with (FrameFeatures::face_used: the detected one, or the
  // last one found when face_reuse_last is on): what training turns label pixels into cells with.
  py::array_t<int32_t> faces_used({n, py::ssize_t(4)});
  auto um = faces_used.mutable_unchecked<2>();
  for (py::ssize_t i = 0; i < n; ++i) {
    const cv::Rect& u = r.frames[i].features.face_used;
    const cv::Rect b = u.area() > 0 ? u : cv::Rect(-1, -1, 0, 0);
    um(i, 0) = b.x, um(i, 1) = b.y, um(i, 2) = b.width, um(i, 3) = b.height;
  }
  py::dict d;
  d["frame_count"] = r.frames.size();
  d["faces_used"] = faces_used;
  d["fps"] = r.fps;
  d["width"] = r.size.width;
  d["height"] = r.size.height;
  d["seconds"] = r.seconds;
  d["faces"] = faces;
  d["face_found"] = column<bool>(r, [](const FramePrediction& f) { return f.features.face_found; });
  d["face_held"] = column<bool>(r, [](const FramePrediction& f) { return f.features.face_held(); });
  d["frames_with_held_face"] = r.frames_with_held_face();
  d["warnings"] = r.warnings;  // what the backend changed to carry on (out of device memory)
  d["processed"] = column<bool>(r, [](const FramePrediction& f) { return f.features.processed; });
  d["moving_pixels"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.features.motion_pixels); });
  d["cleaned_pixels"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.features.cleaned_pixels); });
  d["right_cell"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.cells.right_cell); });
  d["left_cell"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.cells.left_cell); });
  d["decoder"] = decoder_name(r.decoder);
  d["svm_right_cell"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.svm_right_cell); });
  d["svm_left_cell"] = column<int32_t>(r, [](const FramePrediction& f) { return int32_t(f.svm_left_cell); });
  d["right_conf"] = column<float>(r, [](const FramePrediction& f) { return f.cells.right_conf; });
  d["left_conf"] = column<float>(r, [](const FramePrediction& f) { return f.cells.left_conf; });
  if (model) {
    const py::ssize_t cells = model->grid.cell_count();
    py::array_t<float> rp({n, cells}), lp({n, cells});
    auto rm = rp.mutable_unchecked<2>();
    auto lm = lp.mutable_unchecked<2>();
    for (py::ssize_t i = 0; i < n; ++i)
      for (py::ssize_t c = 0; c < cells; ++c) {
        const auto& w = r.frames[i].cells;
        rm(i, c) = c < py::ssize_t(w.right_prob.size()) ? float(w.right_prob[c]) : 0.f;
        lm(i, c) = c < py::ssize_t(w.left_prob.size()) ? float(w.left_prob[c]) : 0.f;
      }
    d["right_prob"] = rp;
    d["left_prob"] = lp;
  }
  if (with_features) {
    py::list feats;
    for (const auto& f : r.frames) {
      if (f.features.features.empty()) {
        feats.append(py::none());
      } else {
        const cv::Mat& m = f.features.features;
        py::array_t<uint8_t> a({m.rows, m.cols});
        for (int y = 0; y < m.rows; ++y) std::memcpy(a.mutable_data(y, 0), m.ptr(y), m.cols);
        feats.append(a);
      }
    }
    d["features"] = feats;
  }
  return d;
}

py::array_t<uint8_t> to_numpy(const cv::Mat& m) {
  if (m.empty()) return py::array_t<uint8_t>();
  const int ch = m.channels();
  std::vector<py::ssize_t> shape = {m.rows, m.cols};
  if (ch > 1) shape.push_back(ch);
  py::array_t<uint8_t> a(shape);
  for (int y = 0; y < m.rows; ++y) std::memcpy(a.mutable_data() + size_t(y) * m.cols * ch, m.ptr(y), size_t(m.cols) * ch);
  return a;
}

py::list table_to_python(const std::vector<ParamInfo>& table) {
  py::list out;
  const char* kinds[] = {"bool", "int", "float", "enum", "string"};
  for (const auto& i : table) {
    py::dict e;
    e["name"] = i.name, e["kind"] = kinds[int(i.kind)], e["unit"] = i.unit, e["group"] = i.group;
    e["help"] = i.help, e["min"] = i.min, e["max"] = i.max, e["choices"] = i.choices;
    out.append(e);
  }
  return out;
}

// Wraps a Python progress callable so native code can call it from a thread without the GIL.
ProgressFn progress_from(py::object callback) {
  if (callback.is_none()) return {};
  return [callback](int done, int total) {
    py::gil_scoped_acquire gil;
    py::object r = callback(done, total);
    return r.is_none() || r.cast<bool>();
  };
}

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

  py::class_<WristModel>(m, "Model")
      .def_static("load", &WristModel::load, py::arg("path"), py::call_guard<py::gil_scoped_release>())
      .def("save", &WristModel::save, py::arg("path"), py::arg("compressed") = false)
      .def_property_readonly("params", [](const WristModel& w) { return to_map(w.extraction); })
      .def_property_readonly("preset", [](const WristModel& w) { return std::string(preset_name(w.extraction.preset)); })
      .def_property_readonly("cell_count", [](const WristModel& w) { return w.grid.cell_count(); })
      .def_property_readonly("grid", [](const WristModel& w) {
        py::dict g;
        g["cols"] = w.grid.cols, g["rows"] = w.grid.rows, g["cell_per_face"] = w.grid.cell_per_face;
        g["origin_left"] = w.grid.origin_left, g["origin_up"] = w.grid.origin_up;
        return g;
      })
      .def_property_readonly("info", [](const WristModel& w) { return w.info; })
      .def(
          "predict",
          [](const WristModel& w, py::array_t<float, py::array::c_style | py::array::forcecast> features,
             bool probability) {
            const int n_features = w.feature_size();
            if (features.ndim() != 2 || features.shape(1) != n_features)
              throw Error("predict: features must be an (n, " + std::to_string(n_features) + ") array of values in [0, 1]");
            const int n = static_cast<int>(features.shape(0));
            if (probability && !w.has_probabilities())
              throw Error("predict: this model has no probability estimates (trained with --no-probability)");
            std::vector<WristPrediction> out;
            {
              py::gil_scoped_release release;
              out = make_cpu_classifier(w)->predict(features.data(), n, probability);
              for (int i = 0; i < n; ++i) w.signer.apply(features.data() + static_cast<size_t>(i) * n_features, w.grid, out[i]);
            }
            py::array_t<int32_t> right(n), left(n);
            for (int i = 0; i < n; ++i) right.mutable_at(i) = out[i].right_cell, left.mutable_at(i) = out[i].left_cell;
            py::dict d;
            d["right_cell"] = right, d["left_cell"] = left;
            if (probability) {
              const int cells = w.grid.cell_count();
              py::array_t<double> rp({n, cells}), lp({n, cells});
              for (int i = 0; i < n; ++i)
                for (int c = 0; c < cells; ++c) rp.mutable_at(i, c) = out[i].right_prob[c], lp.mutable_at(i, c) = out[i].left_prob[c];
              d["right_prob"] = rp, d["left_prob"] = lp;
            }
            return d;
          },
          py::arg("features"), py::arg("probability") = true,
          "Both wrists' cells (and with probability, per-cell probabilities) for n feature vectors "
          "(an (n, feature_size) array, values in [0, 1], as analyse(with_features=True) returns them / 255)")
      .def_static(
          "calibrated",
          [](const std::string& base, py::array_t<float, py::array::c_style | py::array::forcecast> features,
             py::array_t<int32_t, py::array::c_style | py::array::forcecast> right_cells,
             py::array_t<int32_t, py::array::c_style | py::array::forcecast> left_cells, const std::string& info) {
            WristModel m;
            {
              py::gil_scoped_release release;
              m = WristModel::load(base);
            }
            const int n_features = m.feature_size(), cells = m.grid.cell_count();
            if (features.ndim() != 2 || features.shape(1) != n_features)
              throw Error("calibrated: features must be an (n, " + std::to_string(n_features) + ") array of values in [0, 1]");
            const auto n = features.shape(0);
            if (n < 1) throw Error("calibrated: no corrected frame");
            if (right_cells.ndim() != 1 || left_cells.ndim() != 1 || right_cells.shape(0) != n || left_cells.shape(0) != n)
              throw Error("calibrated: right_cells and left_cells need one cell per feature row");
            m.signer = SignerExemplars{};
            m.signer.features = n_features;
            for (py::ssize_t i = 0; i < n; ++i) {
              const int r = right_cells.at(i), l = left_cells.at(i);
              if (r < 0 || r > cells || l < 0 || l > cells)
                throw Error("calibrated: row " + std::to_string(i) + ": cell outside 0.." + std::to_string(cells) +
                            " (0: that wrist not given)");
              if (r == 0 && l == 0) throw Error("calibrated: row " + std::to_string(i) + " gives neither wrist");
              m.signer.add(features.data() + static_cast<size_t>(i) * n_features, r, l);
            }
            m.signer.set_scales();
            m.info = info.empty() ? "calibrated on " + std::to_string(n) + " frames; base: " + m.info : info;
            return m;
          },
          py::arg("base"), py::arg("features"), py::arg("right_cells"), py::arg("left_cells"), py::arg("info") = "",
          "The model at path `base` calibrated to one signer: each row of features (values in [0, 1]) with its "
          "corrected right and left cell (0: that wrist not given) becomes an exemplar the model consults beside "
          "its SVMs (sasl train --base does the same from labelled frames)")
      .def_property_readonly("signer_exemplars", [](const WristModel& w) { return w.signer.count(); })
      .def_property_readonly("support_vectors", [](const WristModel& w) {
        return py::make_tuple(w.support_vectors_right(), w.support_vectors_left());
      });

  m.def("steady_seconds", &steady_seconds,
        "The clock of a live result's capture_time and result_time, seconds (the same as time.monotonic())");
  auto live_result = [](const LiveResult& r) {
    py::dict d;
    d["sequence"] = r.sequence, d["frame"] = r.frame, d["capture_time"] = r.capture_time;
    d["result_time"] = r.result_time, d["processed"] = r.processed, d["face"] = r.face;
    d["right_cell"] = r.right_cell, d["left_cell"] = r.left_cell;
    d["right_conf"] = r.right_conf, d["left_conf"] = r.left_conf;
    return d;
  };
  py::class_<LiveSession>(m, "LiveSession",
                          "Live analysis of a camera (index), stream URL or video file played at its own rate, "
                          "on threads of its own: latest() hands out the newest answer without waiting")
      .def(py::init([](const std::string& source, const WristModel* model, const std::string& preset,
                       const std::map<std::string, std::string>& params, const std::string& backend, bool realtime,
                       double fps) {
             const ExtractionParams p = params_from(preset, params, model);
             LiveOptions o;
             o.backend = backend, o.realtime = realtime, o.fps = fps;
             py::gil_scoped_release release;
             return std::make_unique<LiveSession>(source, model, p, o);
           }),
           py::arg("source"), py::arg("model") = nullptr, py::arg("preset") = "",
           py::arg("params") = std::map<std::string, std::string>{}, py::arg("backend") = "cpu",
           py::arg("realtime") = true, py::arg("fps") = 0.0, py::keep_alive<1, 3>(),
           "source: a camera index ('0'), a stream URL or a video file; model: as analyse's (None: extraction "
           "only); realtime: a file plays at its own rate, frames dropped when the analysis falls behind (False: "
           "every frame analysed, as fast as it goes). Raises Error when the source cannot be opened")
      .def("latest", [live_result](const LiveSession& s) -> py::object {
             const LiveResult r = s.latest();
             if (r.sequence == 0) return py::none();
             return live_result(r);
           },
           "The newest analysed frame's answer (a dict), or None before the first; never waits")
      .def("latest_image", [](const LiveSession& s, int max_width) -> py::object {
             int64_t sequence = 0;
             cv::Mat rgba;
             {
               py::gil_scoped_release release;
               const cv::Mat bgr = s.latest_frame(&sequence);
               if (bgr.empty()) return py::none();
               cv::Mat small = bgr;
               if (max_width > 0 && bgr.cols > max_width)
                 cv::resize(bgr, small, cv::Size(max_width, std::max(1, bgr.rows * max_width / bgr.cols)), 0, 0,
                            cv::INTER_AREA);
               cv::Mat flipped;
               cv::cvtColor(small, flipped, cv::COLOR_BGR2RGBA);
               cv::flip(flipped, flipped, 0);
               flipped.convertTo(rgba, CV_32F, 1.0 / 255.0);
             }
             py::array_t<float> out({rgba.rows, rgba.cols, 4});
             std::memcpy(out.mutable_data(), rgba.ptr<float>(), rgba.total() * 4 * sizeof(float));
             return py::make_tuple(sequence, out);
           },
           py::arg("max_width") = 640,
           "(sequence, image) of the newest analysed frame, or None: an (h, w, 4) float32 RGBA array, "
           "values in [0, 1], bottom row first (Blender's Image.pixels order), at most max_width wide")
      .def("take_results", [live_result](LiveSession& s) {
             py::list out;
             for (const LiveResult& r : s.take_results()) out.append(live_result(r));
             return out;
           },
           "Every analysed frame's answer since the last call, in order")
      .def("stats", [](const LiveSession& s) {
             const LiveStats t = s.stats();
             py::dict d;
             d["captured"] = t.captured, d["analysed"] = t.analysed, d["dropped"] = t.dropped;
             d["processed"] = t.processed, d["seconds"] = t.seconds, d["capture_fps"] = t.capture_fps;
             d["analysed_fps"] = t.analysed_fps, d["latency_median_ms"] = t.latency_median_ms;
             d["latency_p99_ms"] = t.latency_p99_ms, d["running"] = t.running, d["ended"] = t.ended;
             d["error"] = t.error;
             return d;
           })
      .def("stop", &LiveSession::stop, py::call_guard<py::gil_scoped_release>(),
           "Ends the session and releases the source (also when the object goes away)")
      .def_property_readonly("running", &LiveSession::running)
      .def_property_readonly("fps", &LiveSession::fps)
      .def_property_readonly("width", &LiveSession::width)
      .def_property_readonly("height", &LiveSession::height)
      .def("set_extra_analysis_seconds", &LiveSession::set_extra_analysis_seconds,
           "Testing: each analysed frame takes this much longer (a slower machine)")
      .def("__enter__", [](LiveSession& s) -> LiveSession& { return s; }, py::return_value_policy::reference)
      .def("__exit__", [](LiveSession& s, py::args) { py::gil_scoped_release release; s.stop(); });

  m.def(
      "analyse",
      [](const std::string& video, const WristModel* model, const std::string& preset,
         const std::map<std::string, std::string>& params, const std::string& backend, bool preload, py::object progress,
         bool with_features, const std::string& csv_out, const std::map<std::string, std::string>& decoder) {
        const ExtractionParams p = params_from(preset, params, model);
        AnalysisOptions o;
        o.decoder = decoder_from_map(decoder);
        o.backend = backend;
        o.preload = preload;
        o.keep_features = with_features;
        o.progress = progress_from(progress);
        AnalysisResult r;
        {
          py::gil_scoped_release release;
          r = analyse_video(video, p, model, o);
          if (!csv_out.empty()) write_predictions_csv(csv_out, r);
        }
        py::dict d = to_python(r, model, with_features);
        d["params"] = to_map(p);
        return d;
      },
      py::arg("video"), py::arg("model") = nullptr, py::arg("preset") = "", py::arg("params") = std::map<std::string, std::string>{},
      py::arg("backend") = "cpu", py::arg("preload") = false, py::arg("progress") = py::none(), py::arg("with_features") = false,
      py::arg("csv_out") = "", py::arg("decoder") = std::map<std::string, std::string>{},
      "Analyse a video. model may be None (extraction only). progress(done, total) -> False cancels "
      "(raises Cancelled). Returns a dict of NumPy arrays, one row per frame, and the parameters used. "
      "csv_out: also write PRED.csv (docs/design.md, \"The command line and headless contracts\") there, "
      "atomically. decoder: the temporal decoder's "
      "parameters ({'decoder': 'viterbi'}, see decoder_param_table); right_cell/left_cell are then the "
      "decoder's and svm_right_cell/svm_left_cell the SVMs' own.");

  m.def(
      "analyse_batch",
      [](const std::vector<std::string>& videos, const WristModel* model, const std::string& preset,
         const std::map<std::string, std::string>& params, const std::string& devices, int jobs,
         const std::vector<std::string>& csv_out, py::object done, const std::map<std::string, std::string>& decoder) {
        if (done.is_none()) throw Error("analyse_batch needs done(index, result, error, worker)");
        const ExtractionParams p = params_from(preset, params, model);
        AnalysisOptions options;
        options.decoder = decoder_from_map(decoder);
        const std::vector<std::string> workers = batch_workers(devices, jobs);
        if (!csv_out.empty() && csv_out.size() != videos.size()) throw Error("csv_out needs one path per video");
        py::gil_scoped_release release;
        analyse_batch(videos, p, model, workers, options, [&](BatchVideoResult& r) {
          if (r.ok && !csv_out.empty()) {
            try {
              write_predictions_csv(csv_out[static_cast<size_t>(r.index)], r.result);
            } catch (const std::exception& e) {
              r.ok = false;
              r.error = e.what();
            }
          }
          py::gil_scoped_acquire gil;
          py::object result = py::none(), error = py::none();
          if (r.ok) {
            py::dict d = to_python(r.result, model, false);
            d["params"] = to_map(p);
            result = d;
          } else {
            error = py::str(r.error);
          }
          py::object go_on = done(r.index, result, error, r.worker);
          return go_on.is_none() || go_on.cast<bool>();
        });
      },
      py::arg("videos"), py::arg("model") = nullptr, py::arg("preset") = "",
      py::arg("params") = std::map<std::string, std::string>{}, py::arg("devices") = "cpu", py::arg("jobs") = 1,
      py::arg("csv_out") = std::vector<std::string>{}, py::arg("done") = py::none(),
      py::arg("decoder") = std::map<std::string, std::string>{},
      "Analyse many videos on several workers (devices: 'all', '0,1', ... CUDA devices or 'cpu'; jobs workers "
      "per device). done(index, result or None, error or None, worker) is called once per video in input "
      "order on this thread; returning False stops the batch. csv_out: one PRED.csv path per video.");

  m.def(
      "stage_images",
      [](const std::string& video, int frame, const std::string& preset, const std::map<std::string, std::string>& params,
         const WristModel* model, const std::string& backend) {
        const ExtractionParams p = params_from(preset, params, model);
        StageImages st;
        FrameFeatures f;
        WristPrediction w;
        {
          py::gil_scoped_release release;
          if (frame < 0) throw Error("frame must be 0 or more");
          auto source = open_video(video);
          auto ex = make_backend(backend)->make_extractor(p);
          cv::Mat img;
          // Stage images depend on earlier frames (motion, alignment): run up to the frame.
          for (int i = 0; i <= frame; ++i) {
            if (!source->next(img)) throw Error("video '" + video + "' has only " + std::to_string(i) + " frames");
            f = ex->process(img, i == frame ? &st : nullptr);
          }
          if (model && f.processed) w = model->predict(feature_vector(f.features), false);
        }
        py::dict d;
        d["face"] = to_numpy(st.face), d["skin"] = to_numpy(st.skin), d["motion"] = to_numpy(st.motion);
        d["moving_skin"] = to_numpy(st.moving_skin), d["cleaned"] = to_numpy(st.cleaned), d["features"] = to_numpy(st.features);
        d["face_found"] = f.face_found, d["processed"] = f.processed, d["moving_pixels"] = f.motion_pixels;
        d["face_box"] = py::make_tuple(f.face_used.x, f.face_used.y, f.face_used.width, f.face_used.height);
        d["right_cell"] = w.right_cell, d["left_cell"] = w.left_cell;
        return d;
      },
      py::arg("video"), py::arg("frame"), py::arg("preset") = "", py::arg("params") = std::map<std::string, std::string>{},
      py::arg("model") = nullptr, py::arg("backend") = "cpu",
      "Stage images (face, skin, motion, moving_skin, cleaned, features) of one frame as NumPy arrays");

  m.def(
      "decode",
      [](py::array_t<int32_t, py::array::c_style | py::array::forcecast> cells, py::object prob,
         py::array_t<int32_t, py::array::c_style | py::array::forcecast> frames, double fps,
         const std::map<std::string, std::string>& decoder, const WristModel* model) {
        const DecoderParams d = decoder_from_map(decoder);
        const GridParams grid = model ? model->grid : GridParams{};
        if (cells.ndim() != 1 || frames.ndim() != 1 || cells.shape(0) != frames.shape(0))
          throw Error("decode: cells and frames must be 1-D arrays of the same length");
        const auto T = static_cast<size_t>(cells.shape(0));
        std::vector<int> c(cells.data(), cells.data() + T), f(frames.data(), frames.data() + T);
        std::vector<std::vector<double>> rows;
        std::vector<const std::vector<double>*> ptrs;
        if (d.decoder == DecoderKind::Viterbi || d.decoder == DecoderKind::Posterior) {
          if (prob.is_none())
            throw Error(std::string("decode: the ") + decoder_name(d.decoder) + " decoder needs the per-cell probabilities");
          auto p = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(prob);
          if (!p || p.ndim() != 2 || static_cast<size_t>(p.shape(0)) != T || p.shape(1) != grid.cell_count())
            throw Error("decode: prob must be a (frames, " + std::to_string(grid.cell_count()) + ") array");
          rows.resize(T);
          ptrs.resize(T);
          for (size_t t = 0; t < T; ++t) {
            rows[t].assign(p.data(static_cast<py::ssize_t>(t), 0), p.data(static_cast<py::ssize_t>(t), 0) + grid.cell_count());
            ptrs[t] = &rows[t];
          }
        }
        std::vector<int> out;
        {
          py::gil_scoped_release release;
          out = decode_cells(d, c, ptrs, f, grid, fps);
        }
        return py::array_t<int32_t>(static_cast<py::ssize_t>(out.size()), out.data());
      },
      py::arg("cells"), py::arg("prob"), py::arg("frames"), py::arg("fps") = 15.0,
      py::arg("decoder") = std::map<std::string, std::string>{{"decoder", "viterbi"}}, py::arg("model") = nullptr,
      "One wrist's cells of a video's processed frames (in order; frames: their frame numbers) decoded "
      "as analyse's decoder does: prob (frames, cells) is needed by viterbi and posterior, cells by smooth. The grid is "
      "the model's, or the default one. Returns the decoded cells (int32).");

  m.def("cell_centre", [](int cell, std::tuple<double, double, double, double> face) {
    const auto [x, y, w, h] = face;
    const cv::Point2d c = sasl::cell_centre(GridParams{}, {x, y, w, h}, cell);
    return py::make_tuple(c.x, c.y);
  }, py::arg("cell"), py::arg("face"));
  m.def("pixel_to_cell", [](double px, double py_, std::tuple<double, double, double, double> face) {
    const auto [x, y, w, h] = face;
    return sasl::pixel_to_cell(GridParams{}, {x, y, w, h}, {px, py_});
  }, py::arg("x"), py::arg("y"), py::arg("face"));
}
