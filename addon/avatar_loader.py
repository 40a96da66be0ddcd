"""Our avatar's builder: shipped inside the add-on zip as avatar_builder.py, or read from the
source tree's avatar/build_avatar.py during development."""
import importlib.util
import os

from . import bridge


def _load():
    try:
        from . import avatar_builder  # the installed zip
        return avatar_builder
    except ImportError:
        path = os.path.join(bridge.SOURCE_ROOT, "avatar", "build_avatar.py")
        spec = importlib.util.spec_from_file_location("sasl_avatar_builder", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module


def build_avatar(scene=None):
    return _load().build_avatar(scene)
