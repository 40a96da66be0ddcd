// Conversions between the core's types and Python objects (bindings.hpp).
#include "bindings.hpp"

#include "sasl/decoder.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"

namespace sasl::python {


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

}  // namespace sasl::python
