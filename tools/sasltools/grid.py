"""The wrist grid (native/include/sasl/grid.hpp; docs/design.md, "The wrist grid"): 14 columns x 12
rows of square cells of side half the face detector's box width, the top-left corner 7 cells left of
and 3 cells above the face centre; cells 1-based, row-major from the top left (1..168).

pixel_to_cell agrees with the native sasl.pixel_to_cell. The add-on keeps its own copy of the
constants (addon/core/mapping.py, shipped on its own in the zip); tests/python/test_grid.py checks
that it agrees with this module on every cell.
"""
import math

COLS, ROWS = 14, 12
CELL_PER_FACE = 0.5          # cell side / face box width
ORIGIN_LEFT, ORIGIN_UP = 7.0, 3.0  # the grid's top-left corner, in cells from the face centre
CELLS = COLS * ROWS


class Grid:
    """A wrist grid: cols x rows square cells of side face width * cell_per_face; the top-left
    corner origin_left cells left of and origin_up cells above the face centre. The defaults are the
    grid every model uses unless its header says otherwise."""

    def __init__(self, cols=COLS, rows=ROWS, cell_per_face=CELL_PER_FACE, origin_left=ORIGIN_LEFT,
                 origin_up=ORIGIN_UP):
        self.cols, self.rows = int(cols), int(rows)
        self.cell_per_face = float(cell_per_face)
        self.origin_left, self.origin_up = float(origin_left), float(origin_up)

    @classmethod
    def of_model(cls, model):
        return cls(**model.grid)

    def as_dict(self):
        return {"cols": self.cols, "rows": self.rows, "cell_per_face": self.cell_per_face,
                "origin_left": self.origin_left, "origin_up": self.origin_up}

    def is_default(self):
        return self.as_dict() == Grid().as_dict()

    @property
    def cells(self):
        return self.cols * self.rows

    def layout(self, face):
        """(cell side, x, y of the grid's top-left corner) in pixels for a face box (x, y, w, h)."""
        x, y, w, h = (float(v) for v in face)
        side = w * self.cell_per_face
        cx, cy = x + w / 2, y + h / 2
        return side, cx - self.origin_left * side, cy - self.origin_up * side

    def locate(self, px, py, face):
        """(cell, inside): the cell under pixel (px, py), points outside the grid clamped onto its
        border cells, and whether the point was inside the grid."""
        side, x0, y0 = self.layout(face)
        col = math.floor((px - x0) / side)
        row = math.floor((py - y0) / side)
        inside = 0 <= col < self.cols and 0 <= row < self.rows
        col = int(min(max(col, 0), self.cols - 1))
        row = int(min(max(row, 0), self.rows - 1))
        return row * self.cols + col + 1, inside

    def pixel_to_cell(self, px, py, face):
        """The cell under pixel (px, py), clamped onto the grid (as sasl.pixel_to_cell)."""
        return self.locate(px, py, face)[0]

    def col_row_of(self, cell):
        """(column, row), 0-based, of one cell."""
        if not 1 <= cell <= self.cells:
            raise ValueError(f"cell {cell} outside 1..{self.cells}")
        return (cell - 1) % self.cols, (cell - 1) // self.cols

    def cell_offset(self, cell):
        """A cell's centre relative to the face centre, in cell sides: (right, down) as in the image."""
        col, row = self.col_row_of(cell)
        return col + 0.5 - self.origin_left, row + 0.5 - self.origin_up

    def cell_centre(self, cell, face):
        """A cell's centre in pixels."""
        side, x0, y0 = self.layout(face)
        col, row = self.col_row_of(cell)
        return x0 + (col + 0.5) * side, y0 + (row + 0.5) * side

    def cell_rect(self, cell, face):
        """(x0, y0, x1, y1) of a cell in pixels."""
        side, x0, y0 = self.layout(face)
        col, row = (cell - 1) % self.cols, (cell - 1) // self.cols
        return x0 + col * side, y0 + row * side, x0 + (col + 1) * side, y0 + (row + 1) * side

    def outline(self, face):
        """(x0, y0, x1, y1) of the whole grid in pixels."""
        side, x0, y0 = self.layout(face)
        return x0, y0, x0 + self.cols * side, y0 + self.rows * side

    # Arrays of cells (numpy)

    def col_row(self, cells):
        import numpy as np
        c = np.asarray(cells) - 1
        return c % self.cols, c // self.cols

    def chebyshev(self, a, b):
        import numpy as np
        ca, ra = self.col_row(a)
        cb, rb = self.col_row(b)
        return np.maximum(np.abs(ca - cb), np.abs(ra - rb))

    def squared_distances(self):
        """(cells, cells) squared Euclidean distance between cell centres, in cells."""
        import numpy as np
        col, row = self.col_row(np.arange(1, self.cells + 1))
        return (col[:, None] - col[None, :]) ** 2 + (row[:, None] - row[None, :]) ** 2


GRID = Grid()  # the default grid


def pixel_to_cell(px, py, face):
    return GRID.pixel_to_cell(px, py, face)


def locate(px, py, face):
    return GRID.locate(px, py, face)


def cell_centre(cell, face):
    return GRID.cell_centre(cell, face)
