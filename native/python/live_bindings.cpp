// The Python module's LiveSession: live analysis of a camera, a stream or a file played at its own rate.
#include "bindings.hpp"

#include <cstring>

#include <opencv2/imgproc.hpp>

#include "sasl/error.hpp"
#include "sasl/live.hpp"

namespace sasl::python {

void bind_live(py::module_& m) {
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
           "Ends the analysis and releases the source (also when the object goes away)")
      .def_property_readonly("running", &LiveSession::running)
      .def_property_readonly("fps", &LiveSession::fps)
      .def_property_readonly("width", &LiveSession::width)
      .def_property_readonly("height", &LiveSession::height)
      .def("set_extra_analysis_seconds", &LiveSession::set_extra_analysis_seconds,
           "Testing: each analysed frame takes this much longer (a slower machine)")
      .def("__enter__", [](LiveSession& s) -> LiveSession& { return s; }, py::return_value_policy::reference)
      .def("__exit__", [](LiveSession& s, py::args) { py::gil_scoped_release release; s.stop(); });
}

}  // namespace sasl::python
