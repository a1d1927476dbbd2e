"""The docs' screenshot of the add-on's panel: Blender with a window, on a virtual screen.

    python cli.py blender-addon --out /tmp/t2m.zip
    blender -b --factory-startup --python-expr "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/t2m.blend')"
    BLENDER_USER_SCRIPTS=/tmp/t2m-scripts xvfb-run -a -s "-screen 0 1400x900x24" \
        blender --factory-startup /tmp/t2m.blend --python scripts/blender_panel_screenshot.py -- /tmp/t2m.zip OUT.png

The docs' image is the sidebar's corner of OUT.png: cropped to (560, 0, 1156, 500) and quantized to 96
colours with Pillow. Opening a saved .blend keeps the splash screen away. Blender 3.4 has no API that picks a sidebar tab, so
the script clicks the tab with X's XTest extension (libxtst6), as a user would.
"""

import ctypes
import sys

import bpy

addon, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.preferences.addon_install(filepath=addon, overwrite=True)
bpy.ops.preferences.addon_enable(module="text2mesh_blender")
sphere = bpy.data.objects.get("Cube")
for name in ("Body", "Lid"):
    sphere.data.materials.append(bpy.data.materials.new(name))
settings = bpy.context.scene.text2mesh
settings.prompt, settings.iterations, settings.texture = "a box made of wicker", 300, 1024
lid = settings.regions.add()
lid.name, lid.prompt = "Lid", "brushed brass"
window = bpy.context.window_manager.windows[0]
area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
area.spaces.active.show_region_ui = True


def click_tab():
    """Click the sidebar's text2mesh tab through XTest (Blender 3.4 has no API that picks a tab)."""
    x11, xtest = ctypes.CDLL("libX11.so.6"), ctypes.CDLL("libXtst.so.6")
    x11.XOpenDisplay.restype = ctypes.c_void_p
    display = ctypes.c_void_p(x11.XOpenDisplay(None))
    ui = next(r for r in area.regions if r.type == "UI")
    # the tabs run down the sidebar's right edge: Item, Tool, View, then text2mesh (at 230 px from the top of
    # the 3D view in the factory layout at this screen size); window y counts downwards
    x = ui.x + ui.width - 10
    y = window.height - (area.y + area.height) + 230
    xtest.XTestFakeMotionEvent(display, -1, x, y, 0)
    xtest.XTestFakeButtonEvent(display, 1, True, 0)
    xtest.XTestFakeButtonEvent(display, 1, False, 0)
    x11.XFlush(display)
    return None


def shoot():
    with bpy.context.temp_override(window=window, area=area):
        bpy.ops.screen.screenshot_area(filepath=out)
    bpy.ops.wm.quit_blender()


bpy.app.timers.register(click_tab, first_interval=2.0)  # after the window has drawn the sidebar
bpy.app.timers.register(shoot, first_interval=4.0)
