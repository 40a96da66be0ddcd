// The thesis's 168-cell wrist grid (docs/design.md, "The wrist grid"), laid relative to the frame's
// face box.
#pragma once
#include <opencv2/core.hpp>

namespace sasl {

struct GridParams {
  int cols = 14;
  int rows = 12;
  double cell_per_face = 0.5;  // cell side / face width
  double origin_left = 7;      // grid's left edge, in cells left of the face centre
  double origin_up = 3;        // grid's top edge, in cells above the face centre

  int cell_count() const { return cols * rows; }
  bool operator==(const GridParams& o) const;
  bool operator!=(const GridParams& o) const { return !(*this == o); }
};

// Pixel -> cell (1-based, row-major from the top left), clamped into the grid.
int pixel_to_cell(const GridParams& g, const cv::Rect2d& face, const cv::Point2d& px);
// Cell -> centre of that cell in pixels. Throws sasl::Error for a cell outside 1..cell_count().
cv::Point2d cell_centre(const GridParams& g, const cv::Rect2d& face, int cell);
// Cell -> (col, row), 0-based.
cv::Point cell_col_row(const GridParams& g, int cell);

}  // namespace sasl
