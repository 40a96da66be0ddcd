"""One wrist grid: sasltools.grid (the tools, the corpus scripts, the tests) agrees with the native
sasl.pixel_to_cell and sasl.cell_centre, and the add-on's own copy (addon/core/mapping.py, shipped alone in the zip)
agrees with sasltools.grid on every cell, cell centres and pixel_to_cell."""
import importlib.util
import itertools
import math

import pytest

from conftest import ROOT
from sasltools import grid

FACES = [(100.0, 50.0, 80.0, 80.0), (17.5, 3.25, 61.0, 57.0), (300, 120, 97, 97)]


def addon_mapping():
    spec = importlib.util.spec_from_file_location("addon_mapping", ROOT / "addon" / "core" / "mapping.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_addon_grid_is_the_tools_grid():
    m = addon_mapping()
    assert (m.COLS, m.ROWS, m.ORIGIN_LEFT, m.ORIGIN_UP) == (grid.COLS, grid.ROWS, grid.ORIGIN_LEFT, grid.ORIGIN_UP)
    for cell in range(1, grid.CELLS + 1):
        assert m.cell_offset(cell) == grid.GRID.cell_offset(cell), cell
    for bad in (0, grid.CELLS + 1):
        with pytest.raises(ValueError):
            m.cell_offset(bad)
        with pytest.raises(ValueError):
            grid.GRID.cell_offset(bad)


def test_addon_world_to_cell_is_pixel_to_cell_on_every_cell():
    """The add-on's world_to_cell (the grid plane, z up) at each cell's centre and near its corners
    gives the cell sasltools' pixel_to_cell gives at the same place in the image (y down)."""
    m = addon_mapping()
    frame = m.AvatarFrame(face_centre=(0.25, -0.5, 1.6), face_width=0.2)
    face = (-0.1, -0.1, 0.2, 0.2)  # an image face box centred on the origin, as wide as the rig's
    side = 0.1
    for cell in range(1, grid.CELLS + 1):
        right, down = grid.GRID.cell_offset(cell)
        cx, cy = grid.cell_centre(cell, face)
        assert math.isclose(cx, right * side, abs_tol=1e-12) and math.isclose(cy, down * side, abs_tol=1e-12)
        for dx, dy in itertools.product((-0.45, 0.0, 0.45), repeat=2):
            r, d = right + dx, down + dy
            point = (0.25 + r * side, -0.5 - 0.12, 1.6 - d * side)
            assert m.world_to_cell(point, frame) == grid.pixel_to_cell(r * side, d * side, face) == cell
            assert m.world_to_cell(m.cell_to_world(cell, frame), frame) == cell


def test_outside_the_grid():
    m = addon_mapping()
    frame = m.AvatarFrame(face_centre=(0.0, 0.0, 0.0), face_width=2.0)  # cell side 1
    face = (-1.0, -1.0, 2.0, 2.0)
    assert m.world_to_cell((-7.5, 0, 2.5), frame) is None and grid.locate(-7.5, -2.5, face) == (1, False)
    assert m.world_to_cell((7.5, 0, -9.5), frame) is None and grid.locate(7.5, 9.5, face) == (grid.CELLS, False)
    assert grid.locate(-6.5, -2.5, face) == (1, True)


def test_pixel_to_cell_and_cell_centres_are_the_native_ones(core):
    for face in FACES:
        x, y, w, h = face
        side = w * grid.CELL_PER_FACE
        x0, y0 = x + w / 2 - grid.ORIGIN_LEFT * side, y + h / 2 - grid.ORIGIN_UP * side
        for i, j in itertools.product(range(-2, 4 * grid.COLS + 3), range(-2, 4 * grid.ROWS + 3)):
            px, py = x0 + (i + 0.5) * side / 4, y0 + (j + 0.5) * side / 4
            assert grid.pixel_to_cell(px, py, face) == core.pixel_to_cell(px, py, face), (face, px, py)
        for cell in range(1, grid.CELLS + 1):
            nx, ny = core.cell_centre(cell, face)
            gx, gy = grid.cell_centre(cell, face)
            assert math.isclose(nx, gx, abs_tol=1e-9) and math.isclose(ny, gy, abs_tol=1e-9), cell
            assert core.pixel_to_cell(gx, gy, face) == cell
