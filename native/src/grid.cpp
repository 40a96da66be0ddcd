// The wrist grid (docs/design.md, "The wrist grid"): square cells of side s = face width *
// cell_per_face, the grid's top-left corner origin_left cells left of and origin_up cells above
// the face centre.
#include "sasl/grid.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "sasl/error.hpp"

namespace sasl {

bool GridParams::operator==(const GridParams& o) const {
  return cols == o.cols && rows == o.rows && cell_per_face == o.cell_per_face && origin_left == o.origin_left &&
         origin_up == o.origin_up;
}

namespace {

struct Layout {
  double side;    // cell side in pixels
  double x0, y0;  // grid's top-left corner in pixels
};

// Refuses what would otherwise divide by zero or turn NaN into a cell number.
Layout layout(const GridParams& g, const cv::Rect2d& face) {
  if (g.cols < 1 || g.rows < 1 || !(g.cell_per_face > 0) || !std::isfinite(g.origin_left) ||
      !std::isfinite(g.origin_up))
    throw Error("invalid grid: " + std::to_string(g.cols) + "x" + std::to_string(g.rows) + " cells, cell_per_face " +
                std::to_string(g.cell_per_face));
  const double side = face.width * g.cell_per_face;
  if (!(side > 0) || !std::isfinite(side) || !std::isfinite(face.x) || !std::isfinite(face.y) ||
      !std::isfinite(face.height))
    throw Error("grid: face box has no usable size (width " + std::to_string(face.width) + ")");
  const double cx = face.x + face.width / 2, cy = face.y + face.height / 2;
  return {side, cx - g.origin_left * side, cy - g.origin_up * side};
}

// floor((v - origin) / side) clamped into [0, n-1]; clamping as a double first keeps far-away
// pixels from overflowing the int.
int clamped_index(double v, double origin, double side, int n) {
  const double i = std::floor((v - origin) / side);
  return static_cast<int>(std::clamp(i, 0.0, static_cast<double>(n - 1)));
}

}  // namespace

int pixel_to_cell(const GridParams& g, const cv::Rect2d& face, const cv::Point2d& px) {
  const Layout l = layout(g, face);
  if (!std::isfinite(px.x) || !std::isfinite(px.y)) throw Error("grid: pixel position is not a number");
  const int col = clamped_index(px.x, l.x0, l.side, g.cols);
  const int row = clamped_index(px.y, l.y0, l.side, g.rows);
  return row * g.cols + col + 1;
}

cv::Point cell_col_row(const GridParams& g, int cell) {
  if (g.cols < 1 || cell < 1 || cell > g.cell_count())
    throw Error("cell " + std::to_string(cell) + " is outside the grid's 1.." + std::to_string(g.cell_count()));
  return {(cell - 1) % g.cols, (cell - 1) / g.cols};
}

cv::Point2d cell_centre(const GridParams& g, const cv::Rect2d& face, int cell) {
  const cv::Point cr = cell_col_row(g, cell);
  const Layout l = layout(g, face);
  return {l.x0 + (cr.x + 0.5) * l.side, l.y0 + (cr.y + 0.5) * l.side};
}

}  // namespace sasl
