#include "sasl/signer.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string_view>

#include "sasl/error.hpp"
#include "sasl/model.hpp"

namespace sasl {

namespace {

double squared_distance(const float* row, const uint8_t* exemplar, int n) {
  double d = 0;
  for (int i = 0; i < n; ++i) {
    const double v = row[i] - exemplar[i] * (1.0 / 255.0);
    d += v * v;
  }
  return d;
}

double median(std::vector<double> v) {
  if (v.empty()) return 1;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

std::vector<float> as_floats(const uint8_t* p, int n) {
  std::vector<float> out(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) out[static_cast<size_t>(i)] = p[i] * (1.0f / 255.0f);
  return out;
}

void revise_wrist(const SignerExemplars& s, const std::vector<int>& cells, double scale, const float* row,
                  const GridParams& grid, int& cell, float& conf, std::vector<double>& prob) {
  const int n = s.count(), cell_count = grid.cell_count();
  std::vector<std::pair<double, int>> near;
  for (int j = 0; j < n; ++j)
    if (cells[static_cast<size_t>(j)] > 0)
      near.push_back({squared_distance(row, &s.values[static_cast<size_t>(j) * s.features], s.features), j});
  if (near.empty()) return;
  const size_t k = std::min(near.size(), static_cast<size_t>(std::max(1, s.k)));
  std::partial_sort(near.begin(), near.begin() + static_cast<long>(k), near.end());

  std::vector<double> post(static_cast<size_t>(cell_count), 0.0);
  for (size_t i = 0; i < k; ++i) {
    const double weight = 1.0 / (1.0 + near[i].first / scale);
    const cv::Point c = cell_col_row(grid, cells[static_cast<size_t>(near[i].second)]);
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = c.x + dx, y = c.y + dy;
        if (x < 0 || y < 0 || x >= grid.cols || y >= grid.rows) continue;
        post[static_cast<size_t>(y * grid.cols + x)] += weight * (dx == 0 && dy == 0 ? 1.0 : s.neighbour_vote);
      }
  }
  if (static_cast<int>(prob.size()) == cell_count) {
    for (int c = 0; c < cell_count; ++c) post[static_cast<size_t>(c)] += s.prior * prob[static_cast<size_t>(c)];
  } else if (cell >= 1 && cell <= cell_count) {
    post[static_cast<size_t>(cell - 1)] += s.prior;
  }
  const double total = std::accumulate(post.begin(), post.end(), 0.0);
  const auto best = std::max_element(post.begin(), post.end());  // the first (lowest cell) on a tie
  cell = static_cast<int>(best - post.begin()) + 1;
  for (double& v : post) v /= total;
  conf = static_cast<float>(post[static_cast<size_t>(cell - 1)]);
  prob = std::move(post);
}

}  // namespace

void SignerExemplars::add(const float* row, int right_cell, int left_cell) {
  if (features <= 0) throw Error("signer exemplars: the feature size is not set");
  for (int i = 0; i < features; ++i)
    values.push_back(static_cast<uint8_t>(std::lround(std::clamp(row[i], 0.0f, 1.0f) * 255.0f)));
  right_cells.push_back(right_cell);
  left_cells.push_back(left_cell);
}

void SignerExemplars::set_scales() {
  auto scale_of = [&](const std::vector<int>& cells) {
    std::vector<int> given;
    for (int j = 0; j < count(); ++j)
      if (cells[static_cast<size_t>(j)] > 0) given.push_back(j);
    std::vector<double> nearest;
    for (int a : given) {
      const std::vector<float> row = as_floats(&values[static_cast<size_t>(a) * features], features);
      double best = -1;
      for (int b : given) {
        if (a == b) continue;
        const double d = squared_distance(row.data(), &values[static_cast<size_t>(b) * features], features);
        if (best < 0 || d < best) best = d;
      }
      if (best < 0) {  // the only exemplar of this wrist: its own size
        best = 0;
        for (float v : row) best += double(v) * v;
      }
      nearest.push_back(best);
    }
    return std::max(1.0, median(nearest));
  };
  scale_right = scale_of(right_cells);
  scale_left = scale_of(left_cells);
}

void SignerExemplars::apply(const float* row, const GridParams& grid, WristPrediction& p) const {
  if (empty()) return;
  revise_wrist(*this, right_cells, scale_right, row, grid, p.right_cell, p.right_conf, p.right_prob);
  revise_wrist(*this, left_cells, scale_left, row, grid, p.left_cell, p.left_conf, p.left_prob);
}

std::string SignerExemplars::to_text() const {
  std::string out;
  for (int j = 0; j < count(); ++j) {
    out += std::to_string(right_cells[static_cast<size_t>(j)]) + " " + std::to_string(left_cells[static_cast<size_t>(j)]);
    const uint8_t* v = &values[static_cast<size_t>(j) * features];
    for (int i = 0; i < features; ++i) out += " " + std::to_string(v[i]);
    out += "\n";
  }
  return out;
}

SignerExemplars SignerExemplars::from_text(std::string_view text, int features, int cell_count) {
  SignerExemplars s;
  s.features = features;
  size_t pos = 0;
  int line = 0;
  while (pos < text.size()) {
    ++line;
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) throw Error("signer section: line " + std::to_string(line) + " has no end");
    const std::string_view l = text.substr(pos, end - pos);
    pos = end + 1;
    std::vector<long> numbers;
    size_t i = 0;
    while (i < l.size()) {
      if (l[i] == ' ') {
        ++i;
        continue;
      }
      long v = 0;
      size_t digits = 0;
      while (i < l.size() && l[i] >= '0' && l[i] <= '9' && digits < 6) v = v * 10 + (l[i++] - '0'), ++digits;
      if (digits == 0 || (i < l.size() && l[i] != ' '))
        throw Error("signer section: line " + std::to_string(line) + ": not a list of whole numbers");
      numbers.push_back(v);
    }
    if (numbers.size() != static_cast<size_t>(features) + 2)
      throw Error("signer section: line " + std::to_string(line) + " has " + std::to_string(numbers.size()) +
                  " numbers, expected 2 cells and " + std::to_string(features) + " feature values");
    for (int w = 0; w < 2; ++w)
      if (numbers[static_cast<size_t>(w)] > cell_count)
        throw Error("signer section: line " + std::to_string(line) + ": cell " + std::to_string(numbers[w]) +
                    " outside 0.." + std::to_string(cell_count));
    for (int k = 0; k < features; ++k)
      if (numbers[static_cast<size_t>(k) + 2] > 255)
        throw Error("signer section: line " + std::to_string(line) + ": feature value above 255");
    s.right_cells.push_back(static_cast<int>(numbers[0]));
    s.left_cells.push_back(static_cast<int>(numbers[1]));
    for (int k = 0; k < features; ++k) s.values.push_back(static_cast<uint8_t>(numbers[static_cast<size_t>(k) + 2]));
  }
  return s;
}

}  // namespace sasl
