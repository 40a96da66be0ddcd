// Files the pipeline reads and writes: stage PNGs, PRED.csv, feature files, libsvm text, labels.

#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "input_file.hpp"
#include "sasl/analysis.hpp"
#include "sasl/atomic_file.hpp"
#include "sasl/error.hpp"
#include "sasl/grid.hpp"

namespace sasl {

void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& fn) {
  write_file_atomically(path, fn);
}

namespace {

std::ofstream open_out(const std::string& tmp, const std::string& path, bool binary = false) {
  std::ofstream out(tmp, binary ? std::ios::binary : std::ios::out);
  if (!out) throw Error("cannot write '" + path + "': " + std::strerror(errno));
  return out;
}

void finish(std::ofstream& out, const std::string& path) {
  out.close();
  if (!out) throw Error("cannot write '" + path + "' (disk full?)");
}

}  // namespace

void write_stage_images(const std::string& dir, int frame, const StageImages& st) {
  char prefix[64];
  std::snprintf(prefix, sizeof prefix, "/frame_%06d_", frame);
  const std::pair<const char*, const cv::Mat*> images[] = {
      {"1_face", &st.face},     {"2_skin", &st.skin},       {"3_motion", &st.motion},
      {"4_moving_skin", &st.moving_skin}, {"5_cleaned", &st.cleaned}, {"6_features", &st.features}};
  for (const auto& [name, img] : images) {
    if (img->empty()) continue;  // e.g. no face yet: no skin stage
    const std::string path = dir + prefix + name + ".png";
    cv::Mat out = *img;
    if (std::strcmp(name, "6_features") == 0)  // 40x30 is too small to see: scale up, keep pixels square
      cv::resize(*img, out, {img->cols * 8, img->rows * 8}, 0, 0, cv::INTER_NEAREST);
    if (!cv::imwrite(path, out)) throw Error("cannot write '" + path + "'");
  }
}

void write_predictions_csv(const std::string& path, const AnalysisResult& result) {
  write_atomically(path, [&](const std::string& tmp) {
    auto out = open_out(tmp, path);
    // With a decoder the SVMs' own cells follow (right_cell, left_cell are the decoder's).
    const bool decoded = result.decoder != DecoderKind::None;
    out << "frame,face_x,face_y,face_w,face_h,moving_pixels,processed,right_cell,left_cell,right_conf,left_conf,"
           "face_held"
        << (decoded ? ",svm_right_cell,svm_left_cell\n" : "\n");
    for (const auto& fp : result.frames) {
      const FrameFeatures& f = fp.features;
      out << f.frame << ',';
      if (f.face_found) out << f.face.x << ',' << f.face.y << ',' << f.face.width << ',' << f.face.height << ',';
      else out << ",,,,";
      out << f.motion_pixels << ',' << (f.processed ? 1 : 0) << ',';
      if (f.processed && fp.cells.right_cell > 0) {
        char conf[64];
        std::snprintf(conf, sizeof conf, "%.4f,%.4f", fp.cells.right_conf, fp.cells.left_conf);
        out << fp.cells.right_cell << ',' << fp.cells.left_cell << ',' << conf;
      } else {
        out << ",,,";
      }
      out << ',' << (f.face_held() ? 1 : 0);
      if (decoded) {
        if (f.processed && fp.svm_right_cell > 0) out << ',' << fp.svm_right_cell << ',' << fp.svm_left_cell;
        else out << ",,";
      }
      out << '\n';
    }
    finish(out, path);
  });
}

// .saslfeat, see docs/formats.md.
void write_features_file(const std::string& path, const AnalysisResult& result, const ExtractionParams& params) {
  write_atomically(path, [&](const std::string& tmp) {
    auto out = open_out(tmp, path, true);
    const auto map = to_map(params);
    out << "SASLFEAT 1\n" << "params " << map.size() << '\n';
    for (const auto& [k, v] : map) out << k << '=' << v << '\n';
    out << "video " << result.size.width << ' ' << result.size.height << ' ' << result.fps << '\n';
    out << "frames " << result.frames.size() << '\n';
    const int n = params.feature_width * params.feature_height;
    for (const auto& fp : result.frames) {
      const FrameFeatures& f = fp.features;
      const bool has = f.processed && !f.features.empty();
      out << f.frame << ' ' << f.face_found << ' ' << f.face.x << ' ' << f.face.y << ' ' << f.face.width << ' '
          << f.face.height << ' ' << f.face_used.x << ' ' << f.face_used.y << ' ' << f.face_used.width << ' '
          << f.face_used.height << ' ' << f.motion_pixels << ' ' << f.processed << ' ' << f.cleaned_pixels << ' '
          << has << '\n';
      if (has) {
        cv::Mat c = f.features.isContinuous() ? f.features : f.features.clone();
        if (static_cast<int>(c.total()) != n) throw Error("internal: feature image has the wrong size");
        out.write(reinterpret_cast<const char*>(c.data), n);
        out << '\n';
      }
    }
    finish(out, path);
  });
}

namespace {

FeatureFile parse_features(std::istream& in, const std::string& path) {
  auto bad = [&](const std::string& why) { return Error("features '" + path + "' is corrupt: " + why); };
  std::string magic;
  int version = 0;
  in >> magic >> version;
  if (magic != "SASLFEAT") throw Error("'" + path + "' is not a sasl features file (.saslfeat)");
  if (version != 1) throw Error("features '" + path + "' has format version " + std::to_string(version) + "; this build reads 1");
  std::string word;
  size_t count = 0;
  in >> word >> count;
  if (word != "params" || !in) throw bad("no parameter block");
  in.ignore(1);
  std::map<std::string, std::string> values;
  for (size_t i = 0; i < count; ++i) {
    std::string line;
    if (!std::getline(in, line)) throw bad("parameter block cut short");
    const auto eq = line.find('=');
    if (eq == std::string::npos) throw bad("bad parameter line '" + line + "'");
    values[line.substr(0, eq)] = line.substr(eq + 1);
  }
  FeatureFile ff;
  ff.params = from_map(Preset::Default, values);
  int w, h;
  double fps;
  size_t frames;
  in >> word >> w >> h >> fps;
  if (word != "video" || !in) throw bad("no video line");
  in >> word >> frames;
  if (word != "frames" || !in) throw bad("no frames line");
  const int n = ff.params.feature_width * ff.params.feature_height;
  for (size_t i = 0; i < frames; ++i) {
    FrameFeatures f;
    int found, processed, has;
    in >> f.frame >> found >> f.face.x >> f.face.y >> f.face.width >> f.face.height >> f.face_used.x >>
        f.face_used.y >> f.face_used.width >> f.face_used.height >> f.motion_pixels >> processed >> f.cleaned_pixels >> has;
    if (!in) throw bad("frame record " + std::to_string(i) + " cut short");
    in.ignore(1);
    f.face_found = found;
    f.processed = processed;
    if (has) {
      f.features.create(ff.params.feature_height, ff.params.feature_width, CV_8U);
      if (!in.read(reinterpret_cast<char*>(f.features.data), n)) throw bad("frame " + std::to_string(i) + " features cut short");
      in.ignore(1);
    }
    ff.frames.push_back(std::move(f));
  }
  return ff;
}

}  // namespace

FeatureFile read_features_file(const std::string& path) {
  check_input_file(path, "features");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot read features '" + path + "': file not found or unreadable");
  return parse_features(in, path);
}

FeatureFile parse_features_file(std::string_view data, const std::string& name) {
  std::istringstream in(std::string(data), std::ios::binary);
  return parse_features(in, name);
}

void write_libsvm_file(const std::string& path, const std::vector<FrameFeatures>& frames, const std::vector<int>& labels) {
  write_atomically(path, [&](const std::string& tmp) {
    auto out = open_out(tmp, path);
    for (size_t i = 0; i < frames.size(); ++i) {
      const FrameFeatures& f = frames[i];
      if (!f.processed || f.features.empty()) continue;
      out << (labels.empty() ? 0 : labels[i]);
      const auto v = feature_vector(f.features);
      char buf[48];
      for (size_t k = 0; k < v.size(); ++k)
        if (v[k] != 0) {
          std::snprintf(buf, sizeof buf, " %zu:%.6g", k + 1, v[k]);
          out << buf;
        }
      out << '\n';
    }
    finish(out, path);
  });
}

namespace {

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream s(line);
  while (std::getline(s, cell, ',')) {
    while (!cell.empty() && (cell.back() == '\r' || cell.back() == ' ')) cell.pop_back();
    while (!cell.empty() && cell.front() == ' ') cell.erase(cell.begin());
    out.push_back(cell);
  }
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

std::vector<FrameLabel> parse_labels(std::istream& in, const std::string& path, int cell_count) {
  std::string line;
  if (!std::getline(in, line)) throw Error("labels '" + path + "' is empty");
  if (line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // the UTF-8 mark spreadsheets save CSV with
  const auto header = split_csv(line);
  std::map<std::string, size_t> col;
  for (size_t i = 0; i < header.size(); ++i) col[header[i]] = i;
  const bool pixels = col.count("right_x") && col.count("right_y") && col.count("left_x") && col.count("left_y");
  const bool cells = col.count("right_cell") && col.count("left_cell");
  if (!col.count("frame") || (!pixels && !cells))
    throw Error("labels '" + path + "' line 1: need columns frame,right_x,right_y,left_x,left_y or frame,right_cell,left_cell");
  std::vector<FrameLabel> labels;
  std::map<int, int> line_of_frame;  // a frame labelled twice is an error, not "the last one wins"
  for (int line_no = 2; std::getline(in, line); ++line_no) {
    if (line.empty() || line == "\r") continue;
    const auto cellsv = split_csv(line);
    auto where = [&](const std::string& why) {
      return Error("labels '" + path + "' line " + std::to_string(line_no) + ": " + why);
    };
    auto field = [&](const char* name) -> const std::string& {
      const size_t i = col.at(name);
      if (i >= cellsv.size()) throw where(std::string("missing column ") + name);
      return cellsv[i];
    };
    auto number = [&](const char* name) {
      const std::string& t = field(name);
      char* end = nullptr;
      const double v = std::strtod(t.c_str(), &end);
      if (t.empty() || *end || !std::isfinite(v)) throw where(std::string(name) + " '" + t + "' is not a number");
      return v;
    };
    auto cell = [&](const char* name) {
      const double v = number(name);
      if (v != std::floor(v)) throw where(std::string(name) + " '" + field(name) + "' is not a whole number");
      if (v < 1 || v > INT_MAX || (cell_count > 0 && v > cell_count))  // (a bigger one is no int)
        throw where(std::string(name) + " " + field(name) + " is outside the grid's cells 1.." +
                    (cell_count > 0 ? std::to_string(cell_count) : std::string("N")));
      return static_cast<int>(v);
    };
    FrameLabel l;
    const double frame = number("frame");
    // Range first: converting a double beyond INT_MAX to int is undefined.
    if (frame < 0 || frame > INT_MAX || frame != std::floor(frame))
      throw where("frame must be a whole number 0.." + std::to_string(INT_MAX));
    l.frame = static_cast<int>(frame);
    if (pixels && !field("right_x").empty()) {
      l.has_pixels = true;
      l.right_x = number("right_x");
      l.right_y = number("right_y");
      l.left_x = number("left_x");
      l.left_y = number("left_y");
    } else if (cells && !field("right_cell").empty()) {
      l.right_cell = cell("right_cell");
      l.left_cell = cell("left_cell");
    } else {
      continue;  // frame without a label
    }
    const auto [earlier, first_time] = line_of_frame.emplace(l.frame, line_no);
    if (!first_time)
      throw where("frame " + std::to_string(l.frame) + " is labelled again (first on line " +
                  std::to_string(earlier->second) + ")");
    labels.push_back(l);
  }
  if (labels.empty()) throw Error("labels '" + path + "' has no labelled frames");
  return labels;
}

}  // namespace

std::vector<FrameLabel> read_labels_csv(const std::string& path, int cell_count) {
  check_input_file(path, "labels", std::uintmax_t(1) << 30);
  std::ifstream in(path);
  if (!in) throw Error("cannot read labels '" + path + "': file not found or unreadable");
  return parse_labels(in, path, cell_count);
}

std::vector<FrameLabel> parse_labels_csv(std::string_view text, const std::string& name, int cell_count) {
  std::istringstream in{std::string(text)};
  return parse_labels(in, name, cell_count);
}

std::vector<TrainingSample> make_samples(const FeatureFile& features, const std::vector<FrameLabel>& labels,
                                         const GridParams& grid) {
  std::map<int, const FrameLabel*> by_frame;
  for (const auto& l : labels) by_frame[l.frame] = &l;
  std::vector<TrainingSample> samples;
  for (const auto& f : features.frames) {
    if (!f.processed || f.features.empty()) continue;
    auto it = by_frame.find(f.frame);
    if (it == by_frame.end()) continue;
    const FrameLabel& l = *it->second;
    TrainingSample s;
    s.features = feature_vector(f.features);
    if (l.has_pixels) {
      const cv::Rect2d face(f.face_used);
      s.right_cell = pixel_to_cell(grid, face, {l.right_x, l.right_y});
      s.left_cell = pixel_to_cell(grid, face, {l.left_x, l.left_y});
    } else {
      if (l.right_cell > grid.cell_count() || l.left_cell > grid.cell_count())
        throw Error("label cell outside 1.." + std::to_string(grid.cell_count()) + " at frame " + std::to_string(l.frame));
      s.right_cell = l.right_cell;
      s.left_cell = l.left_cell;
    }
    samples.push_back(std::move(s));
  }
  return samples;
}

int mirrored_cell(const GridParams& grid, int cell) {
  const cv::Point cr = cell_col_row(grid, cell);
  return cr.y * grid.cols + (grid.cols - 1 - cr.x) + 1;
}

std::vector<TrainingSample> mirrored_samples(const std::vector<TrainingSample>& samples, const GridParams& grid,
                                             const ExtractionParams& params) {
  if (!params.grid_features)
    throw Error("mirroring needs features cut from the grid around the face (grid_features, the default preset's); "
                "these were extracted with grid_features=false, where the face is not at the features' centre");
  if (std::abs(2 * grid.origin_left - grid.cols) > 1e-9)
    throw Error("mirroring needs a grid centred on the face (origin_left = cols / 2)");
  const int w = params.feature_width, h = params.feature_height;
  std::vector<TrainingSample> out;
  out.reserve(samples.size());
  for (const TrainingSample& s : samples) {
    if (static_cast<int>(s.features.size()) != w * h)
      throw Error("a training sample has " + std::to_string(s.features.size()) + " features, not " +
                  std::to_string(w) + " x " + std::to_string(h));
    TrainingSample m;
    m.features.resize(s.features.size());
    for (int r = 0; r < h; ++r)
      for (int c = 0; c < w; ++c) m.features[r * w + c] = s.features[r * w + (w - 1 - c)];
    m.right_cell = mirrored_cell(grid, s.left_cell);
    m.left_cell = mirrored_cell(grid, s.right_cell);
    out.push_back(std::move(m));
  }
  return out;
}

}  // namespace sasl
