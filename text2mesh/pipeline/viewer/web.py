"""The viewer in a browser, for a server without a display: a page of ours that draws the meshes with WebGL.

A small HTTP server (the standard library's, on 127.0.0.1) serves the page of :mod:`.web_page`, the
meshes as flat binary arrays and ``state.json`` (what is shown, the run's view, the light); the
browser draws them, so dragging and zooming cost the server nothing and no GPU or display is needed
on it. The page opens at the run's anchor, framed and lit as ``--screenshot`` renders it. With
``--follow`` a thread polls the run's preview follower (:mod:`.follow`, the window's too), swaps the
result for each new preview and prints the iteration, similarity and state; the page polls the
state and keeps its camera.

Why not Open3D's WebRTC visualizer (which this replaced): it renders with Filament on Vulkan and
streams video only when its window redraws. On a small server with a software Vulkan driver the
first frame took 20 to 60 s and a still view sent none, so a browser could show nothing at all; its
native libraries also filled the terminal with engine and STUN lines no Python filter could catch.
"""

from __future__ import annotations

import io
import json
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io.colors import GRAY
from text2mesh.io.images import to_uint8
from text2mesh.pipeline.render.shading import light
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.watch import describe_preview
from text2mesh.pipeline.viewer.follow import POLL_S, PreviewFollower
from text2mesh.pipeline.viewer.scene import load_scene, read_o3d_mesh, read_textured, view_pose
from text2mesh.pipeline.viewer.target import DEFAULT_VIEW, ViewOptions, ViewTarget
from text2mesh.pipeline.viewer.web_page import page_html

__all__ = ["DEFAULT_WEB_PORT", "check_web", "serve_web", "WebScene"]

DEFAULT_WEB_PORT = 8888


def check_web(port: int) -> None:
    """Refuse, in one line, a port the web viewer cannot serve on: out of range, or in use.

    Raises:
        Text2MeshError: naming the problem and the fix.
    """
    if not 1 <= port <= 65535:
        raise ConfigError(f"--web takes a TCP port in 1..65535, got {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        # as the server binds: a port that an earlier viewer left in TIME_WAIT is free to serve on
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            raise Text2MeshError(f"--web {port}: the port is in use; give another, e.g. --web {port + 1}") from None


def _mesh_bytes(vertices: np.ndarray, second: np.ndarray, faces: np.ndarray) -> bytes:
    """One part as the page reads it: positions [V, 3] float32, colours [V, 3] (or UVs [V, 2]) float32,
    triangles [F, 3] uint32, back to back, little-endian."""
    return b"".join(np.ascontiguousarray(array, dtype=dtype).tobytes()
                    for array, dtype in ((vertices, "<f4"), (second, "<f4"), (faces, "<u4")))


def _pose_json(points: np.ndarray, angles: tuple[float, float]) -> dict:
    pose = view_pose(points, angles)
    distance = float(np.linalg.norm(pose.eye - pose.center))
    radius = float(np.linalg.norm(points - pose.center, axis=1).max())
    return {"center": pose.center.tolist(), "distance": distance, "radius": radius, "azimuth": angles[0],
            "elevation": angles[1], "fov": pose.fov}


class WebScene:
    """What the page shows, in the bytes it reads; the follow thread replaces the result.

    Args:
        target: what to show.
        options: the starting colour mode, original beside it, textured copy, and whether to follow.
    """

    def __init__(self, target: ViewTarget, options: ViewOptions) -> None:
        scene = load_scene(target)
        self._lock = threading.Lock()
        self._followed = target.run_folder if options.follow else None
        self._follower = PreviewFollower(self._followed) if self._followed is not None else None
        self._up, self.version = target.up, 0
        self._parts: dict[str, tuple[dict, bytes]] = {}
        self._set_part("result", scene.result, scene.colors)
        angles = target.anchor or DEFAULT_VIEW
        result_points = np.asarray(scene.result.vertices)
        self._poses = {"result": _pose_json(result_points, angles)}
        if scene.original is not None:
            original_points = np.asarray(scene.original.vertices)
            self._set_part("original", scene.original, np.full_like(original_points, GRAY))
            self._poses["original"] = _pose_json(np.concatenate([result_points, original_points]), angles)
        self.texture_png = None
        if target.textured_path is not None:
            self._set_textured(target.textured_path)
        elif options.textured:
            raise ConfigError("--textured: this view has no mesh_textured.obj; bake the run first (cli.py bake RUN)")
        self._start = {"gray": options.gray, "original": options.show_original and scene.original is not None,
                       "textured": options.textured}
        self._caption = self._describe(RunFolder(self._followed).read_preview_state() if self._followed else None,
                                       target.mesh_path)

    def _set_part(self, name: str, mesh, colors: np.ndarray) -> None:
        faces = np.asarray(mesh.triangles)
        data = _mesh_bytes(np.asarray(mesh.vertices), colors, faces)
        self._parts[name] = ({"vertices": len(mesh.vertices), "faces": len(faces), "uv": False}, data)

    def _set_textured(self, path: Path) -> None:
        from PIL import Image  # deferred: only a textured copy needs the image written out

        textured = read_textured(path, self._up)
        corners = textured.vertices[textured.faces].reshape(-1, 3)  # one vertex per corner: UVs are per corner
        faces = np.arange(len(corners), dtype=np.uint32).reshape(-1, 3)
        data = _mesh_bytes(corners, textured.corner_uvs.reshape(-1, 2), faces)
        self._parts["textured"] = ({"vertices": len(corners), "faces": len(faces), "uv": True}, data)
        buffer = io.BytesIO()
        Image.fromarray(to_uint8(textured.texture)).save(buffer, format="PNG")
        self.texture_png = buffer.getvalue()

    def _describe(self, state: dict | None, shown: Path) -> str:
        if self._followed is None:
            return f"text2mesh: {shown}"
        if state is None:
            return f"text2mesh: {self._followed}: waiting for the run's next preview"
        return f"text2mesh: {self._followed}: {describe_preview(state)}"

    def state_json(self) -> bytes:
        """``state.json``: the version of the meshes, the caption, the parts' sizes and addresses, the run's
        view of the result (and of it with the original beside it), the starting modes and the light."""
        with self._lock:
            parts = {name: dict(info, url=f"mesh/{name}?v={self.version}") for name, (info, _) in self._parts.items()}
            state = {"version": self.version, "caption": self._caption, "parts": parts, "poses": self._poses,
                     "start": self._start, "light": [float(light(0.0)), float(light(1.0) - light(0.0))],
                     "gray": GRAY, "texture": "texture.png" if self.texture_png is not None else None}
        return json.dumps(state).encode("utf-8")

    def part_bytes(self, name: str) -> bytes | None:
        """The current bytes of the part ``name`` (result, original, textured); None when there is none."""
        with self._lock:
            part = self._parts.get(name)
        return None if part is None else part[1]

    def follow_step(self) -> str | None:
        """Show the run's preview if the run wrote a new one since the last; returns the line that says
        what it shows (None when there was nothing new, or the view does not follow a run)."""
        preview = None if self._follower is None else self._follower.poll()
        if preview is None:
            return None
        shown = read_o3d_mesh(preview.mesh_path, self._up)
        colors = (np.asarray(shown.vertex_colors) if shown.has_vertex_colors()
                  else np.full((len(shown.vertices), 3), GRAY))
        with self._lock:
            self._set_part("result", shown, colors)
            self._caption = self._describe(preview.state, preview.mesh_path)
            self.version += 1
        return preview.line

    def follow(self, stop: threading.Event) -> None:
        """Reload the preview whenever it changes, until ``stop`` is set (the follow thread's body)."""
        while not stop.wait(POLL_S):
            try:
                line = self.follow_step()
            except Text2MeshError as error:  # a preview this reader refuses: say so, keep the last one shown
                print(f"{self._followed}: the new preview was not shown: {error}", flush=True)
                continue
            if line is not None:
                print(line, flush=True)


def _handler(scene: WebScene, page: bytes):
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (the standard library's name)
            path = self.path.split("?", 1)[0]
            part = scene.part_bytes(path[len("/mesh/"):]) if path.startswith("/mesh/") else None
            if path in ("/", "/index.html"):
                self._send(page, "text/html; charset=utf-8")
            elif path == "/state.json":
                self._send(scene.state_json(), "application/json")
            elif part is not None:
                self._send(part, "application/octet-stream")
            elif path == "/texture.png" and scene.texture_png is not None:
                self._send(scene.texture_png, "image/png")
            else:
                self.send_error(404)

        def _send(self, body: bytes, kind: str) -> None:
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")  # a new preview is new bytes at the same address
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format, *args) -> None:  # noqa: A002
            pass  # a line per request would bury the follow lines

    return Handler


def serve_web(target: ViewTarget, options: ViewOptions, port: int = DEFAULT_WEB_PORT) -> None:
    """Serve the view at ``http://localhost:PORT`` until the process is stopped (Ctrl-C).

    Args:
        target: what to show; with ``options.follow`` its run folder's live preview is reloaded.
        options: the colour mode, the original beside it, the textured copy and the size of the view.
        port: the HTTP port, on 127.0.0.1 only (another machine reaches it through an SSH tunnel).

    Raises:
        Text2MeshError: a busy port, --follow of a mesh file, --textured without a textured copy.
    """
    check_web(port)
    if options.follow and target.run_folder is None:
        raise ConfigError("--follow reloads a stylize run folder's live preview; give a run folder, not a file")
    scene = WebScene(target, options)
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port), _handler(scene, page_html(*options.size)))
    except OSError:
        raise Text2MeshError(f"--web {port}: the port is in use; give another, e.g. --web {port + 1}") from None
    server.daemon_threads = True
    stop = threading.Event()
    if options.follow:
        threading.Thread(target=scene.follow, args=(stop,), name="follow-preview", daemon=True).start()
    print(f"serving the viewer at http://localhost:{port} (from another machine: ssh -L {port}:localhost:{port} "
          f"this server, then open that address); Ctrl-C stops it", flush=True)
    try:
        server.serve_forever(poll_interval=0.25)
    finally:
        stop.set()
        server.server_close()
