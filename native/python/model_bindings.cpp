// The Python module's Model class: loading, saving, predicting, calibrating to one signer.
#include "bindings.hpp"

#include "sasl/error.hpp"
#include "sasl/signer.hpp"

namespace sasl::python {

void bind_model(py::module_& m) {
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
}

}  // namespace sasl::python
