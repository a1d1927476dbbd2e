"""The viewer in a browser, for a server without a display: Open3D's WebRTC visualizer.

Open3D renders the scene offscreen (Filament on Vulkan; a software driver such as Mesa's llvmpipe
is enough) and streams it to the page it serves; the page takes the mouse and keys back. With
``--follow`` a thread watches the run's ``preview.json`` and swaps the mesh on the GUI thread, the
window title saying the iteration, similarity and state.
"""

from __future__ import annotations

import ctypes.util
import os
import socket
import threading
import time

from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io.colors import GRAY
from text2mesh.pipeline.run.files import FILE_NAMES
from text2mesh.pipeline.run.watch import describe_preview, read_preview_state
from text2mesh.pipeline.viewer.scene import load_scene, paint, read_o3d_mesh
from text2mesh.pipeline.viewer.target import ViewOptions, ViewTarget
from text2mesh.pipeline.viewer.window import preview_stamp

__all__ = ["DEFAULT_WEB_PORT", "check_web", "serve_web"]

DEFAULT_WEB_PORT = 8888
_POLL_S = 0.5


def check_web(port: int) -> None:
    """Refuse, in one line, what would keep the web viewer from starting: no Vulkan driver, a busy port.

    Raises:
        Text2MeshError: naming the problem and the fix.
    """
    if not 1 <= port <= 65535:
        raise ConfigError(f"--web takes a TCP port in 1..65535, got {port}")
    if ctypes.util.find_library("vulkan") is None:
        raise Text2MeshError("--web renders with Vulkan and there is no Vulkan driver here; install one (a software "
                             "one will do: apt-get install libvulkan1 mesa-vulkan-drivers), or use --screenshot FILE.png")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            raise Text2MeshError(f"--web {port}: the port is in use; give another, e.g. --web {port + 1}") from None


def serve_web(target: ViewTarget, options: ViewOptions, port: int = DEFAULT_WEB_PORT) -> None:
    """Serve the view at ``http://localhost:PORT`` until the process is stopped.

    Args:
        target: what to show; with ``options.follow`` its run folder's live preview is reloaded.
        options: the colour mode and the size of the streamed view.
        port: the HTTP port of the page (the stream uses WebRTC on top of it).
    """
    check_web(port)
    if options.follow and target.run_folder is None:
        raise ConfigError("--follow reloads a stylize run folder's live preview; give a run folder, not a file")
    # Open3D reads where to serve from the environment, once, when WebRTC is enabled
    os.environ["WEBRTC_IP"], os.environ["WEBRTC_PORT"] = "localhost", str(port)
    import open3d as o3d  # deferred: about 2 s to import, and only the viewer needs it

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    o3d.visualization.webrtc_server.enable_webrtc()
    app = o3d.visualization.gui.Application.instance
    app.initialize()
    width, height = options.size
    window = o3d.visualization.O3DVisualizer("text2mesh", width, height)
    scene = load_scene(target)
    paint(scene, options.gray)
    window.add_geometry("result", scene.result)
    window.reset_camera_to_default()
    app.add_window(window)
    if options.follow:
        _follow_in_background(app, window, target, options)
    print(f"serving the viewer at http://localhost:{port} (from another machine: ssh -L {port}:localhost:{port} "
          f"this server, then open that address); Ctrl-C stops it", flush=True)
    app.run()


def _follow_in_background(app, window, target: ViewTarget, options: ViewOptions) -> None:
    folder = target.run_folder
    seen = {"stamp": preview_stamp(folder)}

    def watch() -> None:
        while True:
            time.sleep(_POLL_S)
            stamp = preview_stamp(folder)
            state = read_preview_state(folder)
            if stamp is None or stamp == seen["stamp"] or state is None:
                continue
            seen["stamp"] = stamp
            shown = read_o3d_mesh(folder / FILE_NAMES["preview"], target.up)
            if options.gray:
                shown.paint_uniform_color([GRAY] * 3)
            title = f"text2mesh: {describe_preview(state)}"

            def swap(mesh=shown, title=title) -> None:  # on the GUI thread; the camera stays
                window.remove_geometry("result")
                window.add_geometry("result", mesh)
                window.title = title

            app.post_to_main_thread(window, swap)
            print(f"{folder}: {describe_preview(state)}", flush=True)

    threading.Thread(target=watch, name="follow-preview", daemon=True).start()
