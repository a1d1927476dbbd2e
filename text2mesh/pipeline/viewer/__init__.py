"""Look at a result: an Open3D window, the same view served to a browser, or a screenshot without a display.

``PATH`` is a stylize run folder (its ``mesh.ply``, or while it trains its live ``preview.ply``;
the input mesh named by its ``config.json``), a morph folder (its frames, stepped through with
``N`` and ``B``) or any mesh file. The modules, in the order they build on each other:

- :mod:`.target`: what to show (:class:`ViewTarget`) and how (:class:`ViewOptions`); the one-line
  refusals of a ``--follow`` that would wait on nothing, and the wait for a run's first preview.
- :mod:`.scene`: the meshes read into Open3D (the result, the original beside it, the textured
  copy), the camera that frames them and the renderer's light in their colours.
- :mod:`.follow`: ``--follow``'s one follower of a running run's live preview, which both the
  window and the web viewer poll for each new preview to show.
- :mod:`.window`: the Open3D window; keys switch between the stylized colours and plain gray
  geometry (``C``), show the original beside the result (``O``), switch to the textured copy
  (``T``, ``mesh_textured.obj`` of a baked run) and step a morph's frames; ``--follow`` reloads
  the preview as the run writes it, the camera staying where the user put it.
- :mod:`.offscreen`: ``--screenshot`` without a display, by Open3D ray casting (no window system).
- :mod:`.web` and :mod:`.web_page`: ``--web``, a small HTTP server on 127.0.0.1 and the WebGL page of
  ours it serves, for a server without a display (the browser draws; ``--follow`` works there too).

Names resolve on first use, so ``view DIR --follow`` refuses a mistyped folder before torch and
Open3D are imported.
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
