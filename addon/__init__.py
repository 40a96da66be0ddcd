"""sasl-avatar: animate an avatar's wrists from a sign-language video (Blender add-on)."""
bl_info = {
    "name": "SASL Avatar",
    "author": "sasl-avatar developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > SASL",
    "description": "Sign video to avatar: face, skin and motion features, libsvm wrist cells, IK keyframes",
    "category": "Animation",
}

from . import operators, panels, preferences, properties  # noqa: E402

_modules = (preferences, properties, operators, panels)


def register():
    for m in _modules:
        m.register()


def unregister():
    for m in reversed(_modules):
        m.unregister()
