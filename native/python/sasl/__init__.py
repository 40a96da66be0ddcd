"""sasl-avatar's native core for Python (and Blender): re-exports the compiled ``_core`` module."""
from ._core import *  # noqa: F401,F403
from ._core import Error, Cancelled, __version__  # noqa: F401
