"""Look at a stylized result: an Open3D window, or an offscreen screenshot without a display.

``PATH`` is a stylize output folder (its ``mesh.ply``, or while it trains its live ``preview.ply``;
the input mesh named by its ``config.json``), a morph folder (its frames, stepped through with
``N`` and ``B``) or any mesh file. In the window, keys switch between the stylized colours and
plain gray geometry (``C``), show the original mesh beside the result (``O``) and switch to the
textured copy (``T``, ``mesh_textured.obj`` of a run baked with ``--texture``); ``--follow``
reloads a running run's preview as it changes; ``--web`` serves the view to a browser instead
(a WebGL page of ours). Without a display, a screenshot is rendered by Open3D raycasting, which
needs no window system at all.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from text2mesh._lazy import lazy_exports

__all__ = ["ViewTarget", "ViewOptions", "resolve_target", "display_available", "ViewerWindow", "show",
           "window_screenshot", "offscreen_screenshot", "serve_web", "DEFAULT_WEB_PORT",
           "wait_for_first_preview", "check_follow"]

# resolved on first use: `view DIR --follow` refuses a mistyped folder before torch and Open3D are imported
_HOMES = {
    **{name: "text2mesh.pipeline.viewer.target" for name in ("ViewTarget", "ViewOptions", "resolve_target",
                                                             "display_available", "wait_for_first_preview",
                                                             "check_follow")},
    **{name: "text2mesh.pipeline.viewer.window" for name in ("ViewerWindow", "show", "window_screenshot")},
    "offscreen_screenshot": "text2mesh.pipeline.viewer.offscreen",
    "serve_web": "text2mesh.pipeline.viewer.web",
    "DEFAULT_WEB_PORT": "text2mesh.pipeline.viewer.web",
}

if TYPE_CHECKING:
    from text2mesh.pipeline.viewer.offscreen import offscreen_screenshot
    from text2mesh.pipeline.viewer.target import (
        ViewOptions,
        ViewTarget,
        check_follow,
        display_available,
        resolve_target,
        wait_for_first_preview,
    )
    from text2mesh.pipeline.viewer.web import DEFAULT_WEB_PORT, serve_web
    from text2mesh.pipeline.viewer.window import ViewerWindow, show, window_screenshot

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())
