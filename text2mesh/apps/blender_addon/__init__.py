"""text2mesh for Blender: stylize the active object from a text prompt (3D viewport > Sidebar > text2mesh).

The add-on runs the installed ``text2mesh`` command in a child process; Blender's Python never imports
torch or text2mesh. ``text2mesh blender-addon --out FILE.zip`` packs this folder as ``text2mesh_blender``.
The submodules are imported by :func:`register`, not here, so that ``runner`` (no bpy) is testable
outside Blender.
"""

bl_info = {
    "name": "text2mesh",
    "author": "text2mesh contributors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > text2mesh",
    "description": "Stylize the active object from a text prompt with the text2mesh command",
    "category": "3D View",
}

_MODULES = ("properties", "operator", "panel")


def register():
    import importlib

    for name in _MODULES:
        importlib.import_module(f".{name}", __name__).register()


def unregister():
    import importlib

    for name in reversed(_MODULES):
        importlib.import_module(f".{name}", __name__).unregister()
