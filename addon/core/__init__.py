"""Blender-side logic without UI: cell mapping, keyframes, animation, preview images."""
