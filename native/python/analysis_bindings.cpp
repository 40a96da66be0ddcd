// The Python module's analysis functions: analyse, analyse_batch, stage_images, decode and the grid.
#include "bindings.hpp"

#include "sasl/batch.hpp"
#include "sasl/decoder.hpp"
#include "sasl/error.hpp"
#include "sasl/grid.hpp"
#include "sasl/stages.hpp"

namespace sasl::python {

void bind_analysis(py::module_& m) {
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

}  // namespace sasl::python
