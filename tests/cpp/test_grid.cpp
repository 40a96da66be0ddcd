// The wrist grid (docs/design.md, "The wrist grid").
#include <gtest/gtest.h>

#include "sasl/error.hpp"
#include "sasl/grid.hpp"

namespace {

using sasl::GridParams;

TEST(Grid, EveryCellCentreMapsBackToItsCell) {
  const GridParams g;
  ASSERT_EQ(g.cell_count(), 168);
  // A square face and an off-grid, non-square one.
  for (const cv::Rect2d face : {cv::Rect2d(270, 140, 100, 100), cv::Rect2d(33.5, 12.25, 81, 95)}) {
    const double s = face.width * g.cell_per_face;
    for (int cell = 1; cell <= g.cell_count(); ++cell) {
      const cv::Point2d c = sasl::cell_centre(g, face, cell);
      EXPECT_EQ(sasl::pixel_to_cell(g, face, c), cell);
      // Points just inside the cell's corners belong to it too.
      for (double dx : {-0.49, 0.49})
        for (double dy : {-0.49, 0.49}) EXPECT_EQ(sasl::pixel_to_cell(g, face, c + cv::Point2d(dx * s, dy * s)), cell);
    }
  }
}

TEST(Grid, OtherGridShapesRoundTrip) {
  GridParams g;
  g.cols = 10;
  g.rows = 5;
  g.cell_per_face = 1;
  g.origin_left = 5;
  g.origin_up = 2;
  const cv::Rect2d face(100, 80, 60, 70);
  for (int cell = 1; cell <= g.cell_count(); ++cell)
    EXPECT_EQ(sasl::pixel_to_cell(g, face, sasl::cell_centre(g, face, cell)), cell);
}

// Face box 100x100 at (270,140): s = 50, face centre (320,190), grid origin x0 = 320 - 7*50 = -30,
// y0 = 190 - 3*50 = 40. Cell 1 spans x in [-30,20), y in [40,90); the grid ends at
// x = -30 + 14*50 = 670 and y = 40 + 12*50 = 640.
TEST(Grid, DesignExampleGeometry) {
  const GridParams g;
  const cv::Rect2d face(270, 140, 100, 100);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {-30, 40}), 1);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {19.99, 89.99}), 1);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {20, 40}), 2);     // next column
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {-30, 90}), 15);   // next row
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {320, 190}), 50);  // face centre: col 7, row 3 -> 3*14+7+1
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {669.99, 639.99}), 168);

  const cv::Point2d first = sasl::cell_centre(g, face, 1);
  EXPECT_DOUBLE_EQ(first.x, -5);
  EXPECT_DOUBLE_EQ(first.y, 65);
  const cv::Point2d last = sasl::cell_centre(g, face, 168);  // col 13, row 11
  EXPECT_DOUBLE_EQ(last.x, -30 + 13.5 * 50);
  EXPECT_DOUBLE_EQ(last.y, 40 + 11.5 * 50);
}

TEST(Grid, ClampsAtEdgesAndCorners) {
  const GridParams g;
  const cv::Rect2d face(270, 140, 100, 100);  // grid spans x [-30,670), y [40,640)
  const double far = 1e9;
  // Edges: a point beyond one edge keeps its other coordinate's row or column.
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {-far, 190}), 3 * 14 + 1);    // left edge, row 3
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {far, 190}), 3 * 14 + 14);    // right edge, row 3
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {320, -far}), 0 * 14 + 8);    // top edge, col 7
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {320, far}), 11 * 14 + 8);    // bottom edge, col 7
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {670, 190}), 3 * 14 + 14);    // exactly on the right border
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {320, 640}), 11 * 14 + 8);    // exactly on the bottom border
  // Corners.
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {-far, -far}), 1);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {far, -far}), 14);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {-far, far}), 155);
  EXPECT_EQ(sasl::pixel_to_cell(g, face, {far, far}), 168);
}

TEST(Grid, CellColumnAndRow) {
  const GridParams g;
  EXPECT_EQ(sasl::cell_col_row(g, 1), cv::Point(0, 0));
  EXPECT_EQ(sasl::cell_col_row(g, 14), cv::Point(13, 0));
  EXPECT_EQ(sasl::cell_col_row(g, 15), cv::Point(0, 1));
  EXPECT_EQ(sasl::cell_col_row(g, 168), cv::Point(13, 11));
}

TEST(Grid, BadCellThrows) {
  const GridParams g;
  const cv::Rect2d face(270, 140, 100, 100);
  for (int cell : {0, -1, 169, 100000}) {
    EXPECT_THROW(sasl::cell_centre(g, face, cell), sasl::Error) << cell;
    EXPECT_THROW(sasl::cell_col_row(g, cell), sasl::Error) << cell;
  }
  try {
    sasl::cell_centre(g, face, 169);
  } catch (const sasl::Error& e) {
    EXPECT_NE(std::string(e.what()).find("169"), std::string::npos) << e.what();
  }
}

TEST(Grid, FaceWithoutSizeThrows) {
  const GridParams g;
  EXPECT_THROW(sasl::pixel_to_cell(g, cv::Rect2d(10, 10, 0, 0), {10, 10}), sasl::Error);
  EXPECT_THROW(sasl::cell_centre(g, cv::Rect2d(10, 10, -5, 5), 1), sasl::Error);
}

TEST(Grid, EqualityComparesEveryField) {
  const GridParams base;
  EXPECT_TRUE(base == GridParams());
  EXPECT_FALSE(base != GridParams());
  GridParams g;
  g.cols = 13;
  EXPECT_NE(g, base);
  g = base;
  g.rows = 11;
  EXPECT_NE(g, base);
  g = base;
  g.cell_per_face = 0.25;
  EXPECT_NE(g, base);
  g = base;
  g.origin_left = 6;
  EXPECT_NE(g, base);
  g = base;
  g.origin_up = 2;
  EXPECT_NE(g, base);
}

}  // namespace
