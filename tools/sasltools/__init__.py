"""Shared by the tools, the corpus scripts and the tests: the wrist grid's geometry (grid.py) and
atomic file writes (atomic.py). Pure Python; the array helpers of grid.Grid use numpy."""
