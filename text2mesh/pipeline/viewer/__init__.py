"""Look at a stylized result: an Open3D window, or an offscreen screenshot without a display.

``PATH`` is a stylize output folder (its ``mesh.ply``, or while it trains its live ``preview.ply``;
the input mesh named by its ``config.json``), a morph folder (its frames, stepped through with
``N`` and ``B``) or any mesh file. In the window, keys switch between the stylized colours and
plain gray geometry (``C``), show the original mesh beside the result (``O``) and switch to the
textured copy (``T``, ``mesh_textured.obj`` of a run baked with ``--texture``); ``--follow``
reloads a running run's preview as it changes. Without a display, a screenshot is rendered by
Open3D raycasting, which needs no window system at all.
"""

from text2mesh.pipeline.viewer.offscreen import offscreen_screenshot
from text2mesh.pipeline.viewer.target import (
                                              ViewOptions,
                                              ViewTarget,
                                              display_available,
                                              resolve_target,
                                              wait_for_first_preview,
)
from text2mesh.pipeline.viewer.web import DEFAULT_WEB_PORT, serve_web
from text2mesh.pipeline.viewer.window import ViewerWindow, show, window_screenshot

__all__ = ["ViewTarget", "ViewOptions", "resolve_target", "display_available", "ViewerWindow", "show",
           "window_screenshot", "offscreen_screenshot", "serve_web", "DEFAULT_WEB_PORT",
           "wait_for_first_preview"]
